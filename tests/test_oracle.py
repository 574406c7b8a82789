"""Our CasADi dynamics against OpenSim 4.6 evaluating the exported .osim (the independent oracle).

OpenSim runs in a worker process (its bundled CasADi clashes with the casadi wheel). For each preset
we draw 60 random states within the joint ranges — feet near the floor so that contact spheres are
loaded — and compare every term of the equations of motion. Tolerances:

- rigid-body terms (mass matrix, inverse dynamics): 1e-9 relative to the largest entry;
- muscle–tendon lengths, velocities, moment arms (the same polynomial in both): 1e-9 m;
- muscle, passive and contact forces and their generalised sum: 1e-7 relative (+ 1e-7 N absolute);
- fitted polynomial paths against OpenSim's published geometric paths: ≤ 3 mm length error over
  the whole coordinate ranges; moment-arm error ≤ 30 mm there and ≤ 5 mm within the gait bounds;
- a 0.3 s drop onto the floor, our explicit dynamics (SciPy Radau) against OpenSim's Manager
  (CPodes), both at tolerance 1e-9: joint angles within 1e-6 rad, pelvis position within 1e-6 m
  (observed: ≤ 3.3e-9 rad and ≤ 1.6e-10 m).
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from gaitioc.model import PRESETS, load_preset
from gaitioc.model.bounds import gait_bounds
from gaitioc.model.dynamics import GaitModel
from gaitioc.model.kinematics import body_poses, point_position
from gaitioc.model.states import random_states
from gaitioc.opensim_backend import client
from gaitioc.opensim_backend.pathfit import fit_errors

pytestmark = pytest.mark.oracle
N_STATES = 60


@pytest.fixture(scope="module", params=PRESETS)
def case(request, tmp_path_factory):
    desc = load_preset(request.param)
    osim = tmp_path_factory.mktemp(request.param) / "model.osim"
    client.export_osim(desc, osim, paths="polynomial")
    return desc, GaitModel(desc), str(osim)


@pytest.fixture(scope="module")
def evaluated(case):
    desc, model, osim = case
    q, qdot, qddot, a = random_states(desc, N_STATES, seed=7)
    ref = client.evaluate(osim, model.coordinate_names, model.muscle_names, q, qdot, qddot, a)
    return q, qdot, qddot, a, ref


def ours(fn, *args):
    """Evaluate a casadi Function over samples (rows) and stack the results."""
    mapped = fn.map(args[0].shape[0])
    out = mapped(*[np.asarray(x).T for x in args])
    return np.asarray(out).T if not isinstance(out, (list, tuple)) else [np.asarray(o).T for o in out]


def assert_rel(actual, expected, rtol, atol=0.0):
    scale = np.max(np.abs(expected))
    assert np.max(np.abs(actual - expected)) <= rtol * scale + atol, (
        f"max error {np.max(np.abs(actual - expected)):.3e} vs scale {scale:.3e}")


def test_at_least_some_states_load_the_feet(case, evaluated):
    *_, ref = evaluated
    loaded = (ref["contact_force"][:, :, 1] > 1.0).any(axis=1)
    assert loaded.sum() >= N_STATES // 4


def test_mass_matrix(case, evaluated):
    desc, model, _ = case
    q, *_rest, ref = evaluated
    for k in range(N_STATES):
        assert_rel(np.asarray(model.mass_matrix(q[k])), ref["mass_matrix"][k], 1e-9)


def test_inverse_dynamics(case, evaluated):
    desc, model, _ = case
    q, qdot, qddot, _a, ref = evaluated
    assert_rel(ours(model.inverse_dynamics, q, qdot, qddot), ref["inverse_dynamics"], 1e-9)


def test_muscle_tendon_lengths_velocities_and_moment_arms(case, evaluated):
    desc, model, _ = case
    q, qdot, _qdd, _a, ref = evaluated
    assert np.max(np.abs(ours(model.mt_length, q) - ref["mt_length"])) < 1e-9
    assert np.max(np.abs(ours(model.mt_velocity, q, qdot) - ref["mt_lengthening_speed"])) < 1e-9
    for k in range(N_STATES):
        assert np.max(np.abs(np.asarray(model.moment_arms(q[k])) - ref["moment_arm"][k])) < 1e-9


def test_muscle_forces(case, evaluated):
    desc, model, _ = case
    q, qdot, _qdd, a, ref = evaluated
    ok = np.isfinite(ref["muscle_force"])
    assert ok.all()
    assert_rel(ours(model.muscle_forces, a, q, qdot), ref["muscle_force"], 1e-7, 1e-7)


def test_passive_torques(case, evaluated):
    desc, model, _ = case
    q, qdot, _qdd, _a, ref = evaluated
    assert_rel(ours(model.passive_torques, q, qdot), ref["passive_torque"], 1e-9, 1e-9)


def test_contact_forces(case, evaluated):
    desc, model, _ = case
    q, qdot, _qdd, _a, ref = evaluated
    for k in range(N_STATES):
        f = np.asarray(model.contact_forces(q[k], qdot[k])).T
        assert_rel(f, ref["contact_force"][k], 1e-7, 1e-7)


def test_all_generalised_forces(case, evaluated):
    """Muscles (via moment arms), passive torques and contacts (via Jᵀf) together."""
    desc, model, _ = case
    q, qdot, _qdd, a, ref = evaluated
    e_act = np.zeros((N_STATES, model.n_actuators))
    assert_rel(ours(model.generalised_forces, q, qdot, a, e_act), ref["generalized_force_all"], 1e-7, 1e-7)


def test_forward_dynamics_matches_realize_acceleration_along_a_gait(tmp_path, walk_model, walk_solution):
    """Our explicit dynamics (q̈, ȧ) against OpenSim's realizeAcceleration at the 16 points of a predicted gait
    (feet loaded in stance, heel strike and push-off) and at the same points with q̇ perturbed by 1 rad/s
    and random activations and excitations, like an unconverged iterate (e.g. Moco's, docs/benchmarks.md)."""
    model = GaitModel(walk_model)
    osim = client.export_osim(walk_model, tmp_path / "model.osim")
    sol = walk_solution
    rng = np.random.default_rng(11)
    q = np.vstack([sol.q, sol.q])
    qdot = np.vstack([sol.qdot, sol.qdot + rng.normal(0.0, 1.0, sol.qdot.shape)])
    a = np.vstack([sol.activation, rng.uniform(0.01, 1.0, sol.activation.shape)])
    e = np.vstack([sol.excitation, rng.uniform(0.0, 1.0, sol.excitation.shape)])
    ref = client.forward_dynamics(osim, model.coordinate_names, model.muscle_names, q, qdot, a, e)
    xdot = ours(model.explicit, np.hstack([q, qdot, a]), np.hstack([e, np.zeros((len(q), model.n_actuators))]))
    assert np.abs(ref["qddot"]).max() > 100.0  # the contacts make some accelerations large
    assert_rel(xdot[:, model.nq: 2 * model.nq], ref["qddot"], 1e-9, 1e-9)
    assert_rel(xdot[:, 2 * model.nq:], ref["activation_dot"], 1e-12, 1e-12)


def test_gastrocnemius_crosses_the_knee(case):
    desc, model, _ = case
    i = model.muscle_names.index("gastroc_r")
    k = model.coordinate_names.index("knee_angle_r")
    for knee in np.radians([-60.0, -20.0, 0.0]):
        q = model.default_q()
        q[k] = knee
        assert np.asarray(model.moment_arms(q))[i, k] < -0.005  # a knee flexor: ≥ 5 mm


@pytest.mark.parametrize("name", ["gait11dof18musc"])
def test_polynomial_paths_fit_opensim_geometry(tmp_path, name):
    desc = load_preset(name)
    osim = tmp_path / "geometry.osim"
    client.export_osim(desc, osim, paths="geometry")
    rng = np.random.default_rng(3)
    worst = {}
    for gait in (False, True):
        for m in desc.muscles[:9]:
            pp = m.path_polynomial
            lo, hi = [], []
            for c in pp.coordinates:
                rng_c = gait_bounds(c) if gait else desc.coordinate(c).range
                lo.append(rng_c[0])
                hi.append(rng_c[1])
            qs = rng.uniform(lo, hi, (400, len(lo)))
            ref = client.path_lengths(osim=str(osim), coordinates=pp.coordinates, q=qs, muscles=[m.name])
            worst[(m.name, gait)] = fit_errors(pp, qs, ref["length"][:, 0], ref["moment_arm"][:, 0, :])
    assert max(v[0] for v in worst.values()) <= 3e-3
    assert max(v[1] for (_, g), v in worst.items() if not g) <= 30e-3
    assert max(v[1] for (_, g), v in worst.items() if g) <= 5e-3


def drop_initial_state(desc, model):
    q0 = model.default_q()
    idx = {n: i for i, n in enumerate(model.coordinate_names)}
    for name, deg in (("hip_flexion_r", 20), ("knee_angle_r", -10), ("ankle_angle_r", 5),
                      ("hip_flexion_l", -10), ("knee_angle_l", -30), ("ankle_angle_l", -5)):
        q0[idx[name]] = np.radians(deg)
    q0[idx["pelvis_ty"]] = 0.0
    poses = body_poses(desc, dict(zip(model.coordinate_names, q0)))
    bottoms = [float(point_position(poses, s.body, s.location)[1]) - s.radius for s in desc.contacts]
    q0[idx["pelvis_ty"]] = 0.02 - min(bottoms)  # lowest sphere 2 cm above the floor
    return q0


@pytest.mark.parametrize("name", PRESETS)
def test_drop_onto_the_floor_matches_opensim_manager(tmp_path, name):
    desc = load_preset(name)
    model = GaitModel(desc)
    osim = tmp_path / "model.osim"
    client.export_osim(desc, osim, paths="polynomial")
    q0 = drop_initial_state(desc, model)
    a0 = np.full(model.nm, 0.05)
    e = np.full(model.nm, 0.05)
    t_final, dt = 0.3, 0.01
    ref = client.simulate(osim, model.coordinate_names, model.muscle_names, q0, np.zeros(model.nq), a0, e,
                          t_final, accuracy=1e-9, report_dt=dt)
    f = model.explicit
    jac = f.factory("explicit_jacobian", ["x", "u"], ["jac:xdot:x"])
    u = np.concatenate([e, np.zeros(model.n_actuators)])
    sol = solve_ivp(lambda t, x: np.asarray(f(x, u)).ravel(), (0.0, t_final),
                    np.concatenate([q0, np.zeros(model.nq), a0]), method="Radau", rtol=1e-9, atol=1e-10,
                    t_eval=ref["time"], jac=lambda t, x: np.asarray(jac(x, u)))
    assert sol.success
    q_ours = sol.y[: model.nq].T
    rot = [i for i, c in enumerate(desc.coordinates) if c.kind == "rotational"]
    trans = [i for i, c in enumerate(desc.coordinates) if c.kind == "translational"]
    assert np.max(np.abs(q_ours[:, rot] - ref["q"][:, rot])) < 1e-6
    assert np.max(np.abs(q_ours[:, trans] - ref["q"][:, trans])) < 1e-6
    ty = model.coordinate_names.index("pelvis_ty")
    assert ref["q"][-1, ty] < q0[ty] - 0.02, "the model fell onto the floor"
