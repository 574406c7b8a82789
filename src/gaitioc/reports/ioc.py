"""Reports of IOC runs: figures, numbers and a summary of one run folder, and a table of trials.

:func:`build_report` reads a run folder written by an IOC estimator (:mod:`gaitioc.ioc.runfolder`)
and writes, into ``<run>/report`` by default,

- ``weights.png``      — each tunable weight against the update (dashed: the desired value);
- ``weight_error.png`` — max |ω − ω_desired| and each |ω_i − ω_desired,i| against the update and
  against cumulative DC evaluations (thesis Fig. 4.3; only when the desired weights are known);
- ``gait.png``         — hip, knee, ankle angle (deg) and GRFx, GRFy (body weights) of the right
  leg over the full cycle, the result's prediction against the reference, RMSE and r in the titles
  (Fig. 4.4/4.5);
- ``activations.png``  — the right-leg muscle activations over the full cycle;
- ``gait.gif``         — a stick-figure animation of the result's prediction (needs Pillow);
- ``report.json``, ``report.md`` — the numbers and a readable summary (Tables 4.2/4.4).

When the run folder holds ``measured/`` (the mean cycle of a ``gaitioc prepare`` reference folder),
the gait is also compared with the measurement itself: "before" is ``first/predict`` (the
prediction at the initial weights, when saved), "after" is the result's gait; both against the
measured mean cycle. The report then also has

- ``gait_measured.png``     — Fig. 4.5: the five quantities, measured mean ± SD (grey band), after
  and (dashed) before IOC, RMSE and r after IOC in the titles;
- ``rmse_before_after.png`` — Fig. 4.7: RMSE before vs after IOC (angles in rad, GRF in BW);
- ``emg.png``               — Fig. 4.6, with ``measured/emg.sto`` and a channel → muscle mapping
  (``emg.json``): each mapped muscle's activation after IOC and its EMG envelope (± SD), scaled by
  the least-squares factor of :func:`gaitioc.data.emg.scale_to` for display only (the envelopes
  are peak-normalised, so only their shape compares with an activation);

and ``report.json`` gains ``measured_task``, ``measured_metrics`` ({"before", "after"}: RMSE and r,
"before" None without ``first/predict``) and ``emg`` (channel → muscle, scale, r), ``report.md`` a
Table-4.2-style comparison. A ``measured/`` folder that cannot be read is skipped with a note.

The gait shown is the result's: ``result/predict``, solved at the recovered weights (AR-IOC: at the
mean weights it reports; GA/bilevel: the best individual). A run that has not finished shows
``last/predict``, the prediction of its last update. Metrics as in
:mod:`gaitioc.analysis.metrics`: RMSE in rad for angles and in body weights for GRF.

:func:`trials_table` lays several runs out as thesis Table 4.1. Figures are drawn on
:class:`matplotlib.figure.Figure` objects with the Agg canvas, so no display and no pyplot state
are involved.
"""
from __future__ import annotations

import importlib.util
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Optional, Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from gaitioc.analysis.metrics import QUANTITIES, SAMPLES, compare_curves, cycle_curves, gait_metrics, measured_curves, pearson_r
from gaitioc.errors import DataError, GaitiocError
from gaitioc.io.files import read_json, write_json
from gaitioc.ioc.runfolder import HISTORY_FILE, RESULT_FILE, RUN_FILE, IOCError, RunFolder
from gaitioc.model.description import ModelDescription
from gaitioc.ocp.solution import SUMMARY_FILE, Solution
from gaitioc.units import G

__all__ = ["build_report", "trial_from_report", "trials_table"]

REPORT_JSON = "report.json"
REPORT_MD = "report.md"
GENERATIONS = {"ga": "generations", "bilevel": "evaluations"}
METHOD_LABELS = {"arioc": "AR-IOC", "ga": "GA", "bilevel": "Bilevel"}
QUANTITY_LABELS = {"hip": ("Hip flexion", "deg", "rad"), "knee": ("Knee angle", "deg", "rad"),
                   "ankle": ("Ankle angle", "deg", "rad"), "grf_x": ("GRF x", "BW", "BW"),
                   "grf_y": ("GRF y", "BW", "BW")}
MEASURED_DIR = "measured"
FIRST_PREDICT = ("first", "predict")
#: Keys of the measured task.json shown in report.json.
MEASURED_TASK_KEYS = ("speed", "stride_time", "stride_time_sd", "n_cycles", "cycle_kind", "mass", "height", "leg_length",
                      "subject")
#: Frame rate of the animation (1/s); frames are resampled so the GIF plays in real time.
GIF_FPS = 25
#: Length (m) of a GRF arrow of one body weight in the animation.
GRF_ARROW_M_PER_BW = 0.4
#: Vertical load (N) above which a foot's GRF arrow is drawn.
GRF_ARROW_MIN_N = 20.0


@dataclass
class _Run:
    """What a report needs from a run folder."""

    path: Path
    run: dict
    history: list[dict]
    result: Optional[dict]
    reference: Solution
    predict: Solution
    model: ModelDescription
    tunable: list[str]
    first: Optional[Solution] = None

    @property
    def method(self) -> str:
        return str(self.run.get("method") or (self.result or {}).get("method") or "unknown")

    @property
    def body_mass(self) -> float:
        mass = self.run.get("body_mass")
        return float(mass) if mass else float(self.model.total_mass)

    @property
    def desired(self) -> Optional[dict[str, float]]:
        return _named(self.run.get("desired"), self.tunable)

    @property
    def init(self) -> Optional[dict[str, float]]:
        return _named(self.run.get("init") or self.history[0].get("weights"), self.tunable)


