"""The inner loop of IOC: the two direct-collocation problems, solved in worker processes.

An :class:`InnerSetup` holds everything both problems need (model, task, the dynamically
consistent reference, which weights are fixed and which tunable); it is plain data, so it travels
to worker processes once. A :class:`SolvePool` keeps one process per worker, each with its own
cached CasADi problems, and solves batches of jobs ("predict" or "track", weights, warm start) in
parallel — AR-IOC's two solves of an update, or a GA generation.

A failed solve is retried from the reference solution, then from the built-in cold start, and the
attempt count is returned with it: every attempt is one DC evaluation.
"""
from __future__ import annotations

import multiprocessing as mp
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Mapping, Optional, Sequence

import numpy as np

from gaitioc.model.description import ModelDescription
from gaitioc.ocp.reference import Reference
from gaitioc.ocp.solution import Solution
from gaitioc.ocp.task import GaitTask
from gaitioc.ocp.terms import FIXED, TRACKING, TUNABLE

#: Terms of eq. 4.1 tuned by default (ω_1..ω_4); effort and passive stay at weight 1.
DEFAULT_TUNABLE = TUNABLE
#: J_t of eq. 4.11: tracking plus squared excitations, the reference-making problem.
J_T_TERMS = ("control", "track_kinematics", "track_grf")
#: IPOPT iterations of one inner solve: a warm-started solve needs 30–100; one far beyond is stuck.
INNER_MAX_ITERATIONS = 1000


@dataclass
class InnerSetup:
    """What the predictive and tracking problems of one IOC run share.

    ``reference``: the dynamically consistent reference gait (a Solution of J_t, eq. 4.11) whose
    joint angles and GRF the tracking problem Ĵ_t follows; ``fixed``: weights that stay constant
    (effort, passive, and torso_effort when the model has a lumbar actuator but it is not tuned).
    """

    model: ModelDescription
    task: GaitTask
    reference: Solution
    tunable: tuple[str, ...] = DEFAULT_TUNABLE
    fixed: dict[str, float] = field(default_factory=lambda: {n: 1.0 for n in FIXED})
    tracking_weights: dict[str, float] = field(default_factory=lambda: {n: 1.0 for n in TRACKING})
    ipopt: dict = field(default_factory=dict)

    @property
    def inner_terms(self) -> tuple[str, ...]:
        return tuple(self.fixed) + tuple(t for t in self.tunable if t not in self.fixed)

    def weights(self, omega: Sequence[float]) -> dict[str, float]:
        """The full weight mapping of J_inner for tunable weights ``omega`` (in ``tunable`` order)."""
        return dict(self.fixed) | {n: float(w) for n, w in zip(self.tunable, omega)}

    def identity(self) -> tuple:
        """What a resumed run must share with the original (for :func:`checkpoint.fingerprint`)."""
        ref = self.reference
        return (self.model.to_dict(), self.task.to_dict(), self.tunable, self.fixed, self.tracking_weights,
                self.ipopt, ref.time, ref.q, ref.grf["r"], ref.grf["l"])

    @property
    def body_mass(self) -> float:
        return float(self.model.total_mass)


def make_consistent(model: ModelDescription, task: GaitTask, reference: Reference,
                    guess: Optional[Solution] = None) -> Solution:
    """Solve J_t (eq. 4.11) so the reference is a gait the model can produce (Alg. 2's first line)."""
    from gaitioc.ocp.solve import track

    return track(model, task, {n: 1.0 for n in J_T_TERMS}, reference, guess=guess, terms=J_T_TERMS)


# -- worker side --------------------------------------------------------------------------------
_setup: Optional[InnerSetup] = None


def _init_worker(setup: InnerSetup) -> None:
    global _setup
    _setup = setup


def solve_job(setup: InnerSetup, kind: str, omega: Sequence[float], guess: Optional[Solution]) -> tuple[Solution, int]:
    """Solve one job in this process, falling back to other starts when one fails.

    Starts, in order: ``guess`` (the warm start), the reference solution, the built-in cold start.
    Returns the first converged solution (or the last failed one) and the number of attempts made.
    """
    from gaitioc.ocp.solve import predict, track

    weights = setup.weights(omega)
    starts = [g for g in (guess, setup.reference) if g is not None]
    starts = [g for i, g in enumerate(starts) if all(g is not h for h in starts[:i])] + [None]
    ipopt = {"max_iter": INNER_MAX_ITERATIONS} | setup.ipopt
    sol = None
    for attempt, start in enumerate(starts, 1):
        if kind == "predict":
            sol = predict(setup.model, setup.task, weights, guess=start, terms=setup.inner_terms, ipopt=ipopt)
        elif kind == "track":
            ref = Reference.from_solution(setup.reference)
            sol = track(setup.model, setup.task, weights | setup.tracking_weights, ref, guess=start,
                        terms=setup.inner_terms + TRACKING, ipopt=ipopt)
        else:
            raise ValueError(f"unknown job kind {kind!r}")
        if sol.success:
            return sol, attempt
    return sol, len(starts)


def _run(job):
    kind, omega, guess = job
    return solve_job(_setup, kind, omega, guess)


class SolvePool:
    """``workers`` processes solving inner-loop jobs; ``workers=0`` solves in this process.

    Use as a context manager; ``solve([(kind, omega, guess), ...])`` returns ``[(Solution,
    attempts), ...]`` in job order.
    """

    def __init__(self, setup: InnerSetup, workers: int = 2):
        self.setup = setup
        self.workers = int(workers)
        self._pool: Optional[ProcessPoolExecutor] = None

    def __enter__(self) -> "SolvePool":
        if self.workers > 0:
            self._pool = ProcessPoolExecutor(self.workers, mp_context=mp.get_context("spawn"),
                                             initializer=_init_worker, initargs=(self.setup,))
        return self

    def __exit__(self, *exc) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def solve(self, jobs: Sequence[tuple[str, Sequence[float], Optional[Solution]]]) -> list[tuple[Solution, int]]:
        jobs = [(k, [float(w) for w in np.asarray(o, dtype=float)], g) for k, o, g in jobs]
        if self._pool is None:
            return [solve_job(self.setup, *job) for job in jobs]
        return list(self._pool.map(_run, jobs))


def cost_vector(sol: Solution, names: Sequence[str]) -> np.ndarray:
    """The named entries of a solution's cost vector, as an array in ``names`` order."""
    return np.array([sol.cost_vector[n] for n in names])


def inner_objective(sol: Solution, weights: Mapping[str, float]) -> float:
    """J_inner = Σ ω_i C_i of a solution under ``weights`` (terms of ``weights`` only)."""
    return float(sum(w * sol.cost_vector[n] for n, w in weights.items()))
