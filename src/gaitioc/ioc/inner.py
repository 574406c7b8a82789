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

from gaitioc import signals
from gaitioc.errors import GaitiocError
from gaitioc.model.description import ModelDescription
from gaitioc.ocp.reference import Reference
from gaitioc.ocp.solution import Solution
from gaitioc.ocp.task import GaitTask, Transcription
from gaitioc.ocp.terms import FIXED, J_T, TRACKING, TUNABLE

#: Terms of eq. 4.1 tuned by default (ω_1..ω_4); effort and passive stay at weight 1.
DEFAULT_TUNABLE = TUNABLE
J_T_TERMS = J_T


def j_t_terms(model) -> tuple[str, ...]:
    """J_t's terms (eq. 4.11) for ``model`` (a description or GaitModel). With a lumbar actuator, eq. 4.13's
    torso effort too, at the inner problem's fixed weight: a reference that held its trunk with an
    uncharged actuator (±80 N·m on subject01) would start every prediction from a point J_inner
    charges ~10⁷, where IPOPT wanders off to a crouched local optimum (docs/ioc_real.md §9)."""
    from gaitioc.ocp.solve import gait_model
    from gaitioc.ocp.terms import TERMS

    return J_T_TERMS + (("torso_effort",) if TERMS["torso_effort"]().applies_to(gait_model(model)) else ())


#: IPOPT iterations of one inner solve: a warm-started solve needs 30–100; one far beyond is stuck.
INNER_MAX_ITERATIONS = 1000
#: IPOPT's status at full tolerance; the adaptive reference Ĵ_t is re-solved from an acceptable-level stop.
FULL_TOLERANCE = "Solve_Succeeded"
NO_ACCEPTABLE_STOP = {"acceptable_iter": 0}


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
    transcription: Transcription = Transcription()

    @property
    def inner_terms(self) -> tuple[str, ...]:
        return tuple(self.fixed) + tuple(t for t in self.tunable if t not in self.fixed)

    def weights(self, omega: Sequence[float]) -> dict[str, float]:
        """The full weight mapping of J_inner for tunable weights ``omega`` (in ``tunable`` order)."""
        return dict(self.fixed) | {n: float(w) for n, w in zip(self.tunable, omega)}

    def identity(self) -> tuple:
        """What a resumed run must share with the original (for :func:`runfolder.fingerprint`)."""
        ref = self.reference
        return (self.model.to_dict(), self.task.to_dict(), self.transcription.to_dict(), self.tunable, self.fixed,
                self.tracking_weights, self.ipopt, ref.time, ref.q, ref.grf["r"], ref.grf["l"])

    def to_dict(self) -> dict:
        """Plain data (JSON): what a run folder stores so ``--resume`` needs no other option."""
        return {"model": self.model.to_dict(), "task": self.task.to_dict(), "transcription": self.transcription.to_dict(),
                "reference": self.reference.to_dict(), "tunable": list(self.tunable), "fixed": dict(self.fixed),
                "tracking_weights": dict(self.tracking_weights), "ipopt": dict(self.ipopt)}

    @classmethod
    def from_dict(cls, data: dict) -> "InnerSetup":
        """The inverse of :meth:`to_dict`; malformed data raises GaitiocError (one line)."""
        try:
            task = dict(data["task"])
            task["half_cycle_bounds"] = tuple(task.get("half_cycle_bounds", (0.3, 0.8)))
            task["bounds"] = {k: tuple(v) for k, v in task.get("bounds", {}).items()}
            return cls(model=ModelDescription.from_dict(data["model"]).validate(), task=GaitTask(**task).validate(),
                       reference=Solution.from_dict(data["reference"]), tunable=tuple(str(n) for n in data["tunable"]),
                       fixed={str(k): float(v) for k, v in data["fixed"].items()},
                       tracking_weights={str(k): float(v) for k, v in data["tracking_weights"].items()},
                       ipopt=dict(data["ipopt"]), transcription=Transcription(**data["transcription"]))
        except GaitiocError:
            raise
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise GaitiocError(f"malformed IOC setup ({type(exc).__name__}: {exc})") from None

    @property
    def body_mass(self) -> float:
        return float(self.model.total_mass)