def _named(weights: Any, names: Sequence[str]) -> Optional[dict[str, float]]:
    """Weights given as name → value or as a list in ``names`` order, as name → value (or None)."""
    if not weights:
        return None
    if isinstance(weights, Mapping):
        return {n: float(weights[n]) for n in names if n in weights}
    return {n: float(w) for n, w in zip(names, weights)}


def _load(run_dir: Path) -> _Run:
    run = read_json(run_dir / RUN_FILE, IOCError)
    history_path = run_dir / HISTORY_FILE
    predict_dir = RunFolder(run_dir).result_gait()
    history = read_json(history_path, IOCError) if history_path.exists() else []
    if not isinstance(history, list):
        raise GaitiocError(f"{history_path}: not a list of update records")
    history = [h for h in history if isinstance(h, dict) and h.get("weights")]
    if not history or not (predict_dir / SUMMARY_FILE).exists():
        raise GaitiocError(f"{run_dir}: no completed update to report")
    result_path = run_dir / RESULT_FILE
    result = read_json(result_path, IOCError) if result_path.exists() else None
    first = history[0]["weights"]
    tunable = list(run.get("tunable") or (first if isinstance(first, Mapping) else
                                          [f"w{i}" for i in range(1, len(first) + 1)]))
    first_dir = run_dir.joinpath(*FIRST_PREDICT)
    first = Solution.load(first_dir) if (first_dir / SUMMARY_FILE).exists() else None
    return _Run(run_dir, run, history, result, Solution.load(run_dir / "reference"), Solution.load(predict_dir),
                ModelDescription.load(run_dir / "model.json"), tunable, first)


@dataclass
class _EMGChannel:
    """One EMG channel against the simulated activation of its muscle, on the EMG's cycle grid (%)."""

    channel: str
    muscle: str
    percent: np.ndarray
    envelope: np.ndarray
    sd: Optional[np.ndarray]
    activation: np.ndarray
    scale: float
    pearson_r: float


@dataclass
class _Measured:
    """The measured mean cycle (curves as :func:`measured_curves`) and the gaits compared with it."""

    task: dict
    mean: dict[str, np.ndarray]
    sd: dict[str, np.ndarray]
    after: dict[str, np.ndarray]
    before: Optional[dict[str, np.ndarray]]
    emg: list[_EMGChannel]
    reconstruction: Optional[dict[str, np.ndarray]] = None


def _load_measured(r: _Run) -> tuple[Optional[_Measured], list[str]]:
    """The run's ``measured/`` comparison (None without one) and notes on what was skipped."""
    from gaitioc.data.reference_folder import read_task

    folder = r.path / MEASURED_DIR
    if not folder.is_dir():
        return None, []
    bw = r.body_mass * G
    try:
        task = read_task(folder)
        mean, sd = measured_curves(folder, bw)
        emg, notes = _emg_channels(r, folder)
    except DataError as exc:
        return None, [f"{MEASURED_DIR}/ not compared: {exc}"]
    before = cycle_curves(r.first, bw) if r.first is not None else None
    return _Measured(task, mean, sd, cycle_curves(r.predict, bw), before, emg, cycle_curves(r.reference, bw)), notes


def _on_percent(table: Any, column: str, percent: np.ndarray) -> np.ndarray:
    """A column of a cycle table (any time span) at ``percent`` of its cycle."""
    t = table.time
    return np.interp(percent, 100.0 * (t - t[0]) / (t[-1] - t[0]), table.column(column))


def _emg_channels(r: _Run, folder: Path) -> tuple[list[_EMGChannel], list[str]]:
    """The mapped EMG channels of ``folder`` against the prediction shown, and notes on skipped ones."""
    from gaitioc.data.emg import scale_to
    from gaitioc.data.reference_folder import read_emg
    from gaitioc.io.storage import read_table

    emg = read_emg(folder)
    if emg is None:
        return [], []
    percent, envelopes, mapping = emg
    if not mapping:
        return [], [f"emg.png not drawn: {MEASURED_DIR}/emg.json maps no EMG channel to a muscle"]
    sd_path = folder / "emg_sd.sto"
    sd_table = read_table(sd_path) if sd_path.is_file() else None
    full = _full(r.predict)
    phase = 100.0 * (full.time - full.time[0]) / full.duration
    channels, notes = [], []
    for ch, env in envelopes.items():
        muscle = mapping.get(ch)
        if muscle is None:
            continue
        if muscle not in full.muscle_names:
            notes.append(f"EMG channel {ch}: muscle {muscle} is not in the model")
            continue
        act = np.interp(percent, phase, full.activation[:, full.muscle_names.index(muscle)])
        try:
            scale = scale_to(act, env)
        except DataError as exc:
            notes.append(f"EMG channel {ch}: {exc}")
            continue
        sd = _on_percent(sd_table, ch, percent) if sd_table is not None and ch in sd_table else None
        channels.append(_EMGChannel(ch, muscle, percent, env, sd, act, scale, pearson_r(act, env)))
    return channels, notes


