"""Scale a generic model description to a subject (thesis Ch. 4.1).

Subject models are obtained from a preset by scaling: segment geometry, contact spheres and the
muscles' optimal fibre and tendon slack lengths are scaled by segment length factors; body masses
are scaled to the subject's mass keeping the preset's mass distribution; maximum isometric forces
follow from muscle volumes estimated from the subject's body mass × height (Handsfield et al. 2014),
the scaled optimal fibre lengths and a specific tension — the method of Rajagopal et al. (2016).

Strength (``strength="handsfield"``)
------------------------------------
    V_total = 47.05 · m · h + 1289.6      [cm³; m in kg, h in m]   (one leg)
    V_i     = f_i · V_total                f_i: fraction of V_total, Handsfield 2014 Appendix A
    F_iso,i = σ · V_i / l_opt,i            σ = 60 N/cm², l_opt in cm (the scaled optimal length)

Where the figures were found (public sources, checked while writing this module):

* ``47.05 · m · h + 1289.6`` — ``scaleOptimalForceSubjectSpecific`` distributed with the Rajagopal
  et al. (2015/2016) full-body gait model ("Note that this function comes with those packaged with
  the Rajagopal et al. (2015) gait model"), also in Python ports of it; several other scripts use
  the rounded ``47 · m · h + 1285`` (e.g. R. Akhundov's ``computeHandsfieldMaxIsoForces.m``, the
  ``compute_muscle_volume_scale_factor`` R helper, Python ``muscle_volume_calculator``), the two
  differ by < 0.2 % over the admitted range of subjects. Handsfield et al. fitted it on 24 young
  healthy adults; it gives the *unilateral* total lower-limb muscle volume.
* fractions ``f_i`` — Handsfield et al. 2014, Appendix A (supplementary table), as tabulated in
  ``computeHandsfieldMaxIsoForces.m`` / ``computeMuscleStrengthScaleFactors.m`` (R. Akhundov, written
  for the Rajagopal 2015 model). The values used here are those of the muscles this model lumps:
  semimembranosus 0.0346, semitendinosus 0.0260, biceps femoris long head 0.0292, biceps femoris
  short head 0.0140, gluteus maximus 0.1193, psoas 0.0380, iliacus 0.0248, rectus femoris 0.0379,
  vastus lateralis 0.1166, vastus medialis 0.0606, vastus intermedius 0.0384, medial gastrocnemius
  0.0362, lateral gastrocnemius 0.0211, soleus 0.0621, tibialis anterior 0.0191.
* ``σ = 60 N/cm²`` — Rajagopal et al. 2016 (the same scripts: "Standard value for rho from Rajagopal
  et al., 2015 = 60"); J. Davis' ``scale-muscle-strength`` uses 61 N/cm² with the same method.
* the alternative ``strength="preset"`` keeps the preset forces scaled by (m/m₀)^(2/3), the rule of
  PredSim's ``completeModelScaling`` (D'Hondt, KU Leuven; "muscle max isometric force | mass^(2/3)",
  after Hof 1996) — it leaves a factor-1 scaling the identity.

Lengths
-------
* Leg bodies (femur, tibia, talus, calcn, toes) scale by k_leg = L/L₀ (L the leg length; when it is
  not given, L = h·L₀/h₀, i.e. k_leg = h/h₀).
* Pelvis and torso (and any other body) scale by the *upper-body* factor
  k_up = (h − L)/(h₀ − L₀): what stands above the hip is the part of the height the leg does not
  explain. It equals h/h₀ when L is not given, and keeps the height of the scaled model consistent
  with the subject's when leg and height are given separately.
* ``segment_factors`` overrides per body: a body name (``"femur_r"``) or a side-free segment name
  (``"femur"``, both sides); a body name wins over its segment name.
* A joint's ``location_in_parent`` scales with the parent's factor, ``location_in_child`` with the
  child's; centres of mass, path points (and the output ``scale`` of MovingPathPoint splines),
  contact sphere locations and radii with their body's factor; inertias with mass factor × length
  factor². Translational coordinates (pelvis_tx, pelvis_ty: range and default) scale with k_leg.
  With every joint at zero the model's leg length (hip joint centre above the lowest sphere point,
  as ``tools/build_presets.py`` defines it) is then exactly k_leg · L₀ = L.
* A muscle's length factor is the ratio of its scaled to unscaled muscle–tendon length at the
  default pose (q = 0), computed from the path points' straight-line geometry (conditional points
  taken when active at q = 0, moving points at their q = 0 spline values, linear interpolation —
  exact at the knots, and all presets have a knot at 0). Optimal fibre length and tendon slack
  length are multiplied by it (their ratio is kept; Rajagopal/OpenSim's ScaleTool likewise keeps
  l_opt/l_ts fixed while scaling with the path length). If every spanned body has the same factor k
  the ratio is k exactly.

Polynomial paths
----------------
After a geometry change the polynomial muscle paths no longer describe the scaled geometry. Pass
``refit_paths(desc) -> desc`` (e.g. one that refits against OpenSim in a worker) to refit them; it is
called only when some length factor differs from 1. Without it, each polynomial's coefficients are
multiplied by the muscle's length factor: l(q) ≈ k · l₀(q), exact when every body the path touches
has the same factor (then every path point — and the length — scales by k). Its fit statistics are
then scaled by k when that holds and set to NaN (unknown) when it does not.

Not scaled (left to the caller): passive joint torque coefficients, torque actuator strength,
contact stiffness/dissipation (PredSim keeps the latter two unchanged by default).
"""
from __future__ import annotations

