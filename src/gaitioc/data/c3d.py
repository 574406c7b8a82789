"""Read and write C3D motion-capture files (markers, force platforms, other analog channels) with ezc3d.

Reading: markers come from ``POINT`` (``POINT:UNITS`` honoured, mm when absent; model outputs
listed in ``POINT:ANGLES/FORCES/MOMENTS/POWERS/SCALARS/REACTIONS`` are left out; invalid
points, residual < 0, are NaN). Force platforms are evaluated by ezc3d (types 1-4) at the analog
rate: force, centre of pressure on the plate surface and free moment ``Tz`` about it, in the lab
frame. A plate measures the action of the foot on the plate; with ``plate_reaction=True`` (the
default) the force and free moment are negated so that :class:`ForceSet` holds the force *on the
body*. Where the plate-normal force is zero the centre of pressure is undefined; it is set to
the plate centre and the free moment to zero. All analog channels not used by a force platform
are returned as :class:`EMG` (labels from ``ANALOG:LABELS``; channels in V, mV or µV converted to
volts, others left as they are).

Writing (:func:`write_c3d`) makes files the reader (and Vicon/Visual3D-style tools) understand:
markers, optional type-2 force platforms (Fx Fy Fz Mx My Mz channels, moments about the plate
centre, ``FORCE_PLATFORM:ORIGIN`` zero, identity ``CAL_MATRIX``) synthesised from force, centre
of pressure and free moment, and optional extra analog channels. Only the plate-normal
component of the free moment can be represented, and the centre of pressure is projected on the
plate surface. Data are stored as 32-bit floats (about 7 significant digits).
"""
from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence, Union

import numpy as np

from gaitioc.data.recording import EMG, Forces, ForceSet, Markers
from gaitioc.data.trc import unit_scale
from gaitioc.errors import DataError

__all__ = ["C3DRecording", "read_c3d", "write_c3d"]

_MODEL_OUTPUT_GROUPS = ("ANGLES", "FORCES", "MOMENTS", "POWERS", "SCALARS", "REACTIONS")
_VOLT_SCALE = {"v": 1.0, "mv": 1e-3, "uv": 1e-6, "µv": 1e-6, "μv": 1e-6}
_FORCE_SCALE = {"n": 1.0, "kn": 1000.0}


@dataclass
class C3DRecording:
    """What a C3D file holds: markers, force-platform forces (analog rate) and the other analogs."""

    markers: Markers
    forces: Optional[Forces] = None
    analogs: Optional[EMG] = None
    source: str = ""


def _open(path: Path, force_platforms: bool):
    import ezc3d

    if not path.is_file():
        raise DataError(f"{path}: file not found" if not path.exists() else f"{path}: is not a file")
    if path.stat().st_size == 0:
        raise DataError(f"{path}: file is empty")
    try:
        return ezc3d.c3d(str(path), extract_forceplat_data=force_platforms)
    except Exception as exc:  # ezc3d raises OSError, RuntimeError, ValueError... on corrupt files
        message = " ".join(str(exc).split()) or type(exc).__name__
        if force_platforms:
            try:
                ezc3d.c3d(str(path))
            except Exception:
                pass
            else:
                raise DataError(f"{path}: force platforms cannot be evaluated ({message}); "
                                "read with force_platforms=False") from None
        raise DataError(f"{path}: not a readable C3D file ({message})") from None


def _param(params, group: str, name: str, default=None):
    try:
        return params[group][name]["value"]
    except KeyError:
        return default


def _strings(params, group: str, name: str) -> list[str]:
    """A CHAR parameter as a list of stripped strings ([] when absent)."""
    value = _param(params, group, name)
    return [] if value is None else [str(v).strip() for v in np.ravel(np.asarray(value, dtype=object))]


def _labels(params, group: str) -> list[str]:
    """``<group>:LABELS`` followed by ``LABELS2``, ``LABELS3``... (C3D's 255-entry limit)."""
    labels = _strings(params, group, "LABELS")
    k = 2
    while _param(params, group, f"LABELS{k}") is not None:
        labels += _strings(params, group, f"LABELS{k}")
        k += 1
    return labels


def _length_scale(c, path: Path) -> float:
    """Metres per unit of ``POINT:UNITS`` (mm when absent), for markers and plate geometry alike."""
    units = (_strings(c["parameters"], "POINT", "UNITS") or [""])[0] or "mm"
    return unit_scale(units, f"{path}: POINT:UNITS")