# -- numbers ----------------------------------------------------------------------------------------
def _weight_series(r: _Run) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(update, cumulative DC evaluations, weights (K, n_tunable)) of ω after each update.

    Point 0 is the initial weights (0 DC evaluations) unless the history starts at update 0 (a GA
    generation 0). An AR-IOC record's ω afterwards is its ``next_weights``; a GA record's is its
    best-so-far ``weights``.
    """
    updates, dc, weights = [], [], []
    init = r.init
    if init is not None and float(r.history[0].get("update", 1)) >= 1:
        updates.append(0.0)
        dc.append(0.0)
        weights.append([init.get(n, math.nan) for n in r.tunable])
    for k, h in enumerate(r.history, start=1):
        w = _named(h.get("next_weights") or h["weights"], r.tunable)
        updates.append(float(h.get("update", k)))
        dc.append(_number(h.get("dc_evaluations")))
        weights.append([w.get(n, math.nan) for n in r.tunable])
    return np.array(updates), np.array(dc), np.array(weights, dtype=float)


def _recovered(r: _Run, series: np.ndarray) -> dict[str, float]:
    return _named((r.result or {}).get("weights"), r.tunable) or dict(zip(r.tunable, map(float, series[-1])))


def _predict_update(r: _Run) -> Any:
    """The update whose weights the gait shown was solved at; None when it was solved at weights of
    no update (AR-IOC's ``result/predict``, at the mean weights).

    AR-IOC: the latest match (a run stopped by a failed update keeps the previous prediction). GA:
    the first match, the generation that found the best-so-far weights.
    """
    w = r.predict.weights
    order = range(1, len(r.history) + 1) if r.method == "ga" else range(len(r.history), 0, -1)
    for k in order:
        h = _named(r.history[k - 1]["weights"], r.tunable) or {}
        if h and all(n in w and math.isclose(w[n], v, rel_tol=1e-12, abs_tol=1e-12) for n, v in h.items()):
            return r.history[k - 1].get("update", k)
    return None if r.result is not None else r.history[-1].get("update", len(r.history))


def _number(x: Any, default: float = math.nan) -> float:
    return default if x is None else float(x)


def _finite_or_none(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _finite_or_none(v) for k, v in x.items()}
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _metrics_dict(metrics) -> dict:
    """The report.json form of a :class:`~gaitioc.analysis.metrics.GaitMetrics`."""
    return {"rmse": metrics.rmse, "pearson_r": metrics.pearson_r}


def _measured_summary(m: _Measured) -> dict:
    """The report.json entries of a measured comparison."""
    out = {"measured_task": {k: m.task.get(k) for k in MEASURED_TASK_KEYS},
           "measured_metrics": {
               "before": _metrics_dict(compare_curves(m.before, m.mean)) if m.before is not None else None,
               "after": _metrics_dict(compare_curves(m.after, m.mean)),
               "jt_reconstruction": (_metrics_dict(compare_curves(m.reconstruction, m.mean))
                                     if m.reconstruction is not None else None)}}
    if m.emg:
        out["emg"] = {c.channel: {"muscle": c.muscle, "scale": c.scale, "pearson_r": c.pearson_r} for c in m.emg}
    return out


def _summary(r: _Run) -> dict:
    series = _weight_series(r)[2]
    recovered = _recovered(r, series)
    desired = r.desired
    errors = ({n: abs(recovered[n] - desired[n]) for n in desired if n in recovered} if desired else None)
    last = r.history[-1]
    result = r.result or {}
    metrics = gait_metrics(r.predict, r.reference, r.body_mass)
    before = gait_metrics(r.first, r.reference, r.body_mass) if r.first is not None else None
    return {
        "method": r.method,
        "run_dir": str(r.path),
        "model_name": r.run.get("model_name", r.model.name),
        "task": (r.run.get("task") or {}) | (r.run.get("transcription") or {}),
        "body_mass": r.body_mass,
        "tunable": r.tunable,
        "init": r.init,
        "weights": recovered,
        "desired": desired,
        "abs_error": errors,
        "max_abs_error": max(errors.values()) if errors else None,
        "updates": int(result.get("updates", len(r.history))),
        "dc_evaluations": int(_number(result.get("dc_evaluations", last.get("dc_evaluations")), 0)),
        "wall_time_s": _number(result.get("wall_time_s", last.get("wall_time_s"))),
        "converged": bool(result.get("converged", False)),
        "finished": r.result is not None,
        "message": result.get("message", "interrupted: no result.json (the run did not finish)"),
        "predict": {"update": _predict_update(r), "weights": r.predict.weights,
                    "status": r.predict.status, "success": r.predict.success},
        "metrics": _metrics_dict(metrics),
        "metrics_before": _metrics_dict(before) if before is not None else None,
        "reference_kind": _reference_kind(r),
    }


def _reference_kind(r: _Run) -> str:
    """What ``reference/`` of the run is: the measured gait's J_t reconstruction, or a synthetic gait."""
    if (r.path / MEASURED_DIR).is_dir():
        return "J_t reconstruction of the measured mean cycle"
    if r.desired:
        return "synthetic gait (predicted at the desired weights)"
    return "J_t reconstruction of the reference files"


# -- figures ----------------------------------------------------------------------------------------
def _figure(width: float, height: float, layout: Optional[str] = "constrained") -> Figure:
    fig = Figure(figsize=(width, height), layout=layout)
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path: Path) -> None:
    fig.savefig(path, dpi=110)


def _grid(n: int) -> tuple[int, int]:
    """(rows, columns) of at most three columns for ``n`` panels (at least one)."""
    cols = max(1, min(n, 3))
    return max(1, math.ceil(n / cols)), cols


