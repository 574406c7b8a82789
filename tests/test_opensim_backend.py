"""OpenSim backend: export, worker tasks and physics checks (OpenSim runs in a subprocess)."""
from __future__ import annotations

import copy
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gaitioc.errors import WorkerError
from gaitioc.model.description import ModelDescription, PathPolynomial
from gaitioc.model.paths import exponents, n_monomials, polynomial
from gaitioc.opensim_backend import client

pytestmark = [
    pytest.mark.oracle,
    pytest.mark.skipif(not client.is_available(), reason="opensim is not importable"),
]

PRESETS = Path(__file__).resolve().parents[1] / "src" / "gaitioc" / "model" / "presets"
NAMES = ["gait9dof18musc", "gait11dof18musc", "gait12dof18musc"]
REFERENCE_2D_GAIT = Path("/work/shared/anchors/opensim-models/2D_gait.osim")

SPANS = {
    "hamstrings": ["hip_flexion", "knee_angle"], "bifemsh": ["knee_angle"], "glut_max": ["hip_flexion"],
    "iliopsoas": ["hip_flexion"], "rect_fem": ["hip_flexion", "knee_angle"], "vasti": ["knee_angle"],
    "gastroc": ["knee_angle", "ankle_angle"], "soleus": ["ankle_angle"], "tib_ant": ["ankle_angle"],
}


def load(name: str) -> ModelDescription:
    return ModelDescription.load(PRESETS / f"{name}.json")


def with_polynomials(desc: ModelDescription, order: int = 3, seed: int = 0) -> ModelDescription:
    """A copy of ``desc`` with a synthetic polynomial path on every muscle."""
    desc = copy.deepcopy(desc)
    rng = np.random.default_rng(seed)
    for m in desc.muscles:
        base, side = m.name.rsplit("_", 1)
        coords = [f"{c}_{side}" for c in SPANS[base]]
        coef = 0.01 * rng.normal(size=n_monomials(len(coords), order))
        coef[0] = m.optimal_fiber_length + m.tendon_slack_length
        m.path_polynomial = PathPolynomial(coordinates=coords, order=order, coefficients=list(coef))
    return desc.validate()


def polynomial_gradient(q: np.ndarray, coefficients, order: int) -> np.ndarray:
    """Exact ∂l/∂q of the polynomial at one point (NumPy)."""
    grad = np.zeros(len(q))
    for c, e in zip(coefficients, exponents(len(q), order)):
        for i, ei in enumerate(e):
            if ei:
                term = c * ei * q[i] ** (ei - 1)
                for j, ej in enumerate(e):
                    if j != i:
                        term *= q[j] ** ej
                grad[i] += term
    return grad


def sample_states(desc: ModelDescription, n: int, seed: int, pelvis_height: float):
    rng = np.random.default_rng(seed)
    names = desc.coordinate_names
    q = np.zeros((n, len(names)))
    for i, c in enumerate(desc.coordinates):
        if c.kind == "rotational":
            lo, hi = c.range
            q[:, i] = rng.uniform(max(lo, -1.0), min(hi, 1.0), size=n)
    q[:, names.index("pelvis_tilt")] *= 0.2
    q[:, names.index("pelvis_ty")] = pelvis_height
    qdot = rng.normal(scale=0.5, size=q.shape)
    qddot = rng.normal(size=q.shape)
    act = rng.uniform(0.01, 1.0, size=(n, len(desc.muscles)))
    return q, qdot, qddot, act


@pytest.fixture(scope="module")
def geometry_exports(tmp_path_factory):
    d = tmp_path_factory.mktemp("osim")
    return {n: client.export_osim(load(n), d / f"{n}_geometry.osim", paths="geometry") for n in NAMES}


@pytest.fixture(scope="module")
def poly11(tmp_path_factory):
    desc = with_polynomials(load("gait11dof18musc"))
    path = client.export_osim(desc, tmp_path_factory.mktemp("osim") / "poly11.osim", paths="polynomial")
    return desc, path


