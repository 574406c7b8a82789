"""Metabolic energy rate of Bhargava et al. (2004), smoothed as OpenSim 4.6's
``Bhargava2004SmoothedMuscleMetabolics`` (opensim-core ``OpenSim/Actuators/
Bhargava2004SmoothedMuscleMetabolics.cpp``, ``calcMetabolicRate``), in CasADi.

Per muscle (v = fibre velocity in m/s, positive lengthening; m = muscle mass; F_act the active
fibre force F_iso·a·f_L·f_V; F_pas the passive fibre force, which for the DGF muscle is
F_iso·(f_PE + d·ṽ) — OpenSim's ``getPassiveFiberForce`` includes the fibre damping; F = F_act + F_pas;
``cond(c, l, r, b) = l + (r − l)·(½ + ½ tanh(b·c))``, OpenSim's tanh conditional)::

    u_ST = r_ST sin(π/2·e),    u_FT = (1 − r_ST)(1 − cos(π/2·e))
    Ȧ = m (40 u_ST + 133 u_FT)                             activation heat (decay function = 1)
    Ṁ = m g(l̃_M) (74 u_ST + 111 u_FT)                      maintenance heat; g piecewise linear
                                                           through (0, .5) (.5, .5) (1, 1) (1.5, 0) (10, 0)
    α = cond(v + ε, 0.25 F, 0, b_v)                        (use_force_dependent_shortening_prop_constant
      [ = cond(v + ε, 0.16 a f_L F_iso + 0.18 F, 0.157 F, b_v) when force dependent ]   false by default)
    Ṡ = −α (v + ε),    ε = 1e-16
    Ẇ = −F_act v                                           (include_negative_mechanical_work = true)
      [ = cond(v + ε, −F_act v, 0, b_v) otherwise ]
    forbid_negative_total_power (default true): Ṡ −= cond(−E, 0, E, b_p), E = Ȧ + Ṁ + Ṡ + Ẇ
    H = Ȧ + Ṁ + Ṡ;  enforce_minimum_heat_rate_per_muscle (default true):
        H = cond(m − H, H, m·1 W/kg, b_h)
    Ė = H + Ẇ

Smoothing constants b_v = velocity_smoothing, b_p = power_smoothing, b_h = heat_rate_smoothing
(all 10 by default); only the "tanh" smoothing type is implemented. Muscle mass, unless given:
m = (F_iso / σ)·ρ·l_opt with σ = 0.25e6 Pa, ρ = 1059.7 kg/m³. OpenSim's *total* metabolic rate adds
the basal rate 1.2 W/kg·(model mass)^1.0, which is not part of the per-muscle rates here.

Note: OpenSim's default is ``use_smoothing = false`` (hard switches); this module reproduces the
smoothed variant (``use_smoothing = true``, ``smoothing_type = "tanh"``). The maintenance rate's
fibre-length dependence g is OpenSim's ``PiecewiseLinearFunction`` (always on in 4.6; it is
not smooth at l̃ = 0.5, 1, 1.5).
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from gaitioc.model import muscle as dgf

# -- constants: Bhargava2004SmoothedMuscleMetabolics.cpp ---------------------------------------
SPECIFIC_TENSION = 0.25e6  # Pa
DENSITY = 1059.7  # kg/m³
RATIO_SLOW_TWITCH = 0.5
ACTIVATION_CONSTANT_SLOW = 40.0  # W/kg
ACTIVATION_CONSTANT_FAST = 133.0
MAINTENANCE_CONSTANT_SLOW = 74.0
MAINTENANCE_CONSTANT_FAST = 111.0
BASAL_COEFFICIENT = 1.2
BASAL_EXPONENT = 1.0
VELOCITY_EPS = 1e-16
MIN_HEAT_RATE_PER_KG = 1.0
FIBER_LENGTH_DEP_X = (0.0, 0.5, 1.0, 1.5, 10.0)
FIBER_LENGTH_DEP_Y = (0.5, 0.5, 1.0, 0.0, 0.0)


@dataclass(frozen=True)
class Smoothing:
    """OpenSim's smoothing properties and switches (defaults as in OpenSim 4.6)."""

    velocity: float = 10.0
    power: float = 10.0
    heat_rate: float = 10.0
    forbid_negative_total_power: bool = True
    include_negative_mechanical_work: bool = True
    enforce_minimum_heat_rate_per_muscle: bool = True
    use_force_dependent_shortening_prop_constant: bool = False


