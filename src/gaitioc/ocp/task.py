"""The walking task of a collocation problem: speed, stride time, mesh and bounds (thesis Ch. 4.2.1)."""
from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Optional

from gaitioc.errors import GaitiocError

#: Joint bounds of Ch. 4.2.1, degrees (by coordinate name without side suffix).
DEFAULT_BOUNDS_DEG = {
    "hip_flexion": (-15.0, 60.0),
    "knee_angle": (-70.0, 5.0),
    "ankle_angle": (-15.0, 25.0),
    "mtp_angle": (-30.0, 45.0),
    "pelvis_tilt": (-20.0, 20.0),
    "lumbar_extension": (-30.0, 30.0),
}
#: Pelvis translation bounds of Ch. 4.2.1, m.
DEFAULT_BOUNDS_M = {"pelvis_tx": (0.0, 1.0), "pelvis_ty": (0.75, 1.25)}


@dataclass
class GaitTask:
    """What to walk: average ``speed`` (m/s) over half a gait cycle of ``stride_time``/2 seconds.

    ``stride_time=None`` leaves the final time free within ``half_cycle_bounds`` (Ch. 5).
    ``nodes`` is the number of mesh intervals (as Moco's ``num_mesh_intervals``; 15 in Ch. 4.2.1,
    50 in Ch. 5). ``scheme``: ``trapezoidal`` or ``hermite-simpson``. ``bounds`` overrides the
    default joint bounds (rad or m by coordinate name); ``min_activation`` is the lower bound of
    activations and excitations.
    """

    speed: float
    stride_time: Optional[float] = 1.0
    nodes: int = 15
    scheme: str = "trapezoidal"
    half_cycle_bounds: tuple[float, float] = (0.3, 0.8)
    min_activation: float = 0.01
    bounds: dict[str, tuple[float, float]] = field(default_factory=dict)

    def validate(self) -> "GaitTask":
        if not (0.0 < self.speed < 10.0):
            raise GaitiocError(f"speed must be in (0, 10) m/s, got {self.speed}")
        if self.stride_time is not None and not (0.2 < self.stride_time < 4.0):
            raise GaitiocError(f"stride time must be in (0.2, 4) s, got {self.stride_time}")
        if not (2 <= self.nodes <= 1000):
            raise GaitiocError(f"nodes must be between 2 and 1000, got {self.nodes}")
        if self.scheme not in ("trapezoidal", "hermite-simpson"):
            raise GaitiocError(f"scheme must be 'trapezoidal' or 'hermite-simpson', got '{self.scheme}'")
        if not 0.0 <= self.min_activation < 1.0:
            raise GaitiocError("min_activation must be in [0, 1)")
        return self

    @property
    def half_cycle_time(self) -> Optional[float]:
        return None if self.stride_time is None else 0.5 * self.stride_time

    def to_dict(self) -> dict:
        return asdict(self)