def _read_markers(c, path: Path, t0: float, rate: float) -> Markers:
    params = c["parameters"]
    points = np.asarray(c["data"]["points"], dtype=float)
    labels = _labels(params, "POINT")[: points.shape[1]]
    if len(labels) != points.shape[1]:
        raise DataError(f"{path}: POINT:LABELS has {len(labels)} labels for {points.shape[1]} points")
    xyz = points[:3].transpose(2, 1, 0) * _length_scale(c, path)
    residuals = np.asarray(c["data"]["meta_points"]["residuals"], dtype=float)
    if residuals.shape == (1, points.shape[1], points.shape[2]):
        xyz[residuals[0].T < 0] = np.nan
    outputs = {label for g in _MODEL_OUTPUT_GROUPS for label in _strings(params, "POINT", g)}
    keep = [j for j, label in enumerate(labels) if label not in outputs]
    n = points.shape[2]
    return Markers(time=t0 + np.arange(n) / rate, labels=[labels[j] for j in keep],
                   xyz=xyz[:, keep, :], source=str(path))


def _read_platforms(c, path: Path, time: np.ndarray, plate_reaction: bool) -> Optional[Forces]:
    sets = []
    length = _length_scale(c, path)
    for i, fp in enumerate(c["data"].get("platform", [])):
        unit_force = str(fp["unit_force"]).strip().lower()
        if unit_force not in _FORCE_SCALE:
            raise DataError(f"{path}: force platform {i + 1} force units '{fp['unit_force']}' (expected N)")
        newton = _FORCE_SCALE[unit_force]
        force = np.asarray(fp["force"], dtype=float).T * newton
        cop = np.asarray(fp["center_of_pressure"], dtype=float).T * length
        tz = np.asarray(fp["Tz"], dtype=float).T * newton * length
        undefined = ~np.all(np.isfinite(cop), axis=1) | ~np.all(np.isfinite(tz), axis=1)
        cop[undefined] = np.asarray(fp["corners"], dtype=float).mean(axis=1) * length
        tz[undefined] = 0.0
        sign = -1.0 if plate_reaction else 1.0
        if force.shape[0] != time.size:
            raise DataError(f"{path}: force platform {i + 1} has {force.shape[0]} samples, "
                            f"analogs have {time.size}")
        sets.append(ForceSet(name=f"FP{i + 1}", force=sign * force, cop=cop, moment=sign * tz))
    return Forces(time=time, sets=sets, source=str(path)) if sets else None


def _platform_channels(params) -> set[int]:
    used = np.ravel(_param(params, "FORCE_PLATFORM", "USED", [0]))
    used = int(used[0]) if used.size else 0
    channel = np.asarray(_param(params, "FORCE_PLATFORM", "CHANNEL", []), dtype=int)
    if used == 0 or channel.size == 0:
        return set()
    channel = channel.reshape(channel.shape[0], -1)
    return {int(k) - 1 for k in channel[:, :used].ravel() if k > 0}


def _read_analogs(c, path: Path, time: np.ndarray) -> Optional[EMG]:
    params = c["parameters"]
    data = np.asarray(c["data"]["analogs"], dtype=float)
    if data.size == 0:
        return None
    data = data[0].T
    labels = _labels(params, "ANALOG")
    if len(labels) < data.shape[1]:
        labels += [f"analog{j + 1}" for j in range(len(labels), data.shape[1])]
    units = _strings(params, "ANALOG", "UNITS")
    units += [""] * (data.shape[1] - len(units))
    skip = _platform_channels(params)
    keep = [j for j in range(data.shape[1]) if j not in skip]
    if not keep:
        return None
    volts = np.array([_VOLT_SCALE.get(units[j].lower(), 1.0) for j in keep])
    return EMG(time=time, labels=[labels[j] for j in keep], data=data[:, keep] * volts, source=str(path))


def read_c3d(path: Union[str, Path], plate_reaction: bool = True, force_platforms: bool = True) -> C3DRecording:
    """Read a C3D file (see the module docstring); any problem raises a one-line :class:`DataError`."""
    path = Path(path)
    c = _open(path, force_platforms)
    header = c["header"]
    rate = float(header["points"]["frame_rate"])
    if not rate > 0:
        raise DataError(f"{path}: POINT:RATE is {rate}, must be positive")
    t0 = float(header["points"]["first_frame"]) / rate
    n_analog = np.asarray(c["data"]["analogs"]).shape[-1] if np.asarray(c["data"]["analogs"]).size else 0
    analog_rate = float(header["analogs"]["frame_rate"])
    analog_time = t0 + np.arange(n_analog) / analog_rate if n_analog and analog_rate > 0 else None
    if np.asarray(c["data"]["points"]).shape[-1] < 2:
        raise DataError(f"{path}: fewer than two frames")
    markers = _read_markers(c, path, t0, rate)
    forces = analogs = None
    if analog_time is not None and analog_time.size >= 2:
        if force_platforms:
            forces = _read_platforms(c, path, analog_time, plate_reaction)
        analogs = _read_analogs(c, path, analog_time)
    return C3DRecording(markers=markers, forces=forces, analogs=analogs, source=str(path))