def make_consistent(model: ModelDescription, task: GaitTask, reference: Reference,
                    guess: Optional[Solution] = None, transcription: Transcription = Transcription()) -> Solution:
    """Solve J_t (eq. 4.11) so the reference is a gait the model can produce (Alg. 2's first line), to
    full tolerance when IPOPT first stops at its acceptable level."""
    from gaitioc.ocp.solve import track

    terms = j_t_terms(model)
    weights = {n: 1.0 for n in terms}
    sol = track(model, task, weights, reference, guess=guess, terms=terms, transcription=transcription)
    if sol.success and sol.status != FULL_TOLERANCE:
        again = track(model, task, weights, reference, guess=sol, terms=terms, transcription=transcription,
                      ipopt=NO_ACCEPTABLE_STOP)
        sol = again if again.success else sol
    return sol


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
    ref = Reference.from_solution(setup.reference) if kind == "track" else None
    sol, attempt = None, 0
    for start in starts:
        attempt += 1
        if kind == "predict":
            sol = predict(setup.model, setup.task, weights, guess=start, terms=setup.inner_terms,
                          transcription=setup.transcription, ipopt=ipopt)
        elif kind == "track":
            sol = track(setup.model, setup.task, weights | setup.tracking_weights, ref, guess=start,
                        terms=setup.inner_terms + TRACKING, transcription=setup.transcription, ipopt=ipopt)
        else:
            raise ValueError(f"unknown job kind {kind!r}")
        if sol.success and kind == "track" and sol.status != FULL_TOLERANCE:
            # Ĉ_ref − C′ is a difference of nearby costs: an acceptable-level Ĵ_t is not precise enough.
            acceptable = sol
            sol = track(setup.model, setup.task, weights | setup.tracking_weights, ref, guess=acceptable,
                        terms=setup.inner_terms + TRACKING, transcription=setup.transcription,
                        ipopt=ipopt | NO_ACCEPTABLE_STOP)
            attempt += 1
            if not sol.success:
                sol = acceptable
        if sol.success:
            return sol, attempt
    return sol, attempt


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

    def __exit__(self, exc_type, exc, tb) -> None:
        if self._pool is None:
            return
        pool, self._pool = self._pool, None
        if exc_type is None or issubclass(exc_type, Exception):
            pool.shutdown(wait=True, cancel_futures=True)
            return
        # interrupted (SIGINT/SIGTERM, SystemExit): stop the workers' solves now, and reap them.
        # Executor.map has cancelled the jobs not yet started; Python 3.11's pool, seeing its workers
        # gone, would set an exception on those cancelled futures and print an InvalidStateError
        # traceback from its management thread, so they are dropped from its pending items first.
        pending = getattr(pool, "_pending_work_items", None)
        if isinstance(pending, dict):
            for work_id in [k for k, item in list(pending.items()) if item.future.done()]:
                pending.pop(work_id, None)
        processes = list((getattr(pool, "_processes", None) or {}).values())
        for p in processes:
            p.terminate()
        for p in processes:
            p.join(5.0)
            if p.is_alive():
                p.kill()
                p.join(1.0)
        pool.shutdown(wait=True, cancel_futures=True)  # the pool sees its workers gone and cleans up

    def solve(self, jobs: Sequence[tuple[str, Sequence[float], Optional[Solution]]]) -> list[tuple[Solution, int]]:
        jobs = [(k, [float(w) for w in np.asarray(o, dtype=float)], g) for k, o, g in jobs]
        if self._pool is None:
            return [solve_job(self.setup, *job) for job in jobs]
        try:
            return list(self._pool.map(_run, jobs))
        except KeyboardInterrupt:  # a worker's solve was interrupted (SIGINT reaches the process group)
            signals.check()
            raise signals.interrupted() from None


def cost_vector(sol: Solution, names: Sequence[str]) -> np.ndarray:
    """The named entries of a solution's cost vector, as an array in ``names`` order."""
    return np.array([sol.cost_vector[n] for n in names])


def inner_objective(sol: Solution, weights: Mapping[str, float]) -> float:
    """J_inner = Σ ω_i C_i of a solution under ``weights`` (terms of ``weights`` only)."""
    return float(sum(w * sol.cost_vector[n] for n, w in weights.items()))