def _plot_weights(r: _Run, path: Path, x_label: str) -> None:
    updates, _, series = _weight_series(r)
    rows, cols = _grid(len(r.tunable))
    fig = _figure(3.6 * cols, 2.6 * rows)
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    desired = r.desired or {}
    for i, name in enumerate(r.tunable):
        ax = axes[i]
        ax.plot(updates, series[:, i], "o-", color=f"C{i}", ms=3, label="ω")
        if name in desired:
            ax.axhline(desired[name], color=f"C{i}", ls="--", lw=1, label="desired")
            ax.legend(fontsize="small")
        ax.set_title(name)
        ax.set_xlabel(x_label)
        ax.set_ylabel("weight")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(alpha=0.3)
    for ax in axes[len(r.tunable):]:
        ax.set_visible(False)
    fig.suptitle(f"{METHOD_LABELS.get(r.method, r.method)} weights")
    _save(fig, path)


def _plot_weight_error(r: _Run, path: Path, x_label: str) -> None:
    updates, dc, series = _weight_series(r)
    desired = r.desired
    names = [n for n in r.tunable if n in desired]
    err = np.abs(series[:, [r.tunable.index(n) for n in names]] - np.array([desired[n] for n in names]))
    fig = _figure(10, 3.6)
    for ax, x, label in zip(fig.subplots(1, 2, sharey=True), (updates, dc), (x_label, "DC evaluations")):
        for j, name in enumerate(names):
            ax.plot(x, err[:, j], lw=1, color=f"C{r.tunable.index(name)}", label=f"|Δ{name}|")
        ax.plot(x, err.max(axis=1), "k-", lw=2, label="max |ω − ω_desired|")
        ax.set_xlabel(label)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
    fig.axes[0].set_ylabel("absolute weight error")
    fig.axes[0].legend(fontsize="small")
    _save(fig, path)


def _gait_axes(fig: Figure) -> np.ndarray:
    """Five panels (2 × 3, the last hidden) for the quantities, in ``QUANTITIES`` order."""
    axes = fig.subplots(2, 3).ravel()
    axes[-1].set_visible(False)
    return axes[:len(QUANTITIES)]


def _corr(r: Any) -> str:
    return f"{r:.3f}" if r is not None and math.isfinite(r) else "–"


def _display_scale(key: str) -> float:
    """Factor from SI (rad, BW) to the plotted unit (deg, BW)."""
    return 180.0 / np.pi if QUANTITY_LABELS[key][1] == "deg" else 1.0


def _gait_panel(ax, key: str, rmse: Any, r: Any, what: str = "") -> None:
    """Title (with RMSE and r), labels and limits of one quantity's panel."""
    title, unit, rmse_unit = QUANTITY_LABELS[key]
    scale = _display_scale(key)
    err = f"{_fmt(rmse, 3)} {rmse_unit}"
    if unit == "deg" and rmse is not None and math.isfinite(rmse):
        err += f" ({rmse * scale:.2g}°)"
    ax.set_title(f"{title}\nRMSE{what} {err}, r = {_corr(r)}", fontsize="medium")
    ax.set_xlabel("gait cycle (%)")
    ax.set_ylabel(f"{title} ({unit})")
    ax.set_xlim(0, 100)
    ax.grid(alpha=0.3)


def _gait_curves(ax, key: str, pct: np.ndarray, after, before, reconstruction, mean, sd, label: str,
                 reconstruction_label: str) -> None:
    """One panel: measured mean ± SD as the reference (when measured), J_t reconstruction, before and after IOC."""
    scale = _display_scale(key)
    if mean is not None:
        if sd is not None and key in sd:
            ax.fill_between(pct, (mean[key] - sd[key]) * scale, (mean[key] + sd[key]) * scale, color="0.82", lw=0,
                            label="reference: measured ± SD")
        ax.plot(pct, mean[key] * scale, color="0.3", lw=1.4, label="reference: measured mean")
    if reconstruction is not None:
        ax.plot(pct, reconstruction[key] * scale, "k:" if mean is not None else "k--", lw=1.3, label=reconstruction_label)
    if before is not None:
        ax.plot(pct, before[key] * scale, "C0--", lw=1.2, label="before IOC (initial weights)")
    ax.plot(pct, after[key] * scale, "C3-", lw=1.5, label=f"after {label}")


def _plot_gait(r: _Run, summary: dict, path: Path, m: Optional["_Measured"] = None) -> None:
    """Fig. 4.4/4.5: after (and before) IOC against the measured mean ± SD and/or the reference the IOC tracked."""
    bw = r.body_mass * G
    pct = np.linspace(0.0, 100.0, SAMPLES)
    label = METHOD_LABELS.get(r.method, r.method)
    fig = _figure(13, 5.6)
    axes = _gait_axes(fig)
    measured = m is not None
    metrics = summary["measured_metrics"]["after"] if measured else summary["metrics"]
    recon_label = "J_t reconstruction (tracked by IOC)" if measured or not r.desired else "reference (synthetic)"
    before = cycle_curves(r.first, bw) if r.first is not None else None
    for ax, key in zip(axes, QUANTITIES):
        _gait_curves(ax, key, pct, cycle_curves(r.predict, bw), before, cycle_curves(r.reference, bw),
                     m.mean if measured else None, m.sd if measured else None, label, recon_label)
        _gait_panel(ax, key, metrics["rmse"][key], metrics["pearson_r"][key], " after IOC")
    axes[0].legend(fontsize="small")
    fig.suptitle("Against the measured gait" if measured else f"Against the {summary['reference_kind']}")
    _save(fig, path)


