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
estimate, and the last iterate is kept as ``final_weights``. Convergence: that mean moved less than
``tol`` over the last ``window`` updates; at most ``max_updates`` updates.

A failed inner solve (after its retries) never feeds a gradient: the update is logged as failed,
momentum is dropped and ω moves halfway back to the last weights whose solves converged.
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable, Optional, Sequence

import numpy as np

from gaitioc.ioc import checkpoint as ck
from gaitioc.ioc.checkpoint import IOCError
from gaitioc.ioc.inner import InnerSetup, SolvePool, cost_vector, inner_objective
from gaitioc.ocp.solution import Solution

MAX_CONSECUTIVE_FAILURES = 5


@dataclass
class ARIOCConfig:
    """Outer-loop settings; η and β from the grid search of ``benchmarks/grid_search_arioc.py``."""

    learning_rate: float = 20.0  # η
    momentum: float = 0.5  # β
    clip: float = 0.1  # largest step ‖η ∇J_outer‖ of one update (gradient clipping)
    lower_bound_fraction: float = 0.1
    bound_patience: int = 5
    max_updates: int = 100
    tol: float = 0.02
    window: int = 10
    workers: int = 2

    def validate(self) -> "ARIOCConfig":
        if not (self.learning_rate > 0 and 0 <= self.momentum < 1 and self.clip > 0):
            raise IOCError("AR-IOC needs learning_rate > 0, 0 <= momentum < 1 and clip > 0")
        if self.max_updates < 1 or self.window < 2 or self.workers < 0:
            raise IOCError("AR-IOC needs max_updates >= 1, window >= 2 and workers >= 0")
        return self


@dataclass
class IOCResult:
    """Outcome of an IOC run (AR-IOC or GA), as ``result.json`` stores it."""

    method: str
    weights: dict[str, float]
    converged: bool
    updates: int
    dc_evaluations: int
    wall_time_s: float
    message: str
    final_weights: Optional[dict[str, float]] = None  # AR-IOC: the last iterate (``weights`` is the mean)
    predict: Optional[Solution] = None
    track: Optional[Solution] = None

    def to_dict(self) -> dict:
        d = asdict(self)
        d.pop("predict"), d.pop("track")
        return d


def _fingerprint(setup: InnerSetup, init: np.ndarray, config: ARIOCConfig) -> str:
    cfg = {k: v for k, v in asdict(config).items() if k not in ("max_updates", "workers")}
    return ck.fingerprint(*setup.identity(), init, cfg)


