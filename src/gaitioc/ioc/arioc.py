"""AR-IOC (Alg. 2, Ch. 4.2.2): tune the weights of J_inner so predicted gait matches the reference.

Every update solves, in parallel processes, both warm-started from the previous update's adaptive
reference (the prediction starts there too, so it settles in the local optimum nearest the
reference gait instead of drifting, update by update, into a distant configuration),

- the tracking problem Ĵ_t(ω) = J_inner(ω) + tracking (eq. 4.9–4.10) → adaptive reference ŷ_ref,
  cost vector Ĉ_ref;
- the predictive problem J_inner(ω) → y', cost vector C';

then follows the gradient of J_outer(ω) = ωᵀC(ŷ_ref) − min_y ωᵀC(y) (eq. 4.6–4.7),
∇J_outer = Ĉ_ref − C', with momentum: v ← β v − η ∇J_outer (clipped to a step length of at most
``clip``), ω ← max(ω + v, ω_lb). The lower bound ω_lb starts at 1/10 of the initial weights and is
halved when a weight has sat on it for more than ``bound_patience`` consecutive updates (Ch. 4.2.2).

The predictive solution must be the minimiser of J_inner: when the adaptive reference scores lower
than it (J_outer < 0, a worse local optimum), the prediction is re-solved from the adaptive
reference and the better of the two kept.

Result: the mean of ω over the last ``window`` successful updates (Polyak–Ruppert averaging). Near
the true weights the prediction now and then switches to a second gait configuration and the
iterate dips for a few updates before it returns (see docs/ioc.md); the mean is the steadier
estimate, and the last iterate is kept as ``final_weights``. The result's gait (``result/predict``)
is one more prediction, solved at the mean weights, so that the gait reported is the gait of the
weights reported. Convergence: that mean moved less than
``tol`` over the last ``window`` updates; at most ``max_updates`` updates.

A failed inner solve (after its retries) never feeds a gradient: the update is logged as failed,
momentum is dropped and ω moves halfway back to the last weights whose solves converged.

:class:`ARIOC` is an estimator (scikit-learn's contract): settings in the constructor,
``fit(setup, init, checkpoint=RunFolder(...))`` returns the estimator with ``weights_``,
``history_`` and ``result_``; the run folder is an optional collaborator that checkpoints every
update (:mod:`gaitioc.ioc.runfolder`).
"""
from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass, field, fields
from typing import Callable, ClassVar, Optional, Sequence

import numpy as np

from gaitioc.ioc.inner import InnerSetup, SolvePool, cost_vector, inner_objective
from gaitioc.ioc.result import IOCResult
from gaitioc.ioc.runfolder import IOCError, RunFolder, fingerprint
from gaitioc.ioc.settings import EstimatorSettings
from gaitioc.ocp.solution import Solution

MAX_CONSECUTIVE_FAILURES = 5
OUTER_OBJECTIVES = ("difference", "ratio")