def _plot_gait_measured(r: _Run, m: _Measured, summary: dict, path: Path) -> None:
    """Fig. 4.5: measured mean ± SD (the reference), J_t reconstruction, after and before IOC."""
    pct = np.linspace(0.0, 100.0, SAMPLES)
    after = summary["measured_metrics"]["after"]
    label = METHOD_LABELS.get(r.method, r.method)
    fig = _figure(13, 5.6)
    axes = _gait_axes(fig)
    for ax, key in zip(axes, QUANTITIES):
        _gait_curves(ax, key, pct, m.after, m.before, m.reconstruction, m.mean, m.sd, label,
                     "J_t reconstruction (tracked by IOC)")
        _gait_panel(ax, key, after["rmse"][key], after["pearson_r"][key], " after IOC")
    axes[0].legend(fontsize="small")
    task = m.task
    fig.suptitle(f"Against the measured gait ({_fmt(task.get('speed'), 3)} m/s, "
                 f"{task.get('n_cycles', '–')} cycles)")
    _save(fig, path)


def _plot_rmse_before_after(summary: dict, path: Path) -> None:
    """Fig. 4.7: grouped bars of the RMSE before and after IOC; angles (rad) and GRF (BW) apart."""
    metrics = summary["measured_metrics"]
    series = [(name, metrics[when]["rmse"], colour) for when, name, colour in
              (("before", "before IOC (initial weights)", "C0"), ("after", "after IOC", "C3"))
              if metrics[when] is not None]
    groups = [[k for k in QUANTITIES if QUANTITY_LABELS[k][2] == unit] for unit in ("rad", "BW")]
    fig = _figure(9, 3.6)
    axes = fig.subplots(1, 2, width_ratios=[len(g) for g in groups])
    width = 0.8 / len(series)
    for ax, keys in zip(axes, groups):
        x = np.arange(len(keys))
        for i, (name, rmse, colour) in enumerate(series):
            values = [_number(rmse[k]) for k in keys]
            bars = ax.bar(x + (i - (len(series) - 1) / 2) * width, values, width, color=colour, label=name)
            ax.bar_label(bars, fmt="%.3g", fontsize="small")
        ax.set_xticks(x, [QUANTITY_LABELS[k][0] for k in keys])
        ax.set_ylabel(f"RMSE ({QUANTITY_LABELS[keys[0]][2]})")
        ax.margins(y=0.15)
        ax.grid(alpha=0.3, axis="y")
    axes[0].legend(fontsize="small")
    fig.suptitle("RMSE against the measured gait")
    _save(fig, path)


def _plot_emg(r: _Run, channels: Sequence[_EMGChannel], path: Path) -> None:
    """Fig. 4.6: each mapped muscle's activation after IOC and its EMG envelope, scaled for display."""
    rows, cols = _grid(len(channels))
    fig = _figure(3.8 * cols, 2.6 * rows)
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    label = METHOD_LABELS.get(r.method, r.method)
    for i, (ax, c) in enumerate(zip(axes, channels)):
        env = c.scale * c.envelope
        if c.sd is not None:
            ax.fill_between(c.percent, env - c.scale * c.sd, env + c.scale * c.sd, color="0.8", lw=0)
        ax.plot(c.percent, env, color="0.35", lw=1.2, label=f"EMG × {c.scale:.3g}")
        ax.plot(c.percent, c.activation, "C0-", lw=1.5, label=f"activation ({label})")
        ax.set_title(f"{c.channel} → {c.muscle}, r = {_corr(c.pearson_r)}", fontsize="medium")
        ax.set_xlim(0, 100)
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
        ax.legend(fontsize="small")
        if i + cols >= len(channels):  # the lowest panel of its column
            ax.set_xlabel("gait cycle (%)")
    for ax in axes[len(channels):]:
        ax.set_visible(False)
    for ax in axes[::cols]:
        ax.set_ylabel("activation")
    fig.suptitle("Activation and EMG envelope\n(EMG scaled to the activation for display)", fontsize="medium")
    _save(fig, path)


def _full(sol: Solution) -> Solution:
    return sol if sol.task.get("cycle") == "full" else sol.full_cycle()


def _resample(sol: Solution, values: np.ndarray, points: int) -> np.ndarray:
    """Columns of ``values`` (on ``sol.time``) at ``points`` equally spaced instants of the cycle."""
    grid = np.linspace(sol.time[0], sol.time[-1], points)
    return np.column_stack([np.interp(grid, sol.time, values[:, j]) for j in range(values.shape[1])]) \
        if values.shape[1] else np.zeros((points, 0))


def _plot_activations(r: _Run, path: Path) -> None:
    pred, ref = _full(r.predict), _full(r.reference)
    muscles = [m for m in pred.muscle_names if m.endswith("_r")]
    pct = np.linspace(0.0, 100.0, SAMPLES)
    a_pred = _resample(pred, pred.activation, SAMPLES)
    a_ref = _resample(ref, ref.activation, SAMPLES)
    rows, cols = _grid(len(muscles))
    fig = _figure(3.6 * cols, 2.4 * rows)
    axes = fig.subplots(rows, cols, squeeze=False, sharex=True, sharey=True).ravel()
    for ax, m in zip(axes, muscles):
        ax.plot(pct, a_pred[:, pred.muscle_names.index(m)], "C0-", lw=1.5,
                label=METHOD_LABELS.get(r.method, r.method))
        if m in ref.muscle_names:
            ax.plot(pct, a_ref[:, ref.muscle_names.index(m)], "k--", lw=1.2, label="reference")
        ax.set_title(m[:-2])
        ax.set_xlim(0, 100)
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
    for ax in axes[len(muscles):]:
        ax.set_visible(False)
    if muscles:
        axes[0].legend(fontsize="small")
    for ax in axes[(rows - 1) * cols:]:
        ax.set_xlabel("gait cycle (%)")
    for ax in axes[::cols]:
        ax.set_ylabel("activation")
    fig.suptitle("Right-leg muscle activations")
    _save(fig, path)


