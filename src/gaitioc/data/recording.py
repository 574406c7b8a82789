"""What a lab recording holds, independent of its file format: markers, force sets, EMG.

Readers (``trc``, ``c3d``, ``forces``, ``tabular``) return these; preprocessing consumes them.
Everything is SI (metres, newtons, newton-metres, volts, seconds). Positions and forces stay in the
frame they were recorded in until :mod:`gaitioc.data.frames` maps them to the model frame
(x forward, y up, z to the right — OpenSim's convention).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from gaitioc.errors import DataError


def _check_time(time: np.ndarray, what: str) -> np.ndarray:
    time = np.asarray(time, dtype=float)
    if time.ndim != 1 or time.size < 2:
        raise DataError(f"{what}: needs at least two time samples")
    if not np.all(np.isfinite(time)) or np.any(np.diff(time) <= 0):
        raise DataError(f"{what}: time must be finite and strictly increasing")
    return time


@dataclass
class Markers:
    """Marker trajectories: ``xyz`` (n frames, m markers, 3) in metres; NaN where a marker is occluded."""

    time: np.ndarray
    labels: list[str]
    xyz: np.ndarray
    source: str = ""

    def __post_init__(self) -> None:
        self.time = _check_time(self.time, self.source or "markers")
        self.labels = [str(s) for s in self.labels]
        self.xyz = np.asarray(self.xyz, dtype=float)
        if self.xyz.shape != (self.time.size, len(self.labels), 3):
            raise DataError(f"{self.source or 'markers'}: positions have shape {self.xyz.shape}, expected "
                            f"({self.time.size}, {len(self.labels)}, 3)")
        if len(set(self.labels)) != len(self.labels):
            raise DataError(f"{self.source or 'markers'}: duplicate marker labels")

    @property
    def rate(self) -> float:
        """Sampling rate (Hz), from the median frame interval."""
        return float(1.0 / np.median(np.diff(self.time)))

    def __contains__(self, label: str) -> bool:
        return label in self.labels

    def __getitem__(self, label: str) -> np.ndarray:
        """The (n, 3) trajectory of one marker."""
        try:
            return self.xyz[:, self.labels.index(label), :]
        except ValueError:
            raise DataError(f"{self.source or 'markers'}: no marker '{label}'") from None


@dataclass
class ForceSet:
    """One force plate, treadmill belt, or a force already assigned to a foot (``side`` 'r'/'l').

    ``force`` (n, 3) N acting on the body, ``cop`` (n, 3) m centre of pressure, ``moment`` (n, 3)
    N·m free moment about the COP (or None).
    """

    name: str
    force: np.ndarray
    cop: np.ndarray
    moment: Optional[np.ndarray] = None
    side: Optional[str] = None


@dataclass
class Forces:
    """Ground reaction forces of all force sets, sampled together at ``time``."""

    time: np.ndarray
    sets: list[ForceSet]
    source: str = ""

    def __post_init__(self) -> None:
        self.time = _check_time(self.time, self.source or "forces")
        if not self.sets:
            raise DataError(f"{self.source or 'forces'}: no force sets")
        for s in self.sets:
            s.force = np.asarray(s.force, dtype=float)
            s.cop = np.asarray(s.cop, dtype=float)
            for what, v in (("force", s.force), ("cop", s.cop), ("moment", s.moment)):
                if v is not None and np.shape(v) != (self.time.size, 3):
                    raise DataError(f"{self.source or 'forces'}: force set '{s.name}' {what} has shape "
                                    f"{np.shape(v)}, expected ({self.time.size}, 3)")
            if s.side not in (None, "r", "l"):
                raise DataError(f"{self.source or 'forces'}: force set '{s.name}' side must be 'r' or 'l'")

    @property
    def rate(self) -> float:
        return float(1.0 / np.median(np.diff(self.time)))


@dataclass
class EMG:
    """Raw (or processed) EMG: ``data`` (n, channels) in volts, one column per ``labels`` entry."""

    time: np.ndarray
    labels: list[str]
    data: np.ndarray
    source: str = ""
    muscles: dict[str, str] = field(default_factory=dict)  # channel label -> model muscle name

    def __post_init__(self) -> None:
        self.time = _check_time(self.time, self.source or "EMG")
        self.labels = [str(s) for s in self.labels]
        self.data = np.asarray(self.data, dtype=float)
        if self.data.shape != (self.time.size, len(self.labels)):
            raise DataError(f"{self.source or 'EMG'}: data has shape {self.data.shape}, expected "
                            f"({self.time.size}, {len(self.labels)})")

    @property
    def rate(self) -> float:
        return float(1.0 / np.median(np.diff(self.time)))
