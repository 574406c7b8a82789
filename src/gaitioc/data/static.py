"""A subject model from a static standing trial: segment scale factors from marker distances, then
the foundation's mass and muscle-strength scaling, then the markers placed on the scaled model.

This is what OpenSim's ScaleTool does (measurement-based scaling, then MarkerPlacer), in the
sagittal plane of our planar model:

1. The static pose is the median of the trial's frames (model frame: x forward, y up, z right).
2. Segment lengths are measured on landmarks: thigh = hip joint centre → knee marker, shank = knee
   → ankle marker, foot = heel → toe tip, pelvis = inter-ASIS width (or ASIS → sacrum depth), torso
   = ASIS height → acromion height; the hip joint centre is the model's, placed by the pelvis
   markers. Each factor is the measured length over the same length on the model with its default
   markers; a segment whose landmarks are missing falls back to the height ratio.
3. :func:`gaitioc.model.scaling.scale` scales geometry by these factors and masses and strengths
   by the subject's mass and height (Handsfield et al. 2014); the leg length is the scaled model's.
4. The static pose is solved by IK on the anatomical markers, and every marker of the trial that
   the marker set knows is moved to where the subject's marker is, in its body's frame.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

from gaitioc.data.ik import inverse_kinematics
from gaitioc.data.recording import Markers
from gaitioc.errors import DataError
from gaitioc.model.description import Anthropometry, ModelDescription
from gaitioc.model.kinematics import body_poses, rotate
from gaitioc.model.markers import Marker, MarkerSet, body_z, default_marker_set, is_anatomical

#: Alternative names of the landmarks the measurements use (OpenSim example protocol, Plug-in Gait).
LANDMARKS = {
    "asis_r": ("R.ASIS", "RASI"), "asis_l": ("L.ASIS", "LASI"), "sacrum": ("V.Sacral", "SACR"),
    "psis_r": ("RPSI",), "psis_l": ("LPSI",),
    "knee_r": ("R.Knee.Lat", "RKNE"), "knee_l": ("L.Knee.Lat", "LKNE"),
    "ankle_r": ("R.Ankle.Lat", "RANK"), "ankle_l": ("L.Ankle.Lat", "LANK"),
    "heel_r": ("R.Heel", "RHEE"), "heel_l": ("L.Heel", "LHEE"),
    "toe_r": ("R.Toe.Tip",), "toe_l": ("L.Toe.Tip",),
    "shoulder_r": ("R.Acromium", "RSHO"), "shoulder_l": ("L.Acromium", "LSHO"),
    "head": ("Top.Head",),
}


@dataclass
class StaticCalibration:
    """The scaled description, its placed markers, and what was measured (m) to get there."""

    description: ModelDescription
    marker_set: MarkerSet
    segment_factors: dict[str, float]
    measured: dict[str, float]
    static_pose: dict[str, float]
    placed: list[str]
    unknown: list[str] = field(default_factory=list)

    def summary(self) -> dict:
        a = self.description.anthropometry
        return {"mass": a.mass, "height": a.height, "leg_length": a.leg_length,
                "segment_factors": self.segment_factors, "measured_m": self.measured,
                "static_pose": self.static_pose, "placed_markers": self.placed, "unknown_markers": self.unknown}


def _pose(markers: Markers) -> dict[str, np.ndarray]:
    """Median position of each marker over the trial (markers missing throughout are left out)."""
    out = {}
    for k, lab in enumerate(markers.labels):
        p = markers.xyz[:, k, :]
        if np.any(np.all(np.isfinite(p), axis=1)):
            out[lab] = np.nanmedian(p, axis=0)
    return out


def _label(pose: dict[str, np.ndarray], key: str) -> Optional[str]:
    """The first of a landmark's alternative names present in ``pose``."""
    return next((name for name in LANDMARKS[key] if name in pose), None)


def _find(pose: dict[str, np.ndarray], key: str) -> Optional[np.ndarray]:
    label = _label(pose, key)
    return None if label is None else pose[label]


def _model_pose(desc: ModelDescription, ms: MarkerSet) -> dict[str, np.ndarray]:
    """Default-marker positions of ``desc`` standing with every joint at zero."""
    poses = body_poses(desc, {})
    z = body_z(desc)
    out = {}
    for lab, m in ms.items():
        x, y, th = poses[m.body]
        dx, dy = rotate(th, m.location)
        out[lab] = np.array([float(x + dx), float(y + dy), z[m.body] + m.location[2]])
    return out


def _hip_centre(desc: ModelDescription, pose: dict[str, np.ndarray], model: dict[str, np.ndarray],
                k_pelvis: float, side: str) -> Optional[np.ndarray]:
    """Sagittal hip joint centre: the model's, placed by the pelvis markers (ASIS and sacrum/PSIS).

    The measured ASIS → sacrum line gives the pelvis tilt relative to the same line of the model's
    default markers; the model's hip offset from its ASIS, scaled by ``k_pelvis``, is rotated by it.
    """
    front = [lab for lab in (_label(pose, "asis_r"), _label(pose, "asis_l")) if lab in model]
    back = [lab for lab in (_label(pose, "sacrum"), _label(pose, "psis_r"), _label(pose, "psis_l")) if lab in model]
    if not front or not back:
        return None
    measured = [np.mean([pose[lab][:2] for lab in labels], axis=0) for labels in (front, back)]
    default = [np.mean([model[lab][:2] for lab in labels], axis=0) for labels in (front, back)]
    (dx, dy), (mx, my) = measured[0] - measured[1], default[0] - default[1]
    tilt = float(np.arctan2(dy, dx) - np.arctan2(my, mx))
    offset = (np.array(_model_hip(desc, side)) - default[0]) * k_pelvis
    return measured[0] + np.array(rotate(tilt, offset), dtype=float)