import copy
import math
from typing import Callable, Mapping, Optional

import numpy as np

from gaitioc.errors import ModelError
from gaitioc.model.description import Anthropometry, ModelDescription, PathPoint

# -- published figures ---------------------------------------------------------------------------
#: Unilateral total lower-limb muscle volume V_total = A·m·h + B (cm³), Handsfield et al. 2014 as
#: used in the Rajagopal et al. 2016 model's scripts.
HANDSFIELD_VOLUME_SLOPE = 47.05  # cm³ / (kg·m)
HANDSFIELD_VOLUME_INTERCEPT = 1289.6  # cm³
#: Muscle specific tension (Rajagopal et al. 2016), N/cm².
SPECIFIC_TENSION = 60.0

#: Handsfield et al. 2014 (Appendix A) volume fractions of V_total of the anatomical muscles.
HANDSFIELD_FRACTIONS: dict[str, float] = {
    "semimembranosus": 0.0346,
    "semitendinosus": 0.0260,
    "biceps_femoris_long_head": 0.0292,
    "biceps_femoris_short_head": 0.0140,
    "gluteus_maximus": 0.1193,
    "psoas": 0.0380,
    "iliacus": 0.0248,
    "rectus_femoris": 0.0379,
    "vastus_lateralis": 0.1166,
    "vastus_medialis": 0.0606,
    "vastus_intermedius": 0.0384,
    "medial_gastrocnemius": 0.0362,
    "lateral_gastrocnemius": 0.0211,
    "soleus": 0.0621,
    "tibialis_anterior": 0.0191,
}

#: The model's lumped muscles (side-free names) and the anatomical muscles each represents.
MUSCLE_GROUPS: dict[str, tuple[str, ...]] = {
    "hamstrings": ("semimembranosus", "semitendinosus", "biceps_femoris_long_head"),
    "bifemsh": ("biceps_femoris_short_head",),
    "glut_max": ("gluteus_maximus",),
    "iliopsoas": ("iliacus", "psoas"),
    "rect_fem": ("rectus_femoris",),
    "vasti": ("vastus_lateralis", "vastus_medialis", "vastus_intermedius"),
    "gastroc": ("medial_gastrocnemius", "lateral_gastrocnemius"),
    "soleus": ("soleus",),
    "tib_ant": ("tibialis_anterior",),
}

#: Fraction of V_total per lumped muscle (sum of its anatomical muscles' fractions).
GROUP_FRACTIONS: dict[str, float] = {
    g: sum(HANDSFIELD_FRACTIONS[a] for a in parts) for g, parts in MUSCLE_GROUPS.items()
}

LEG_SEGMENTS = ("femur", "tibia", "talus", "calcn", "toes")
UPPER_SEGMENTS = ("pelvis", "torso")

MASS_RANGE = (20.0, 250.0)  # kg
HEIGHT_RANGE = (1.0, 2.5)  # m
LEG_FRACTION_RANGE = (0.35, 0.65)  # leg length / height

STRENGTH_METHODS = ("handsfield", "preset")

