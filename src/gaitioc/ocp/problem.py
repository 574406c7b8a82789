"""Direct collocation of a half gait cycle: the GaitProblem (problem + transcription + IPOPT).

Implicit formulation (as Moco's and PredSim's): states are coordinates q, speeds q̇ and muscle
activations a; controls are excitations e (and torque-actuator controls); accelerations q̈ are slack
controls and the multibody equations are imposed as the residual M q̈ + c − τ = 0 at every point.
Trapezoidal (default) or Hermite–Simpson transcription over N mesh intervals. Constraints: average
speed (pelvis forward distance / time = v), left/right symmetry of the start and end states (every
position and speed except pelvis_tx, every activation), bounds of Ch. 4.2.1.

The NLP is built once per (model, task, transcription, terms); weights and the terms' per-point
parameters (tracking references) are NLP parameters, so IOC re-solves the same problem with new
weights without rebuilding it. The problem knows no term by name: each term declares the
quantities it reads (:mod:`gaitioc.ocp.quantities`) and whether it divides by distance, and the
problem builds exactly those at every point. Exact
derivatives: everything nonlinear is one per-point SX function φ(z_k); the constraint Jacobian and
the Hessian of the Lagrangian are assembled from its per-point derivatives (block diagonal over the
mesh) instead of differentiating the whole NLP, so a 50-interval problem builds in a fraction of a
second. Variables are scaled (speeds by 5, accelerations by 50). IPOPT with MUMPS solves it.

With a compliant-tendon model (``GaitModel(desc, tendon="compliant")``) the normalised tendon
forces F̃_T are states too and their rates dF̃_T/dt slack controls (De Groote et al. 2016): the
muscle–tendon equilibrium F̃_T − (a f_L f_V + f_PE)·cos α = 0 holds at every point, F̃_T is
mirrored by the symmetry constraint, and the multibody residual takes the muscle forces F_iso·F̃_T.
"""
from __future__ import annotations

import time as _time
from dataclasses import dataclass
from typing import Mapping, Optional, Sequence

import casadi as ca
import numpy as np

from gaitioc import signals
from gaitioc.errors import GaitiocError
from gaitioc.model.dynamics import GaitModel
from gaitioc.model.mirror import mirror_permutation
from gaitioc.model.muscle import MAX_NORM_TENDON_FORCE, MIN_NORM_TENDON_FORCE, rigid_tendon_force_function
from gaitioc.ocp.quantities import Point, Quantities
from gaitioc.ocp.reference import Reference
from gaitioc.ocp.solution import Solution
from gaitioc.ocp.task import GaitTask, Transcription
from gaitioc.ocp.terms import CostTerm, make_terms
from gaitioc.ocp.terms.base import DEFAULT_LEG_LENGTH
from gaitioc.units import G

#: Quantities computed from rigid-tendon fibre lengths (refused on a compliant-tendon model).
RIGID_TENDON_QUANTITIES = frozenset({"metabolic_rate"})
QDOT_BOUND = 20.0  # rad/s (and m/s for translations)
#: Typical magnitudes of speeds and accelerations: the NLP works with variables divided by these.
QDOT_SCALE, QDDOT_SCALE = 5.0, 50.0
#: Bound and scale of the compliant-tendon force rate dF̃_T/dt (1/s); F̃_T itself is bounded by
#: the muscle model's [MIN_NORM_TENDON_FORCE, MAX_NORM_TENDON_FORCE].
TENDON_FORCE_RATE_BOUND, TENDON_FORCE_RATE_SCALE = 100.0, 10.0


class PathConstraint:
    """An equality constraint r(point, parameters) = 0 at every collocation point (Moco's MocoPathConstraint).

    Subclasses set ``name`` and implement ``residual``; per-point parameters (e.g. a controller's
    reference at each point's time) are declared by ``parameters()`` (name → size) and filled by
    ``parameter_values(model, times)`` (times in s from the start of the half cycle; with a free
    final time they are those of the initial guess). ``key()`` must tell apart any two instances
    that differ in what they build *or* in the parameter values they fill: a cached problem keeps
    the instance it was built with.
    """

    name: str = ""

    def parameters(self) -> dict[str, int]:
        return {}

    def parameter_values(self, model: GaitModel, times: np.ndarray) -> dict[str, np.ndarray]:
        """name → (size, len(times))."""
        return {}

    def residual(self, model: GaitModel, point: Point, parameters: Mapping[str, ca.SX]) -> ca.SX:
        raise NotImplementedError

    def key(self) -> tuple:
        return (type(self).__module__, type(self).__qualname__, self.name,
                tuple(sorted((k, repr(v)) for k, v in vars(self).items() if not k.startswith("_"))))


IPOPT_DEFAULTS = {"tol": 1e-4, "constr_viol_tol": 1e-6, "acceptable_tol": 1e-3, "max_iter": 3000,
                  "print_level": 0, "sb": "yes", "linear_solver": "mumps", "mu_strategy": "monotone"}