def start_run(out_dir: Path, method: str, setup: InnerSetup, init: Sequence[float], config: dict,
              desired: Optional[Sequence[float]] = None) -> None:
    """Write the static part of a run folder (run.json, model.json, reference/)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    ck.save_setup(out_dir, setup)
    setup.model.save(out_dir / "model.json")
    ck.save_solution(out_dir / "reference", setup.reference)
    ck.write_json(out_dir / ck.RUN_FILE, {
        "method": method, "config": config, "task": setup.task.to_dict(), "tunable": list(setup.tunable),
        "fixed": setup.fixed, "tracking_weights": setup.tracking_weights,
        "init": dict(zip(setup.tunable, map(float, init))),
        "desired": dict(zip(setup.tunable, map(float, desired))) if desired is not None else None,
        "body_mass": setup.body_mass, "leg_length": setup.model.anthropometry.leg_length,
        "model_name": setup.model.name})


def run_arioc(setup: InnerSetup, init: Sequence[float], out_dir: Path | str,
              config: Optional[ARIOCConfig] = None, resume: bool = False,
              desired: Optional[Sequence[float]] = None,
              progress: Optional[Callable[[dict], None]] = None) -> IOCResult:
    """Run AR-IOC from ``init`` (tunable weights in ``setup.tunable`` order) into ``out_dir``.

    ``resume``: continue the checkpoint in ``out_dir`` (same setup, init and settings; a larger
    ``max_updates`` extends a finished run). ``desired``: the true weights of a synthetic
    experiment, recorded for the report. ``progress`` is called with each update's history record.
    """
    config = (config or ARIOCConfig()).validate()
    out_dir = Path(out_dir)
    init = np.asarray(init, dtype=float)
    if init.shape != (len(setup.tunable),):
        raise IOCError(f"{len(setup.tunable)} initial weights needed ({', '.join(setup.tunable)}), got {init.size}")
    if np.any(~np.isfinite(init)) or np.any(init < 0):
        raise IOCError(f"initial weights must be finite and non-negative, got {init.tolist()}")
    fp = _fingerprint(setup, init, config)
    if resume:
        state = ck.load_state(out_dir)
        if state.get("method") != "arioc" or state.get("fingerprint") != fp:
            raise IOCError(f"{out_dir}: the checkpoint is of a different run (method, reference, task, "
                           "initial weights or settings differ)")
    else:
        if (out_dir / ck.STATE_FILE).exists():
            raise IOCError(f"{out_dir} already holds an IOC run; pass --resume to continue it or choose another --out")
        start_run(out_dir, "arioc", setup, init, asdict(config), desired)
        state = {"method": "arioc", "fingerprint": fp, "omega": init.copy(), "velocity": np.zeros_like(init),
                 "lower_bound": config.lower_bound_fraction * init, "bound_count": np.zeros(init.size, int),
                 "omega_good": None, "failures": 0, "history": [], "warm_track": setup.reference,
                 "warm_predict": setup.reference, "dc_evaluations": 0, "wall_time_s": 0.0,
                 "converged": False, "message": ""}
        ck.save_state(out_dir, state)

    names = setup.tunable
    with SolvePool(setup, config.workers) as pool:
        while len(state["history"]) < config.max_updates and not state["converged"]:
            t0 = time.perf_counter()
            omega = state["omega"]
            (trk, n_t), (pred, n_p) = pool.solve([("track", omega, state["warm_track"]),
                                                  ("predict", omega, state["warm_track"])])
            record = {"update": len(state["history"]) + 1, "weights": dict(zip(names, omega.tolist())),
                      "track_status": trk.status, "predict_status": pred.status,
                      "track_time_s": trk.solve_time_s, "predict_time_s": pred.solve_time_s,
                      "track_iterations": trk.iterations, "predict_iterations": pred.iterations,
                      "track_attempts": n_t, "predict_attempts": n_p,
                      "lower_bound": dict(zip(names, state["lower_bound"].tolist()))}
            state["dc_evaluations"] += n_t + n_p
            if trk.success and pred.success:
                pred, n_r = _better_prediction(pool, setup, omega, trk, pred)
                state["dc_evaluations"] += n_r
                record.update(predict_restarts=n_r, predict_status=pred.status)
                _gradient_step(state, config, trk, pred, names, setup, record)
                state["warm_track"], state["warm_predict"] = trk, pred
            else:
                _failed_step(state, record, out_dir)
            state["wall_time_s"] += time.perf_counter() - t0
            record["dc_evaluations"] = state["dc_evaluations"]
            record["wall_time_s"] = state["wall_time_s"]
            state["history"].append(record)
            state["converged"] = _converged(state["history"], config)
            ck.save_state(out_dir, state)
            ck.write_json(out_dir / ck.HISTORY_FILE, state["history"])
            ck.save_solution(out_dir / "last" / "track", trk)
            ck.save_solution(out_dir / "last" / "predict", pred)
            if len(state["history"]) == 1 and pred.success:
                ck.save_solution(out_dir / "first" / "predict", pred)
            if progress:
                progress(record)
    return _finish(out_dir, state, names, config)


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


def outer_gradient(reference: Solution, prediction: Solution, names: Sequence[str]) -> np.ndarray:
    """∇J_outer = C(y_ref) − C(y') (eq. 4.7) over the tunable terms ``names``."""
    return cost_vector(reference, names) - cost_vector(prediction, names)


def _gradient_step(state, config, trk, pred, names, setup, record) -> None:
    omega = state["omega"]
    grad = outer_gradient(trk, pred, names)  # with the adaptive reference ŷ_ref of Ĵ_t
    weights = setup.weights(omega)
    step = config.learning_rate * grad
    norm = float(np.linalg.norm(step))
    clipped = norm > config.clip
    if clipped:
        step *= config.clip / norm
    v = config.momentum * state["velocity"] - step
    new = omega + v
    lb = state["lower_bound"]
    at_bound = new < lb
    new = np.where(at_bound, lb, new)
    v = np.where(at_bound, 0.0, v)
    count = np.where(at_bound, state["bound_count"] + 1, 0)
    relax = count > config.bound_patience
    state["lower_bound"] = np.where(relax, lb / 2, lb)
    state["bound_count"] = np.where(relax, 0, count)
    state["omega_good"] = omega.copy()
    state["omega"], state["velocity"], state["failures"] = new, v, 0
    record.update(gradient=dict(zip(names, grad.tolist())), clipped=clipped,
                  j_outer=inner_objective(trk, weights) - inner_objective(pred, weights),
                  cost_track={n: trk.cost_vector[n] for n in trk.cost_vector},
                  cost_predict={n: pred.cost_vector[n] for n in pred.cost_vector},
                  next_weights=dict(zip(names, new.tolist())), ok=True)


def _failed_step(state, record, out_dir) -> None:
    state["failures"] += 1
    record.update(ok=False, gradient=None, j_outer=None)
    good = state["omega_good"]
    if good is None or state["failures"] >= MAX_CONSECUTIVE_FAILURES:
        why = ("the inner problems fail at the initial weights" if good is None
               else f"{MAX_CONSECUTIVE_FAILURES} consecutive updates failed")
        state["message"] = f"stopped: {why} (track: {record['track_status']}, predict: {record['predict_status']})"
        state["history"].append(record | {"next_weights": None})
        ck.save_state(out_dir, state)
        ck.write_json(out_dir / ck.HISTORY_FILE, state["history"])
        raise IOCError(f"AR-IOC {state['message']}; see {out_dir / ck.HISTORY_FILE}")
    state["omega"] = 0.5 * (state["omega"] + good)
    state["velocity"] = np.zeros_like(state["omega"])
    record["next_weights"] = dict(zip(record["weights"], state["omega"].tolist()))


def averaged_weights(history: list[dict], window: int, skip: int = 0) -> Optional[np.ndarray]:
    """Mean of the weights after the last ``window`` successful updates (leaving out the last ``skip``)."""
    ok = [h for h in history if h.get("ok")]
    ok = ok[:len(ok) - skip] if skip else ok
    if not ok:
        return None
    return np.mean([list(h["next_weights"].values()) for h in ok[-window:]], axis=0)


def _converged(history: list[dict], config: ARIOCConfig) -> bool:
    """The running mean over ``window`` updates moved less than ``tol`` in the last ``window`` updates."""
    if sum(1 for h in history if h.get("ok")) < 2 * config.window or not history[-1].get("ok"):
        return False
    now, before = averaged_weights(history, config.window), averaged_weights(history, config.window, config.window)
    return bool(np.max(np.abs(now - before)) < config.tol)


def _finish(out_dir: Path, state: dict, names, config) -> IOCResult:
    n = len(state["history"])
    converged = state["converged"]
    message = (f"converged after {n} updates (the {config.window}-update mean of every weight moved < {config.tol} "
               f"over the last {config.window})" if converged
               else f"stopped at the update limit ({n} updates) without meeting the convergence criterion")
    mean = averaged_weights(state["history"], config.window)
    recovered = mean if mean is not None else state["omega"]
    result = IOCResult("arioc", dict(zip(names, recovered.tolist())), converged, n,
                       state["dc_evaluations"], state["wall_time_s"], message,
                       final_weights=dict(zip(names, state["omega"].tolist())),
                       predict=state["warm_predict"], track=state["warm_track"])
    ck.write_json(out_dir / ck.RESULT_FILE, result.to_dict())
    return result