@dataclass
class ARIOCState:
    """Everything an AR-IOC run needs to continue exactly (the checkpoint's content)."""

    omega: np.ndarray
    velocity: np.ndarray
    lower_bound: np.ndarray
    bound_count: np.ndarray
    warm_track: Solution
    warm_predict: Solution
    omega_good: Optional[np.ndarray] = None
    failures: int = 0
    history: list = field(default_factory=list)
    dc_evaluations: int = 0
    wall_time_s: float = 0.0
    converged: bool = False
    message: str = ""

    @classmethod
    def initial(cls, init: np.ndarray, setup: InnerSetup, lower_bound_fraction: float) -> "ARIOCState":
        return cls(omega=init.copy(), velocity=np.zeros_like(init), lower_bound=lower_bound_fraction * init,
                   bound_count=np.zeros(init.size, int), warm_track=setup.reference, warm_predict=setup.reference)

    def to_dict(self) -> dict:
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        d["warm_track"], d["warm_predict"] = self.warm_track.to_dict(), self.warm_predict.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "ARIOCState":
        try:
            return cls(omega=np.array(d["omega"], float), velocity=np.array(d["velocity"], float),
                       lower_bound=np.array(d["lower_bound"], float), bound_count=np.array(d["bound_count"], int),
                       warm_track=Solution.from_dict(d["warm_track"]), warm_predict=Solution.from_dict(d["warm_predict"]),
                       omega_good=None if d["omega_good"] is None else np.array(d["omega_good"], float),
                       failures=int(d["failures"]), history=list(d["history"]), dc_evaluations=int(d["dc_evaluations"]),
                       wall_time_s=float(d["wall_time_s"]), converged=bool(d["converged"]), message=str(d["message"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise IOCError(f"malformed AR-IOC checkpoint ({type(exc).__name__}: {exc})") from None


@dataclass
class ARIOC(EstimatorSettings):
    """AR-IOC (Alg. 2). η and β from the grid search of ``benchmarks/grid_search_arioc.py``.

    ``clip``: largest step ‖η ∇J_outer‖ of one update; ``lower_bound_fraction``/``bound_patience``:
    the adaptive lower bound of Ch. 4.2.2; ``tol``/``window``: the convergence test on the running
    mean; ``outer_tol``: J_outer (eq. 4.6) averaged over the last ``window`` updates must be at most
    this fraction of J_inner(y′) for the result to count as converged (eq. 4.5: J_outer → 0 at ω*);
    ``workers``: processes for the two solves of an update (0: this process).

    ``outer``: ``"difference"`` follows eq. 4.7, ∇J_outer = Ĉ_ref − C′. ``"ratio"`` minimises the
    relative suboptimality R(ω) = ωᵀĈ_ref / ωᵀC′ − 1 instead (scale-free, like the fixed effort
    weight): its gradient times ωᵀC′ is Ĉ_ref − (1 + R) C′. Both vanish at the same ω when the
    reference is an optimum (synthetic data: R = 0). On a measured gait that is worse than every
    prediction in every term, the difference lowers every weight (J_outer → its value at ω = 0),
    while the ratio raises the weights of the terms in which the data is relatively good.

    A run whose running mean settled while a weight sits on a lower bound that has been halved (the
    gradient kept pushing it down), or whose J_outer stayed far from 0, is reported as NOT
    converged, with the reason (issue 11: on measured gait the data can be worse than the
    prediction in every term, and the weights then slide down the halving bound).
    """

    learning_rate: float = 20.0  # η
    momentum: float = 0.5  # β
    clip: float = 0.1
    lower_bound_fraction: float = 0.1
    bound_patience: int = 5
    max_updates: int = 100
    tol: float = 0.02
    window: int = 10
    outer_tol: float = 0.05
    outer: str = "difference"
    workers: int = 2

    label: ClassVar[str] = "AR-IOC"
    method: ClassVar[str] = "arioc"
    #: Settings a resumed run may change (they do not alter the updates already made).
    RESUMABLE: ClassVar[tuple[str, ...]] = ("max_updates", "workers", "outer_tol")

    def validate(self) -> "ARIOC":
        if not (self.learning_rate > 0 and 0 <= self.momentum < 1 and self.clip > 0):
            raise IOCError("AR-IOC needs learning_rate > 0, 0 <= momentum < 1 and clip > 0")
        if self.outer not in OUTER_OBJECTIVES:
            raise IOCError(f"AR-IOC outer must be one of {', '.join(OUTER_OBJECTIVES)}, got '{self.outer}'")
        if self.max_updates < 1 or self.window < 2 or self.workers < 0 or not self.outer_tol > 0:
            raise IOCError("AR-IOC needs max_updates >= 1, window >= 2, workers >= 0 and outer_tol > 0")
        return self

    def _fingerprint(self, setup: InnerSetup, init: np.ndarray) -> str:
        cfg = {k: v for k, v in self.get_params().items() if k not in self.RESUMABLE}
        if cfg["outer"] == "difference":  # run folders from before the setting existed still resume
            del cfg["outer"]
        return fingerprint(*setup.identity(), init, cfg)

    # -- fitting ---------------------------------------------------------------------------------------
    def fit(self, setup: InnerSetup, init: Sequence[float], checkpoint: Optional[RunFolder] = None,
            resume: bool = False, desired: Optional[Sequence[float]] = None,
            progress: Optional[Callable[[dict], None]] = None) -> "ARIOC":
        """Run AR-IOC from ``init`` (tunable weights in ``setup.tunable`` order).

        ``checkpoint``: a :class:`RunFolder` written after every update; ``resume`` continues its
        checkpoint (same setup, init and settings but ``RESUMABLE``; a larger ``max_updates``
        extends a finished run). ``desired``: the true weights of a synthetic experiment, recorded
        for the report. ``progress`` is called with each update's history record.
        """
        self.validate()
        init = self.checked_init(setup.tunable, init, checkpoint, resume)
        fp = self._fingerprint(setup, init)
        with checkpoint.lock() if checkpoint is not None else contextlib.nullcontext():
            state = self._start(setup, init, checkpoint, resume, desired, fp)
            with SolvePool(setup, self.workers) as pool:
                while len(state.history) < self.max_updates and not state.converged:
                    record = self._update(pool, setup, state, checkpoint, fp)
                    if progress:
                        progress(record)
                recovered = self._recovered(state)
                t0 = time.perf_counter()
                final = self._result_prediction(pool, setup, state, recovered)
            self._finish(state, setup, checkpoint, recovered, final, time.perf_counter() - t0)
        return self

    def _start(self, setup, init, checkpoint, resume, desired, fp) -> ARIOCState:
        if checkpoint is None:
            return ARIOCState.initial(init, setup, self.lower_bound_fraction)
        checkpoint.recover()
        if resume:
            state = ARIOCState.from_dict(checkpoint.load_state(self.method, fp, ("omega", "history")))
            if state.history:  # a kill after the commit and before last/ was written: last/ from the commit
                checkpoint.save_solution("last/track", state.warm_track)
                checkpoint.save_solution("last/predict", state.warm_predict)
            return state
        if checkpoint.has_checkpoint():
            raise IOCError(f"{checkpoint.path} already holds an IOC run; pass --resume to continue it or choose "
                           "another --out")
        checkpoint.start(self.method, setup, init, self.get_params(), desired)
        state = ARIOCState.initial(init, setup, self.lower_bound_fraction)
        checkpoint.save_state(self.method, fp, state.to_dict())
        return state

    def _update(self, pool: SolvePool, setup: InnerSetup, state: ARIOCState, checkpoint, fp) -> dict:
        names = setup.tunable
        t0 = time.perf_counter()
        omega = state.omega
        (trk, n_t), (pred, n_p) = pool.solve([("track", omega, state.warm_track),
                                              ("predict", omega, state.warm_track)])
        record = {"update": len(state.history) + 1, "weights": dict(zip(names, omega.tolist())),
                  "track_status": trk.status, "predict_status": pred.status,
                  "track_time_s": trk.solve_time_s, "predict_time_s": pred.solve_time_s,
                  "track_iterations": trk.iterations, "predict_iterations": pred.iterations,
                  "track_attempts": n_t, "predict_attempts": n_p,
                  "lower_bound": dict(zip(names, state.lower_bound.tolist()))}
        state.dc_evaluations += n_t + n_p
        if trk.success and pred.success:
            pred, n_r = _better_prediction(pool, setup, omega, trk, pred)
            state.dc_evaluations += n_r
            record.update(predict_restarts=n_r, predict_status=pred.status)
            self._gradient_step(state, trk, pred, names, setup, record)
            state.warm_track, state.warm_predict = trk, pred
        else:
            self._failed_step(state, record, checkpoint, fp)
        state.wall_time_s += time.perf_counter() - t0
        record["dc_evaluations"] = state.dc_evaluations
        record["wall_time_s"] = state.wall_time_s
        state.history.append(record)
        state.converged = _converged(state.history, self)
        if checkpoint is not None:
            checkpoint.save_state(self.method, fp, state.to_dict())
            checkpoint.save_solution("last/track", trk)
            checkpoint.save_solution("last/predict", pred)
            if len(state.history) == 1 and pred.success:
                checkpoint.save_solution("first/predict", pred)
        return record

    def _gradient_step(self, state: ARIOCState, trk, pred, names, setup, record) -> None:
        omega = state.omega
        weights = setup.weights(omega)
        j_ref, j_pred = inner_objective(trk, weights), inner_objective(pred, weights)
        ratio = j_ref / j_pred if self.outer == "ratio" and j_pred > 0 else 1.0
        grad = outer_gradient(trk, pred, names, ratio)  # with the adaptive reference ŷ_ref of Ĵ_t
        step = self.learning_rate * grad
        norm = float(np.linalg.norm(step))
        clipped = norm > self.clip
        if clipped:
            step *= self.clip / norm
        v = self.momentum * state.velocity - step
        new = omega + v
        lb = state.lower_bound
        at_bound = new < lb
        new = np.where(at_bound, lb, new)
        v = np.where(at_bound, 0.0, v)
        count = np.where(at_bound, state.bound_count + 1, 0)
        relax = count > self.bound_patience
        state.lower_bound = np.where(relax, lb / 2, lb)
        state.bound_count = np.where(relax, 0, count)
        state.omega_good = omega.copy()
        state.omega, state.velocity, state.failures = new, v, 0
        record.update(gradient=dict(zip(names, grad.tolist())), clipped=clipped,
                      j_outer=j_ref - j_pred, j_inner_predict=j_pred, cost_ratio=j_ref / j_pred if j_pred > 0 else None,
                      cost_track={n: trk.cost_vector[n] for n in trk.cost_vector},
                      cost_predict={n: pred.cost_vector[n] for n in pred.cost_vector},
                      next_weights=dict(zip(names, new.tolist())), ok=True)

    def _failed_step(self, state: ARIOCState, record, checkpoint, fp) -> None:
        state.failures += 1
        record.update(ok=False, gradient=None, j_outer=None)
        good = state.omega_good
        if good is None or state.failures >= MAX_CONSECUTIVE_FAILURES:
            why = ("the inner problems fail at the initial weights" if good is None
                   else f"{MAX_CONSECUTIVE_FAILURES} consecutive updates failed")
            state.message = f"stopped: {why} (track: {record['track_status']}, predict: {record['predict_status']})"
            state.history.append(record | {"next_weights": None})
            where = ""
            if checkpoint is not None:
                checkpoint.save_state(self.method, fp, state.to_dict())
                where = f"; see {checkpoint.file('history.json')}"
            self.history_ = state.history
            raise IOCError(f"AR-IOC {state.message}{where}")
        state.omega = 0.5 * (state.omega + good)
        state.velocity = np.zeros_like(state.omega)
        record["next_weights"] = dict(zip(record["weights"], state.omega.tolist()))

    def _recovered(self, state: ARIOCState) -> np.ndarray:
        """The result's weights: the mean over the last ``window`` updates (the current iterate before that)."""
        mean = averaged_weights(state.history, self.window)
        return mean if mean is not None else state.omega

    def _result_prediction(self, pool: SolvePool, setup: InnerSetup, state: ARIOCState,
                           recovered: np.ndarray) -> tuple[Solution, int, Optional[str]]:
        """(prediction at the recovered weights, its DC evaluations, a note when it failed).

        The last update's prediction was solved at that update's weights, not at the mean the result
        reports, so the gait of the result is solved once more, as an update's prediction is (from the
        last adaptive reference, re-solved from it when that scores lower). A failure keeps the last
        update's prediction, and the result says so.
        """
        last = state.warm_predict
        if last is not setup.reference and all(
                np.isclose(last.weights.get(n, np.nan), w, rtol=1e-12, atol=1e-12)
                for n, w in zip(setup.tunable, recovered)):
            return last, 0, None
        (pred, attempts), = pool.solve([("predict", recovered, state.warm_track)])
        if pred.success:
            pred, again = _better_prediction(pool, setup, recovered, state.warm_track, pred)
            return pred, attempts + again, None
        return last, attempts, (f"the prediction at the recovered weights failed ({pred.status}): the gait shown "
                                "is the last update's prediction, solved at that update's weights")

    def _finish(self, state: ARIOCState, setup: InnerSetup, checkpoint, recovered: np.ndarray,
                final: tuple[Solution, int, Optional[str]], final_s: float = 0.0) -> None:
        names = setup.tunable
        n = len(state.history)
        settled = state.converged
        init = np.array(list(state.history[0]["weights"].values()), float) if state.history else state.omega
        why_not, notes = self._diagnose(state, names, init)
        converged = settled and not why_not
        nodes = setup.transcription.nodes
        if converged:
            message = (f"converged after {n} updates (the {self.window}-update mean of every weight moved < {self.tol} "
                       f"over the last {self.window}; {nodes} mesh intervals)")
        elif settled:
            message = (f"NOT converged: the {self.window}-update mean settled after {n} updates, but "
                       + "; ".join(why_not) + f" ({nodes} mesh intervals)")
        else:
            message = (f"stopped at the update limit ({n} updates) without meeting the convergence criterion"
                       + (": " + "; ".join(why_not) if why_not else "") + f" ({nodes} mesh intervals)")
        predict, attempts, failed = final
        if failed:
            notes.append(failed)
        result = IOCResult(self.method, dict(zip(names, recovered.tolist())), converged, n,
                           state.dc_evaluations + attempts, state.wall_time_s + final_s, message,
                           final_weights=dict(zip(names, state.omega.tolist())), notes=notes, nodes=nodes,
                           predict=predict, track=state.warm_track, result_predict_dc=attempts)
        if checkpoint is not None:
            checkpoint.write_result(result)
        self.result_, self.history_ = result, state.history
        self.weights_, self.final_weights_ = result.weights, result.final_weights
        self.converged_, self.n_updates_, self.dc_evaluations_ = converged, n, state.dc_evaluations

    def _diagnose(self, state: ARIOCState, names, init: np.ndarray) -> tuple[list[str], list[str]]:
        """(reasons the run is not converged, notes): halving bounds, J_outer far from 0, one-signed gradients."""
        why, notes = [], []
        halved = state.lower_bound < self.lower_bound_fraction * init * (1 - 1e-9)
        on_bound = state.omega <= state.lower_bound * (1 + 1e-9)
        stuck = [nm for nm, h, b in zip(names, halved, on_bound) if h and b]
        if stuck:
            why.append(f"{len(stuck)} of {len(names)} weights on their lower bound (still halving: "
                       + ", ".join(f"{nm} ≤ {lb:.3g}" for nm, lb in zip(names, state.lower_bound) if nm in stuck) + ")")
        ok = [h for h in state.history if h.get("ok")][-self.window:]
        if ok:
            j_outer = float(np.mean([h["j_outer"] for h in ok]))
            j_inner = float(np.mean([h.get("j_inner_predict", np.nan) for h in ok]))
            rel = j_outer / j_inner if j_inner > 0 else np.inf
            if not abs(rel) <= self.outer_tol:
                why.append(f"J_outer = {j_outer:.4g} is not near 0 ({100 * rel:.1f} % of J_inner, limit "
                           f"{100 * self.outer_tol:.0f} %)")
            positive = sum(1 for h in ok if all(h["cost_track"][n] > h["cost_predict"][n] for n in names))
            if positive == len(ok):
                consequence = ("so gradient descent can only lower every weight" if self.outer == "difference" else
                               "so only the ratio objective's weighing against ρ moves the weights")
                notes.append(f"in each of the last {len(ok)} updates every Ĉ_ref − C′ was positive: the adaptive "
                             f"reference is worse than the prediction in every tuned term (Pareto-dominated), {consequence}")
        return why, notes

    # -- resuming a folder -----------------------------------------------------------------------------
    @classmethod
    def resume(cls, folder: RunFolder, progress: Optional[Callable[[dict], None]] = None, **changes) -> "ARIOC":
        """Continue the run in ``folder`` with its own settings, changing only ``RESUMABLE`` ones."""
        run = folder.read_run()
        if run["method"] != cls.method:
            raise IOCError(f"{folder.path} holds a {run['method']} run, not {cls.method}")
        bad = set(changes) - set(cls.RESUMABLE)
        if bad:
            raise IOCError(f"a resumed AR-IOC run can change only {', '.join(cls.RESUMABLE)}, not {sorted(bad)}")
        estimator = cls(**run["config"]).set_params(**{k: v for k, v in changes.items() if v is not None})
        folder.check_checkpoint()
        setup = folder.load_setup()
        init = [run["init"][n] for n in setup.tunable]
        desired = [run["desired"][n] for n in setup.tunable] if run.get("desired") else None
        return estimator.fit(setup, init, folder, resume=True, desired=desired, progress=progress)


def _better_prediction(pool: SolvePool, setup: InnerSetup, omega, trk: Solution, pred: Solution):
    """y' must minimise J_inner: if the adaptive reference scores lower, predict again from it.

    The tracking solution satisfies every constraint of the predictive problem, so J_inner(ŷ_ref)
    < J_inner(y') means the predictive solve sits in a worse local optimum; its gradient would
    point the wrong way (J_outer < 0). The better of the two predictions is kept.
    """
    weights = setup.weights(omega)
    if inner_objective(trk, weights) >= inner_objective(pred, weights):
        return pred, 0
    (again, attempts), = pool.solve([("predict", omega, trk)])
    if again.success and inner_objective(again, weights) < inner_objective(pred, weights):
        return again, attempts
    return pred, attempts


def outer_gradient(reference: Solution, prediction: Solution, names: Sequence[str], ratio: float = 1.0) -> np.ndarray:
    """∇J_outer = C(y_ref) − C(y') (eq. 4.7) over the tunable terms ``names``; with ``ratio`` = ρ,
    C(y_ref) − ρ C(y') (the ``outer="ratio"`` objective, ρ = ωᵀC(y_ref) / ωᵀC(y'))."""
    return cost_vector(reference, names) - ratio * cost_vector(prediction, names)


def averaged_weights(history: list[dict], window: int, skip: int = 0) -> Optional[np.ndarray]:
    """Mean of the weights after the last ``window`` successful updates (leaving out the last ``skip``)."""
    ok = [h for h in history if h.get("ok")]
    ok = ok[:len(ok) - skip] if skip else ok
    if not ok:
        return None
    return np.mean([list(h["next_weights"].values()) for h in ok[-window:]], axis=0)


def _converged(history: list[dict], settings: ARIOC) -> bool:
    """The running mean over ``window`` updates moved less than ``tol`` in the last ``window`` updates."""
    if sum(1 for h in history if h.get("ok")) < 2 * settings.window or not history[-1].get("ok"):
        return False
    now = averaged_weights(history, settings.window)
    before = averaged_weights(history, settings.window, settings.window)
    return bool(np.max(np.abs(now - before)) < settings.tol)
