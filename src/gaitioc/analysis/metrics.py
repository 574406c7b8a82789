"""Gait metrics of Tables 4.2 and 4.4: RMSE and Pearson r of joint angles and GRF, eq. 4.12.

A simulated gait is compared with a reference over one full gait cycle of the right leg, both
rebuilt from their half cycles when needed and resampled to 101 points of normalised time (so a
15-node solution and a 100-sample lab average compare directly). Joint angles in radians, GRF as a
body-weight ratio (GRF [N] / body weight [N]), as the thesis reports them.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from gaitioc.ocp.terms import G

#: Quantity → (kind, name): a coordinate of the right leg or a component of the right foot's GRF.
QUANTITIES = {"hip": ("q", "hip_flexion_r"), "knee": ("q", "knee_angle_r"), "ankle": ("q", "ankle_angle_r"),
              "grf_x": ("grf", 0), "grf_y": ("grf", 1)}
SAMPLES = 101


@dataclass
class GaitMetrics:
    """``rmse`` (rad; GRF in body weights) and ``pearson_r`` by quantity (hip, knee, ankle, grf_x, grf_y)."""

    rmse: dict[str, float]
    pearson_r: dict[str, float]

    @property
    def fitness(self) -> float:
        """Sum of the five RMSEs: the GA's fitness (Ch. 4.3.3)."""
        return float(sum(self.rmse.values()))

    def to_dict(self) -> dict:
        return asdict(self) | {"fitness": self.fitness}


def _full(sol):
    return sol if sol.task.get("cycle") == "full" else sol.full_cycle()


def cycle_curves(sol, body_weight: float) -> dict[str, np.ndarray]:
    """The five quantities of ``sol`` over one full cycle at ``SAMPLES`` points of normalised time."""
    full = _full(sol)
    s = (full.time - full.time[0]) / (full.time[-1] - full.time[0])
    grid = np.linspace(0.0, 1.0, SAMPLES)
    out = {}
    for key, (kind, name) in QUANTITIES.items():
        if kind == "q":
            y = full.q[:, full.coordinate_names.index(name)]
        else:
            y = full.grf["r"][:, name] / body_weight
        out[key] = np.interp(grid, s, y)
    return out


def _pearson(a: np.ndarray, b: np.ndarray) -> float:
    if np.std(a) == 0 or np.std(b) == 0:
        return float("nan")
    return float(np.corrcoef(a, b)[0, 1])


def gait_metrics(sol, reference, mass: float) -> GaitMetrics:
    """RMSE and Pearson r of ``sol`` against ``reference`` (both Solutions) for a subject of ``mass`` kg."""
    bw = mass * G
    a, b = cycle_curves(sol, bw), cycle_curves(reference, bw)
    rmse = {k: float(np.sqrt(np.mean((a[k] - b[k]) ** 2))) for k in QUANTITIES}
    r = {k: _pearson(a[k], b[k]) for k in QUANTITIES}
    return GaitMetrics(rmse, r)


def dimensionless_speed(speed: float, leg_length: float) -> float:
    """v̂ = v / √(l_leg g) (eq. 4.12)."""
    return float(speed / np.sqrt(leg_length * G))


def dimensionless_stride_time(stride_time: float, leg_length: float) -> float:
    """t̂_s = t_s / √(l_leg / g) (eq. 4.12)."""
    return float(stride_time / np.sqrt(leg_length / G))
