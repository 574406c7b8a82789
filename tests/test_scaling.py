"""Scaling a preset to a subject (gaitioc.model.scaling)."""
from __future__ import annotations

import copy
import math
from pathlib import Path

import pytest

from gaitioc.errors import ModelError
from gaitioc.model import scaling
from gaitioc.model.description import ModelDescription, PathPolynomial
from gaitioc.model.kinematics import body_poses, rotate
from gaitioc.model.paths import n_monomials

PRESETS = Path(__file__).resolve().parents[1] / "src" / "gaitioc" / "model" / "presets"
NAMES = ["gait9dof18musc", "gait11dof18musc", "gait12dof18musc"]


def load(name: str = "gait9dof18musc") -> ModelDescription:
    return ModelDescription.load(PRESETS / f"{name}.json")


def leg_length(d: ModelDescription, side: str = "r") -> float:
    """tools/build_presets.py's definition, written out independently of the module under test."""
    poses = body_poses(d, {})
    hip = poses[f"femur_{side}"]
    lowest = min(poses[c.body][1] + float(rotate(poses[c.body][2], c.location)[1]) - c.radius
                 for c in d.contacts)
    return float(hip[1] - lowest)


def assert_close(a, b, tol=1e-12, path="") -> None:
    """Recursive equality of to_dict() trees, numbers to ``tol`` (relative or absolute)."""
    if isinstance(a, dict):
        assert a.keys() == b.keys(), path
        for k in a:
            assert_close(a[k], b[k], tol, f"{path}.{k}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            assert_close(x, y, tol, f"{path}[{i}]")
    elif isinstance(a, float) and isinstance(b, float):
        if math.isnan(a) or math.isnan(b):
            assert math.isnan(a) and math.isnan(b), path
        else:
            assert abs(a - b) <= tol * max(1.0, abs(a), abs(b)), f"{path}: {a} != {b}"
    else:
        assert a == b, path


@pytest.mark.parametrize("name", NAMES)
def test_factor_one_reproduces_preset(name):
    d = load(name)
    a = d.anthropometry
    out = scaling.scale(d, a.mass, a.height, a.leg_length, strength="preset", name=d.name)
    assert_close(out.to_dict(), d.to_dict())
    # default name only differs by the suffix
    out = scaling.scale(d, a.mass, a.height, a.leg_length, strength="preset")
    assert out.name == f"{d.name}_scaled"
    assert_close({**out.to_dict(), "name": d.name}, d.to_dict())


def test_input_not_mutated():
    d = load()
    before = copy.deepcopy(d.to_dict())
    scaling.scale(d, 80.0, 1.85, 0.95, segment_factors={"torso": 1.1})
    assert d.to_dict() == before


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("mass,height,leg", [(70.0, 1.75, None), (55.0, 1.60, 0.80), (95.0, 1.92, 1.01)])
def test_mass_total_and_distribution(name, mass, height, leg):
    d = load(name)
    out = scaling.scale(d, mass, height, leg)
    assert out.total_mass == pytest.approx(mass, rel=1e-12)
    for b0, b in zip(d.bodies, out.bodies):
        assert b.mass / out.total_mass == pytest.approx(b0.mass / d.total_mass, rel=1e-12)
    assert out.anthropometry.mass == mass and out.anthropometry.height == height


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("height,leg", [(1.75, None), (1.60, 0.80), (1.92, 1.01), (1.74, 0.95)])
def test_leg_length_matches_request(name, height, leg):
    d = load(name)
    out = scaling.scale(d, 70.0, height, leg)
    expected = leg if leg is not None else d.anthropometry.leg_length * height / d.anthropometry.height
    for side in ("r", "l"):
        assert abs(leg_length(out, side) - expected) < 1e-3
        assert abs(leg_length(out, side) - expected) < 1e-9  # exact by construction
    assert out.anthropometry.leg_length == pytest.approx(expected, rel=1e-12)
    assert scaling.standing_leg_length(out) == pytest.approx(leg_length(out), abs=1e-12)


def test_geometry_factors():
    d = load()
    a = d.anthropometry
    out = scaling.scale(d, a.mass, 1.80, 0.95)
    k_leg = 0.95 / a.leg_length
    k_up = (1.80 - 0.95) / (a.height - a.leg_length)
    f0, f = d.body("femur_r"), out.body("femur_r")
    assert f.com[1] == pytest.approx(f0.com[1] * k_leg)
    assert f.inertia[2] == pytest.approx(f0.inertia[2] * k_leg**2)  # mass unchanged here
    assert out.body("torso").com[1] == pytest.approx(d.body("torso").com[1] * k_up)
    knee0, knee = d.joint_of_body("tibia_r"), out.joint_of_body("tibia_r")
    assert knee.location_in_parent[1] == pytest.approx(knee0.location_in_parent[1] * k_leg)
    hip0, hip = d.joint_of_body("femur_r"), out.joint_of_body("femur_r")
    assert hip.location_in_parent[1] == pytest.approx(hip0.location_in_parent[1] * k_up)
    for c0, c in zip(d.contacts, out.contacts):
        assert c.radius == pytest.approx(c0.radius * k_leg)
        assert c.location[0] == pytest.approx(c0.location[0] * k_leg)
    ty0, ty = d.coordinate("pelvis_ty"), out.coordinate("pelvis_ty")
    assert ty.default == pytest.approx(ty0.default * k_leg)
    assert ty.range[1] == pytest.approx(ty0.range[1] * k_leg)
    assert d.coordinate("hip_flexion_r").range == out.coordinate("hip_flexion_r").range
    vas0 = next(m for m in d.muscles if m.name == "vasti_r")
    vas = next(m for m in out.muscles if m.name == "vasti_r")
    moving0 = next(p for p in vas0.path if p.moving_x is not None)
    moving = next(p for p in vas.path if p.moving_x is not None)
    assert moving.moving_x.scale == pytest.approx(moving0.moving_x.scale * k_leg)  # tibia point
    # vasti span femur and tibia only: the muscle length factor is k_leg
    assert vas.optimal_fiber_length == pytest.approx(vas0.optimal_fiber_length * k_leg, rel=1e-12)
    assert vas.tendon_slack_length == pytest.approx(vas0.tendon_slack_length * k_leg, rel=1e-12)
    # hamstrings span pelvis (k_up) and tibia (k_leg): the ratio of the straight-line lengths at
    # q = 0 (not bounded by k_up and k_leg: the ischium lies below the hip, so shrinking the pelvis
    # lengthens the path)
    ham0 = next(m for m in d.muscles if m.name == "hamstrings_r")
    ham = next(m for m in out.muscles if m.name == "hamstrings_r")
    k = ham.optimal_fiber_length / ham0.optimal_fiber_length
    ratio = scaling.muscle_tendon_length(out, "hamstrings_r") / scaling.muscle_tendon_length(d, "hamstrings_r")
    assert k == pytest.approx(ratio, rel=1e-12)
    assert k != pytest.approx(k_leg) and 0.9 < k < 1.2
    assert ham.tendon_slack_length / ham0.tendon_slack_length == pytest.approx(k, rel=1e-12)


def test_muscle_tendon_length_two_points():
    """Soleus: one point on the tibia, one on the calcaneus; written out by hand at q = 0."""
    d = load()
    sol = next(m for m in d.muscles if m.name == "soleus_r")
    (p1, p2) = sol.path
    poses = body_poses(d, {})
    z = {"tibia_r": 0.0823306940058688, "calcn_r": 0.0823306940058688 + 0.00723828107321956}
    assert d.joint_of_body("femur_r").location_in_parent[2] == z["tibia_r"]
    pts = []
    for p in (p1, p2):
        x, y, th = poses[p.body]
        dx, dy = rotate(th, p.location)
        pts.append((x + float(dx), y + float(dy), z[p.body] + p.location[2]))
    assert scaling.muscle_tendon_length(d, "soleus_r") == pytest.approx(math.dist(*pts), rel=1e-12)
    # plausible against the preset's l_opt + l_ts (within 25 %: vasti are short at full extension)
    for m in d.muscles:
        assert scaling.muscle_tendon_length(d, m.name) == pytest.approx(
            m.optimal_fiber_length + m.tendon_slack_length, rel=0.25), m.name


def test_segment_factors_override():
    d = load("gait11dof18musc")
    a = d.anthropometry
    out = scaling.scale(d, a.mass, a.height, a.leg_length, strength="preset",
                        segment_factors={"calcn": 1.2, "calcn_l": 0.9, "torso": 1.1})
    assert out.body("calcn_r").com[0] == pytest.approx(d.body("calcn_r").com[0] * 1.2)
    assert out.body("calcn_l").com[0] == pytest.approx(d.body("calcn_l").com[0] * 0.9)  # body name wins
    assert out.body("torso").com[1] == pytest.approx(d.body("torso").com[1] * 1.1)
    assert out.body("femur_r").com == d.body("femur_r").com
    mtp0, mtp = d.joint_of_body("toes_r"), out.joint_of_body("toes_r")
    assert mtp.location_in_parent[0] == pytest.approx(mtp0.location_in_parent[0] * 1.2)
    factors = scaling.length_factors(d, a.height, a.leg_length, {"calcn": 1.2, "calcn_l": 0.9})
    assert factors["calcn_r"] == 1.2 and factors["calcn_l"] == 0.9 and factors["ground"] == 1.0


def test_handsfield_figures():
    fr = scaling.GROUP_FRACTIONS
    assert fr["hamstrings"] == pytest.approx(0.0346 + 0.0260 + 0.0292)
    assert fr["vasti"] == pytest.approx(0.1166 + 0.0606 + 0.0384)
    assert fr["iliopsoas"] == pytest.approx(0.0380 + 0.0248)
    assert fr["gastroc"] == pytest.approx(0.0362 + 0.0211)
    assert set(fr) == {"hamstrings", "bifemsh", "glut_max", "iliopsoas", "rect_fem", "vasti",
                       "gastroc", "soleus", "tib_ant"}
    assert scaling.total_muscle_volume(70.0, 1.75) == pytest.approx(47.05 * 70 * 1.75 + 1289.6)


def test_handsfield_forces_plausible():
    d = load()
    out = scaling.scale(d, 70.0, 1.75)
    f = {m.name: m.max_isometric_force for m in out.muscles}
    assert all(v > 0 for v in f.values())
    assert f["vasti_r"] == f["vasti_l"]
    # vasti: σ·V/l_opt by hand: 60 N/cm² × 0.2156 × 7053.2 cm³ / 10.83 cm ≈ 8.4 kN
    vas = next(m for m in out.muscles if m.name == "vasti_r")
    v_total = 47.05 * 70.0 * 1.75 + 1289.6
    assert f["vasti_r"] == pytest.approx(60.0 * 0.2156 * v_total / (vas.optimal_fiber_length * 100))
    assert 3000 < f["vasti_r"] < 12000
    # same order as the preset's (Delp 1990, gait10dof18musc) forces for the big extensors
    base = {m.name: m.max_isometric_force for m in d.muscles}
    for muscle in ("hamstrings_r", "glut_max_r", "iliopsoas_r", "rect_fem_r", "vasti_r",
                   "gastroc_r", "soleus_r"):
        assert 0.5 < f[muscle] / base[muscle] < 2.0, muscle
    for v in f.values():
        assert 200 < v < 15000
    # stronger with body size: mass×height larger → every force larger (at the same lengths)
    heavy = scaling.scale(d, 90.0, 1.75)
    assert all(m.max_isometric_force > f[m.name] for m in heavy.muscles)


def test_preset_strength_mass_two_thirds():
    d = load()
    a = d.anthropometry
    out = scaling.scale(d, 80.0, a.height, a.leg_length, strength="preset")
    k = (80.0 / d.total_mass) ** (2 / 3)
    for m0, m in zip(d.muscles, out.muscles):
        assert m.max_isometric_force == pytest.approx(m0.max_isometric_force * k)
        assert m.optimal_fiber_length == m0.optimal_fiber_length  # same geometry


def with_polynomials(d: ModelDescription) -> ModelDescription:
    d = copy.deepcopy(d)
    for m in d.muscles:
        coords = ["hip_flexion_" + m.side, "knee_angle_" + m.side]
        n = n_monomials(2, 3)
        m.path_polynomial = PathPolynomial(coords, 3, [0.3] + [0.01 * (i + 1) for i in range(n - 1)],
                                           fit_rms=1e-4, fit_max=3e-4, moment_arm_max=1e-3)
    return d.validate()


def test_polynomial_uniform_scaling():
    d = with_polynomials(load())
    out = scaling.scale(d, 70.0, 1.80)  # leg length from height: every body k = 1.80/1.74
    k = 1.80 / d.anthropometry.height
    for m0, m in zip(d.muscles, out.muscles):
        assert m.path_polynomial.coefficients == pytest.approx([c * k for c in m0.path_polynomial.coefficients],
                                                               rel=1e-12)
        assert m.path_polynomial.fit_rms == pytest.approx(m0.path_polynomial.fit_rms * k)
    # different leg and upper-body factors: coefficients still scaled, fit errors unknown for
    # muscles spanning both kinds of body
    out = scaling.scale(d, 70.0, 1.80, 0.95)
    ham = next(m for m in out.muscles if m.name == "hamstrings_r")
    vas = next(m for m in out.muscles if m.name == "vasti_r")
    assert math.isnan(ham.path_polynomial.fit_rms)
    assert not math.isnan(vas.path_polynomial.fit_rms)


def test_refit_paths_callable():
    d = with_polynomials(load())
    calls = []

    def refit(desc):
        calls.append(desc.name)
        desc = copy.deepcopy(desc)
        for m in desc.muscles:
            m.path_polynomial.fit_rms = 0.0
        return desc

    out = scaling.scale(d, 70.0, 1.80, refit_paths=refit)
    assert calls == [f"{d.name}_scaled"]
    assert all(m.path_polynomial.fit_rms == 0.0 for m in out.muscles)
    # polynomial left to the refit: not pre-scaled
    assert out.muscles[0].path_polynomial.coefficients == d.muscles[0].path_polynomial.coefficients
    a = d.anthropometry
    scaling.scale(d, a.mass, a.height, a.leg_length, refit_paths=refit)  # geometry unchanged
    assert len(calls) == 1
    with pytest.raises(ModelError):
        scaling.scale(d, 70.0, 1.80, refit_paths=lambda desc: None)


@pytest.mark.parametrize("kwargs,match", [
    (dict(mass=0.0, height=1.75), "mass"),
    (dict(mass=-70.0, height=1.75), "mass"),
    (dict(mass=400.0, height=1.75), "mass"),
    (dict(mass=float("nan"), height=1.75), "mass"),
    (dict(mass="70", height=1.75), "mass"),
    (dict(mass=70.0, height=0.5), "height"),
    (dict(mass=70.0, height=3.0), "height"),
    (dict(mass=70.0, height=1.75, leg_length=-0.9), "leg length"),
    (dict(mass=70.0, height=1.75, leg_length=0.3), "leg length"),
    (dict(mass=70.0, height=1.75, leg_length=1.3), "leg length"),
    (dict(mass=70.0, height=1.75, segment_factors={"humerus": 1.1}), "humerus"),
    (dict(mass=70.0, height=1.75, segment_factors={"femur": 0.0}), "femur"),
    (dict(mass=70.0, height=1.75, segment_factors={"femur_r": -1.0}), "femur_r"),
    (dict(mass=70.0, height=1.75, strength="strong"), "strength"),
])
def test_bad_inputs(kwargs, match):
    d = load()
    with pytest.raises(ModelError, match=match) as exc:
        scaling.scale(d, **kwargs)
    assert "\n" not in str(exc.value)


def test_missing_anthropometry_and_unknown_muscle():
    d = copy.deepcopy(load())
    d.anthropometry = None
    with pytest.raises(ModelError, match="anthropometry"):
        scaling.scale(d, 70.0, 1.75)
    d = copy.deepcopy(load())
    d.muscles[0].name = "sartorius_r"
    with pytest.raises(ModelError, match="sartorius_r"):
        scaling.scale(d, 70.0, 1.75)
    scaling.scale(d, 70.0, 1.75, strength="preset")  # fine without volumes
