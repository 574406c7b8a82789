"""What to walk and how to discretise it: the :class:`GaitTask` and the :class:`Transcription`.

The task says what (average speed, stride time or a free final time, bounds); the transcription
says how (mesh intervals, collocation scheme) — the same task can be solved on any mesh, as rockit
separates an ``Ocp`` from its ``method``. Solver options are passed to the problem separately.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Optional

import numpy as np

from gaitioc.errors import GaitiocError
from gaitioc.model.bounds import coordinate_bounds

#: Default bound of |q̈| (rad/s², m/s²) of every coordinate.
DEFAULT_MAX_ACCELERATION = 500.0


@dataclass
class GaitTask:
    """What to walk: average ``speed`` (m/s) over half a gait cycle of ``stride_time``/2 seconds.

    ``stride_time=None`` leaves the final time free within ``half_cycle_bounds`` (Ch. 5).
    ``bounds`` overrides the Ch. 4.2.1 coordinate bounds (rad or m by coordinate name, see
    :mod:`gaitioc.model.bounds`); ``min_activation`` is the lower bound of activations and
    excitations; ``max_acceleration`` bounds |q̈| of every coordinate (rad/s² or m/s²). Moco's explicit
    dynamics has no such bound. A wider bound admits lower-effort optima whose q̈ alternates between
    neighbouring points at the foot–ground contact (trapezoidal ringing that forward simulation does not
    reproduce); the default keeps them out (docs/benchmarks.md, issue 15).
    """

    speed: float
    stride_time: Optional[float] = 1.0
    half_cycle_bounds: tuple[float, float] = (0.3, 0.8)
    min_activation: float = 0.01
    bounds: dict[str, tuple[float, float]] = field(default_factory=dict)
    max_acceleration: float = DEFAULT_MAX_ACCELERATION

    def validate(self) -> "GaitTask":
        if not (np.isfinite(self.speed) and 0.0 < self.speed < 10.0):
            raise GaitiocError(f"speed must be in (0, 10) m/s, got {self.speed}")
        if self.stride_time is not None and not (np.isfinite(self.stride_time) and 0.2 < self.stride_time < 4.0):
            raise GaitiocError(f"stride time must be in (0.2, 4) s, got {self.stride_time}")
        lo, hi = self.half_cycle_bounds
        if not 0.0 < lo < hi:
            raise GaitiocError(f"half_cycle_bounds must be increasing and positive, got {self.half_cycle_bounds}")
        if not 0.0 <= self.min_activation < 1.0:
            raise GaitiocError("min_activation must be in [0, 1)")
        if not (np.isfinite(self.max_acceleration) and self.max_acceleration > 0.0):
            raise GaitiocError(f"max_acceleration must be a positive number of rad/s², got {self.max_acceleration}")
        for name, (blo, bhi) in self.bounds.items():
            if not blo < bhi:
                raise GaitiocError(f"bounds of '{name}' must be increasing, got ({blo}, {bhi})")
        return self

    @property
    def half_cycle_time(self) -> Optional[float]:
        return None if self.stride_time is None else 0.5 * self.stride_time

    def coordinate_bounds(self, desc) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) of every coordinate of ``desc``: the Ch. 4.2.1 table, then ``bounds``."""
        return coordinate_bounds(desc, self.bounds)

    def to_dict(self) -> dict:
        """Plain data; ``max_acceleration`` only where it differs from its default, so that run folders
        written before it existed keep their fingerprint (``--resume``) and read back the same."""
        out = asdict(self)
        if out["max_acceleration"] == DEFAULT_MAX_ACCELERATION:
            del out["max_acceleration"]
        return out


SCHEMES = ("trapezoidal", "hermite-simpson")


@dataclass(frozen=True)
class Transcription:
    """How the half cycle is discretised: ``nodes`` mesh intervals (Moco's ``num_mesh_intervals``;
    15 in Ch. 4.2.1, 50 in Ch. 5) with the ``scheme`` ``trapezoidal`` or ``hermite-simpson``."""

    nodes: int = 15
    scheme: str = "trapezoidal"

    def __post_init__(self) -> None:
        if isinstance(self.nodes, bool) or not isinstance(self.nodes, (int, np.integer)) or not 2 <= self.nodes <= 1000:
            raise GaitiocError(f"nodes must be an integer between 2 and 1000, got {self.nodes!r}")
        if self.scheme not in SCHEMES:
            raise GaitiocError(f"scheme must be 'trapezoidal' or 'hermite-simpson', got '{self.scheme}'")
        object.__setattr__(self, "nodes", int(self.nodes))

    @property
    def n_points(self) -> int:
        return self.nodes + 1 if self.scheme == "trapezoidal" else 2 * self.nodes + 1

    def fractions(self) -> np.ndarray:
        """Times of the collocation points as fractions of the half cycle (mesh and midpoints)."""
        return np.linspace(0.0, 1.0, self.n_points)

    def quadrature(self) -> np.ndarray:
        """Weights w with ∫f dt ≈ T Σ_k w_k f(t_k) over the points."""
        P = self.n_points
        if self.scheme == "trapezoidal":
            w = np.full(P, 1.0)
            w[0] = w[-1] = 0.5
        else:
            w = np.zeros(P)
            for k in range(0, P - 1, 2):
                w[k] += 1 / 6
                w[k + 1] += 4 / 6
                w[k + 2] += 1 / 6
        return w / self.nodes

    def to_dict(self) -> dict:
        return asdict(self)