_SCALING_SOURCE = (
    "Weng J. (2023) thesis, Ch. 4.1 — subject model by scaling: segment geometry, contact spheres, "
    "optimal fibre and tendon slack lengths by segment length factors; masses by the subject's mass "
    "keeping the mass distribution (gaitioc.model.scaling)."
)
_HANDSFIELD_SOURCE = (
    "Handsfield G.G., Meyer C.H., Hart J.M., Abel M.F., Blemker S.S. (2014) Relationships of 35 lower "
    "limb muscles to height and body mass quantified using MRI. J Biomech 47:631-638; Rajagopal A. et "
    "al. (2016) Full-body musculoskeletal model for muscle-driven simulation of human gait. IEEE Trans "
    "Biomed Eng 63:2068-2079 — max isometric force = 60 N/cm² × muscle volume / optimal fibre length, "
    "volume = Handsfield fraction × (47.05·mass·height + 1289.6) cm³."
)
_PRESET_STRENGTH_SOURCE = (
    "Hof A.L. (1996) Scaling gait data to body size. Gait Posture 4:222-223; PredSim "
    "completeModelScaling (KU Leuven) — max isometric force scaled by (mass ratio)^(2/3)."
)


# -- public helpers ------------------------------------------------------------------------------
def total_muscle_volume(mass: float, height: float) -> float:
    """Unilateral total lower-limb muscle volume (cm³) from Handsfield et al. 2014."""
    return HANDSFIELD_VOLUME_SLOPE * mass * height + HANDSFIELD_VOLUME_INTERCEPT


def muscle_group(name: str) -> str:
    """Side-free name of a muscle or body (``"vasti_r"`` → ``"vasti"``)."""
    base, sep, side = name.rpartition("_")
    return base if sep and side in ("r", "l") else name


def handsfield_volume(muscle_name: str, mass: float, height: float) -> float:
    """Volume (cm³) of one of the model's lumped muscles for a subject."""
    group = muscle_group(muscle_name)
    if group not in GROUP_FRACTIONS:
        raise ModelError(f"muscle '{muscle_name}': no Handsfield volume fraction (use strength='preset')")
    return GROUP_FRACTIONS[group] * total_muscle_volume(mass, height)


def handsfield_force(muscle_name: str, mass: float, height: float, optimal_fiber_length: float) -> float:
    """Max isometric force (N) = σ · V / l_opt with V from the subject's mass and height."""
    return SPECIFIC_TENSION * handsfield_volume(muscle_name, mass, height) / (optimal_fiber_length * 100.0)


def standing_leg_length(desc: ModelDescription, side: str = "r") -> float:
    """Hip joint centre height above the lowest contact-sphere point with every joint at zero.

    The leg length of the presets' anthropometry (``tools/build_presets.py``) and of scaling.
    """
    from gaitioc.model.kinematics import body_poses, point_position

    poses = body_poses(desc, {})
    femur = f"femur_{side}"
    if femur not in poses or not desc.contacts:
        raise ModelError(f"model '{desc.name}': leg length needs body '{femur}' and contact spheres")
    lowest = min(float(point_position(poses, c.body, c.location)[1]) - c.radius for c in desc.contacts)
    return float(poses[femur][1]) - lowest


def muscle_tendon_length(desc: ModelDescription, muscle_name: str, q: Optional[Mapping[str, float]] = None) -> float:
    """Straight-line muscle–tendon length (m) through the active path points at coordinates ``q``.

    Conditional points count when their coordinate lies in range; moving points use their splines
    (linear interpolation between knots, exact at knots). No wrapping: a geometric estimate used
    for length *ratios*, not a replacement of OpenSim's path.
    """
    from gaitioc.model.kinematics import body_poses, point_position

    q = dict(q or {})
    poses = body_poses(desc, q)
    z = _body_z(desc)
    muscle = next((m for m in desc.muscles if m.name == muscle_name), None)
    if muscle is None:
        raise ModelError(f"model '{desc.name}' has no muscle '{muscle_name}'")
    points = []
    for p in muscle.path:
        if p.conditional_coordinate is not None and p.conditional_range is not None:
            v = q.get(p.conditional_coordinate, 0.0)
            if not p.conditional_range[0] <= v <= p.conditional_range[1]:
                continue
        loc = _point_location(p, q)
        x, y = point_position(poses, p.body, loc)
        points.append((float(x), float(y), z[p.body] + loc[2]))
    if len(points) < 2:
        raise ModelError(f"muscle '{muscle_name}': fewer than two active path points")
    return float(sum(math.dist(a, b) for a, b in zip(points, points[1:])))