# -- animation --------------------------------------------------------------------------------------
def _leg_chain(desc: ModelDescription, side: str) -> list[str]:
    """Bodies from the thigh to the most distal foot segment of ``side`` (joint-tree order)."""
    children: dict[str, list[str]] = {}
    for j in desc.joints:
        children.setdefault(j.parent, []).append(j.child)
    root = [c for c in children.get("pelvis", []) if c.endswith("_" + side)]
    chain = root[:1]
    while chain:
        nxt = next((c for c in children.get(chain[-1], []) if c.endswith("_" + side)), None)
        if nxt is None:
            break
        chain.append(nxt)
    return chain


def _stick_frames(r: _Run, frames: int) -> tuple[dict[str, np.ndarray], np.ndarray, dict]:
    """Polylines (name → (frames, points, 2)) of the stick figure, the frame times and the GRF."""
    from gaitioc.ocp.solve import gait_model

    full = _full(r.predict)
    q = _resample(full, full.q, frames)
    model = gait_model(r.model)
    names = model.body_names
    raw = np.asarray(model.body_positions.map(frames)(q.T)).reshape(3, frames, len(names))
    pose = {b: raw[:, :, i] for i, b in enumerate(names)}

    def point(body: str, loc: Sequence[float]) -> np.ndarray:
        x, y, th = pose[body]
        c, s = np.cos(th), np.sin(th)
        return np.stack([x + c * loc[0] - s * loc[1], y + s * loc[0] + c * loc[1]], axis=-1)

    lines: dict[str, np.ndarray] = {}
    torso = r.model.torso_body if r.model.torso_body in pose else None
    trunk = [point("pelvis", (0.0, 0.0))]
    if torso:
        com = next(b.com for b in r.model.bodies if b.name == torso)
        trunk += [point(torso, (0.0, 0.0)), point(torso, (2 * com[0], 2 * com[1]))]
    lines["trunk"] = np.stack(trunk, axis=1)
    for side in ("r", "l"):
        chain = _leg_chain(r.model, side)
        if not chain:
            continue
        pts = [point("pelvis", (0.0, 0.0))] + [point(b, (0.0, 0.0)) for b in chain]
        spheres = [c for c in r.model.contacts if c.body in chain]
        if spheres:
            def bottom(c):
                return point(c.body, c.location[:2]) - np.array([0.0, c.radius])

            distal = [c for c in spheres if c.body == chain[-1]] or spheres
            pts.append(bottom(max(distal, key=lambda c: c.location[0])))
            heel = min(spheres, key=lambda c: (chain.index(c.body), c.location[0]))
            k = chain.index(heel.body)
            foot = [point(heel.body, (0.0, 0.0)), bottom(heel)]
            if k + 1 < len(chain):
                foot.append(point(chain[k + 1], (0.0, 0.0)))
            lines[f"foot_{side}"] = np.stack(foot, axis=1)
        lines[f"leg_{side}"] = np.stack(pts, axis=1)
    grf = {s: _resample(full, full.grf[s], frames) for s in ("r", "l")}
    return lines, np.linspace(0.0, 1.0, frames), grf


def _animate(r: _Run, path: Path) -> None:
    from matplotlib.animation import FuncAnimation, PillowWriter

    full = _full(r.predict)
    frames = max(20, round(full.duration * GIF_FPS) + 1)
    lines, phase, grf = _stick_frames(r, frames)
    bw = r.body_mass * G
    xy = np.concatenate([v.reshape(-1, 2) for v in lines.values()])
    x_lo, x_hi = float(xy[:, 0].min()) - 0.15, float(xy[:, 0].max()) + 0.15
    y_hi = float(xy[:, 1].max()) + 0.1
    fig = _figure(max(4.0, 2.0 * (x_hi - x_lo)), 3.2, layout=None)  # fixed layout: frames draw faster
    ax = fig.add_subplot()
    ax.set_aspect("equal")
    ax.set_xlim(x_lo, x_hi)
    ax.set_ylim(-0.05, y_hi)
    ax.axhline(0.0, color="0.4", lw=1.5)
    ax.set_axis_off()  # tick labels would cost most of each frame's drawing time
    style = {"trunk": ("k", 3), "leg_r": ("C3", 2.5), "foot_r": ("C3", 2.5),
             "leg_l": ("C0", 2.5), "foot_l": ("C0", 2.5)}
    artists = {k: ax.plot([], [], "-o", color=style[k][0], lw=style[k][1], ms=3)[0] for k in lines}
    arrows = {s: ax.plot([], [], "-", color=c, lw=1.5, alpha=0.7)[0] for s, c in (("r", "C3"), ("l", "C0"))}
    title = ax.set_title("")
    label = METHOD_LABELS.get(r.method, r.method)

    def draw(i: int):
        for k, art in artists.items():
            art.set_data(lines[k][i, :, 0], lines[k][i, :, 1])
        for s, art in arrows.items():
            fx, fy, cop = grf[s][i]
            if fy > GRF_ARROW_MIN_N:
                scale = GRF_ARROW_M_PER_BW / bw
                art.set_data([cop, cop + fx * scale], [0.0, fy * scale])
            else:
                art.set_data([], [])
        title.set_text(f"{label} gait (right leg red), {100 * phase[i]:.0f} % of the cycle")
        return [*artists.values(), *arrows.values(), title]

    draw(0)
    fig.tight_layout(pad=0.3)
    anim = FuncAnimation(fig, draw, frames=frames, blit=False)
    anim.save(path, writer=PillowWriter(fps=GIF_FPS), dpi=90)


