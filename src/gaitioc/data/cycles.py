"""Gait cycles, time normalisation, cycle averages and walking speed (thesis Ch. 4.3.4, Fig. 4.9).

A gait cycle runs from one heel strike to the next of the same foot. Cycles whose duration is
more than ``max_deviation`` (20 %) away from the median are rejected — a stumble, a turn, or a
missed heel strike merging two strides. Each cycle is resampled to 0–100 % (101 points) by linear
interpolation: at 100 Hz its error (h²|f''|/8) is about 0.1 % of the range of a gait curve, it
keeps NaN stretches (COP in swing) local and never overshoots.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from scipy.signal import savgol_filter

from gaitioc.data.filters import _runs, window_length
from gaitioc.data.recording import _check_time
from gaitioc.errors import DataError

__all__ = ["GaitCycles", "gait_cycles", "normalise_cycle", "CycleAverage", "average_cycles",
           "treadmill_speed", "overground_speed"]

_FOOT = {"r": "right", "l": "left"}


class GaitCycles(list):
    """The accepted cycles, a list of (t0, t1) in s; ``rejected`` holds the others and
    ``median_duration`` the median stride time (s) they were judged by."""

    def __init__(self, accepted, rejected, median_duration: float):
        super().__init__(accepted)
        self.rejected = list(rejected)
        self.median_duration = float(median_duration)


def _no_cycle(count: int, foot: str, detail: str) -> DataError:
    return DataError(f"no full gait cycle: found {count} heel strike(s) of the "
                     f"{_FOOT.get(foot, foot)} foot {detail}")


def gait_cycles(heel_strike_times: Sequence[float], t_start: float, t_end: float,
                max_deviation: float = 0.2, foot: str = "r") -> GaitCycles:
    """Cycles between consecutive heel strikes of one foot within [t_start, t_end] (s).

    Cycles whose duration differs from the median by more than ``max_deviation`` (fraction) are
    moved to ``.rejected``. ``foot`` ('r'/'l') only names the foot in error messages.
    """
    hs = np.sort(np.asarray(heel_strike_times, dtype=float).ravel())
    if not np.all(np.isfinite(hs)):
        raise DataError("heel strike times must be finite")
    if not t_end > t_start:
        raise DataError(f"gait cycles: t_end ({t_end} s) must be after t_start ({t_start} s)")
    hs = hs[(hs >= t_start) & (hs <= t_end)]
    span = f"between t = {t_start:.3f} s and {t_end:.3f} s"
    if hs.size < 2:
        raise _no_cycle(hs.size, foot, f"{span} (two are needed)")
    pairs = list(zip(hs[:-1].tolist(), hs[1:].tolist()))
    durations = np.diff(hs)
    median = float(np.median(durations))
    ok = np.abs(durations - median) <= max_deviation * median
    if not ok.any():
        raise _no_cycle(hs.size, foot, f"{span} with a stride time within {max_deviation:.0%} "
                                       f"of the median ({median:.3f} s)")
    return GaitCycles([p for p, k in zip(pairs, ok) if k], [p for p, k in zip(pairs, ok) if not k],
                      median)


def _check_values(time: np.ndarray, values) -> np.ndarray:
    values = np.asarray(values, dtype=float)
    if values.ndim not in (1, 2) or values.shape[0] != time.size:
        raise DataError(f"values have shape {values.shape}, expected ({time.size},) or "
                        f"({time.size}, k) like time")
    return values


def _resample(time: np.ndarray, values: np.ndarray, t0: float, t1: float, points: int) -> np.ndarray:
    if not (time[0] <= t0 < t1 <= time[-1]):
        raise DataError(f"cycle {t0:.3f}–{t1:.3f} s is not within the data "
                        f"({time[0]:.3f}–{time[-1]:.3f} s)")
    at = np.linspace(t0, t1, points)
    if values.ndim == 1:
        return np.interp(at, time, values)
    return np.column_stack([np.interp(at, time, values[:, j]) for j in range(values.shape[1])])


def normalise_cycle(time, values, t0: float, t1: float, points: int = 101) -> np.ndarray:
    """``values`` ((n,) or (n, k)) of the cycle [t0, t1] resampled at ``points`` from 0 to 100 %."""
    time = _check_time(time, "cycle data")
    return _resample(time, _check_values(time, values), t0, t1, points)


@dataclass
class CycleAverage:
    """Mean and sample standard deviation over cycles at ``percent`` of the gait cycle; NaN-aware
    (a point is averaged over the cycles where it is finite)."""

    percent: np.ndarray
    mean: np.ndarray
    sd: np.ndarray
    n_cycles: int
    stride_time_mean: float
    stride_time_sd: float


def average_cycles(time, values, cycles: Sequence[tuple[float, float]],
                   points: int = 101) -> CycleAverage:
    """Average ``values`` over the ``cycles`` after normalising each to 0–100 %."""
    time = _check_time(time, "cycle data")
    values = _check_values(time, values)
    if len(cycles) == 0:
        raise DataError("no full gait cycle to average")
    stack = np.stack([_resample(time, values, t0, t1, points) for t0, t1 in cycles])
    strides = np.array([t1 - t0 for t0, t1 in cycles], dtype=float)
    ddof = 1 if len(cycles) > 1 else 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN points stay NaN
        mean = np.nanmean(stack, axis=0)
        sd = np.nanstd(stack, axis=0, ddof=ddof)
    return CycleAverage(np.linspace(0.0, 100.0, points), mean, sd, len(cycles),
                        float(strides.mean()), float(strides.std(ddof=ddof)))


def treadmill_speed(time, foot_xyz, stance_mask, window_s: float = 0.1,
                    trim: float = 0.25) -> float:
    """Belt speed (m/s): median of −dx/dt of a foot marker over mid-stance.

    The velocity is a Savitzky–Golay derivative (cubic, ``window_s`` ≈ 10 Hz). Mid-stance is each
    stance stretch of ``stance_mask`` without its first and last ``trim`` fraction, where the foot
    rolls on or off and does not move with the belt.
    """
    time = _check_time(time, "foot trajectory")
    xyz = np.asarray(foot_xyz, dtype=float)
    x = xyz[:, 0] if xyz.ndim == 2 else xyz
    stance = np.asarray(stance_mask, dtype=bool)
    if x.shape != time.shape or stance.shape != time.shape:
        raise DataError(f"treadmill speed: foot trajectory {xyz.shape} and stance mask "
                        f"{stance.shape} must have {time.size} samples like time")
    rate = 1.0 / float(np.median(np.diff(time)))
    n = window_length(window_s, rate)
    if x.size < n or not np.all(np.isfinite(x)):
        raise DataError("treadmill speed: the foot trajectory must be finite and longer than "
                        f"{window_s} s (fill its gaps first)")
    velocity = savgol_filter(x, n, 3, deriv=1, delta=1.0 / rate)
    mid = np.zeros_like(stance)
    for a, b in _runs(stance):
        cut = int(round(trim * (b - a)))
        mid[a + cut:b - cut] = True
    if not mid.any():
        raise DataError("treadmill speed: no stance samples in the stance mask")
    return float(np.median(-velocity[mid]))


def overground_speed(time, pelvis_x, cycles: Sequence[tuple[float, float]]) -> float:
    """Walking speed (m/s): forward pelvis progression over the cycles / their total duration."""
    time = _check_time(time, "pelvis trajectory")
    x = _check_values(time, pelvis_x)
    if x.ndim != 1 or not np.all(np.isfinite(x)):
        raise DataError("overground speed: pelvis x must be a finite (n,) array")
    if len(cycles) == 0:
        raise DataError("no full gait cycle to compute the walking speed over")
    t0 = np.array([c[0] for c in cycles], dtype=float)
    t1 = np.array([c[1] for c in cycles], dtype=float)
    if t0.min() < time[0] or t1.max() > time[-1]:
        raise DataError("overground speed: the cycles reach beyond the pelvis trajectory")
    progression = np.interp(t1, time, x) - np.interp(t0, time, x)
    return float(progression.sum() / (t1 - t0).sum())