# -- scaling -------------------------------------------------------------------------------------
def scale(
    desc: ModelDescription,
    mass: float,
    height: float,
    leg_length: Optional[float] = None,
    segment_factors: Optional[dict[str, float]] = None,
    strength: str = "handsfield",
    refit_paths: Optional[Callable[[ModelDescription], ModelDescription]] = None,
    name: Optional[str] = None,
) -> ModelDescription:
    """A new, validated description of ``desc`` scaled to a subject; ``desc`` is not changed.

    ``mass`` (kg), ``height`` (m), ``leg_length`` (m, hip joint centre to floor standing; default
    height × the preset's leg/height ratio). ``segment_factors`` overrides length factors per body
    or side-free segment. ``strength``: ``"handsfield"`` or ``"preset"`` (see the module docstring).
    ``refit_paths``: called on the scaled description to refit polynomial paths when the geometry
    changed. ``name``: of the result, default ``f"{desc.name}_scaled"``.
    """
    base = desc.anthropometry
    if base is None:
        raise ModelError(f"model '{desc.name}' has no anthropometry to scale from")
    mass = _number("mass", mass)
    height = _number("height", height)
    if not MASS_RANGE[0] <= mass <= MASS_RANGE[1]:
        raise ModelError(f"mass must be within {MASS_RANGE[0]:g}-{MASS_RANGE[1]:g} kg, got {mass:g} kg")
    if not HEIGHT_RANGE[0] <= height <= HEIGHT_RANGE[1]:
        raise ModelError(f"height must be within {HEIGHT_RANGE[0]:g}-{HEIGHT_RANGE[1]:g} m, got {height:g} m")
    if leg_length is None:
        k_leg = height / base.height
        leg = base.leg_length * k_leg
        k_up = k_leg
    else:
        leg = _number("leg length", leg_length)
        if leg <= 0:
            raise ModelError(f"leg length must be positive, got {leg:g} m")
        lo, hi = LEG_FRACTION_RANGE
        if not lo * height <= leg <= hi * height:
            raise ModelError(f"leg length must be {lo:g}-{hi:g} of the height ({lo * height:.3f}-"
                             f"{hi * height:.3f} m), got {leg:g} m")
        k_leg = leg / base.leg_length
        k_up = (height - leg) / (base.height - base.leg_length)
    if strength not in STRENGTH_METHODS:
        raise ModelError(f"strength must be one of {', '.join(STRENGTH_METHODS)}, got {strength!r}")
    if refit_paths is not None and not callable(refit_paths):
        raise ModelError("refit_paths must be a callable taking and returning a model description")

    factors = _length_factors(desc, k_leg, k_up, segment_factors)
    base_mass = desc.total_mass
    k_mass = mass / base_mass

    out = copy.deepcopy(desc)
    out.name = name if name is not None else f"{desc.name}_scaled"

    # bodies: mass (distribution kept), centre of mass, inertia
    for b in out.bodies:
        k = factors[b.name]
        b.mass = b.mass * k_mass
        b.com = _mul(b.com, k)
        b.inertia = _mul(b.inertia, k_mass * k * k)

    # joints and translational coordinates
    for j in out.joints:
        j.location_in_parent = _mul(j.location_in_parent, factors[j.parent])
        j.location_in_child = _mul(j.location_in_child, factors[j.child])
        for c in j.coordinates:
            if c.kind == "translational":
                c.range = (c.range[0] * k_leg, c.range[1] * k_leg)
                c.default = c.default * k_leg

    # contact spheres
    for c in out.contacts:
        k = factors[c.body]
        c.location = _mul(c.location, k)
        c.radius = c.radius * k

    # muscle paths
    for m in out.muscles:
        for p in m.path:
            k = factors[p.body]
            p.location = _mul(p.location, k)
            for spline in (p.moving_x, p.moving_y, p.moving_z):
                if spline is not None:
                    spline.scale = spline.scale * k

    geometry_changed = any(f != 1.0 for f in factors.values())
    for m_old, m in zip(desc.muscles, out.muscles):
        if geometry_changed:
            k_mt = muscle_tendon_length(out, m.name) / muscle_tendon_length(desc, m_old.name)
        else:
            k_mt = 1.0
        m.optimal_fiber_length = m.optimal_fiber_length * k_mt
        m.tendon_slack_length = m.tendon_slack_length * k_mt
        if strength == "handsfield":
            m.max_isometric_force = handsfield_force(m.name, mass, height, m.optimal_fiber_length)
        else:
            m.max_isometric_force = m.max_isometric_force * k_mass ** (2.0 / 3.0)
        if m.path_polynomial is not None and geometry_changed and refit_paths is None:
            pp = m.path_polynomial
            pp.coefficients = [c * k_mt for c in pp.coefficients]
            uniform = len({factors[p.body] for p in m.path}) == 1
            for attr in ("fit_rms", "fit_max", "moment_arm_max"):
                setattr(pp, attr, getattr(pp, attr) * k_mt if uniform else float("nan"))

    out.anthropometry = Anthropometry(mass=mass, height=height, leg_length=leg)

    added = []
    if geometry_changed or k_mass != 1.0:
        added.append(_SCALING_SOURCE)
    if strength == "handsfield":
        added.append(_HANDSFIELD_SOURCE)
    elif k_mass != 1.0:
        added.append(_PRESET_STRENGTH_SOURCE)
    out.sources = list(out.sources) + [s for s in added if s not in out.sources]

    out.validate()
    if geometry_changed and refit_paths is not None:
        refitted = refit_paths(out)
        if not isinstance(refitted, ModelDescription):
            raise ModelError("refit_paths must return a model description")
        out = refitted.validate()
    return out