def _pillow_available() -> bool:
    return importlib.util.find_spec("PIL") is not None


# -- text -------------------------------------------------------------------------------------------
def _fmt(x: Any, digits: int = 4) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    return f"{x:.{digits}g}"


def _duration(seconds: Any) -> str:
    if seconds is None or not math.isfinite(float(seconds)):
        return "–"
    s = float(seconds)
    if s < 120:
        return f"{s:.1f} s"
    if s < 7200:
        return f"{s / 60:.1f} min"
    return f"{s / 3600:.2f} h"


def _markdown(s: dict, files: list[str], notes: list[str]) -> str:
    method = METHOD_LABELS.get(s["method"], s["method"])
    task = s.get("task") or {}
    init, desired, errors = s["init"] or {}, s["desired"] or {}, s["abs_error"] or {}
    out = [f"# {method} report: {Path(s['run_dir']).name}", "",
           f"- model: {s['model_name']}, body mass {s['body_mass']:.2f} kg",
           (f"- task: speed {_fmt(task.get('speed'))} m/s, stride time {_fmt(task.get('stride_time'))} s, "
            f"{task.get('nodes', '–')} nodes ({task.get('scheme', '–')})"),
           f"- outcome: {s['message']}",
           (f"- {s['updates']} {GENERATIONS.get(s['method'], 'updates')}, {s['dc_evaluations']} DC "
            f"evaluations, wall time {_duration(s['wall_time_s'])}"),
           ]
    if s["max_abs_error"] is not None:
        out.append(f"- max |ω − ω_desired| = {s['max_abs_error']:.4g}")
    out += ["", "## Weights", "", "| term | initial | recovered | desired | abs error |", "|---|---|---|---|---|"]
    for n in s["tunable"]:
        out.append(f"| {n} | {_fmt(init.get(n))} | {_fmt(s['weights'].get(n))} | {_fmt(desired.get(n))} "
                   f"| {_fmt(errors.get(n))} |")
    p = s["predict"]
    where = (f"the prediction of update {p['update']}" if p["update"] is not None
             else "the prediction at the recovered weights")
    out += ["", f"## Gait: {where} ({p['status']})", "",
            (f"Against the reference ({s.get('reference_kind', 'reference')}) over the full cycle of the right "
             "leg; RMSE in rad for angles and in body weights for GRF."), "",
            "| | " + " | ".join(f"{QUANTITY_LABELS[k][0]} ({QUANTITY_LABELS[k][2]})" for k in QUANTITIES) + " |",
            "|---" * (len(QUANTITIES) + 1) + "|",
            "| RMSE after IOC | " + " | ".join(_fmt(s["metrics"]["rmse"][k], 3) for k in QUANTITIES) + " |",
            "| r after IOC | " + " | ".join(_fmt(s["metrics"]["pearson_r"][k], 3) for k in QUANTITIES) + " |"]
    if s.get("metrics_before"):
        out.append("| RMSE before IOC | " + " | ".join(_fmt(s["metrics_before"]["rmse"][k], 3) for k in QUANTITIES) + " |")
    out += _measured_markdown(s)
    if not p["success"]:
        notes = [f"the prediction shown did not converge ({p['status']}): its gait is not a valid solution"] + notes
    if notes:
        out += ["", "## Notes", ""] + [f"- {n}" for n in notes]
    out += ["", "## Figures", ""]
    out += [f"![{f}]({f})" for f in files if f.endswith((".png", ".gif"))]
    return "\n".join(out) + "\n"


def _measured_markdown(s: dict) -> list[str]:
    """The Table-4.2-style comparison with the measured gait (nothing without one)."""
    metrics = s.get("measured_metrics")
    if metrics is None:
        return []
    task = s["measured_task"]
    stride = _fmt(task.get("stride_time"), 3)
    if task.get("stride_time_sd") is not None:
        stride += f" ± {_fmt(task['stride_time_sd'], 2)}"
    before, after = metrics["before"] or {}, metrics["after"]
    out = ["", "## Against the measured gait", "",
           f"- measured: speed {_fmt(task.get('speed'), 3)} m/s, stride time {stride} s, "
           f"{task.get('n_cycles', '–')} {'half cycle(s), mirrored' if task.get('cycle_kind') == 'half' else 'cycles'}",
           ("- before: the prediction at the initial weights" if before else
            "- before: – (no prediction at the initial weights in first/predict)"),
           "- after: the prediction shown (the result's gait); RMSE in rad for angles and in body weights for GRF", "",
           "| quantity | RMSE before | RMSE after | r before | r after |", "|---|---|---|---|---|"]
    for k in QUANTITIES:
        out.append(f"| {QUANTITY_LABELS[k][0]} ({QUANTITY_LABELS[k][2]}) "
                   f"| {_fmt(before.get('rmse', {}).get(k), 3)} | {_fmt(after['rmse'][k], 3)} "
                   f"| {_fmt(before.get('pearson_r', {}).get(k), 3)} | {_fmt(after['pearson_r'][k], 3)} |")
    jt = metrics.get("jt_reconstruction")
    if jt:
        out += ["", "The J_t reconstruction (the dynamically consistent gait the IOC tracks) against the measured mean:",
                "", "| | " + " | ".join(QUANTITY_LABELS[k][0] for k in QUANTITIES) + " |", "|---" * (len(QUANTITIES) + 1) + "|",
                "| RMSE | " + " | ".join(_fmt(jt["rmse"][k], 3) for k in QUANTITIES) + " |",
                "| r | " + " | ".join(_fmt(jt["pearson_r"][k], 3) for k in QUANTITIES) + " |"]
    if s.get("emg"):
        out += ["", "EMG against the activation after IOC (scale: display factor of the peak-normalised envelope)",
                "", "| channel | muscle | scale | r |", "|---|---|---|---|"]
        out += [f"| {ch} | {e['muscle']} | {_fmt(e['scale'], 3)} | {_fmt(e['pearson_r'], 3)} |"
                for ch, e in s["emg"].items()]
    return out


