"""A trajectory from elsewhere (another solver, a recording) evaluated under a GaitProblem's NLP.

``evaluate`` packs the trajectory into the NLP's variables *without* clipping to the bounds and
returns the NLP objective, the cost vector, the largest constraint violation of each constraint
group and the largest bound violation, so that two solvers' optima can be compared under one cost
function. A foreign trajectory rarely carries accelerations: ``accelerations_from_dynamics`` solves
the problem's own implicit multibody residual M(q) q̈ + c(q, q̇) − τ(q, q̇, a) = 0 for q̈ at every
point (the residual is affine in q̈), so the dynamics group is zero by construction and any model
disagreement shows up in the speed defects instead.
"""
from __future__ import annotations

from typing import Mapping, Optional

import casadi as ca
import numpy as np

from gaitioc.model.dynamics import GaitModel
from gaitioc.ocp.problem import GaitProblem, Guess
from gaitioc.ocp.reference import Reference


def accelerations_from_dynamics(model: GaitModel, q, qdot, activation, actuator_controls=None) -> np.ndarray:
    """q̈ (n, nq) with the implicit residual zero at each row of q, q̇ (n, nq) and activations (n, nm)."""
    q, qdot, a = (np.atleast_2d(np.asarray(v, dtype=float)) for v in (q, qdot, activation))
    n = q.shape[0]
    ea = np.zeros((n, model.n_actuators)) if actuator_controls is None else np.asarray(actuator_controls, float)
    qdd = ca.SX.sym("qdd", model.nq)
    qs, qds = ca.SX.sym("q", model.nq), ca.SX.sym("qd", model.nq)
    as_, eas = ca.SX.sym("a", model.nm), ca.SX.sym("ea", model.n_actuators)
    r = model.implicit_residual(qs, qds, qdd, as_, eas)
    solve = ca.Function("qdd", [qs, qds, as_, eas, qdd],
                        [-ca.solve(ca.jacobian(r, qdd), ca.substitute(r, qdd, ca.SX.zeros(model.nq)))])
    out = solve.map(n)(q.T, qdot.T, a.T, ea.reshape(n, -1).T, np.zeros((model.nq, n)))
    return np.asarray(out).T


def pack(problem: GaitProblem, guess: Guess, T: Optional[float] = None) -> np.ndarray:
    """The NLP variables of ``guess`` resampled onto the problem's points (scaled; not clipped)."""
    T = problem.task.half_cycle_time if T is None else float(T)
    return problem.pack(guess, T)


def evaluate(problem: GaitProblem, weights: Mapping[str, float], guess: Guess,
             reference: Optional[Reference] = None) -> dict:
    """objective (the NLP's f), cost_vector, constraint_groups (max |g| by group), bound_violation."""
    T = problem.task.half_cycle_time or float(guess.time[-1])
    x = pack(problem, guess, T)
    p = problem.parameters(weights, reference, T)
    nlp = problem._nlp
    f = float(ca.Function("f", [nlp["x"], nlp["p"]], [nlp["f"]])(x, p))
    C = np.asarray(problem._cost_vector(x, p)).ravel()
    bound = float(np.max(np.maximum(problem.lbx - x, 0) + np.maximum(x - problem.ubx, 0)))
    return {"objective": f, "cost_vector": {n: float(c) for n, c in zip(problem.term_names, C)},
            "constraint_groups": problem.constraint_groups(x, p), "bound_violation_scaled": bound}