def muscle_mass(max_isometric_force, optimal_fiber_length, specific_tension=SPECIFIC_TENSION,
                density=DENSITY):
    """m = (F_iso/σ)·ρ·l_opt (Bhargava2004SmoothedMuscleMetabolics_MuscleParameters::setMuscleMass)."""
    return np.asarray(max_isometric_force, dtype=float) / specific_tension * density * np.asarray(
        optimal_fiber_length, dtype=float)


def _cond(cond, left, right, b):
    """OpenSim's tanh conditional: left + (right − left)(½ + ½ tanh(b·cond))."""
    return left + (-left + right) * (0.5 + 0.5 * ca.tanh(b * cond))


def fiber_length_dependence(norm_fiber_length):
    """The maintenance rate's PiecewiseLinearFunction (constant beyond its end points)."""
    x, y = FIBER_LENGTH_DEP_X, FIBER_LENGTH_DEP_Y
    out = y[-1]
    for i in range(len(x) - 2, -1, -1):
        seg = y[i] + (y[i + 1] - y[i]) / (x[i + 1] - x[i]) * (norm_fiber_length - x[i])
        out = ca.if_else(norm_fiber_length < x[i + 1], seg, out)
    return ca.if_else(norm_fiber_length < x[0], y[0], out)


def bhargava2004_smoothed(excitation, activation, norm_fiber_length, fiber_velocity,
                          active_fiber_force, passive_fiber_force, norm_active_force_length,
                          max_isometric_force, muscle_mass, ratio_slow_twitch=RATIO_SLOW_TWITCH,
                          smoothing: Smoothing = Smoothing()):
    """Per-muscle metabolic rates (W) of the smoothed Bhargava 2004 model (module docstring).

    Works elementwise on CasADi symbols / numbers. Returns a dict with ``total`` (Ė, what OpenSim's
    ``getMuscleMetabolicRate`` reports), ``activation``, ``maintenance``, ``shortening`` (after the
    negative-power correction) and ``mechanical_work`` (as OpenSim's component rates).
    """
    s = smoothing
    e, a, lm, v = excitation, activation, norm_fiber_length, fiber_velocity
    f_act, f_pas, mass = active_fiber_force, passive_fiber_force, muscle_mass
    f_tot = f_act + f_pas
    u_st = ratio_slow_twitch * ca.sin(np.pi / 2 * e)
    u_ft = (1 - ratio_slow_twitch) * (1 - ca.cos(np.pi / 2 * e))
    iso_active = a * norm_active_force_length * max_isometric_force

    adot = mass * 1.0 * (ACTIVATION_CONSTANT_SLOW * u_st + ACTIVATION_CONSTANT_FAST * u_ft)
    mdot = mass * fiber_length_dependence(lm) * (MAINTENANCE_CONSTANT_SLOW * u_st
                                                 + MAINTENANCE_CONSTANT_FAST * u_ft)
    ve = v + VELOCITY_EPS
    if s.use_force_dependent_shortening_prop_constant:
        alpha = _cond(ve, 0.16 * iso_active + 0.18 * f_tot, 0.157 * f_tot, s.velocity)
    else:
        alpha = _cond(ve, 0.25 * f_tot, 0.0, s.velocity)
    sdot = -alpha * ve
    if s.include_negative_mechanical_work:
        wdot = -f_act * v
    else:
        wdot = _cond(ve, -f_act * v, 0.0, s.velocity)
    if s.forbid_negative_total_power:
        e_before = adot + mdot + sdot + wdot
        sdot = sdot - _cond(-e_before, 0.0, e_before, s.power)
    heat = adot + mdot + sdot
    if s.enforce_minimum_heat_rate_per_muscle:
        heat = _cond(-heat + MIN_HEAT_RATE_PER_KG * mass, heat, MIN_HEAT_RATE_PER_KG * mass, s.heat_rate)
    return {"total": heat + wdot, "activation": adot, "maintenance": mdot, "shortening": sdot,
            "mechanical_work": wdot}