def length_factors(
    desc: ModelDescription,
    height: float,
    leg_length: Optional[float] = None,
    segment_factors: Optional[dict[str, float]] = None,
) -> dict[str, float]:
    """The per-body length factors :func:`scale` would use (``"ground"`` included, always 1)."""
    base = desc.anthropometry
    if base is None:
        raise ModelError(f"model '{desc.name}' has no anthropometry to scale from")
    if leg_length is None:
        k_leg = k_up = height / base.height
    else:
        k_leg = leg_length / base.leg_length
        k_up = (height - leg_length) / (base.height - base.leg_length)
    return _length_factors(desc, k_leg, k_up, segment_factors)


# -- internals -----------------------------------------------------------------------------------
def _length_factors(desc: ModelDescription, k_leg: float, k_up: float,
                    segment_factors: Optional[dict[str, float]]) -> dict[str, float]:
    factors = {"ground": 1.0}
    for b in desc.bodies:
        factors[b.name] = k_leg if muscle_group(b.name) in LEG_SEGMENTS else k_up
    if segment_factors:
        if not isinstance(segment_factors, Mapping):
            raise ModelError("segment_factors must map body or segment names to factors")
        bodies = {b.name for b in desc.bodies}
        segments = {muscle_group(b) for b in bodies}
        for key, value in segment_factors.items():
            if key not in bodies and key not in segments:
                raise ModelError(f"segment_factors: model '{desc.name}' has no body or segment '{key}'")
            v = _number(f"segment factor '{key}'", value)
            if v <= 0:
                raise ModelError(f"segment factor '{key}' must be positive, got {v:g}")
        # side-free names first, so a body name overrides its segment's factor
        for key, value in segment_factors.items():
            if key not in bodies:
                for b in bodies:
                    if muscle_group(b) == key:
                        factors[b] = float(value)
        for key, value in segment_factors.items():
            if key in bodies:
                factors[key] = float(value)
    return factors


def _number(what: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ModelError(f"{what} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ModelError(f"{what} must be finite, got {value!r}")
    return value


def _mul(v, k: float) -> tuple[float, float, float]:
    return (v[0] * k, v[1] * k, v[2] * k)


def _body_z(desc: ModelDescription) -> dict[str, float]:
    """z (out-of-plane) position of each body origin: rotations are about z, so offsets add."""
    z = {"ground": 0.0}
    for j in desc.joints:
        z[j.child] = z[j.parent] + j.location_in_parent[2] - j.location_in_child[2]
    return z


def _point_location(p: PathPoint, q: Mapping[str, float]) -> tuple[float, float, float]:
    if p.moving_coordinate is None:
        return tuple(p.location)
    v = q.get(p.moving_coordinate, 0.0)
    loc = list(p.location)
    for i, spline in enumerate((p.moving_x, p.moving_y, p.moving_z)):
        if spline is not None:
            loc[i] = float(np.interp(v, spline.x, spline.y)) * spline.scale
    return tuple(loc)
