"""The outcome of an IOC fit, as every method reports it (and as ``result.json`` stores it)."""
from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Optional

from gaitioc.ocp.solution import Solution


@dataclass
class IOCResult:
    """``weights``: the recovered tunable weights; ``converged``: the method's own test passed
    (see each method); ``message`` says what happened in words, ``notes`` anything a reader must
    know about the result (e.g. weights resting on bounds); ``nodes``: the mesh intervals the inner
    problems used; ``predict``: the gait of ``weights`` (``result/predict`` in a run folder)."""

    method: str
    weights: dict[str, float]
    converged: bool
    updates: int
    dc_evaluations: int
    wall_time_s: float
    message: str
    final_weights: Optional[dict[str, float]] = None  # AR-IOC: the last iterate (``weights`` is the mean)
    notes: list[str] = field(default_factory=list)
    nodes: Optional[int] = None  # mesh intervals of the inner problems
    result_predict_dc: int = 0  # DC evaluations of the prediction at the recovered weights (in ``dc_evaluations``)
    predict: Optional[Solution] = None
    track: Optional[Solution] = None

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name not in ("predict", "track")}
