"""Direct collocation of a half gait cycle: the GaitProblem (problem + transcription + IPOPT).

Implicit formulation (as Moco's and PredSim's): states are coordinates q, speeds q̇ and muscle
activations a; controls are excitations e (and torque-actuator controls); accelerations q̈ are slack
controls and the multibody equations are imposed as the residual M q̈ + c − τ = 0 at every point.
Trapezoidal (default) or Hermite–Simpson transcription over N mesh intervals. Constraints: average
speed (pelvis forward distance / time = v), left/right symmetry of the start and end states (every
position and speed except pelvis_tx, every activation), bounds of Ch. 4.2.1.

The NLP is built once per (model, task, terms); weights, tracking references and tracking weights are
NLP parameters, so IOC re-solves the same problem with new weights without rebuilding it. Exact
Hessians come from CasADi (the SX graph is expanded), IPOPT with MUMPS solves it.
"""
from __future__ import annotations

import time as _time
from dataclasses import dataclass
from typing import Mapping, Optional, Sequence

import casadi as ca
import numpy as np

from gaitioc.errors import GaitiocError
from gaitioc.model.dynamics import GaitModel
from gaitioc.model.mirror import mirror_permutation
from gaitioc.ocp.reference import Reference
from gaitioc.ocp.solution import Solution
from gaitioc.ocp.task import DEFAULT_BOUNDS_DEG, DEFAULT_BOUNDS_M, GaitTask
from gaitioc.ocp.terms import G, CostTerm, Node, make_terms

QDOT_BOUND = 20.0  # rad/s (and m/s for translations)
QDDOT_BOUND = 500.0  # rad/s²
IPOPT_DEFAULTS = {"tol": 1e-4, "constr_viol_tol": 1e-6, "acceptable_tol": 1e-3, "max_iter": 3000,
                  "print_level": 0, "linear_solver": "mumps", "mu_strategy": "adaptive"}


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

    @classmethod
    def from_solution(cls, sol: Solution) -> "Guess":
        return cls(sol.time - sol.time[0], sol.q, sol.qdot, sol.qddot, sol.activation, sol.excitation,
                   sol.actuator_controls)


