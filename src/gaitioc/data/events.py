"""Gait events from the vertical ground reaction force of one foot (thesis Ch. 4.3.4).

A foot is in stance while its (already smoothed) vertical force exceeds a threshold, 50 N as in
the thesis: well above plate noise, typically reached within ~10 ms of initial contact. The contact mask is
cleaned in two steps before events are read off it:

1. stretches above the threshold shorter than ``min_stance_s`` (spikes, a touch of the plate
   edge) are dropped;
2. stretches below it shorter than ``min_swing_s`` inside stance (a dip towards the threshold)
   are filled.

A heel strike is then an upward crossing that starts a stance of at least ``min_stance_s`` after
at least ``min_swing_s`` below the threshold; a toe-off the mirror image. Where the record starts
or ends, only the recorded part of a stance or swing counts towards these minimums. Event times
are interpolated linearly between the two samples around the crossing.
"""
from __future__ import annotations

import numpy as np

from gaitioc.data.filters import _runs
from gaitioc.data.recording import _check_time
from gaitioc.errors import DataError

__all__ = ["contact_mask", "heel_strikes", "toe_offs"]


def _check(time, vertical_force) -> tuple[np.ndarray, np.ndarray]:
    time = _check_time(time, "vertical force")
    force = np.asarray(vertical_force, dtype=float)
    if force.shape != time.shape:
        raise DataError(f"vertical force has shape {force.shape}, expected ({time.size},) like time")
    bad = ~np.isfinite(force)
    if bad.any():
        raise DataError(f"vertical force is not finite at t = {time[np.argmax(bad)]:.3f} s "
                        f"({int(bad.sum())} samples); fill or trim it before event detection")
    return time, force


def _samples(seconds: float, dt: float) -> int:
    return int(np.ceil(seconds / dt - 1e-9))


def _set_short_runs(mask: np.ndarray, value: bool, min_samples: int) -> np.ndarray:
    """Flip runs of ``value`` shorter than ``min_samples``; for False (swing) only interior runs,
    as the record may have cut those touching an end."""
    out = mask.copy()
    for a, b in _runs(mask == value):
        if b - a < min_samples and (value or (a > 0 and b < mask.size)):
            out[a:b] = not value
    return out


def contact_mask(time, vertical_force, threshold: float = 50.0, min_stance_s: float = 0.15,
                 min_swing_s: float = 0.1) -> np.ndarray:
    """Boolean stance mask: force above ``threshold``, blips dropped and dips filled."""
    time, force = _check(time, vertical_force)
    dt = float(np.median(np.diff(time)))
    mask = force > threshold
    mask = _set_short_runs(mask, True, _samples(min_stance_s, dt))
    return _set_short_runs(mask, False, _samples(min_swing_s, dt))


def _crossing(time: np.ndarray, force: np.ndarray, k: int, threshold: float) -> float:
    """Time where the force passes ``threshold`` between samples k-1 and k."""
    f0, f1 = force[k - 1], force[k]
    frac = 0.0 if f1 == f0 else np.clip((threshold - f0) / (f1 - f0), 0.0, 1.0)
    return float(time[k - 1] + frac * (time[k] - time[k - 1]))


def _events(time, vertical_force, threshold, min_stance_s, min_swing_s, upward) -> np.ndarray:
    time, force = _check(time, vertical_force)
    mask = contact_mask(time, force, threshold, min_stance_s, min_swing_s)
    dt = float(np.median(np.diff(time)))
    need_stance, need_swing = _samples(min_stance_s, dt), _samples(min_swing_s, dt)
    swings = _runs(~mask)
    swing_ending = {b: b - a for a, b in swings}
    swing_starting = {a: b - a for a, b in swings}
    events = []
    for a, b in _runs(mask):
        swing = swing_ending.get(a, 0) if upward else swing_starting.get(b, 0)
        if b - a >= need_stance and swing >= need_swing:
            events.append(_crossing(time, force, a if upward else b, threshold))
    return np.asarray(events, dtype=float)


def heel_strikes(time, vertical_force, threshold: float = 50.0, min_stance_s: float = 0.15,
                 min_swing_s: float = 0.1) -> np.ndarray:
    """Heel-strike times (s): upward threshold crossings of the smoothed vertical force (N)."""
    return _events(time, vertical_force, threshold, min_stance_s, min_swing_s, upward=True)


def toe_offs(time, vertical_force, threshold: float = 50.0, min_stance_s: float = 0.15,
             min_swing_s: float = 0.1) -> np.ndarray:
    """Toe-off times (s): downward threshold crossings of the smoothed vertical force (N)."""
    return _events(time, vertical_force, threshold, min_stance_s, min_swing_s, upward=False)