#: Mesh on which IPOPT's tolerances are set (the 15 intervals of Ch. 4.2.1). Every cost term is an
#: integral, so each mesh variable's share of the objective gradient shrinks as 1/N, and IPOPT's test
#: of the dual infeasibility (``tol``, absolute, max norm) is 15/N times as loose on N intervals.
#: A tracking problem on a finer mesh has its objective scaled by N/15 (``obj_scaling_factor``), so
#: that the test means what it means on 15: at 50 intervals it then stops below Moco's converged
#: tracking optimum (1.3 %) instead of 5.5 % above it, in 50 iterations instead of 39. Predictive
#: problems keep the unscaled test: at 50 intervals they are flat near their optimum, and the scaled
#: test turns the exoskeleton's active case from converged into cycling at IPOPT's iteration cap
#: (docs/benchmarks.md, issue 15). On 15 intervals and coarser the factor is 1.
TOLERANCE_NODES = 15
#: From this many mesh intervals on, MUMPS orders the KKT matrix with METIS (nested dissection,
#: ``mumps_pivot_order`` 5) instead of its automatic choice (AMF here). The KKT system of a mesh is
#: banded with a periodic coupling (symmetry); METIS keeps its factorisation near linear in N:
#: 0.12 instead of 0.47 CPU s per iteration at 100 intervals, where the solve then converges (47
#: iterations) instead of stalling at IPOPT's acceptable level (docs/benchmarks.md, issue 15).
#: Below, the ordering changes the rounding and through it which nearby optimum the flat predictive
#: problems end in: at 15 intervals (the IOC's and the demo's mesh) that changed the demo's path, and
#: at 50 the exoskeleton's natural case stopped converging in its cold stage. A tracking problem has
#: one optimum (every converged point within 0.09°), so it takes METIS from
#: :data:`METIS_MIN_NODES_TRACKING` intervals (5.4 instead of 8.6 CPU s at 50, one pair of runs).
METIS_MIN_NODES = 75
METIS_MIN_NODES_TRACKING = 50


def default_solver_options(transcription: Transcription, tracking: bool = False) -> dict:
    """:data:`IPOPT_DEFAULTS`; the objective scale (N/15 for a ``tracking`` problem on a mesh finer than
    :data:`TOLERANCE_NODES`, else 1); MUMPS's ordering (METIS from :data:`METIS_MIN_NODES` intervals,
    :data:`METIS_MIN_NODES_TRACKING` when tracking; else its automatic choice, 7). Both are always given,
    so that passing one problem kind's defaults as options to another gives that kind's solve."""
    n = transcription.nodes
    scale = n / TOLERANCE_NODES if tracking and n > TOLERANCE_NODES else 1.0
    metis = n >= (METIS_MIN_NODES_TRACKING if tracking else METIS_MIN_NODES)
    return dict(IPOPT_DEFAULTS) | {"obj_scaling_factor": scale, "mumps_pivot_order": 5 if metis else 7}


#: IPOPT options of a primal–dual warm start (:meth:`GaitProblem.solve` with ``warm_start``): start the
#: barrier parameter near its final value and keep the given point and multipliers off their bounds
#: by almost nothing, so that IPOPT continues from the previous optimum instead of re-centring it.
WARM_START_IPOPT = {"warm_start_init_point": "yes", "mu_init": 1e-6, "warm_start_bound_push": 1e-9,
                    "warm_start_bound_frac": 1e-9, "warm_start_slack_bound_push": 1e-9,
                    "warm_start_slack_bound_frac": 1e-9, "warm_start_mult_bound_push": 1e-9}


@dataclass
class Guess:
    """Trajectories on a time grid, used as the NLP's initial point (resampled to the mesh)."""

    time: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    qddot: np.ndarray
    activation: np.ndarray
    excitation: np.ndarray
    actuator_controls: np.ndarray
    #: Normalised tendon forces (N, nm) of a compliant-tendon solution; None: estimated when packed.
    tendon_force: Optional[np.ndarray] = None

    @classmethod
    def from_solution(cls, sol: Solution) -> "Guess":
        return cls(sol.time - sol.time[0], sol.q, sol.qdot, sol.qddot, sol.activation, sol.excitation,
                   sol.actuator_controls, sol.tendon_force)