def basal_rate(model_mass, coefficient=BASAL_COEFFICIENT, exponent=BASAL_EXPONENT):
    """OpenSim's basal rate added to ``getTotalMetabolicRate``: coefficient·mass^exponent (W)."""
    return coefficient * model_mass**exponent


def fiber_quantities(model, q, qdot, a):
    """Rigid-tendon DGF fibre quantities of a GaitModel's muscles (SX columns, nm each).

    Returns l̃_M, v_M (m/s, + lengthening), F_act = F_iso a f_L f_V, F_pas = F_iso (f_PE + d ṽ)
    (OpenSim's passive fibre force, damping included) and f_L.
    """
    if model.compliant:
        raise NotImplementedError("metabolics: only the rigid-tendon model is supported")
    lmt = model.mt_length(q)
    vmt = model.mt_velocity(q, qdot)
    cols = {k: [] for k in ("lm", "v", "fact", "fpas", "fl")}
    for i, m in enumerate(model.desc.muscles):
        fiso, lopt, lts, alpha, vmax, e0, _strain, width_scale, damping = dgf.muscle_parameters(m)
        width = lopt * np.sin(alpha)
        along = lmt[i] - lts
        lm = ca.sqrt(along**2 + width**2)
        cos_pen = along / lm
        v_fiber = vmt[i] * cos_pen
        v_norm = v_fiber / (vmax * lopt)
        lm_norm = lm / lopt
        fl = dgf.active_force_length(lm_norm, width_scale)
        cols["lm"].append(lm_norm)
        cols["v"].append(v_fiber)
        cols["fact"].append(fiso * a[i] * fl * dgf.force_velocity(v_norm))
        cols["fpas"].append(fiso * (dgf.passive_force_length(lm_norm, e0) + damping * v_norm))
        cols["fl"].append(fl)
    return tuple(ca.vertcat(*cols[k]) for k in ("lm", "v", "fact", "fpas", "fl"))


def default_muscle_masses(model) -> np.ndarray:
    """OpenSim's default masses (F_iso/σ)·ρ·l_opt of a GaitModel's muscles (kg)."""
    return muscle_mass([m.max_isometric_force for m in model.desc.muscles],
                       [m.optimal_fiber_length for m in model.desc.muscles])


def metabolic_rate_function(model, muscle_masses=None, ratio_slow_twitch=RATIO_SLOW_TWITCH,
                            smoothing: Smoothing = Smoothing(), components: bool = False) -> ca.Function:
    """``metabolic_rate(e, a, q, qdot) -> Edot (nm,)`` in W for a rigid-tendon GaitModel.

    ``muscle_masses`` (nm,) default to :func:`default_muscle_masses`; ``ratio_slow_twitch`` is a
    scalar or (nm,). With ``components=True`` the Function also returns the activation,
    maintenance, shortening and mechanical-work rates (nm each).
    """
    nm = model.nm
    e, a = ca.SX.sym("e", nm), ca.SX.sym("a", nm)
    q, qd = ca.SX.sym("q", model.nq), ca.SX.sym("qdot", model.nq)
    lm, v, fact, fpas, fl = fiber_quantities(model, q, qd, a)
    mass = default_muscle_masses(model) if muscle_masses is None else np.asarray(muscle_masses, float)
    ratio = np.broadcast_to(np.asarray(ratio_slow_twitch, dtype=float), (nm,))
    fiso = np.array([m.max_isometric_force for m in model.desc.muscles], dtype=float)
    out = bhargava2004_smoothed(e, a, lm, v, fact, fpas, fl, ca.DM(fiso), ca.DM(mass), ca.DM(ratio),
                                smoothing)
    names = ["Edot"] + (["activation", "maintenance", "shortening", "mechanical_work"] if components else [])
    keys = ["total"] + (names[1:] if components else [])
    return ca.Function("metabolic_rate", [e, a, q, qd], [out[k] for k in keys],
                       ["e", "a", "q", "qdot"], names)