# -- writing ----------------------------------------------------------------------------------
def _mean_rate(time: np.ndarray) -> float:
    return float((time.size - 1) / (time[-1] - time[0]))


def _default_plate(force: np.ndarray, cop: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Corners (4, 3) m of a horizontal plate under the loaded centre of pressure."""
    v = int(np.argmax(np.abs(up)))
    h1, h2 = [k for k in range(3) if k != v]
    loaded = np.linalg.norm(force, axis=1) > 1e-6
    points = cop[loaded] if np.any(loaded) else cop
    lo, hi = np.nanmin(points, axis=0), np.nanmax(points, axis=0)
    centre = (lo + hi) / 2
    centre[v] = float(np.nanmedian(points[:, v]))
    half = np.maximum(0.2, (hi - lo) / 2 + 0.05)
    corners = np.tile(centre, (4, 1))
    for row, (a, b) in enumerate(((1, 1), (-1, 1), (-1, -1), (1, -1))):
        corners[row, h1] += a * half[h1]
        corners[row, h2] += b * half[h2]
    return corners


def _plate_axes(corners: np.ndarray) -> np.ndarray:
    """Plate axes as the columns of a rotation, as ezc3d builds them: x = c1 - c2, y = c1 - c4, z = x × y."""
    x = corners[0] - corners[1]
    z = np.cross(x, corners[0] - corners[3])
    y = np.cross(z, x)
    return np.column_stack([x / np.linalg.norm(x), y / np.linalg.norm(y), z / np.linalg.norm(z)])


def _ordered_corners(corners: np.ndarray, up: np.ndarray) -> np.ndarray:
    """The same plate with its corners ordered so that its z axis points into the floor (AMTI)."""
    z = np.cross(corners[0] - corners[1], corners[0] - corners[3])
    return corners[[1, 0, 3, 2]] if np.dot(z, up) > 0 else corners


def _plate_channels(s: ForceSet, corners: np.ndarray, length: float, sign: float) -> np.ndarray:
    """Fx Fy Fz (N) Mx My Mz (N·unit, about the plate centre) in the plate frame, (6, n)."""
    rot = _plate_axes(corners)
    centre = corners.mean(axis=0)
    force = sign * rot.T @ s.force.T
    r = rot.T @ (s.cop - centre).T
    r[2] = 0.0
    free = np.zeros_like(force)
    if s.moment is not None:
        free[2] = (rot.T @ (sign * np.asarray(s.moment, dtype=float)).T)[2]
    moment = free - np.cross(force.T, r.T).T
    return np.vstack([force, moment / length])


def _analog_layout(markers: Markers, series: Sequence[np.ndarray], path: Path) -> tuple[int, float]:
    """Analog samples per frame and analog rate; checks the analog time base against the markers."""
    rate = _mean_rate(markers.time)
    sizes = {t.size for t in series}
    if len(sizes) > 1:
        raise DataError(f"{path}: refusing to write: forces and analogs have different sample counts {sorted(sizes)}")
    time = series[0]
    ratio = time.size / markers.time.size
    if ratio < 1 or abs(ratio - round(ratio)) > 1e-9:
        raise DataError(f"{path}: refusing to write: {time.size} analog samples is not an integer multiple "
                        f"of {markers.time.size} marker frames")
    if abs(time[0] - markers.time[0]) > 0.5 / (rate * round(ratio)):
        raise DataError(f"{path}: refusing to write: analog time starts at {time[0]!r}, markers at "
                        f"{markers.time[0]!r}")
    return int(round(ratio)), rate * round(ratio)


def write_c3d(path: Union[str, Path], markers: Markers, forces: Optional[Forces] = None,
              analogs: Optional[EMG] = None, units: str = "mm",
              plate_corners: Optional[Sequence[np.ndarray]] = None, plate_reaction: bool = True) -> Path:
    """Write a C3D file atomically (see the module docstring) and return its path.

    ``units``: marker/plate length units in the file. ``plate_corners``: per force set a (4, 3)
    array of corner positions (m, lab frame, in any order around the plate; empty = default); by
    default a horizontal plate (normal = the axis of the largest mean force) under each set's
    centre of pressure. ``plate_reaction`` must match
    the reader's: the plates record the negated force.
    """
    import ezc3d

    path = Path(path)
    length = unit_scale(units, str(path))
    unit_name = {1.0: "m", 0.01: "cm", 0.001: "mm"}[length]
    rate = _mean_rate(markers.time)
    first = markers.time[0] * rate
    if abs(first - round(first)) > 1e-6 or round(first) < 0:
        raise DataError(f"{path}: refusing to write: first marker time {markers.time[0]!r} is not a "
                        f"whole number of frames at {rate:g} Hz")
    c = ezc3d.c3d()
    c["header"]["points"]["first_frame"] = int(round(first))
    c["parameters"]["POINT"]["RATE"]["value"] = np.array([rate])
    c["parameters"]["POINT"]["LABELS"]["value"] = list(markers.labels)
    c["parameters"]["POINT"]["DESCRIPTIONS"]["value"] = [""] * len(markers.labels)
    c.add_parameter("POINT", "UNITS", unit_name)
    n, m = markers.xyz.shape[:2]
    points = np.ones((4, m, n))
    points[:3] = markers.xyz.transpose(2, 1, 0) / length
    residuals = np.zeros((1, m, n))
    residuals[0][np.any(np.isnan(markers.xyz), axis=2).T] = -1.0
    c["data"]["points"] = points
    c["data"]["meta_points"] = {"residuals": residuals, "camera_masks": np.zeros((7, m, n), dtype=bool)}

    channels, labels, channel_units = [], [], []
    series = [s.time for s in (forces, analogs) if s is not None]
    ratio, analog_rate = _analog_layout(markers, series, path) if series else (1, rate)
    if forces is not None:
        total = np.sum([s.force for s in forces.sets], axis=0)
        v = int(np.argmax(np.mean(np.abs(total), axis=0)))
        up = np.zeros(3)
        up[v] = 1.0 if np.mean(total[:, v]) >= 0 else -1.0
        if plate_corners is not None and len(plate_corners) == 0:
            plate_corners = None
        if plate_corners is not None and len(plate_corners) != len(forces.sets):
            raise DataError(f"{path}: refusing to write: {len(plate_corners)} plate corner sets for "
                            f"{len(forces.sets)} force sets")
        corner_list = []
        for i, s in enumerate(forces.sets):
            corners = (np.asarray(plate_corners[i], dtype=float) if plate_corners is not None
                       else _default_plate(s.force, s.cop, up))
            if corners.shape != (4, 3):
                raise DataError(f"{path}: refusing to write: plate corners of '{s.name}' have shape "
                                f"{corners.shape}, expected (4, 3)")
            corners = _ordered_corners(corners, up)
            corner_list.append(corners)
            channels.append(_plate_channels(s, corners, length, -1.0 if plate_reaction else 1.0))
            labels += [f"{q}{i + 1}" for q in ("Fx", "Fy", "Fz", "Mx", "My", "Mz")]
            channel_units += ["N"] * 3 + [f"N{unit_name}"] * 3
        k = len(forces.sets)
        fp = c["parameters"]["FORCE_PLATFORM"]
        fp["USED"]["value"] = np.array([k])
        fp["TYPE"]["value"] = np.full(k, 2)
        fp["CORNERS"]["value"] = np.stack([cn.T / length for cn in corner_list], axis=2)
        fp["ORIGIN"]["value"] = np.zeros((3, k))
        fp["CHANNEL"]["value"] = np.arange(1, 6 * k + 1).reshape(k, 6).T
        fp["CAL_MATRIX"]["value"] = np.repeat(np.eye(6)[:, :, None], k, axis=2)
    if analogs is not None:
        channels.append(analogs.data.T)
        labels += list(analogs.labels)
        channel_units += ["V"] * len(analogs.labels)
    data = np.vstack(channels) if channels else np.zeros((0, n * ratio))
    if not np.all(np.isfinite(data)):
        raise DataError(f"{path}: refusing to write: non-finite force or analog values")
    c["parameters"]["ANALOG"]["RATE"]["value"] = np.array([analog_rate])
    c["parameters"]["ANALOG"]["LABELS"]["value"] = labels
    c["parameters"]["ANALOG"]["DESCRIPTIONS"]["value"] = [""] * len(labels)
    c["parameters"]["ANALOG"]["UNITS"]["value"] = channel_units
    c["parameters"]["ANALOG"]["SCALE"]["value"] = np.ones(len(labels))
    c["data"]["analogs"] = data[None, :, :]
    _atomic_c3d(c, path)
    return path


def _atomic_c3d(c, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".c3d", dir=path.parent)
    os.close(fd)
    try:
        c.write(tmp)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException as exc:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if isinstance(exc, (ValueError, TypeError, RuntimeError)):
            raise DataError(f"{path}: refusing to write: {' '.join(str(exc).split())}") from None
        raise

