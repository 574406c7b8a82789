"""DeGroote–Fregly 2016 Hill-type muscle, written to match OpenSim 4.6 exactly.

Source: opensim-core ``OpenSim/Actuators/DeGrooteFregly2016Muscle.h`` (curves, constants, fiber
width, kT) and ``DeGrooteFregly2016Muscle.cpp`` (``calcMuscleLengthInfoHelper``,
``calcFiberVelocityInfoHelper``, ``calcMuscleDynamicsInfoHelper``,
``computeStateVariableDerivatives``). Every expression below follows those functions term by term;
the curve functions work on CasADi symbols (SX/MX) and plain floats.

Parameter vector ``p`` (one column per muscle, see :func:`muscle_parameters`), in this order::

    0 max_isometric_force F_iso (N)        5 passive_fiber_strain_at_one_norm_force e0
    1 optimal_fiber_length l_opt (m)       6 tendon_strain_at_one_norm_force
    2 tendon_slack_length l_Ts (m)         7 active_force_width_scale
    3 pennation_angle_at_optimal α_opt     8 fiber_damping
    4 max_contraction_velocity (l_opt/s)

Tendon compliance uses the normalised tendon force F̃_T as state, as OpenSim's DGF muscle:

* implicit form (Moco's 'implicit' mode): the control/variable dF̃_T/dt is given; the residual
  F̃_T − (a·f_L·f_V + f_PE + d·ṽ)·cos α must vanish (OpenSim's residual is this × F_iso);
* explicit form (OpenSim's default 'explicit' mode): dF̃_T/dt is computed by inverting the
  force–velocity curve (note: OpenSim's explicit inversion ignores fibre damping; so do we).
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from gaitioc.model.description import Muscle

# -- constants: DeGrooteFregly2016Muscle.h -----------------------------------------------------
B11, B21, B31, B41 = 0.8150671134243542, 1.055033428970575, 0.162384573599574, 0.063303448465465
B12, B22, B32, B42 = 0.433004984392647, 0.716775413397760, -0.029947116970696, 0.200356847296188
B13, B23, B33, B43 = 0.1, 1.0, 0.353553390593274, 0.0
KPE = 4.0
C1, C2, C3 = 0.200, 1.0, 0.200
D1, D2, D3, D4 = -0.3211346127989808, -8.149, -0.374, 0.8825327733249912
MIN_NORM_FIBER_LENGTH = 0.2
MAX_NORM_FIBER_LENGTH = 1.8
MIN_NORM_TENDON_FORCE = 0.0
MAX_NORM_TENDON_FORCE = 5.0
# computeStateVariableDerivatives: "static const double tanhSteepness = 0.1"
ACTIVATION_TANH_STEEPNESS = 0.1

N_PARAMS = 9


def muscle_parameters(m: Muscle) -> np.ndarray:
    """The parameter vector ``p`` of one muscle (order in the module docstring)."""
    return np.array([m.max_isometric_force, m.optimal_fiber_length, m.tendon_slack_length,
                     m.pennation_angle_at_optimal, m.max_contraction_velocity,
                     m.passive_fiber_strain_at_one_norm_force, m.tendon_strain_at_one_norm_force,
                     m.active_force_width_scale, m.fiber_damping], dtype=float)


# -- curves ------------------------------------------------------------------------------------
def _gaussian_like(x, b1, b2, b3, b4):
    # calcGaussianLikeCurve: b1 * exp(-0.5 * (x - b2)^2 / (b3 + b4 x)^2)
    return b1 * ca.exp(-0.5 * (x - b2) ** 2 / (b3 + b4 * x) ** 2)


def active_force_length(norm_fiber_length, width_scale=1.0):
    """calcActiveForceLengthMultiplier (three Gaussian-like terms, width scaled about 1)."""
    x = (norm_fiber_length - 1.0) / width_scale + 1.0
    return (_gaussian_like(x, B11, B21, B31, B41) + _gaussian_like(x, B12, B22, B32, B42)
            + _gaussian_like(x, B13, B23, B33, B43))


def passive_force_length(norm_fiber_length, e0=0.6):
    """calcPassiveForceMultiplier: zero at l̃ = 0.2, one at l̃ = 1 + e0."""
    offset = ca.exp(KPE * (MIN_NORM_FIBER_LENGTH - 1.0) / e0)
    denom = ca.exp(KPE) - offset
    return (ca.exp(KPE * (norm_fiber_length - 1.0) / e0) - offset) / denom


def force_velocity(norm_fiber_velocity):
    """calcForceVelocityMultiplier: d1·log(t + sqrt(t² + 1)) + d4, t = d2·ṽ + d3."""
    t = D2 * norm_fiber_velocity + D3
    return D1 * ca.log(t + ca.sqrt(t**2 + 1.0)) + D4


def force_velocity_inverse(fv):
    """calcForceVelocityInverseCurve: (sinh((f_V − d4)/d1) − d3)/d2."""
    return (ca.sinh(1.0 / D1 * (fv - D4)) - D3) / D2


def tendon_stiffness_parameter(tendon_strain_at_one_norm_force=0.049):
    """kT = log((1 + c3)/c1) / (1 + ε_T − c2) (getTendonStiffnessParameter)."""
    return ca.log((1.0 + C3) / C1) / (1.0 + tendon_strain_at_one_norm_force - C2)


def tendon_force_length(norm_tendon_length, kT):
    """calcTendonForceMultiplier: c1·exp(kT(l̃_T − c2)) − c3."""
    return C1 * ca.exp(kT * (norm_tendon_length - C2)) - C3


def tendon_force_length_derivative(norm_tendon_length, kT):
    """calcTendonForceMultiplierDerivative: c1·kT·exp(kT(l̃_T − c2))."""
    return C1 * kT * ca.exp(kT * (norm_tendon_length - C2))


def tendon_force_length_inverse(norm_tendon_force, kT):
    """calcTendonForceLengthInverseCurve: log((F̃_T + c3)/c1)/kT + c2."""
    return ca.log((1.0 / C1) * (norm_tendon_force + C3)) / kT + C2


# -- activation --------------------------------------------------------------------------------
def activation_derivative(u, a, tau_act=0.015, tau_deact=0.060):
    """ȧ of DeGrooteFregly2016Muscle::computeStateVariableDerivatives (OpenSim 4.6).

    f = 0.5·tanh(b(u − a)) with b = 0.1, z = 0.5 + 1.5a,
    ȧ = [(f + 0.5)/(τ_a z) + (0.5 − f) z/τ_d]·(u − a).

    (OpenSim stores τ_a, τ_d in function-level ``static const`` variables, i.e. the first DGF
    muscle's values are used for all; here each muscle uses its own — identical when all muscles
    share the time constants, as in the presets.)
    """
    z = 0.5 + 1.5 * a
    temp_act = 1.0 / (tau_act * z)
    temp_deact = z / tau_deact
    f = 0.5 * ca.tanh(ACTIVATION_TANH_STEEPNESS * (u - a))
    return (temp_act * (f + 0.5) + temp_deact * (-f + 0.5)) * (u - a)


# -- muscle–tendon mechanics -------------------------------------------------------------------
def _unpack(p):
    return tuple(p[i] for i in range(N_PARAMS))


def _fiber_geometry(lmt, tendon_length, lopt, alpha):
    # calcMuscleLengthInfoHelper: constant-thickness pennation
    width = lopt * ca.sin(alpha)
    along = lmt - tendon_length
    lm = ca.sqrt(along**2 + width**2)
    cos_pen = along / lm
    return lm, lm / lopt, cos_pen


def rigid_tendon_force(a, lmt, vmt, p):
    """Tendon force (N) with an inextensible tendon (ignore_tendon_compliance = true).

    l_M = sqrt((l_MT − l_Ts)² + (l_opt sin α_opt)²), cos α = (l_MT − l_Ts)/l_M,
    ṽ = v_MT·cos α / (v_max·l_opt), F_T = F_iso·(a f_L f_V + f_PE + d·ṽ)·cos α.
    """
    fiso, lopt, lts, alpha, vmax, e0, _strain, width_scale, damping = _unpack(p)
    _lm, lm_norm, cos_pen = _fiber_geometry(lmt, lts, lopt, alpha)
    v_norm = vmt * cos_pen / (vmax * lopt)
    fl = active_force_length(lm_norm, width_scale)
    fpe = passive_force_length(lm_norm, e0)
    fv = force_velocity(v_norm)
    return fiso * (a * fl * fv + fpe + damping * v_norm) * cos_pen


def compliant_fiber_state(lmt, ftn, p):
    """Normalised fibre length, cos α and normalised tendon length for tendon force state F̃_T."""
    _fiso, lopt, lts, alpha, _vmax, _e0, strain, _ws, _d = _unpack(p)
    kT = tendon_stiffness_parameter(strain)
    lt_norm = tendon_force_length_inverse(ftn, kT)
    _lm, lm_norm, cos_pen = _fiber_geometry(lmt, lts * lt_norm, lopt, alpha)
    return lm_norm, cos_pen, lt_norm


def compliant_tendon_residual(a, lmt, vmt, ftn, dftn, p):
    """Implicit muscle–tendon equilibrium residual, normalised by F_iso (OpenSim's ÷ F_iso).

    calcEquilibriumResidual with implicit velocity info: ṽ_T = dF̃_T / f_T'(l̃_T),
    v_M = (v_MT − l_Ts ṽ_T)·cos α, residual = F̃_T − (a f_L f_V + f_PE + d ṽ)·cos α.
    """
    _fiso, lopt, lts, _alpha, vmax, e0, strain, width_scale, damping = _unpack(p)
    kT = tendon_stiffness_parameter(strain)
    lm_norm, cos_pen, lt_norm = compliant_fiber_state(lmt, ftn, p)
    vt_norm = dftn / tendon_force_length_derivative(lt_norm, kT)
    v_along = vmt - lts * vt_norm
    v_norm = v_along * cos_pen / (vmax * lopt)
    fl = active_force_length(lm_norm, width_scale)
    fpe = passive_force_length(lm_norm, e0)
    fv = force_velocity(v_norm)
    return ftn - (a * fl * fv + fpe + damping * v_norm) * cos_pen


def compliant_tendon_force_derivative(a, lmt, vmt, ftn, p):
    """Explicit dF̃_T/dt of OpenSim's 'explicit' tendon compliance mode.

    f_V = (F̃_T/cos α − f_PE)/(a f_L) (no damping term, as in OpenSim), ṽ = f_V⁻¹,
    v_T = v_MT − ṽ·v_max·l_opt / cos α, dF̃_T/dt = (v_T/l_Ts)·f_T'(l̃_T).
    """
    _fiso, lopt, lts, _alpha, vmax, e0, strain, width_scale, _d = _unpack(p)
    kT = tendon_stiffness_parameter(strain)
    lm_norm, cos_pen, lt_norm = compliant_fiber_state(lmt, ftn, p)
    fl = active_force_length(lm_norm, width_scale)
    fpe = passive_force_length(lm_norm, e0)
    fv = (ftn / cos_pen - fpe) / (a * fl)
    v_norm = force_velocity_inverse(fv)
    v_along = v_norm * vmax * lopt / cos_pen
    vt_norm = (vmt - v_along) / lts
    return vt_norm * tendon_force_length_derivative(lt_norm, kT)


# -- casadi Functions (scalar muscle; use .map over columns of p) -------------------------------
def _sym(name, n=1):
    return ca.SX.sym(name, n)


def rigid_tendon_force_function() -> ca.Function:
    """Function('dgf_rigid_tendon_force', [a, lmt, vmt, p(9)], [F_T])."""
    a, lmt, vmt, p = _sym("a"), _sym("lmt"), _sym("vmt"), _sym("p", N_PARAMS)
    return ca.Function("dgf_rigid_tendon_force", [a, lmt, vmt, p], [rigid_tendon_force(a, lmt, vmt, p)],
                       ["a", "lmt", "vmt", "p"], ["F"])


def compliant_tendon_residual_function() -> ca.Function:
    """Function('dgf_tendon_residual', [a, lmt, vmt, ftn, dftn, p(9)], [residual])."""
    a, lmt, vmt, ftn, dftn, p = (_sym("a"), _sym("lmt"), _sym("vmt"), _sym("ftn"), _sym("dftn"),
                                 _sym("p", N_PARAMS))
    return ca.Function("dgf_tendon_residual", [a, lmt, vmt, ftn, dftn, p],
                       [compliant_tendon_residual(a, lmt, vmt, ftn, dftn, p)],
                       ["a", "lmt", "vmt", "ftn", "dftn", "p"], ["residual"])


def compliant_tendon_force_derivative_function() -> ca.Function:
    """Function('dgf_tendon_force_derivative', [a, lmt, vmt, ftn, p(9)], [dftn])."""
    a, lmt, vmt, ftn, p = _sym("a"), _sym("lmt"), _sym("vmt"), _sym("ftn"), _sym("p", N_PARAMS)
    return ca.Function("dgf_tendon_force_derivative", [a, lmt, vmt, ftn, p],
                       [compliant_tendon_force_derivative(a, lmt, vmt, ftn, p)],
                       ["a", "lmt", "vmt", "ftn", "p"], ["dftn"])


def activation_derivative_function() -> ca.Function:
    """Function('dgf_activation_derivative', [u, a, tau_act, tau_deact], [adot])."""
    u, a, ta, td = _sym("u"), _sym("a"), _sym("tau_act"), _sym("tau_deact")
    return ca.Function("dgf_activation_derivative", [u, a, ta, td], [activation_derivative(u, a, ta, td)],
                       ["u", "a", "tau_act", "tau_deact"], ["adot"])