# -- process isolation -------------------------------------------------------------------------
def test_client_imports_neither_opensim_nor_casadi():
    code = ("import sys, gaitioc.opensim_backend.client; "
            "assert 'opensim' not in sys.modules and 'casadi' not in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_worker_does_not_import_casadi():
    code = ("import sys, gaitioc.opensim_backend.worker, gaitioc.opensim_backend.export; "
            "assert 'casadi' not in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_worker_errors_are_one_line(geometry_exports):
    with pytest.raises(WorkerError, match="unknown task"):
        client.call("no_such_task")
    with pytest.raises(WorkerError, match="no coordinate") as info:
        client.path_lengths(geometry_exports["gait9dof18musc"], ["nope"], np.zeros((1, 1)), [])
    assert "\n" not in str(info.value)


# -- export and evaluate -----------------------------------------------------------------------
@pytest.mark.parametrize("name", NAMES)
def test_geometry_export_loads_and_mass_matrix(name, geometry_exports):
    desc = load(name)
    names = desc.coordinate_names
    q, qdot, qddot, act = sample_states(desc, 2, seed=1, pelvis_height=0.94)
    # evaluate reloads the printed file with opensim.Model(path).initSystem() in the worker
    out = client.evaluate(geometry_exports[name], names, desc.muscle_names, q, qdot, qddot, act)
    n, nq, nm = 2, len(names), len(desc.muscles)
    shapes = {"mass_matrix": (n, nq, nq), "inverse_dynamics": (n, nq), "mt_length": (n, nm),
              "mt_lengthening_speed": (n, nm), "moment_arm": (n, nm, nq), "muscle_force": (n, nm),
              "passive_torque": (n, len(desc.passive_torques)), "contact_force": (n, len(desc.contacts), 3),
              "generalized_force_all": (n, nq)}
    for key, shape in shapes.items():
        assert out[key].shape == shape, key
        assert np.all(np.isfinite(out[key])), key
    M = out["mass_matrix"]
    np.testing.assert_allclose(M, M.transpose(0, 2, 1), atol=1e-12)
    tx, ty = names.index("pelvis_tx"), names.index("pelvis_ty")
    np.testing.assert_allclose(M[:, tx, tx], desc.total_mass, rtol=1e-12)
    np.testing.assert_allclose(M[:, ty, ty], desc.total_mass, rtol=1e-12)
    np.testing.assert_allclose(M[:, tx, ty], 0.0, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(M) > 0)
    assert out["passive_torque_names"] == [t.name for t in desc.passive_torques]


def test_inverse_dynamics_static_and_linear_in_qddot(geometry_exports):
    desc = load("gait9dof18musc")
    names = desc.coordinate_names
    q, qdot, qddot, act = sample_states(desc, 2, seed=2, pelvis_height=1.2)
    q[0] = 0.0
    q[0, names.index("pelvis_ty")] = 1.2
    qdot[0] = 0.0
    qddot[0] = 0.0
    out = client.evaluate(geometry_exports["gait9dof18musc"], names, desc.muscle_names, q, qdot, qddot, act)
    tau = out["inverse_dynamics"]
    # standing still: actuators must hold the weight (τ_ty = +m g), no horizontal force
    assert tau[0, names.index("pelvis_ty")] == pytest.approx(desc.total_mass * desc.gravity, rel=1e-12)
    assert tau[0, names.index("pelvis_tx")] == pytest.approx(0.0, abs=1e-9)
    # τ(q̈) − τ(0) = M q̈ (evaluate the same state with zero q̈)
    out0 = client.evaluate(geometry_exports["gait9dof18musc"], names, desc.muscle_names, q[1:], qdot[1:],
                           np.zeros_like(qddot[1:]), act[1:])
    np.testing.assert_allclose(tau[1] - out0["inverse_dynamics"][0], out["mass_matrix"][1] @ qddot[1],
                               rtol=1e-9, atol=1e-9)


def test_generalized_force_all_airborne(poly11):
    """With no contact, the applied generalized force is Rᵀ F_muscle + passive torques."""
    desc, path = poly11
    names = desc.coordinate_names
    q, qdot, qddot, act = sample_states(desc, 3, seed=3, pelvis_height=1.6)
    out = client.evaluate(path, names, desc.muscle_names, q, qdot, qddot, act)
    assert np.abs(out["contact_force"]).max() < 1e-3
    expected = np.einsum("kmi,km->ki", out["moment_arm"], out["muscle_force"])
    for j, t in enumerate(desc.passive_torques):
        expected[:, names.index(t.coordinate)] += out["passive_torque"][:, j]
    np.testing.assert_allclose(out["generalized_force_all"], expected, rtol=1e-9, atol=1e-8)
    assert np.all(out["muscle_force"] > 0)


def test_passive_torque_expression(poly11):
    desc, path = poly11
    names = desc.coordinate_names
    q, qdot, qddot, act = sample_states(desc, 2, seed=4, pelvis_height=1.6)
    out = client.evaluate(path, names, desc.muscle_names, q, qdot, qddot, act)
    for j, t in enumerate(desc.passive_torques):
        x, v = q[:, names.index(t.coordinate)], qdot[:, names.index(t.coordinate)]
        if t.kind == "double_exponential":
            k1, k2, k3, k4 = t.k
            th1, th2 = t.theta
            ref = k1 * np.exp(k2 * (x - th2)) + k3 * np.exp(k4 * (x - th1)) - t.damping * v
        else:
            ref = -t.stiffness * (x - t.rest_angle) - t.damping * v
        np.testing.assert_allclose(out["passive_torque"][:, j], ref, rtol=1e-12, atol=1e-12)


def test_contact_force_is_on_the_sphere_and_upward(geometry_exports):
    desc = load("gait11dof18musc")
    names = desc.coordinate_names
    q = np.zeros((1, len(names)))
    q[0, names.index("pelvis_ty")] = 0.90  # feet pressed into the floor
    z = np.zeros_like(q)
    out = client.evaluate(geometry_exports["gait11dof18musc"], names, desc.muscle_names, q, z, z,
                          np.full((1, len(desc.muscles)), 0.01))
    f = out["contact_force"][0]
    assert np.all(f[:, 1] > 1.0)  # every sphere penetrates: the floor pushes it up
    np.testing.assert_allclose(f[:, 2], 0.0, atol=1e-9)
    # total vertical contact force = the generalized force on pelvis_ty from contacts (+ muscles: 0)
    assert out["generalized_force_all"][0, names.index("pelvis_ty")] == pytest.approx(f[:, 1].sum(), rel=1e-9)


# -- paths -------------------------------------------------------------------------------------
def test_polynomial_path_matches_numpy(poly11):
    desc, path = poly11
    names = desc.coordinate_names
    q, qdot, qddot, act = sample_states(desc, 4, seed=5, pelvis_height=1.6)
    out = client.evaluate(path, names, desc.muscle_names, q, qdot, qddot, act)
    for k in range(q.shape[0]):
        for j, m in enumerate(desc.muscles):
            pp = m.path_polynomial
            idx = [names.index(c) for c in pp.coordinates]
            x = q[k, idx]
            assert out["mt_length"][k, j] == pytest.approx(polynomial(list(x), pp.coefficients, pp.order), abs=1e-12)
            dl = np.zeros(len(names))
            dl[idx] = polynomial_gradient(x, pp.coefficients, pp.order)
            np.testing.assert_allclose(out["moment_arm"][k, j], -dl, atol=1e-12)
            assert out["mt_lengthening_speed"][k, j] == pytest.approx(dl @ qdot[k], abs=1e-12)


def test_path_lengths_polynomial(poly11):
    desc, path = poly11
    coords = ["hip_flexion_r", "knee_angle_r", "ankle_angle_r"]
    muscles = ["hamstrings_r", "gastroc_r", "soleus_r"]
    rng = np.random.default_rng(6)
    q = rng.uniform(-1.0, 0.5, size=(50, 3))
    out = client.path_lengths(path, coords, q, muscles)
    assert out["length"].shape == (50, 3) and out["moment_arm"].shape == (50, 3, 3)
    for j, name in enumerate(muscles):
        pp = next(m for m in desc.muscles if m.name == name).path_polynomial
        idx = [coords.index(c) for c in pp.coordinates]
        for k in range(q.shape[0]):
            x = q[k, idx]
            assert out["length"][k, j] == pytest.approx(polynomial(list(x), pp.coefficients, pp.order), abs=1e-12)
            dl = np.zeros(3)
            dl[idx] = polynomial_gradient(x, pp.coefficients, pp.order)
            np.testing.assert_allclose(out["moment_arm"][k, j], -dl, atol=1e-12)


def test_geometry_moment_arms_are_minus_dl_dq(geometry_exports):
    """Within the coordinate ranges. (Beyond the knee's range, knee > 0.1745, OpenSim's own
    computeMomentArm of the moving patellar points disagrees with −dl/dq: a property of the
    published model, reproduced identically by 2D_gait.osim.)"""
    desc = load("gait9dof18musc")
    coords = ["hip_flexion_r", "knee_angle_r", "ankle_angle_r"]
    rng = np.random.default_rng(7)
    q = np.column_stack([rng.uniform(desc.coordinate(c).range[0] + 1e-3, desc.coordinate(c).range[1] - 1e-3, size=5)
                         for c in coords])
    h = 1e-6
    pts = [q]
    for i in range(3):
        e = np.zeros(3)
        e[i] = h
        pts += [q + e, q - e]
    out = client.path_lengths(geometry_exports["gait9dof18musc"], coords, np.vstack(pts), desc.muscle_names)
    L = out["length"].reshape(7, 5, -1)
    for i in range(3):
        fd = -(L[1 + 2 * i] - L[2 + 2 * i]) / (2 * h)
        np.testing.assert_allclose(out["moment_arm"][:5, :, i], fd, atol=1e-8)


@pytest.mark.skipif(not REFERENCE_2D_GAIT.exists(), reason="reference 2D_gait.osim not available")
def test_geometry_paths_reproduce_published_model(geometry_exports):
    """The gait9dof18musc geometric paths equal OpenSim Moco's 2D_gait.osim muscle paths."""
    desc = load("gait9dof18musc")
    coords = ["hip_flexion_r", "knee_angle_r", "ankle_angle_r", "hip_flexion_l", "knee_angle_l", "ankle_angle_l"]
    rng = np.random.default_rng(8)
    q = np.column_stack([rng.uniform(*desc.coordinate(c).range, size=40) for c in coords])
    ours = client.path_lengths(geometry_exports["gait9dof18musc"], coords, q, desc.muscle_names)
    ref = client.path_lengths(REFERENCE_2D_GAIT, coords, q, desc.muscle_names)
    np.testing.assert_allclose(ours["length"], ref["length"], atol=1e-12)
    np.testing.assert_allclose(ours["moment_arm"], ref["moment_arm"], atol=1e-12)


@pytest.mark.parametrize("name", ["gait9dof18musc", "gait12dof18musc"])
def test_polynomial_export_other_presets(name, tmp_path):
    desc = with_polynomials(load(name), order=2, seed=9)
    path = client.export_osim(desc, tmp_path / f"{name}.osim", paths="polynomial")
    text = path.read_text()
    assert text.count("<FunctionBasedPath") == len(desc.muscles)
    assert "<MultivariatePolynomialFunction" in text


# -- simulate ----------------------------------------------------------------------------------
def test_simulate_short(geometry_exports):
    desc = load("gait9dof18musc")
    names = desc.coordinate_names
    q0 = np.array([c.default for c in desc.coordinates])
    q0[names.index("pelvis_ty")] = 1.2  # airborne: smooth, fast
    nm = len(desc.muscles)
    out = client.simulate(geometry_exports["gait9dof18musc"], names, desc.muscle_names, q0, np.zeros(len(names)),
                          np.full(nm, 0.05), np.full(nm, 0.6), t_final=0.05, report_dt=0.01)
    assert out["time"].shape == (6,)
    assert out["q"].shape == (6, len(names)) and out["qdot"].shape == (6, len(names))
    assert out["activation"].shape == (6, nm)
    np.testing.assert_allclose(out["q"][0], q0, atol=1e-12)
    a = out["activation"][:, 0]
    assert a[0] == pytest.approx(0.05) and np.all(np.diff(a) > 0) and a[-1] < 0.6
    # free flight: the centre of mass falls at g; the pelvis height roughly follows ½ g t²
    drop = q0[names.index("pelvis_ty")] - out["q"][-1, names.index("pelvis_ty")]
    assert 0.5 * 0.5 * desc.gravity * 0.05**2 < drop < 2.0 * 0.5 * desc.gravity * 0.05**2