def _distance(a: Optional[np.ndarray], b: Optional[np.ndarray]) -> Optional[float]:
    return None if a is None or b is None else float(np.linalg.norm(a[:2] - b[:2]))


def segment_factors(desc: ModelDescription, pose: dict[str, np.ndarray], height_ratio: float) -> tuple[dict, dict]:
    """Length factors per segment and the measured lengths (see the module docstring)."""
    ms = default_marker_set(desc)
    model = _model_pose(desc, ms)
    measured, factors = {}, {}
    ra, la = _find(pose, "asis_r"), _find(pose, "asis_l")
    if ra is not None and la is not None:
        measured["pelvis_width"] = float(abs(ra[2] - la[2]))
        factors["pelvis"] = measured["pelvis_width"] / abs(model["R.ASIS"][2] - model["L.ASIS"][2])
    elif _distance(ra, _find(pose, "sacrum")) is not None:
        measured["pelvis_depth"] = _distance(ra, _find(pose, "sacrum"))
        factors["pelvis"] = measured["pelvis_depth"] / _distance(model["R.ASIS"], model["V.Sacral"])
    k_pelvis = factors.get("pelvis", height_ratio)
    for seg, (a, b), (ma, mb) in (("femur", ("hip", "knee"), ("hip", "R.Knee.Lat")),
                                  ("tibia", ("knee", "ankle"), ("R.Knee.Lat", "R.Ankle.Lat")),
                                  ("foot", ("heel", "toe"), ("R.Heel", "R.Toe.Tip"))):
        lengths = []
        for side in ("r", "l"):
            pa = _hip_centre(desc, pose, model, k_pelvis, side) if a == "hip" else _find(pose, f"{a}_{side}")
            d = _distance(pa, _find(pose, f"{b}_{side}"))
            if d is not None:
                lengths.append(d)
        if lengths:
            measured[seg] = float(np.mean(lengths))
            ref_a = np.array([*_model_hip(desc, "r"), 0.0]) if ma == "hip" else model[ma]
            factors[seg] = measured[seg] / _distance(ref_a, model[mb])
    shoulders = [p for p in (_find(pose, "shoulder_r"), _find(pose, "shoulder_l")) if p is not None]
    asis = [p for p in (ra, la) if p is not None]
    if shoulders and asis:
        measured["trunk_height"] = float(np.mean(shoulders, axis=0)[1] - np.mean(asis, axis=0)[1])
        factors["torso"] = measured["trunk_height"] / float(model["R.Acromium"][1] - model["R.ASIS"][1])
    out = {k: v for k, v in factors.items() if k != "foot"}
    if "foot" in factors:
        out.update({"talus": factors["foot"], "calcn": factors["foot"], "toes": factors["foot"]})
    for k, v in out.items():
        if not 0.5 <= v <= 2.0:
            raise DataError(f"static trial: the {k} scale factor would be {v:.2f} (measured {measured}); "
                            "check marker names, units (mm vs m) and the lab frame")
    return out, measured


def _model_hip(desc: ModelDescription, side: str) -> tuple[float, float]:
    """Sagittal hip joint centre of ``desc`` with every coordinate at zero."""
    x, y, _ = body_poses(desc, {})[f"femur_{side}"]
    return float(x), float(y)


def calibrate(desc: ModelDescription, static: Markers, mass: float, height: Optional[float] = None,
              refit_paths: Optional[Callable[[ModelDescription], ModelDescription]] = None,
              strength: str = "handsfield") -> StaticCalibration:
    """Scale ``desc`` to the subject standing in ``static`` (model frame) and place its markers;
    ``strength`` as in :func:`gaitioc.model.scaling.scale`.

    ``height`` (m) defaults to the ``Top.Head`` marker's height above the floor (y = 0).
    """
    from gaitioc.model.scaling import scale, standing_leg_length

    pose = _pose(static)
    if height is None:
        head = _find(pose, "head")
        if head is None:
            raise DataError(f"{static.source or 'static trial'}: no head marker (Top.Head) to measure the height; "
                            "give the height")
        height = float(head[1])
    base = desc.anthropometry
    factors, measured = segment_factors(desc, pose, height / base.height)
    scaled = scale(desc, mass=mass, height=height, segment_factors=factors, refit_paths=refit_paths,
                   strength=strength, name=f"{desc.name}_subject")
    scaled.anthropometry = Anthropometry(mass=float(mass), height=float(height),
                                         leg_length=standing_leg_length(scaled))
    ms = default_marker_set(scaled)
    anatomical = [lab for lab in pose if lab in ms and is_anatomical(lab)]
    if len(anatomical) < 3:
        raise DataError(f"{static.source or 'static trial'}: fewer than 3 anatomical markers the model knows "
                        f"({', '.join(anatomical) or 'none'})")
    frame = np.array([pose[lab] for lab in anatomical])[None]
    still = Markers(np.array([0.0, 1.0]), anatomical, np.repeat(frame, 2, axis=0), source=static.source)
    ik = inverse_kinematics(scaled, ms, still)
    q = ik.q[0]
    poses = body_poses(scaled, dict(zip(scaled.coordinate_names, q)))
    z = body_z(scaled)
    placed = MarkerSet()
    for lab, p in pose.items():
        if lab not in ms:
            continue
        body = ms[lab].body
        x, y, th = (float(v) for v in poses[body])
        lx, ly = rotate(-th, (p[0] - x, p[1] - y))
        placed[lab] = Marker(body, (float(lx), float(ly), float(p[2] - z[body])))
    return StaticCalibration(scaled, placed.for_model(scaled), factors, measured,
                             {n: float(v) for n, v in zip(scaled.coordinate_names, q)}, sorted(placed),
                             sorted(lab for lab in pose if lab not in ms))