# -- public -----------------------------------------------------------------------------------------
def _plot_measured(r: _Run, m: _Measured, summary: dict, out: Path) -> list[str]:
    """The figures of the measured comparison; their file names."""
    _plot_gait_measured(r, m, summary, out / "gait_measured.png")
    _plot_rmse_before_after(summary, out / "rmse_before_after.png")
    files = ["gait_measured.png", "rmse_before_after.png"]
    if m.emg:
        _plot_emg(r, m.emg, out / "emg.png")
        files.append("emg.png")
    return files


def build_report(run_dir: Path | str, out_dir: Path | str | None = None) -> Path:
    """Write the report of the IOC run folder ``run_dir`` into ``out_dir`` (default
    ``run_dir/report``) and return ``out_dir``. See the module docstring for the files.

    Raises GaitiocError when the folder holds no run or no completed update.
    """
    run_dir = Path(run_dir)
    out = Path(out_dir) if out_dir is not None else run_dir / "report"
    r = _load(run_dir)
    out.mkdir(parents=True, exist_ok=True)
    summary = _summary(r)
    measured, notes = _load_measured(r)
    if measured is not None:
        summary |= _measured_summary(measured)
    x_label = {"ga": "generation", "bilevel": "evaluation"}.get(r.method, "update")
    files = []
    _plot_weights(r, out / "weights.png", x_label)
    files.append("weights.png")
    if r.desired:
        _plot_weight_error(r, out / "weight_error.png", x_label)
        files.append("weight_error.png")
    _plot_gait(r, summary, out / "gait.png", measured)
    files.append("gait.png")
    _plot_activations(r, out / "activations.png")
    files.append("activations.png")
    if measured is not None:
        files += _plot_measured(r, measured, summary, out)
    if r.first is None:
        notes.append(f"no gait before IOC: the run has no {'/'.join(FIRST_PREDICT)} (the prediction at the initial "
                     "weights; AR-IOC writes it after its first update)")
    if not _pillow_available():
        notes.append("gait.gif not written: Pillow is not installed")
    elif not np.all(np.isfinite(r.predict.q)):
        notes.append("gait.gif not written: the prediction shown has non-finite coordinates")
    else:
        _animate(r, out / "gait.gif")
        files.append("gait.gif")
    files += [REPORT_JSON, REPORT_MD]
    summary["files"] = files
    summary["notes"] = notes
    write_json(out / REPORT_JSON, _finite_or_none(summary))
    (out / REPORT_MD).write_text(_markdown(summary, files, notes))
    return out


def trial_from_report(report: Mapping[str, Any]) -> dict:
    """The :func:`trials_table` row of a ``report.json`` record."""
    return {k: report.get(k) for k in ("init", "desired", "max_abs_error", "updates", "dc_evaluations",
                                       "wall_time_s")} | {"recovered": report.get("weights")}


def _weights_text(w: Any, order: Optional[Sequence[str]]) -> str:
    if w is None:
        return "–"
    if isinstance(w, Mapping):
        values = [w[n] for n in order if n in w] if order else list(w.values())
    else:
        values = list(w)
    return "(" + ", ".join(_fmt(float(v), 3) for v in values) + ")"


def trials_table(trials: Sequence[Mapping[str, Any]]) -> str:
    """A fixed-width text table of IOC trials in the layout of thesis Table 4.1.

    Each trial has ``init``, ``recovered``, ``desired`` (weight lists, or name → weight mappings,
    listed in the order of the first mapping's names), ``max_abs_error``, ``updates``,
    ``dc_evaluations``, ``wall_time_s`` and optionally ``name`` (default: its 1-based index).
    """
    order = next((list(t[k]) for t in trials for k in ("init", "recovered", "desired")
                  if isinstance(t.get(k), Mapping)), None)
    header = ["Trial", "Initial weights", "IOC solution", "Desired", "max|err|", "Updates", "DC evals",
              "Wall time"]
    rows = [[str(t.get("name", i)), _weights_text(t.get("init"), order), _weights_text(t.get("recovered"), order),
             _weights_text(t.get("desired"), order), _fmt(t.get("max_abs_error"), 3),
             "–" if t.get("updates") is None else str(int(t["updates"])),
             "–" if t.get("dc_evaluations") is None else str(int(t["dc_evaluations"])),
             _duration(t.get("wall_time_s"))] for i, t in enumerate(trials, start=1)]
    widths = [max(len(row[c]) for row in [header] + rows) for c in range(len(header))]
    right = {4, 5, 6, 7}

    def line(cells: list[str]) -> str:
        return "  ".join(c.rjust(w) if i in right else c.ljust(w) for i, (c, w) in enumerate(zip(cells, widths)))

    rule = "-" * len(line(header))
    out = [line(header), rule] + [line(row) for row in rows]
    if order:
        out.append(f"weights: ({', '.join(order)})")
    return "\n".join(out) + "\n"
