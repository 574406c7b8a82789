"""Map a recording from its lab frame to the model frame: x forward, y up, z to the right.

Conventions:

* The model frame is OpenSim's ground frame for gait: x in the walking direction, y up, z to the
  subject's right, right-handed (z = x × y). Lab frames are assumed right-handed too, so the map
  is a proper rotation ``R`` (det +1) with ``model = R @ lab``; its rows are the lab-frame unit
  vectors of forward, up and right (= forward × up).
* Axis names: ``"x"``, ``"+y"``, ``"-z"``... (a bare name means its positive direction); the
  vertical names the lab axis that points *up*, the forward the one the subject walks along.
* ``vertical="auto"``: the unsigned axis is the one on which the summed ground reaction force has
  the largest mean magnitude (without forces: the largest mean per-frame spread of the markers,
  head to feet). Its sign puts the foot markers below the rest of the markers; without foot
  markers it makes the mean vertical force positive (upward on the body).
* ``forward="auto"``: the mean heel→toe direction of the feet (``foot_pairs`` of (heel, toe)
  labels, by default common names such as ``R.Heel``/``R.Toe.Tip``, ``RHEE``/``RTOE``), projected
  on the horizontal plane and snapped to the nearest ± horizontal lab axis. The angle it was
  snapped by is reported as ``forward_deviation_deg``.
* Forces are forces *on the body*: if the mean vertical force (after the up direction is fixed)
  is negative, the file holds the force on the plate; force and moment of every set are negated
  (``force_sign_flipped`` in the info). With automatic vertical and no foot markers this check
  cannot fire, since the sign was taken from the forces.

:func:`to_model_frame` returns the rotated markers and forces and an ``info`` dict (plain JSON
values) that :func:`apply_frame` reuses, e.g. for the static trial of the same session.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Optional, Sequence, Union

import numpy as np

from gaitioc.data.recording import Forces, ForceSet, Markers
from gaitioc.errors import DataError

__all__ = ["LabFrame", "rotation", "detect_frame", "to_model_frame", "apply_frame", "DEFAULT_FOOT_PAIRS"]

DEFAULT_FOOT_PAIRS: tuple[tuple[str, str], ...] = tuple(
    (heel.format(s=s), toe.format(s=s)) for s in ("R", "L") for heel, toe in (
        ("{s}.Heel", "{s}.Toe.Tip"), ("{s}.Heel", "{s}.Toe"), ("{s}HEE", "{s}TOE"), ("{s}Heel", "{s}Toe"),
        ("{s}_Heel", "{s}_Toe"), ("{s}_HEE", "{s}_TOE"), ("{s}CAL", "{s}TOE"), ("{s}HEEL", "{s}TOE")))
_AXES = {"x": 0, "y": 1, "z": 2}


def _axis(spec: str, what: str) -> np.ndarray:
    """Unit vector of an axis name such as ``"y"``, ``"+x"``, ``"-z"``."""
    name = str(spec).strip().lower()
    sign = -1.0 if name.startswith("-") else 1.0
    name = name.lstrip("+-")
    if name not in _AXES:
        raise DataError(f"unknown {what} axis '{spec}' (use auto, x, y, z, +x, -x, +y, -y, +z or -z)")
    v = np.zeros(3)
    v[_AXES[name]] = sign
    return v


def _name(v: np.ndarray) -> str:
    k = int(np.argmax(np.abs(v)))
    return ("+" if v[k] > 0 else "-") + "xyz"[k]


@dataclass(frozen=True)
class LabFrame:
    """Which lab axis points up and which one the subject walks along (``"auto"``: detect it)."""

    vertical: str = "auto"
    forward: str = "auto"

    def __post_init__(self) -> None:
        up = None if self.vertical == "auto" else _axis(self.vertical, "vertical")
        fwd = None if self.forward == "auto" else _axis(self.forward, "forward")
        if up is not None and fwd is not None and abs(np.dot(up, fwd)) > 0:
            raise DataError(f"vertical '{self.vertical}' and forward '{self.forward}' are the same lab axis")

    @property
    def resolved(self) -> bool:
        return self.vertical != "auto" and self.forward != "auto"


def _summed_force(forces: Forces) -> np.ndarray:
    return np.sum([s.force for s in forces.sets], axis=0)


def _foot_pairs(markers: Markers, foot_pairs: Optional[Sequence[tuple[str, str]]]) -> list[tuple[str, str]]:
    """The (heel, toe) pairs present in ``markers`` (labels matched case-insensitively)."""
    by_lower = {label.lower(): label for label in markers.labels}
    pairs = []
    for heel, toe in (foot_pairs if foot_pairs is not None else DEFAULT_FOOT_PAIRS):
        if heel.lower() in by_lower and toe.lower() in by_lower:
            pair = (by_lower[heel.lower()], by_lower[toe.lower()])
            if pair not in pairs:
                pairs.append(pair)
    if foot_pairs is not None and not pairs:
        raise DataError(f"{markers.source or 'markers'}: none of the foot marker pairs {list(foot_pairs)} is present")
    return pairs


def _vertical_axis(markers: Markers, forces: Optional[Forces]) -> tuple[int, str]:
    if forces is not None:
        return int(np.argmax(np.mean(np.abs(_summed_force(forces)), axis=0))), "forces"
    spread = np.nanmax(markers.xyz, axis=1) - np.nanmin(markers.xyz, axis=1)
    if not np.any(np.isfinite(spread)):
        raise DataError(f"{markers.source or 'markers'}: no frame with a visible marker to find the vertical axis")
    return int(np.argmax(np.nanmean(spread, axis=0))), "markers"


def _vertical_sign(k: int, markers: Markers, forces: Optional[Forces], pairs) -> tuple[float, str]:
    """+1 if lab axis ``k`` points up: feet below the other markers, else upward mean force."""
    feet = sorted({label for pair in pairs for label in pair})
    if feet:
        idx = [markers.labels.index(label) for label in feet]
        height = np.nanmean(markers.xyz[:, :, k]) - np.nanmean(markers.xyz[:, idx, k])
        if np.isfinite(height) and abs(height) > 0.05:
            return (1.0 if height > 0 else -1.0), "foot markers"
    if forces is not None:
        return (1.0 if np.mean(_summed_force(forces)[:, k]) >= 0 else -1.0), "force direction"
    return 1.0, "assumed"


def _forward_axis(markers: Markers, up: np.ndarray, pairs) -> tuple[np.ndarray, float]:
    if not pairs:
        raise DataError(f"{markers.source or 'markers'}: no heel/toe markers to detect the walking direction "
                        f"(give forward='+x'... or foot_pairs=[(heel, toe), ...])")
    d = np.concatenate([markers[toe] - markers[heel] for heel, toe in pairs])
    d = d - np.outer(d @ up, up)
    mean = np.nanmean(d, axis=0)
    if not np.all(np.isfinite(mean)) or np.linalg.norm(mean) < 1e-3:
        raise DataError(f"{markers.source or 'markers'}: heel->toe directions average to nothing; "
                        "give the forward axis")
    candidates = [k for k in range(3) if up[k] == 0]
    k = max(candidates, key=lambda j: abs(mean[j]))
    fwd = np.zeros(3)
    fwd[k] = np.sign(mean[k])
    deviation = float(np.degrees(np.arccos(np.clip(np.dot(mean, fwd) / np.linalg.norm(mean), -1, 1))))
    return fwd, deviation


def detect_frame(markers: Markers, forces: Optional[Forces] = None, frame: LabFrame = LabFrame(),
                 foot_pairs: Optional[Sequence[tuple[str, str]]] = None) -> tuple[LabFrame, dict]:
    """Resolve the ``auto`` axes of ``frame`` from the recording; returns the explicit frame and how."""
    pairs = _foot_pairs(markers, foot_pairs)
    how: dict = {}
    if frame.vertical == "auto":
        k, how["vertical_from"] = _vertical_axis(markers, forces)
        sign, how["vertical_sign_from"] = _vertical_sign(k, markers, forces, pairs)
        up = np.zeros(3)
        up[k] = sign
    else:
        up, how["vertical_from"] = _axis(frame.vertical, "vertical"), "given"
    if frame.forward == "auto":
        fwd, how["forward_deviation_deg"] = _forward_axis(markers, up, pairs)
        how["forward_from"] = "heel->toe " + ", ".join(f"{h}->{t}" for h, t in pairs)
    else:
        fwd, how["forward_from"] = _axis(frame.forward, "forward"), "given"
    if abs(np.dot(up, fwd)) > 0:
        raise DataError(f"vertical {_name(up)} and forward {_name(fwd)} are the same lab axis")
    return LabFrame(vertical=_name(up), forward=_name(fwd)), how


def rotation(frame: LabFrame, markers: Optional[Markers] = None, forces: Optional[Forces] = None,
             foot_pairs: Optional[Sequence[tuple[str, str]]] = None) -> np.ndarray:
    """The rotation ``R`` (3, 3) with ``model = R @ lab``; ``auto`` axes need ``markers``."""
    if not frame.resolved:
        if markers is None:
            raise DataError("automatic lab axes need the markers (and forces) to be detected")
        frame, _ = detect_frame(markers, forces, frame, foot_pairs)
    fwd, up = _axis(frame.forward, "forward"), _axis(frame.vertical, "vertical")
    return np.vstack([fwd, up, np.cross(fwd, up)])


def _rotate_markers(markers: Markers, rot: np.ndarray) -> Markers:
    return replace(markers, xyz=markers.xyz @ rot.T)


def _rotate_forces(forces: Forces, rot: np.ndarray, flip: bool) -> Forces:
    sign = -1.0 if flip else 1.0
    sets = [ForceSet(name=s.name, force=sign * s.force @ rot.T, cop=s.cop @ rot.T,
                     moment=None if s.moment is None else sign * np.asarray(s.moment, dtype=float) @ rot.T,
                     side=s.side) for s in forces.sets]
    return Forces(time=forces.time, sets=sets, source=forces.source)


def _describe(frame: LabFrame, flipped: bool) -> str:
    text = f"lab {frame.vertical} up, {frame.forward} forward"
    if frame.vertical == "+y" and frame.forward == "+x":
        text += " (already the model frame)"
    return text + ("; force signs flipped (file held the force on the plate)" if flipped else "")


def to_model_frame(markers: Markers, forces: Optional[Forces] = None, vertical: str = "auto",
                   forward: str = "auto", foot_pairs: Optional[Sequence[tuple[str, str]]] = None
                   ) -> tuple[Markers, Optional[Forces], dict]:
    """Markers and forces in the model frame, and an ``info`` dict describing the map (see module doc)."""
    frame, how = detect_frame(markers, forces, LabFrame(vertical, forward), foot_pairs)
    rot = rotation(frame)
    flipped = False
    if forces is not None:
        up_force = _summed_force(forces) @ rot[1]
        flipped = bool(np.mean(up_force) < 0)
    info = {"vertical": frame.vertical, "forward": frame.forward, "rotation": rot.tolist(),
            "force_sign_flipped": flipped, "description": _describe(frame, flipped), **how}
    return apply_frame(markers, info), (apply_frame(forces, info) if forces is not None else None), info


def apply_frame(data: Union[Markers, Forces], info: dict) -> Union[Markers, Forces]:
    """Apply the map found by :func:`to_model_frame` (its ``info``) to other markers or forces."""
    rot = np.asarray(info["rotation"], dtype=float)
    if rot.shape != (3, 3) or not np.allclose(rot @ rot.T, np.eye(3)) or not np.isclose(np.linalg.det(rot), 1.0):
        raise DataError("lab frame info: 'rotation' is not a proper 3x3 rotation")
    if isinstance(data, Markers):
        return _rotate_markers(data, rot)
    return _rotate_forces(data, rot, bool(info.get("force_sign_flipped", False)))