class GaitProblem:
    """A half-gait-cycle collocation problem with named cost terms; ``solve`` returns a Solution.

    ``terms``: term names (:data:`gaitioc.ocp.terms.TERMS`) or :class:`CostTerm` instances;
    ``transcription``: mesh and scheme; ``solver_options``: IPOPT options over
    :func:`default_solver_options` (as rockit's ``ocp.solver('ipopt', opts)``; :meth:`solver` changes them);
    ``path_constraints``: :class:`PathConstraint` instances imposed at every point.
    """

    def __init__(self, model: GaitModel, task: GaitTask, terms: Sequence[str | CostTerm],
                 transcription: Transcription = Transcription(), solver_options: Optional[Mapping] = None,
                 path_constraints: Sequence[PathConstraint] = ()):
        self.model, self.task, self.transcription = model, task.validate(), transcription
        self.terms = []
        for term in make_terms(terms):
            if not term.applies_to(model):
                raise GaitiocError(f"cost term '{term.name}' does not apply to model '{model.desc.name}'")
            self.terms.append(term.initialized(model))
        self.term_names = [t.name for t in self.terms]
        self.compliant = bool(model.compliant)
        if self.compliant:
            needs = sorted({n for t in self.terms for n in t.needs} & RIGID_TENDON_QUANTITIES)
            if needs:
                raise GaitiocError(f"quantities {needs} assume rigid tendons: not available with a compliant-tendon model")
        desc = model.desc
        self.mass = desc.total_mass
        self.leg_length = desc.anthropometry.leg_length if desc.anthropometry else DEFAULT_LEG_LENGTH
        names = model.coordinate_names
        self.i_tx, self.i_ty = names.index("pelvis_tx"), names.index("pelvis_ty")
        self._param_sizes = [(t, n, k) for t in self.terms for n, k in t.parameters().items()]
        self.path_constraints = list(path_constraints)
        self._path_param_sizes = [(c, n, k) for c in self.path_constraints for n, k in c.parameters().items()]
        self.solver_options = default_solver_options(transcription, self.needs_reference) | dict(solver_options or {})
        self.last_stats: dict = {}  # CasADi's timing and call counts of the latest solve
        self._build()

    @property
    def needs_reference(self) -> bool:
        return any(t.needs_reference for t in self.terms)

    def solver(self, name: str, options: Optional[Mapping] = None) -> "GaitProblem":
        """Set the NLP solver's options (only ``'ipopt'``), over :func:`default_solver_options`."""
        if name != "ipopt":
            raise GaitiocError(f"unknown solver '{name}' (only 'ipopt')")
        self.solver_options = default_solver_options(self.transcription, self.needs_reference) | dict(options or {})
        self._nlp_opts["ipopt"] = dict(self.solver_options)
        self._solver = ca.nlpsol("gait", "ipopt", self._nlp, self._nlp_opts)
        return self

    # -- construction --------------------------------------------------------------------------
    def _point_fractions(self) -> np.ndarray:
        return self.transcription.fractions()

    def _node_function(self) -> ca.Function:
        """Integrands of every term at one point, from that point's variables and parameters."""
        m = self.model
        nq, nm, na = m.nq, m.nm, m.n_actuators
        q, qd, qdd = ca.SX.sym("q", nq), ca.SX.sym("qd", nq), ca.SX.sym("qdd", nq)
        a, e, ea = ca.SX.sym("a", nm), ca.SX.sym("e", nm), ca.SX.sym("ea", na)
        par = ca.SX.sym("par", self.n_params)
        params, k = {}, 0
        for term, name, size in self._param_sizes:
            params[(term.name, name)] = par[k:k + size]
            k += size
        quantities = Quantities(m, Point(q, qd, qdd, a, e, ea), self.mass, self.leg_length)
        integrands = []
        for term in self.terms:
            quantities.parameters = {n: params[(term.name, n)] for n in term.parameters()}
            integrands.append(term.integrand(quantities.view(term.needs, term.parameters())))
        return ca.Function("integrands", [q, qd, qdd, a, e, ea, par], [ca.vertcat(*integrands)])

    @property
    def n_params(self) -> int:
        """Per-point parameters of all terms and path constraints together."""
        return sum(k for _, _, k in self._param_sizes) + sum(k for _, _, k in self._path_param_sizes)

    def _path_residuals(self, point: Point, par: ca.SX) -> ca.SX:
        k = sum(size for _, _, size in self._param_sizes)
        out = []
        for c in self.path_constraints:
            params = {}
            for c_, name, size in self._path_param_sizes:
                if c_ is c:
                    params[name] = par[k:k + size]
                    k += size
            out.append(ca.vec(c.residual(self.model, point, params)))
        return ca.vertcat(*out) if out else ca.SX(0, 1)

    def _bounds(self):
        return self.task.coordinate_bounds(self.model.desc)

    def _integrand_function(self) -> ca.Function:
        """The cost integrands at one point, from its scaled variables and parameters."""
        zs = ca.SX.sym("z", self.nz)
        q, qd, qdd, a, e, ea, _, _ = self._split(zs * ca.DM(self.scale))
        par = ca.SX.sym("par", self.n_params)
        return ca.Function("integrands_point", [zs, par], [self._node_function()(q, qd, qdd, a, e, ea, par)])

    def _point_function(self) -> ca.Function:
        """Everything nonlinear at one point: cost integrands, scaled residual, activation rates,
        tendon equilibrium (compliant tendons), path constraints."""
        m = self.model
        zs = ca.SX.sym("z", self.nz)
        z = zs * ca.DM(self.scale)
        q, qd, qdd, a, e, ea, ftn, dftn = self._split(z)
        par = ca.SX.sym("par", self.n_params)
        integrands = self._node_function()(q, qd, qdd, a, e, ea, par)
        tendon = [ftn] if self.compliant else []
        residual = m.implicit_residual(q, qd, qdd, a, ea, *tendon) / (self.mass * G * self.leg_length)
        adot = m.activation_dot(e, a)
        equilibrium = m.tendon_residual(a, q, qd, ftn, dftn) if self.compliant else ca.SX(0, 1)
        path = self._path_residuals(Point(q, qd, qdd, a, e, ea), par)
        self.n_path = int(path.numel())
        self.n_tendon = int(equilibrium.numel())
        return ca.Function("point", [zs, par], [ca.vertcat(integrands, residual, adot, equilibrium, path)])

    def _build(self) -> None:
        m, task = self.model, self.task
        nq, nm, na = m.nq, m.nm, m.n_actuators
        nt_ = nm if self.compliant else 0
        self.nz = nz = 3 * nq + 2 * nm + na + 2 * nt_
        self.scale = np.concatenate([np.ones(nq), np.full(nq, QDOT_SCALE), np.full(nq, QDDOT_SCALE),
                                     np.ones(2 * nm + na + nt_), np.full(nt_, TENDON_FORCE_RATE_SCALE)])
        frac = self._point_fractions()
        P = len(frac)
        self.fractions, self.n_points = frac, P
        self.free_time = free_time = task.stride_time is None
        nt, npar = len(self.terms), self.n_params
        nx = nz * P + (1 if free_time else 0)
        x = ca.MX.sym("x", nx)
        p = ca.MX.sym("p", nt + npar * P)
        ZS = ca.reshape(x[:nz * P], nz, P)  # scaled variables, point-major
        Z = ZS * ca.repmat(ca.DM(self.scale), 1, P)
        T = x[-1] if free_time else ca.MX(task.half_cycle_time)
        W = p[:nt]
        PAR = ca.reshape(p[nt:], npar, P)  # per-point term parameters, point-major
        point = self._point_function()
        nphi = point.size1_out(0)
        PHI = point.map(P)(ZS, PAR)
        _, g = self._assemble(Z, PHI, T, W)
        # f from the cost integrands alone: f and its gradient then skip the dynamics residuals
        f = self._objective(self._integrand_function().map(P)(ZS, PAR), T, W)
        nlp = {"x": x, "p": p, "f": f, "g": g}
        self._nlp = nlp
        self._cost_vector = ca.Function("cost_vector", [x, p], [self._cost(Z, PHI, T)])
        opts: dict = {"print_time": False, "ipopt": dict(self.solver_options)}
        if free_time:
            opts["expand"] = True  # the time variable couples every point: let CasADi do the Hessian
        else:
            opts["hess_lag"] = self._hessian_of_lagrangian(x, p, Z, ZS, T, W, PAR, point, nphi)
            opts["jac_g"] = self._constraint_jacobian(x, p, Z, ZS, T, W, PAR, point, nphi, g)
        self._nlp_opts = opts
        self._solver = ca.nlpsol("gait", "ipopt", nlp, opts)
        self._bounds_x()
        self.ng = int(g.numel())

    def _split(self, Z):
        """q, q̇, q̈, a, e, actuator controls, F̃_T, dF̃_T/dt (the last two empty with rigid tendons):
        rows of ``Z`` (one column per point) or entries of one point's ``z``."""
        m = self.model
        nt_ = m.nm if self.compliant else 0
        cuts = np.cumsum([0, m.nq, m.nq, m.nq, m.nm, m.nm, m.n_actuators, nt_, nt_])
        return tuple(Z[int(i):int(j), :] for i, j in zip(cuts[:-1], cuts[1:]))

    def _quadrature(self) -> np.ndarray:
        return self.transcription.quadrature()

    def _divided(self) -> np.ndarray:
        return np.array([1.0 if t.divide_by_distance else 0.0 for t in self.terms])

    def _cost(self, Z, PHI, T):
        """C_i = (1/d)∫c_i dt for terms divided by distance, ∫c_i dt for the others."""
        nt = len(self.terms)
        Q = Z[:self.model.nq, :]
        distance = Q[self.i_tx, -1] - Q[self.i_tx, 0]
        integral = ca.mtimes(PHI[:nt, :], ca.DM(self._quadrature())) * T
        div = ca.DM(self._divided())
        return integral * (div / distance + (1 - div))

    def _assemble(self, Z, PHI, T, W):
        """Objective and constraints, linear in the point outputs PHI (and in Z for fixed time)."""
        m, task = self.model, self.task
        nq = m.nq
        nt = len(self.terms)
        Q, QD, QDD, A, E, EA, FTN, DFTN = self._split(Z)
        npath, nm, ntd = self.n_path, m.nm, self.n_tendon
        integrands, residual = PHI[:nt, :], PHI[nt:nt + nq, :]
        adot = PHI[nt + nq:nt + nq + nm, :]
        equilibrium = PHI[nt + nq + nm:nt + nq + nm + ntd, :]
        path = PHI[PHI.shape[0] - npath:, :]
        states = [(Q, QD), (QD, QDD), (A, adot)] + ([(FTN, DFTN)] if self.compliant else [])
        P, n_int = self.n_points, self.transcription.nodes
        h = T / n_int
        g, names = [ca.vec(residual)], [("dynamics", residual.numel())]
        if ntd:
            g.append(ca.vec(equilibrium))
            names.append(("tendon equilibrium", equilibrium.numel()))
        if self.transcription.scheme == "trapezoidal":
            k0, k1 = list(range(n_int)), list(range(1, n_int + 1))
            for X, F in states:
                d = X[:, k1] - X[:, k0] - h / 2 * (F[:, k0] + F[:, k1])
                g.append(ca.vec(d))
                names.append(("defects", d.numel()))
        else:
            k0, km, k1 = list(range(0, P - 1, 2)), list(range(1, P, 2)), list(range(2, P, 2))
            for X, F in states:
                d1 = X[:, k1] - X[:, k0] - h / 6 * (F[:, k0] + 4 * F[:, km] + F[:, k1])
                d2 = X[:, km] - 0.5 * (X[:, k0] + X[:, k1]) - h / 8 * (F[:, k0] - F[:, k1])
                g += [ca.vec(d1), ca.vec(d2)]
                names += [("defects", d1.numel()), ("defects", d2.numel())]
            for U in (E, EA):
                if U.numel():
                    d = U[:, km] - 0.5 * (U[:, k0] + U[:, k1])
                    g.append(ca.vec(d))
                    names.append(("control midpoints", d.numel()))
        # symmetry: mirrored end state equals the start state (all but pelvis_tx; all activations)
        perm_q = mirror_permutation(m.coordinate_names)
        perm_m = mirror_permutation(m.muscle_names)
        keep = [i for i in range(nq) if i != self.i_tx]
        sym = ca.vertcat(Q[perm_q, -1][keep] - Q[keep, 0], QD[perm_q, -1][keep] - QD[keep, 0],
                         A[perm_m, -1] - A[:, 0], *([FTN[perm_m, -1] - FTN[:, 0]] if self.compliant else []))
        g.append(sym)
        names.append(("symmetry", sym.numel()))
        speed = Q[self.i_tx, -1] - Q[self.i_tx, 0] - task.speed * T
        g.append(speed)
        names.append(("speed", 1))
        if npath:
            g.append(ca.vec(path))
            names.append(("path constraints", path.numel()))
        self._g_names = names
        return self._objective(integrands, T, W), ca.vertcat(*g)

    def _objective(self, integrands, T, W):
        """J = Σ ω_i (1/d)∫c_i dt with d = v·T at every feasible point (the speed constraint): the
        time cancels and J stays separable over the mesh; the reported cost vector divides by d.
        Terms not divided by distance contribute ω_i ∫c_i dt = ω_i T Σ_k w_k c_ik."""
        per_term = ca.mtimes(integrands, ca.DM(self._quadrature()))
        div = self._divided()
        f = ca.dot(W * ca.DM(div), per_term) / self.task.speed
        if not np.all(div):
            f = f + T * ca.dot(W * ca.DM(1 - div), per_term)
        return f

    def _hessian_of_lagrangian(self, x, p, Z, ZS, T, W, PAR, point, nphi) -> ca.Function:
        """Exact Hessian of the Lagrangian from per-point Hessians (block diagonal over the mesh).

        With a fixed final time, f and g are linear in Z and in the point outputs φ(z_k), so
        ∇²L = blockdiag_k ∇²_z(γ_kᵀ φ(z_k)) with γ = ∂L/∂φ: one small symbolic Hessian, mapped.
        """
        P, nz = self.n_points, self.nz
        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", self._nlp["g"].numel())
        PHI = ca.MX.sym("PHI", nphi, P)
        f_lin, g_lin = self._assemble(Z, PHI, T, W)
        gamma = ca.reshape(ca.gradient(lam_f * f_lin + ca.dot(lam_g, g_lin), PHI), nphi, P)
        z, gam = ca.SX.sym("z", nz), ca.SX.sym("gamma", nphi)
        par = ca.SX.sym("par", PAR.shape[0])
        hz = ca.triu(ca.hessian(ca.dot(gam, point(z, par)), z)[0])
        hpoint = ca.Function("point_hessian", [z, gam, par], [hz])
        blocks = hpoint.map(P)(ZS, gamma, PAR)
        H = ca.diagcat(*[blocks[:, k * nz:(k + 1) * nz] for k in range(P)])
        return ca.Function("nlp_hess_l", [x, p, lam_f, lam_g], [H], ["x", "p", "lam_f", "lam_g"],
                           ["triu_hess_gamma_x_x"])

    def _constraint_jacobian(self, x, p, Z, ZS, T, W, PAR, point, nphi, g) -> ca.Function:
        """∂g/∂x = A_z + A_φ·blockdiag_k(∂φ/∂z_k): constant sparse maps around per-point Jacobians."""
        P, nz = self.n_points, self.nz
        PHI = ca.MX.sym("PHI", nphi, P)
        _, g_lin = self._assemble(Z, PHI, T, W)
        zero_x, zero_p = np.zeros(x.numel()), np.zeros(p.numel())
        a_z = ca.Function("a_z", [x, p, PHI], [ca.jacobian(g_lin, x)])(zero_x, zero_p, np.zeros(PHI.shape))
        a_phi = ca.Function("a_phi", [x, p, PHI], [ca.jacobian(g_lin, ca.vec(PHI))])(zero_x, zero_p,
                                                                                     np.zeros(PHI.shape))
        z = ca.SX.sym("z", nz)
        par = ca.SX.sym("par", PAR.shape[0])
        jpoint = ca.Function("point_jacobian", [z, par], [ca.jacobian(point(z, par), z)])
        blocks = jpoint.map(P)(ZS, PAR)
        J = ca.diagcat(*[blocks[:, k * nz:(k + 1) * nz] for k in range(P)])
        jac = ca.DM(a_z) + ca.mtimes(ca.DM(a_phi), J)
        return ca.Function("nlp_jac_g", [x, p], [g, jac], ["x", "p"], ["g", "jac_g_x"])

    def _bounds_x(self) -> None:
        m, task, P = self.model, self.task, self.n_points
        nq, nm = m.nq, m.nm
        qlo, qhi = self._bounds()
        nt_ = nm if self.compliant else 0
        amax = task.max_acceleration
        lo = np.concatenate([qlo, np.full(nq, -QDOT_BOUND), np.full(nq, -amax), np.full(nm, task.min_activation),
                             np.full(nm, task.min_activation), [a.min_control for a in m.desc.actuators],
                             np.full(nt_, MIN_NORM_TENDON_FORCE), np.full(nt_, -TENDON_FORCE_RATE_BOUND)])
        hi = np.concatenate([qhi, np.full(nq, QDOT_BOUND), np.full(nq, amax), np.ones(nm), np.ones(nm),
                             [a.max_control for a in m.desc.actuators],
                             np.full(nt_, MAX_NORM_TENDON_FORCE), np.full(nt_, TENDON_FORCE_RATE_BOUND)])
        LO, HI = np.tile((lo / self.scale)[:, None], (1, P)), np.tile((hi / self.scale)[:, None], (1, P))
        LO[self.i_tx, 0] = HI[self.i_tx, 0] = 0.0
        self.lbx, self.ubx = LO.ravel(order="F"), HI.ravel(order="F")
        if self.free_time:
            self.lbx = np.append(self.lbx, task.half_cycle_bounds[0])
            self.ubx = np.append(self.ubx, task.half_cycle_bounds[1])

    # -- packing -------------------------------------------------------------------------------
    def pack(self, guess: Guess, T: float) -> np.ndarray:
        """The NLP variables of ``guess`` resampled onto this problem's points (scaled, not clipped)."""
        t = self.fractions * T
        tt = guess.time / guess.time[-1] * T if self.free_time else guess.time
        cols = []

        def resampled(arr):
            arr = np.asarray(arr, dtype=float).reshape(len(guess.time), -1)
            return (np.stack([np.interp(t, tt, arr[:, j]) for j in range(arr.shape[1])], axis=1)
                    if arr.shape[1] else np.zeros((len(t), 0)))

        for arr in (guess.q, guess.qdot, guess.qddot, guess.activation, guess.excitation, guess.actuator_controls):
            cols.append(resampled(arr))
        if self.compliant:
            ftn = resampled(guess.tendon_force if guess.tendon_force is not None
                            else self._equilibrium_tendon_force(guess))
            cols += [ftn, np.gradient(ftn, t, axis=0)]
        x = (np.concatenate(cols, axis=1) / self.scale).ravel()  # point-major, scaled: z_0, z_1, …
        return np.append(x, T) if self.free_time else x

    def _equilibrium_tendon_force(self, guess: Guess) -> np.ndarray:
        """F̃_T of a guess without tendon forces: the rigid-tendon muscle force / F_iso at each of its rows."""
        m, n = self.model, len(guess.time)
        q, qd = np.asarray(guess.q, float).reshape(n, -1), np.asarray(guess.qdot, float).reshape(n, -1)
        a = np.asarray(guess.activation, float).reshape(n, -1)
        lmt = np.asarray(m.mt_length.map(n)(q.T)).T
        vmt = np.asarray(m.mt_velocity.map(n)(q.T, qd.T)).T
        force = rigid_tendon_force_function().map(n * m.nm)
        p = np.tile(np.asarray(m.muscle_parameters, float), (1, n))
        F = np.asarray(force(a.ravel(), lmt.ravel(), vmt.ravel(), p)).reshape(n, m.nm)
        return F / np.asarray(m.muscle_parameters, float)[0]

    def _pack(self, guess: Guess, T: float) -> np.ndarray:
        return np.clip(self.pack(guess, T), self.lbx, self.ubx)

    def _unpack(self, x: np.ndarray):
        P, nz = self.n_points, self.nz
        Zt = np.asarray(x[:nz * P]).reshape(P, nz) * self.scale
        q, qd, qdd, a, e, ea, ftn, _dftn = self._split(Zt.T)
        T = float(x[-1]) if self.free_time else self.task.half_cycle_time
        return (q.T, qd.T, a.T, e.T, ea.T, qdd.T, ftn.T if self.compliant else None), T

    def parameters(self, weights: Mapping[str, float], reference: Optional[Reference], T: float) -> np.ndarray:
        """The NLP parameter vector: weights (defaults for terms not given), then per-point term parameters."""
        unknown = set(weights) - set(self.term_names)
        if unknown:
            raise GaitiocError(f"weights given for terms not in this problem: {sorted(unknown)}")
        w = np.array([float(weights.get(t.name, t.default_weight)) for t in self.terms])
        P = self.n_points
        par = np.zeros((self.n_params, P))
        n_term = sum(k for _, _, k in self._param_sizes)
        if self._path_param_sizes:
            t = self.fractions * T
            k = n_term
            for c in self.path_constraints:
                values = c.parameter_values(self.model, t)
                for c_, name, size in self._path_param_sizes:
                    if c_ is c:
                        par[k:k + size] = np.asarray(values[name], dtype=float).reshape(size, P)
                        k += size
        if self._param_sizes:
            if reference is None:
                raise GaitiocError("this problem's terms track a reference: pass one")
            t = self.fractions * T
            values = {}
            for term in {id(t_): t_ for t_, _, _ in self._param_sizes}.values():
                values[term.name] = term.parameter_values(reference, self.model, t)
            k = 0
            for term, name, size in self._param_sizes:
                par[k:k + size] = np.asarray(values[term.name][name]).reshape(size, P)
                k += size
        return np.concatenate([w, par.ravel(order="F")])

    # -- solving -------------------------------------------------------------------------------
    def solve(self, weights: Mapping[str, float], guess: Optional[Guess] = None, reference: Optional[Reference] = None,
              ipopt: Optional[Mapping] = None, warm_start: Optional[Mapping[str, np.ndarray]] = None) -> Solution:
        """Solve from ``guess`` with ``weights`` (and a tracking ``reference``); never raises on failure.

        ``warm_start``: a primal–dual point of this problem (:attr:`last_point` after an earlier
        solve) to start from instead of ``guess``, variables and multipliers both, with the IPOPT
        options :data:`WARM_START_IPOPT` (``ipopt`` still overrides them): a re-solve after a small
        change of the weights or the reference then takes a few iterations.
        """
        if self.needs_reference and reference is None:
            raise GaitiocError("a tracking problem needs a reference")
        if guess is None and warm_start is None:
            raise GaitiocError("a solve needs a guess or a warm start")
        start: dict = {}
        if warm_start is not None:
            start = self._warm_start_point(warm_start)
            ipopt = WARM_START_IPOPT | dict(ipopt or {})
        solver = self._solver
        if ipopt:
            opts = dict(self._nlp_opts)
            opts["ipopt"] = dict(opts["ipopt"], **ipopt)
            solver = ca.nlpsol("gait", "ipopt", self._nlp, opts)
        if warm_start is not None:
            T0 = self.task.half_cycle_time or float(start["x0"][-1])
        else:
            T0 = self.task.half_cycle_time or float(np.clip(guess.time[-1], *self.task.half_cycle_bounds))
            start["x0"] = self._pack(guess, T0)
        p = self.parameters(weights, reference, T0)
        t0 = _time.perf_counter()
        res = solver(p=p, lbx=self.lbx, ubx=self.ubx, lbg=0.0, ubg=0.0, **start)
        wall = _time.perf_counter() - t0
        stats = solver.stats()
        signals.check_solve(stats.get("return_status", ""))
        self.last_stats = {k: v for k, v in stats.items() if k.startswith(("t_proc_", "t_wall_", "n_call_"))}
        x = np.asarray(res["x"]).ravel()
        #: the primal-dual point IPOPT returned, for :meth:`weight_sensitivity`
        self.last_point = {"x": x, "p": np.asarray(p, dtype=float), "lam_x": np.asarray(res["lam_x"]).ravel(),
                           "lam_g": np.asarray(res["lam_g"]).ravel()}
        (q, qd, a, e, ea, qdd, ftn), T = self._unpack(x)
        if reference is not None and self.free_time:
            p = self.parameters(weights, reference, T)
        C = np.asarray(self._cost_vector(x, p)).ravel()
        gval = np.asarray(res["g"]).ravel()
        viol = max(float(np.max(np.abs(gval))) if gval.size else 0.0,
                   float(np.max(np.maximum(self.lbx - x, 0) + np.maximum(x - self.ubx, 0))))
        status = stats.get("return_status", "unknown")
        success = bool(stats.get("success", False))
        time = self.fractions * T
        grf = self._grf(q, qd)
        return Solution(
            time=time, coordinate_names=list(self.model.coordinate_names), muscle_names=list(self.model.muscle_names),
            actuator_names=list(self.model.actuator_names),
            coordinate_joints=[j.name for j in self.model.desc.joints for _ in j.coordinates],
            q=q, qdot=qd, qddot=qdd, activation=a, excitation=e, actuator_controls=ea, grf=grf, tendon_force=ftn,
            cost_vector={n: float(c) for n, c in zip(self.term_names, C)},
            weights={n: float(w) for n, w in zip(self.term_names, p[:len(self.term_names)])},
            objective=float(res["f"]), status=status, success=success,
            iterations=int(stats.get("iter_count", -1)), solve_time_s=wall, max_constraint_violation=viol,
            task=self.task.to_dict() | self.transcription.to_dict(), model_name=self.model.desc.name,
            message="" if success else f"IPOPT did not converge: {status}")

    def _warm_start_point(self, point: Mapping[str, np.ndarray]) -> dict:
        sizes = {"x": self.lbx.size, "lam_x": self.lbx.size, "lam_g": self.ng}
        out = {}
        for key, size in sizes.items():
            value = np.asarray(point.get(key, ()), dtype=float).ravel()
            if value.size != size or not np.all(np.isfinite(value)):
                raise GaitiocError(f"warm start: '{key}' must hold {size} finite values of this problem "
                                   f"(got {value.size}); pass this problem's last_point")
            out[key + "0"] = value
        return out

    # -- parametric sensitivity ------------------------------------------------------------------
    def weight_sensitivity(self, point: Mapping[str, np.ndarray], names: Sequence[str],
                           active_tol: float = 1e-6) -> np.ndarray:
        """dx*/dω: the derivative of the optimal NLP variables with respect to the weights ``names``.

        Parametric sensitivity of the KKT conditions at the primal-dual ``point`` IPOPT returned
        (:attr:`last_point`): with the bounds active at the optimum held fixed (lbx = ubx, or a
        nonzero bound multiplier with the variable within ``active_tol`` of its bound), the free
        variables F solve ``[H_FF A_Fᵀ; A_F 0] [dx_F; dλ] = [−∂∇_x f/∂ω_i; 0]``, where H is the
        Hessian of the Lagrangian and A = ∂g/∂x. The weights enter f linearly and not g, so
        ∂∇_x f/∂ω_i = ∇_x f_i. Returns an (n_x, len(names)) array (scaled variables, as ``x``).
        """
        import scipy.sparse as sp
        from scipy.sparse.linalg import splu

        x, p, lam_x, lam_g = (np.asarray(point[k], dtype=float) for k in ("x", "p", "lam_x", "lam_g"))
        nlp = self._nlp
        if not hasattr(self, "_sens_functions"):
            lam_g_sym = ca.MX.sym("lam_g", nlp["g"].numel())
            lag = nlp["f"] + ca.dot(lam_g_sym, nlp["g"])
            hess = ca.Function("hess_l", [nlp["x"], nlp["p"], lam_g_sym], [ca.hessian(lag, nlp["x"])[0]])
            jac = ca.Function("jac_g", [nlp["x"], nlp["p"]], [ca.jacobian(nlp["g"], nlp["x"])])
            grad = ca.Function("grad_f", [nlp["x"], nlp["p"]], [ca.gradient(nlp["f"], nlp["x"])])
            self._sens_functions = (hess.expand(), jac.expand(), grad.expand())
        hess, jac, grad = self._sens_functions

        H = sp.csc_matrix(hess(x, p, lam_g).sparse())
        A = sp.csc_matrix(jac(x, p).sparse())
        near = np.minimum(x - self.lbx, self.ubx - x) < active_tol * (1.0 + np.abs(x))
        active = (self.ubx - self.lbx <= 0.0) | (near & (np.abs(lam_x) > 0.0))
        free = np.flatnonzero(~active)
        nt = len(self.term_names)
        rhs = []
        for name in names:
            q = p.copy()
            q[:nt] = 0.0
            q[self.term_names.index(name)] = 1.0
            rhs.append(-np.asarray(grad(x, q)).ravel()[free])
        ng = A.shape[0]
        K = sp.bmat([[H[free][:, free], A[:, free].T], [A[:, free], -1e-12 * sp.identity(ng)]], format="csc")
        B = np.vstack([np.stack(rhs, axis=1), np.zeros((ng, len(names)))])
        dz = splu(K).solve(B)
        dx = np.zeros((x.size, len(names)))
        dx[free] = dz[:free.size]
        return dx

    def _grf(self, q, qd) -> dict[str, np.ndarray]:
        n = q.shape[0]
        f_r, cop_r, f_l, cop_l = self.model.grf.map(n)(q.T, qd.T)
        f_r, f_l = np.asarray(f_r), np.asarray(f_l)
        return {"r": np.column_stack([f_r[0], f_r[1], np.asarray(cop_r).ravel()]),
                "l": np.column_stack([f_l[0], f_l[1], np.asarray(cop_l).ravel()])}

    def constraint_groups(self, sol_x: np.ndarray, p: np.ndarray) -> dict[str, float]:
        """Max |g| by constraint group (dynamics, defects, symmetry, speed) for diagnostics."""
        gfun = ca.Function("g", [self._nlp["x"], self._nlp["p"]], [self._nlp["g"]])
        gval = np.asarray(gfun(sol_x, p)).ravel()
        out, k = {}, 0
        for name, n in self._g_names:
            out[name] = max(out.get(name, 0.0), float(np.max(np.abs(gval[k:k + n]))) if n else 0.0)
            k += n
        return out