class GaitProblem:
    """A half-gait-cycle collocation problem with named cost terms; ``solve`` returns a Solution."""

    def __init__(self, model: GaitModel, task: GaitTask, terms: Sequence[str | CostTerm],
                 tracked_coordinates: Optional[Sequence[str]] = None):
        self.model, self.task = model, task.validate()
        self.terms = [t for t in make_terms([t for t in terms if isinstance(t, str)])] + \
                     [t for t in terms if isinstance(t, CostTerm)]
        self.term_names = [t.name for t in self.terms]
        desc = model.desc
        self.mass = desc.total_mass
        self.leg_length = desc.anthropometry.leg_length if desc.anthropometry else 0.9
        names = model.coordinate_names
        self.i_tx, self.i_ty = names.index("pelvis_tx"), names.index("pelvis_ty")
        self.tracked = list(tracked_coordinates) if tracked_coordinates is not None else \
            [n for n in names if n != "pelvis_tx"]
        unknown = [c for c in self.tracked if c not in names]
        if unknown:
            raise GaitiocError(f"tracked coordinates not in the model: {unknown}")
        self._build()

    # -- construction --------------------------------------------------------------------------
    def _point_fractions(self) -> np.ndarray:
        n = self.task.nodes
        if self.task.scheme == "trapezoidal":
            return np.linspace(0.0, 1.0, n + 1)
        return np.linspace(0.0, 1.0, 2 * n + 1)

    def _node_function(self) -> ca.Function:
        """Integrands of every term at one point, from that point's variables and references."""
        m = self.model
        nq, nm, na = m.nq, m.nm, m.n_actuators
        q, qd, qdd = ca.SX.sym("q", nq), ca.SX.sym("qd", nq), ca.SX.sym("qdd", nq)
        a, e, ea = ca.SX.sym("a", nm), ca.SX.sym("e", nm), ca.SX.sym("ea", na)
        kref = ca.SX.sym("kref", len(self.tracked))
        fref = ca.SX.sym("fref", 4)
        _, _, com_a = m.com(q, qd, qdd)
        com_p, _, _ = m.com(q, qd, qdd)
        f_r, _, f_l, _ = m.grf(q, qd)
        _, v_r, _, v_l = m.foot_kinematics(q, qd)
        bos = m.bos_midpoint(q, qd)[0]
        passive_all = m.passive_torques(q, qd)
        keep = [i for i, t in enumerate(m.desc.passive_torques) if t.kind == "double_exponential"]
        passive = ca.vertcat(*[passive_all[i] for i in keep]) if keep else ca.SX(0, 1)
        act_tau = ca.vertcat(*[act.optimal_force * ea[j] for j, act in enumerate(m.desc.actuators)]) \
            if na else ca.SX(0, 1)
        idx = [m.coordinate_names.index(c) for c in self.tracked]
        kinds = [m.desc.coordinate(c).kind for c in self.tracked]
        unit = ca.DM([180.0 / np.pi if k == "rotational" else 100.0 for k in kinds])
        tracked = ca.vertcat(*[q[i] for i in idx]) * unit if idx else ca.SX(0, 1)
        bw = self.mass * G / 100.0
        grf_tracked = ca.vertcat(f_r[0], f_r[1], f_l[0], f_l[1]) / bw
        node = Node(q=q, qdot=qd, qddot=qdd, activation=a, excitation=e, actuator_controls=ea,
                    actuator_torques=act_tau, passive_torques=passive, torso_angle=m.torso_angle(q),
                    com_acceleration=com_a, com_x=com_p[0], bos_x=bos, grf={"r": f_r, "l": f_l},
                    foot_velocity={"r": v_r, "l": v_l}, tracked=tracked, tracked_ref=kref,
                    grf_tracked=grf_tracked, grf_ref=fref, mass=self.mass, leg_length=self.leg_length)
        integrands = ca.vertcat(*[t.integrand(node) for t in self.terms])
        return ca.Function("integrands", [q, qd, qdd, a, e, ea, kref, fref], [integrands])

    def _bounds(self):
        m, task = self.model, self.task
        lo, hi = np.empty(m.nq), np.empty(m.nq)
        for i, c in enumerate(m.desc.coordinates):
            key = c.name if c.name in DEFAULT_BOUNDS_DEG or c.name in DEFAULT_BOUNDS_M else c.name.rsplit("_", 1)[0]
            if c.name in task.bounds:
                lo[i], hi[i] = task.bounds[c.name]
            elif key in DEFAULT_BOUNDS_M:
                lo[i], hi[i] = DEFAULT_BOUNDS_M[key]
            elif key in DEFAULT_BOUNDS_DEG:
                lo[i], hi[i] = np.radians(DEFAULT_BOUNDS_DEG[key])
            else:
                lo[i], hi[i] = c.range
        return lo, hi

    def _build(self) -> None:
        m, task = self.model, self.task
        nq, nm, na = m.nq, m.nm, m.n_actuators
        frac = self._point_fractions()
        P = len(frac)
        self.fractions = frac
        hs = task.scheme == "hermite-simpson"
        Q, QD, QDD = (ca.MX.sym(n, nq, P) for n in ("Q", "QD", "QDD"))
        A, E = ca.MX.sym("A", nm, P), ca.MX.sym("E", nm, P)
        EA = ca.MX.sym("EA", na, P)
        free_time = task.stride_time is None
        T = ca.MX.sym("T") if free_time else ca.MX(task.half_cycle_time)
        n_terms = len(self.terms)
        W = ca.MX.sym("W", n_terms)
        KREF = ca.MX.sym("KREF", len(self.tracked), P)
        FREF = ca.MX.sym("FREF", 4, P)

        blocks = [Q, QD, A, E, EA, QDD]
        x_parts = [ca.vec(b) for b in blocks] + ([T] if free_time else [])
        x = ca.vertcat(*x_parts)
        p = ca.vertcat(W, ca.vec(KREF), ca.vec(FREF))
        self._layout = [(b.shape) for b in blocks]

        scale_tau = self.mass * G * self.leg_length
        g, g_names = [], []
        residual = m.implicit_residual.map(P)(Q, QD, QDD, A, EA) / scale_tau
        g.append(ca.vec(residual)); g_names.append(("dynamics", residual.numel()))
        adot = m.activation_dot.map(P)(E, A)
        n_int = task.nodes
        h = T / n_int
        if not hs:
            k0, k1 = list(range(n_int)), list(range(1, n_int + 1))
            defect = lambda X, F: X[:, k1] - X[:, k0] - h / 2 * (F[:, k0] + F[:, k1])  # noqa: E731
            for X, F in ((Q, QD), (QD, QDD), (A, adot)):
                d = defect(X, F)
                g.append(ca.vec(d)); g_names.append(("defects", d.numel()))
            wq = np.full(P, 1.0); wq[0] = wq[-1] = 0.5
            quad = wq / n_int
        else:
            k0, km, k1 = list(range(0, P - 1, 2)), list(range(1, P, 2)), list(range(2, P, 2))
            for X, F in ((Q, QD), (QD, QDD), (A, adot)):
                d1 = X[:, k1] - X[:, k0] - h / 6 * (F[:, k0] + 4 * F[:, km] + F[:, k1])
                d2 = X[:, km] - 0.5 * (X[:, k0] + X[:, k1]) - h / 8 * (F[:, k0] - F[:, k1])
                g += [ca.vec(d1), ca.vec(d2)]; g_names += [("defects", d1.numel()), ("defects", d2.numel())]
            for U in (E, EA):
                if U.numel():
                    d = U[:, km] - 0.5 * (U[:, k0] + U[:, k1])
                    g.append(ca.vec(d)); g_names.append(("control midpoints", d.numel()))
            wq = np.zeros(P)
            for a0, am, a1 in zip(k0, km, k1):
                wq[a0] += 1 / 6; wq[am] += 4 / 6; wq[a1] += 1 / 6
            quad = wq / n_int

        # symmetry: mirrored end state equals the start state (all but pelvis_tx; all activations)
        perm_q = mirror_permutation(m.coordinate_names)
        perm_m = mirror_permutation(m.muscle_names)
        keep = [i for i in range(nq) if i != self.i_tx]
        sym = ca.vertcat(Q[perm_q, -1][keep] - Q[keep, 0], QD[perm_q, -1][keep] - QD[keep, 0],
                         A[perm_m, -1] - A[:, 0])
        g.append(sym); g_names.append(("symmetry", sym.numel()))
        distance = Q[self.i_tx, -1] - Q[self.i_tx, 0]
        speed = distance - task.speed * T
        g.append(speed); g_names.append(("speed", 1))
        self._g_names = g_names

        integrands = self._node_function().map(P)(Q, QD, QDD, A, E, EA, KREF, FREF)
        # The objective divides by v·T, which equals the distance walked d at every feasible point
        # (speed constraint) and keeps J separable over the mesh (a sparser Hessian); the reported
        # cost vector divides by the distance itself.
        integral = ca.mtimes(integrands, ca.DM(quad)) * T
        C = integral / distance
        J = ca.dot(W, integral) / (task.speed * T)

        nlp = {"x": x, "p": p, "f": J, "g": ca.vertcat(*g)}
        self._cost_vector = ca.Function("cost_vector", [x, p], [C])
        self._solver = ca.nlpsol("gait", "ipopt", nlp, {"expand": True, "print_time": False,
                                                         "ipopt": dict(IPOPT_DEFAULTS)})
        self._ipopt_opts = dict(IPOPT_DEFAULTS)
        self._nlp = nlp
        self.n_points, self.free_time = P, free_time

        # bounds
        qlo, qhi = self._bounds()
        lbx_blocks = [np.tile(qlo[:, None], (1, P)), np.full((nq, P), -QDOT_BOUND),
                      np.full((nm, P), task.min_activation), np.full((nm, P), task.min_activation),
                      np.full((na, P), -1.0), np.full((nq, P), -QDDOT_BOUND)]
        ubx_blocks = [np.tile(qhi[:, None], (1, P)), np.full((nq, P), QDOT_BOUND),
                      np.ones((nm, P)), np.ones((nm, P)), np.ones((na, P)), np.full((nq, P), QDDOT_BOUND)]
        for j, act in enumerate(m.desc.actuators):
            lbx_blocks[4][j, :], ubx_blocks[4][j, :] = act.min_control, act.max_control
        lbx_blocks[0][self.i_tx, 0] = ubx_blocks[0][self.i_tx, 0] = 0.0
        lbx = np.concatenate([b.ravel(order="F") for b in lbx_blocks])
        ubx = np.concatenate([b.ravel(order="F") for b in ubx_blocks])
        if free_time:
            lbx = np.append(lbx, task.half_cycle_bounds[0])
            ubx = np.append(ubx, task.half_cycle_bounds[1])
        self.lbx, self.ubx = lbx, ubx
        self.ng = int(self._nlp["g"].numel())

    # -- packing -------------------------------------------------------------------------------
    def _pack(self, guess: Guess, T: float) -> np.ndarray:
        P = self.n_points
        t = self.fractions * T
        parts = []
        for arr in (guess.q, guess.qdot, guess.activation, guess.excitation, guess.actuator_controls, guess.qddot):
            arr = np.asarray(arr, dtype=float).reshape(len(guess.time), -1)
            if arr.shape[1] == 0:
                parts.append(np.zeros(0))
                continue
            tt = guess.time / guess.time[-1] * T if self.free_time else guess.time
            res = np.stack([np.interp(t, tt, arr[:, j]) for j in range(arr.shape[1])])
            parts.append(res.ravel(order="F"))
        x = np.concatenate(parts)
        if self.free_time:
            x = np.append(x, T)
        return np.clip(x, self.lbx, self.ubx)

    def _unpack(self, x: np.ndarray):
        P = self.n_points
        out, k = [], 0
        for rows, _ in self._layout:
            n = rows * P
            out.append(np.asarray(x[k:k + n]).reshape((rows, P), order="F").T)
            k += n
        T = float(x[k]) if self.free_time else self.task.half_cycle_time
        return out, T

    def parameters(self, weights: Mapping[str, float], reference: Optional[Reference], T: float) -> np.ndarray:
        unknown = set(weights) - set(self.term_names)
        if unknown:
            raise GaitiocError(f"weights given for terms not in this problem: {sorted(unknown)}")
        w = np.array([float(weights.get(n, 1.0)) for n in self.term_names])
        P = self.n_points
        kref = np.zeros((len(self.tracked), P))
        fref = np.zeros((4, P))
        if reference is not None:
            t = self.fractions * T
            kref, fref = reference.sample_for(self.tracked, self.model.desc, t, self.mass * G / 100.0)
        return np.concatenate([w, kref.ravel(order="F"), fref.ravel(order="F")])

    # -- solving -------------------------------------------------------------------------------
    def solve(self, weights: Mapping[str, float], guess: Guess, reference: Optional[Reference] = None,
              ipopt: Optional[Mapping] = None) -> Solution:
        """Solve from ``guess`` with ``weights`` (and a tracking ``reference``); never raises on failure."""
        if any(n.startswith("track_") for n in self.term_names) and reference is None:
            raise GaitiocError("a tracking problem needs a reference")
        solver = self._solver
        if ipopt:
            opts = dict(self._ipopt_opts); opts.update(ipopt)
            solver = ca.nlpsol("gait", "ipopt", self._nlp, {"expand": True, "print_time": False, "ipopt": opts})
        T0 = self.task.half_cycle_time or float(np.clip(guess.time[-1], *self.task.half_cycle_bounds))
        x0 = self._pack(guess, T0)
        p = self.parameters(weights, reference, T0)
        t0 = _time.perf_counter()
        res = solver(x0=x0, p=p, lbx=self.lbx, ubx=self.ubx, lbg=0.0, ubg=0.0)
        wall = _time.perf_counter() - t0
        stats = solver.stats()
        x = np.asarray(res["x"]).ravel()
        (q, qd, a, e, ea, qdd), T = self._unpack(x)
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
            q=q, qdot=qd, qddot=qdd, activation=a, excitation=e, actuator_controls=ea, grf=grf,
            cost_vector={n: float(c) for n, c in zip(self.term_names, C)},
            weights={n: float(w) for n, w in zip(self.term_names, p[:len(self.term_names)])},
            objective=float(res["f"]), status=status, success=success,
            iterations=int(stats.get("iter_count", -1)), solve_time_s=wall, max_constraint_violation=viol,
            task=self.task.to_dict(), model_name=self.model.desc.name,
            message="" if success else f"IPOPT did not converge: {status}")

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
