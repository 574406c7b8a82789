"""From a lab recording to an IOC-ready reference folder (thesis Ch. 4.3.4, Fig. 4.9).

``prepare`` reads markers (.trc, .c3d, .csv), ground reaction forces (.mot/.sto, the C3D's force
platforms, .csv) and optionally a static trial and EMG, then:

1. maps the lab frame to the model frame (x forward, y up, z right; detected or given);
2. fills short marker gaps, Savitzky–Golay-smooths markers and forces;
3. assigns force sets to feet (centre of pressure vs foot markers; sets with a known side directly);
4. finds heel strikes where the smoothed vertical GRF of a foot rises through 50 N, keeps the right
   foot's cycles during which both feet's loads are fully recorded, and measures stride time and
   speed (belt speed from the feet in stance on a treadmill, pelvis progression overground);
5. scales the model to the subject (static trial → segment factors, else height/leg length) and
   runs planar IK with the subject's markers — or imports an OpenSim IK result;
6. averages the cycles (101 points) and writes the reference folder.

The reference folder (written to a temporary folder and renamed, so a failure leaves none):
``coordinates.sto`` (mean cycle, degrees; pelvis_tx relative to the cycle start, as if walking
over ground), ``coordinates_sd.sto``, ``grf.sto`` (per foot, OpenSim ExternalLoads names),
``grf_sd.sto``, ``task.json`` (speed, stride time, subject, cycles, checks), ``model.json`` (the
scaled model), ``markers.json`` (its marker set), ``ik.sto`` (the whole trial), and with EMG
``emg.sto`` / ``emg_sd.sto`` (cycle-averaged envelopes, peak-normalised) and ``emg.json``.
"""
from __future__ import annotations

import json
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Optional

import numpy as np

from gaitioc.data import cycles as cyc
from gaitioc.data.emg import emg_envelope
from gaitioc.data.events import heel_strikes, toe_offs
from gaitioc.data.feet import assign_to_feet
from gaitioc.data.filters import fill_gaps, smooth_forces, smooth_markers
from gaitioc.data.forces import read_forces
from gaitioc.data.frames import apply_frame, to_model_frame
from gaitioc.data.ik import inverse_kinematics
from gaitioc.data.recording import EMG, Forces, Markers
from gaitioc.data.static import LANDMARKS, calibrate
from gaitioc.data.tabular import read_emg, read_forces_csv, read_markers_csv
from gaitioc.data.trc import read_trc
from gaitioc.errors import DataError
from gaitioc.io.files import atomic_write_text, plain_values
from gaitioc.io.outputs import check_output, replace_folder
from gaitioc.io.storage import write_table
from gaitioc.model import load_preset
from gaitioc.model.markers import default_marker_set
from gaitioc.model.scaling import STRENGTH_METHODS, scale
from gaitioc.opensim_backend.pathfit import fit_paths
from gaitioc.units import STANDARD_GRAVITY, dimensionless_speed, dimensionless_stride_time

#: Tolerated difference between the given body mass and the one the GRF implies.
MASS_TOLERANCE = 0.25
#: Below this forward pelvis speed (m/s) the recording is taken as treadmill walking.
TREADMILL_PELVIS_SPEED = 0.25
#: Shoulder markers move with the shoulder girdle, not rigidly with the trunk: low IK weight.
IK_WEIGHTS = {"R.Acromium": 0.1, "L.Acromium": 0.1, "RSHO": 0.1, "LSHO": 0.1, "Top.Head": 0.1}
#: Markers whose forward progression is the pelvis's (overground speed, treadmill detection).
PELVIS_MARKERS = ("R.ASIS", "L.ASIS", "V.Sacral", "RASI", "LASI", "RPSI", "LPSI", "SACR")


@dataclass
class PrepareOptions:
    """What ``gaitioc prepare`` takes besides the files (SI units)."""

    mass: Optional[float] = None
    height: Optional[float] = None
    leg_length: Optional[float] = None
    preset: str = "gait12dof18musc"
    vertical: str = "auto"
    forward: str = "auto"
    treadmill: Optional[bool] = None
    speed: Optional[float] = None
    threshold: float = 50.0
    emg_map: Mapping[str, str] = field(default_factory=dict)
    marker_map: Mapping[str, str] = field(default_factory=dict)
    refit_paths: bool = True
    #: Muscle strength of the scaled model: "handsfield" (per-muscle volumes) or "preset" (the preset's
    #: forces × (m/m₀)^(2/3)); see gaitioc.model.scaling.
    strength: str = "handsfield"
    name: Optional[str] = None


def _read_markers(path: Path) -> tuple[Markers, Optional[Forces], Optional[EMG]]:
    suffix = path.suffix.lower()
    if suffix == ".trc":
        return read_trc(path), None, None
    if suffix == ".c3d":
        from gaitioc.data.c3d import read_c3d

        rec = read_c3d(path)
        return rec.markers, rec.forces, rec.analogs
    if suffix == ".csv":
        return read_markers_csv(path), None, None
    raise DataError(f"{path}: unknown marker file type '{suffix}' (use .trc, .c3d or .csv)")


def _read_forces(path: Path, external_loads: Optional[Path]) -> Forces:
    if path.suffix.lower() in (".mot", ".sto"):
        xml = external_loads
        if xml is None and path.with_suffix(".xml").is_file():
            xml = path.with_suffix(".xml")
        return read_forces(path, xml)
    if path.suffix.lower() == ".c3d":
        from gaitioc.data.c3d import read_c3d

        forces = read_c3d(path).forces
        if forces is None:
            raise DataError(f"{path}: the C3D file has no force platforms")
        return forces
    if path.suffix.lower() == ".csv":
        return read_forces_csv(path)
    raise DataError(f"{path}: unknown GRF file type '{path.suffix}' (use .mot, .sto, .c3d or .csv)")


def _find(markers: Markers, names) -> Optional[np.ndarray]:
    for n in names:
        if n in markers:
            return markers[n]
    return None


def _foot_positions(markers: Markers, time: np.ndarray) -> dict[str, np.ndarray]:
    """Heel–toe midpoint of each foot, interpolated to the force samples."""
    out = {}
    for side in ("r", "l"):
        parts = [p for p in (_find(markers, LANDMARKS[f"heel_{side}"]), _find(markers, LANDMARKS[f"toe_{side}"]),
                             _find(markers, (f"{side.upper()}.Midfoot.Sup", f"{side.upper()}TOE")))
                 if p is not None]
        if not parts:
            raise DataError(f"{markers.source or 'markers'}: no heel or toe marker of the "
                            f"{'right' if side == 'r' else 'left'} foot to assign the GRF to")
        mid = np.nanmean(np.stack(parts), axis=0)
        out[side] = np.column_stack([np.interp(time, markers.time, mid[:, k]) for k in range(3)])
    return out


def _belt_speed(markers: Markers, feet, threshold: float) -> float:
    """Belt speed: how fast the stance foot's markers move backward in mid-stance.

    Per foot, the fastest of its heel, midfoot and toe markers (median velocity over the middle 40 %
    of each stance, :func:`cycles.treadmill_speed`): a foot rolling over the belt carries every
    marker above the contact point forward a little, so the fastest marker is the least biased.
    The mean over the two feet.
    """
    speeds = []
    for side in ("r", "l"):
        loaded = np.interp(markers.time, feet.time, (feet.force[side][:, 1] > threshold).astype(float)) > 0.5
        names = (LANDMARKS[f"heel_{side}"], LANDMARKS[f"toe_{side}"], (f"{side.upper()}.Midfoot.Sup", f"{side.upper()}TOE"))
        found = [cyc.treadmill_speed(markers.time, p, loaded, trim=0.3)
                 for p in (_find(markers, n) for n in names) if p is not None]
        if found:
            speeds.append(max(found))
    if not speeds:
        raise DataError(f"{markers.source or 'markers'}: no foot marker to measure the treadmill speed; give --speed")
    return float(np.mean(speeds))


def _check_marker_units(markers: Markers) -> None:
    height = np.nanmedian(markers.xyz[:, :, 1])
    if not np.isfinite(height):
        raise DataError(f"{markers.source or 'markers'}: no marker is seen in any frame")
    if height > 5.0:
        raise DataError(f"{markers.source or 'markers'}: markers are {height:.0f} m above the floor on median; "
                        "the file's units look like millimetres (check its Units header)")
    if height < 0.1:
        raise DataError(f"{markers.source or 'markers'}: markers are {height * 100:.1f} cm above the floor on median; "
                        "wrong units (m given as km?) or the wrong vertical axis")


def _valid_cycles(hs: dict, to: dict, t_lo: float, t_hi: float):
    """Right-foot cycles inside the recorded span during which every contact begins and ends."""
    cycles = cyc.gait_cycles(hs["r"], t_lo, t_hi, foot="r")
    good = []
    for t0, t1 in cycles:
        left_hs = [t for t in hs["l"] if t0 < t < t1]
        left_to = [t for t in to["l"] if t0 < t < t1]
        right_to = [t for t in to["r"] if t0 < t < t1]
        if len(left_hs) == 1 and len(left_to) == 1 and len(right_to) == 1:
            good.append((t0, t1))
    if not good:
        raise DataError(f"no full gait cycle with both feet's GRF recorded: {len(cycles)} right-foot cycle(s) "
                        f"found, but the left foot's contact is not complete in any (force plates missed it?)")
    return good, [c for c in cycles if c not in good] + list(cycles.rejected)


def _average_coordinates(ik, cycles, treadmill_speed: float):
    """Mean and SD cycle of every coordinate; pelvis_tx relative to each cycle's start."""
    names = ik.coordinate_names
    mean, sd = {}, {}
    for j, name in enumerate(names):
        values = ik.q[:, j]
        if name == "pelvis_tx":
            values = values + treadmill_speed * (ik.time - ik.time[0])
            stack = np.stack([cyc.normalise_cycle(ik.time, values, t0, t1) - np.interp(t0, ik.time, values)
                              for t0, t1 in cycles])
            mean[name], sd[name] = stack.mean(axis=0), stack.std(axis=0, ddof=1 if len(cycles) > 1 else 0)
        else:
            avg = cyc.average_cycles(ik.time, values, cycles)
            mean[name], sd[name] = avg.mean, avg.sd
    return mean, sd


def _average_grf(feet, cycles, treadmill_speed: float, pelvis_x):
    """Mean and SD cycle of each foot's force and COP (COP relative to the pelvis at cycle start)."""
    mean, sd = {}, {}
    t = feet.time
    for side in ("r", "l"):
        f = cyc.average_cycles(t, feet.force[side], cycles)
        cop = feet.cop[side].copy()
        cop[:, 0] = cop[:, 0] + treadmill_speed * (t - t[0])
        stack = []
        for t0, t1 in cycles:
            c = cyc.normalise_cycle(t, cop, t0, t1)
            c[:, 0] -= np.interp(t0, t, pelvis_x)
            stack.append(c)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # swing: no COP in any cycle
            cop_mean = np.nan_to_num(np.nanmean(np.stack(stack), axis=0))
        mean[side] = np.column_stack([f.mean, cop_mean])
        sd[side] = f.sd
    return mean, sd


def _write_reference(folder: Path, stride_time: float, coords, coords_sd, desc, grf, grf_sd) -> None:
    t = np.linspace(0.0, stride_time, 101)
    names = list(coords)
    rot = [desc.coordinate(n).kind == "rotational" if n in desc.coordinate_names else True for n in names]
    for fname, values in (("coordinates.sto", coords), ("coordinates_sd.sto", coords_sd)):
        data = np.column_stack([np.degrees(values[n]) if r else values[n] for n, r in zip(names, rot)])
        write_table(folder / fname, t, names, data, in_degrees=True,
                    metadata={"description": "mean gait cycle from the right heel strike, 101 points"})
    labels = [f"ground_force_{s}_{p}{a}" for s in ("r", "l") for p in "vp" for a in "xyz"]
    write_table(folder / "grf.sto", t, labels, np.hstack([grf["r"], grf["l"]]))
    sd_labels = [f"ground_force_{s}_v{a}" for s in ("r", "l") for a in "xyz"]
    write_table(folder / "grf_sd.sto", t, sd_labels, np.nan_to_num(np.hstack([grf_sd["r"], grf_sd["l"]])))


def _emg_reference(folder: Path, emg: EMG, cycles, emg_map: Mapping[str, str], muscles) -> dict:
    env = emg_envelope(emg, normalise=None)
    t = np.linspace(0.0, float(np.mean([b - a for a, b in cycles])), 101)
    avg = cyc.average_cycles(env.time, env.data, cycles)
    peak = np.nanmax(avg.mean, axis=0)
    peak[~(peak > 0)] = 1.0
    write_table(folder / "emg.sto", t, env.labels, avg.mean / peak,
                metadata={"description": "cycle-averaged EMG envelopes (20-450 Hz band-pass, rectified, "
                                         "6 Hz low-pass), peak-normalised"})
    write_table(folder / "emg_sd.sto", t, env.labels, avg.sd / peak)
    mapping = {}
    for ch in env.labels:
        target = emg_map.get(ch) or emg.muscles.get(ch)
        if target is None and ch in muscles:
            target = ch
        if target is not None:
            if target not in muscles:
                raise DataError(f"EMG channel '{ch}' is mapped to '{target}', which is not a muscle of the model")
            mapping[ch] = target
    info = {"channels": env.labels, "muscles": mapping, "cycles": len(cycles), "peak_volts": peak.tolist()}
    (folder / "emg.json").write_text(json.dumps(info, indent=1) + "\n")
    return info


def prepare(out: Path, markers_file: Optional[Path], grf_file: Optional[Path], options: PrepareOptions,
            static_file: Optional[Path] = None, emg_file: Optional[Path] = None,
            ik_file: Optional[Path] = None, external_loads: Optional[Path] = None,
            overwrite: bool = False, progress=None) -> dict:
    """Run the pipeline and write the reference folder ``out``; returns the task.json contents.

    Without ``markers_file``: from ``ik_file`` and ``grf_file`` alone (:mod:`gaitioc.data.from_ik`).
    """
    out = Path(out)
    check_output(out, replace=overwrite)
    if options.strength not in STRENGTH_METHODS:
        raise DataError(f"--strength must be one of {', '.join(STRENGTH_METHODS)}, got '{options.strength}'")
    if markers_file is None:
        if ik_file is None:
            raise DataError("give a marker file (--trc), or an OpenSim IK result (--ik) with its GRF (--grf)")
        if grf_file is None:
            raise DataError(f"--ik {ik_file} without markers needs the ground reaction forces (--grf)")
        if static_file is not None:
            raise DataError("--static needs the walking trial's markers (--trc); with --ik alone give --height")
    elif options.mass is None:
        raise DataError("give the body mass (--mass) with a marker file")
    for f in (markers_file, grf_file, static_file, emg_file, ik_file, external_loads):
        if f is not None and Path(f).is_dir():
            raise DataError(f"{f}: is a folder, not a data file")
        if f is not None and not Path(f).is_file():
            raise DataError(f"file not found: {f}")
    with replace_folder(out, "prepare", replace=overwrite) as tmp:
        say = progress or (lambda msg: None)
        if markers_file is None:
            return _prepare_from_ik(tmp, Path(ik_file), Path(grf_file), options, emg_file, external_loads, say)
        return _prepare_into(tmp, Path(markers_file), grf_file and Path(grf_file), options, static_file, emg_file,
                             ik_file, external_loads, say)


def _prepare_into(folder: Path, markers_file: Path, grf_file: Optional[Path], options: PrepareOptions,
                  static_file, emg_file, ik_file, external_loads, say) -> dict:
    _check_emg_map(options)
    markers, forces, analogs = _read_markers(markers_file)
    markers, names = _model_names(markers, options)
    if grf_file is not None:
        forces = _read_forces(grf_file, external_loads)
    if forces is None:
        raise DataError(f"{markers_file}: no ground reaction forces (give --grf)")
    markers, forces, frame = to_model_frame(markers, forces, vertical=options.vertical, forward=options.forward)
    _check_marker_units(markers)
    say(f"lab frame: {frame.get('description', frame)}")
    if names["renamed"]:
        say("markers renamed: " + ", ".join(f"{k}->{v}" for k, v in names["renamed"].items()))
    if names["unmatched"]:
        say(f"note: {len(names['unmatched'])} marker(s) match no model marker, not used: {', '.join(names['unmatched'])}")
    known = _known_labels(options.preset)
    markers = smooth_markers(fill_gaps(markers, required=[m for m in markers.labels if m in known]))
    feet = assign_to_feet(smooth_forces(forces), _foot_positions(markers, forces.time))
    hs = {s: heel_strikes(feet.time, feet.force[s][:, 1], options.threshold) for s in ("r", "l")}
    to = {s: toe_offs(feet.time, feet.force[s][:, 1], options.threshold) for s in ("r", "l")}
    t_lo, t_hi = max(markers.time[0], feet.time[0]), min(markers.time[-1], feet.time[-1])
    cycles, rejected = _valid_cycles(hs, to, t_lo, t_hi)
    strides = np.array([b - a for a, b in cycles])
    say(f"{len(cycles)} gait cycle(s), stride time {strides.mean():.3f} s")
    speed, treadmill, belt, pelvis_speed = _walking_speed(markers, feet, cycles, options)
    grf_mass = _mass_from_grf(feet, cycles, options.mass)

    desc, marker_set, calibration = _subject_model(options, static_file, frame, say)
    imported = None
    if ik_file is not None:
        ik, imported = _import_ik(ik_file, desc, say)
    else:
        span = (markers.time >= cycles[0][0] - 0.05) & (markers.time <= cycles[-1][1] + 0.05)
        say(f"inverse kinematics on {span.sum()} frames ...")
        ik = inverse_kinematics(desc, marker_set, Markers(markers.time[span], markers.labels, markers.xyz[span],
                                                          markers.source), weights=IK_WEIGHTS)
    coords, coords_sd = _average_coordinates(ik, cycles, belt)
    pelvis_ik = ik.coordinate("pelvis_tx") + belt * (ik.time - ik.time[0])
    grf, grf_sd = _average_grf(feet, cycles, belt, np.interp(feet.time, ik.time, pelvis_ik, left=np.nan, right=np.nan))
    stride_time = float(strides.mean())
    _write_reference(folder, stride_time, coords, coords_sd, desc, grf, grf_sd)
    write_table(folder / "ik.sto", ik.time, ik.coordinate_names,
                np.column_stack([np.degrees(ik.q[:, j]) if desc.coordinate(n).kind == "rotational" else ik.q[:, j]
                                 for j, n in enumerate(ik.coordinate_names)]), in_degrees=True)
    desc.save(folder / "model.json")
    marker_set.save(folder / "markers.json")
    emg_info = None
    if emg_file is not None or analogs is not None:
        emg = read_emg(emg_file) if emg_file is not None else analogs
        emg_info = _emg_reference(folder, emg, cycles, options.emg_map, desc.muscle_names)

    a = desc.anthropometry
    task = {
        "speed": float(speed), "stride_time": stride_time,
        "stride_time_sd": float(strides.std(ddof=1) if len(strides) > 1 else 0.0),
        "n_cycles": len(cycles), "cycles": [list(c) for c in cycles], "rejected_cycles": [list(c) for c in rejected],
        "heel_strikes": {s: [float(t) for t in v] for s, v in hs.items()},
        "treadmill": bool(treadmill), "belt_speed": belt if treadmill else None, "pelvis_speed": pelvis_speed,
        "mass": float(a.mass), "height": float(a.height), "leg_length": float(a.leg_length), "mass_from_grf": grf_mass,
        "dimensionless_speed": dimensionless_speed(speed, a.leg_length),
        "dimensionless_stride_time": dimensionless_stride_time(stride_time, a.leg_length),
        "subject": options.name or markers_file.stem, "model": desc.name, "preset": options.preset, "strength": options.strength,
        "lab_frame": frame, "foot_assignment": feet.info,
        "ik": {"source": str(ik_file) if ik_file else "markers",
               "rms_error_m": {"mean": float(np.mean(ik.rms_error)), "max": float(np.max(ik.rms_error))},
               "marker_rms_m": ik.marker_rms, **({"dropped_out_of_plane": imported.out_of_plane,
                                                   "unusable_columns": imported.unusable} if ik_file else {})},
        "static": calibration, "emg": emg_info, "marker_names": names,
        "sources": {"markers": str(markers_file), "grf": str(grf_file) if grf_file else None,
                    "static": str(static_file) if static_file else None, "emg": str(emg_file) if emg_file else None},
    }
    atomic_write_text(folder / "task.json", json.dumps(plain_values(task), indent=1) + "\n")
    return task


def _walking_speed(markers: Markers, feet, cycles, options: PrepareOptions) -> tuple[float, bool, float, float]:
    """(speed, treadmill?, belt speed (0 overground), pelvis speed) — see the module docstring."""
    pelvis_labels = [m for m in markers.labels if m in PELVIS_MARKERS]
    pelvis = (np.mean([markers[m][:, 0] for m in pelvis_labels], axis=0) if pelvis_labels
              else np.nanmean(markers.xyz[:, :, 0], axis=1))
    pelvis_speed = cyc.overground_speed(markers.time, pelvis, cycles)
    treadmill = options.treadmill if options.treadmill is not None else abs(pelvis_speed) < TREADMILL_PELVIS_SPEED
    belt = _belt_speed(markers, feet, options.threshold) if treadmill else 0.0
    speed = options.speed if options.speed is not None else belt + pelvis_speed
    if not 0.1 < speed < 4.0:
        raise DataError(f"walking speed {speed:.2f} m/s is outside 0.1-4 m/s; check the lab frame and units "
                        "(or give --speed)")
    return float(speed), bool(treadmill), float(belt), float(pelvis_speed)


def _mass_from_grf(feet, cycles, mass: float) -> float:
    """Body mass (kg) the mean vertical GRF over whole cycles implies; refused when ``mass`` is far off."""
    weight = [np.mean(np.interp(np.linspace(a, b, 500), feet.time, feet.force["r"][:, 1] + feet.force["l"][:, 1]))
              for a, b in cycles]
    grf_mass = float(np.mean(weight) / STANDARD_GRAVITY)
    if abs(grf_mass - mass) > MASS_TOLERANCE * mass:
        raise DataError(f"--mass is {mass:g} kg but the vertical GRF averages {grf_mass:.1f} kg over the "
                        "cycles; check the mass (kg, not lb) and the force units")
    return grf_mass


def _model_names(markers: Markers, options: PrepareOptions, partial: bool = False) -> tuple[Markers, dict]:
    """Lab labels → the preset's marker names (``--marker-map``, side styles); refused when the feet are not named."""
    from gaitioc.data.marker_names import rename_markers

    mapping = {k: v for k, v in options.marker_map.items() if not partial or k in markers.labels}
    markers, info = rename_markers(markers, _known_labels(options.preset), mapping)
    if partial:
        return markers, info
    feet = [s for s in ("r", "l") if not any(n in markers for k in ("heel", "toe") for n in LANDMARKS[f"{k}_{s}"])]
    used = [m for m in markers.labels if m in _known_labels(options.preset)]
    if feet or len(used) < 3:
        what = f"no heel or toe marker of the {' and '.join('right' if s == 'r' else 'left' for s in feet)} foot" \
            if feet else f"only {len(used)} marker(s) of the model's set"
        raise DataError(f"{markers.source or 'markers'}: {what}; unmatched names: "
                        f"{', '.join(info['unmatched']) or 'none'} (map them with --marker-map FILE, lines 'lab = model')")
    return markers, info


def _check_emg_map(options: PrepareOptions) -> None:
    """Every ``--emg-map`` target is a muscle of the preset (checked before the long steps)."""
    muscles = load_preset(options.preset).muscle_names
    for channel, muscle in options.emg_map.items():
        if muscle not in muscles:
            raise DataError(f"EMG channel '{channel}' is mapped to '{muscle}', which is not a muscle of "
                            f"{options.preset} ({', '.join(muscles)})")


def _known_labels(preset: str) -> set[str]:
    """Marker labels the preset's default marker set knows (these must be seen, gaps short)."""
    return set(default_marker_set(load_preset(preset)))


def _subject_model(options: PrepareOptions, static_file, frame, say):
    """The scaled description, its marker set, and the static calibration summary (or None)."""
    base = load_preset(options.preset)
    refit = fit_paths if options.refit_paths else None
    if static_file is not None:
        static, _, _ = _read_markers(Path(static_file))
        static, _ = _model_names(static, options, partial=True)
        static = apply_frame(static, frame)
        _check_marker_units(static)
        say("scaling the model to the static trial ...")
        cal = calibrate(base, static, options.mass, options.height, refit_paths=refit, strength=options.strength)
        return cal.description, cal.marker_set, cal.summary()
    if options.height is None:
        raise DataError("give --height (or a --static trial with a head marker) to scale the model")
    say("scaling the model to mass and height ...")
    desc = scale(base, mass=options.mass, height=options.height, leg_length=options.leg_length, refit_paths=refit,
                 strength=options.strength)
    return desc, default_marker_set(desc), None


def _import_ik(path: Path, desc, say):
    """An OpenSim IK result (.mot, degrees honoured) on the model's coordinates; dropped columns noted."""
    from gaitioc.data.from_ik import import_ik

    imported = import_ik(path, desc, turn_around=False)
    for note in imported.notes:
        say(f"note: {note}")
    return imported.ik, imported


def _prepare_from_ik(folder: Path, ik_file: Path, grf_file: Path, options: PrepareOptions, emg_file,
                     external_loads, say) -> dict:
    """The reference folder from an OpenSim IK result and GRF without markers (see :mod:`gaitioc.data.from_ik`)."""
    from gaitioc.data import from_ik as fi

    _check_emg_map(options)
    if emg_file is not None:
        raise DataError("--emg is not supported with --ik without markers yet")
    base = load_preset(options.preset)
    forces = _read_forces(grf_file, external_loads)
    imported = fi.import_ik(ik_file, base)
    for note in imported.notes:
        say(f"note: {note}")
    ik = imported.ik
    forces, frame = fi.check_forces_frame(forces, imported.reversed)
    feet = fi.assign(smooth_forces(forces), base, ik)
    ev = fi.combine_events(feet, fi.kinematic_events(base, ik), options.threshold)
    t_lo, t_hi = max(ik.time[0], feet.time[0]), min(ik.time[-1], feet.time[-1])
    pelvis_x = ik.coordinate("pelvis_tx")
    cycles = fi.full_cycles(ev, t_lo, t_hi)
    halves = [] if cycles else fi.half_cycles(ev, t_lo, t_hi)
    if cycles:
        strides = np.array([b - a for a, b in cycles])
        coords, coords_sd = _average_coordinates(ik, cycles, 0.0)
        grf, grf_sd = _average_grf(feet, cycles, 0.0, np.interp(feet.time, ik.time, pelvis_x))
        spans, stride_time = cycles, float(strides.mean())
        stride_sd = float(strides.std(ddof=1) if len(strides) > 1 else 0.0)
        kind = f"{len(cycles)} full cycle(s)"
    elif halves:
        mean, sd, g, g_sd, durations = fi.half_cycle_average(ik, feet, halves)
        coords, coords_sd, grf, grf_sd = fi.mirror_to_full(mean, sd, g, g_sd)
        spans, stride_time = [(a, b) for a, b, _ in halves], float(2 * durations.mean())
        stride_sd = float(2 * durations.std(ddof=1)) if len(durations) > 1 else 0.0
        kind = f"{len(halves)} half cycle(s), mirrored (left/right symmetry)"
    else:
        ev_text = "; ".join(f"{s}: heel strikes {np.round(ev.hs[s], 3).tolist()} ({len(ev.hs_force[s])} on a plate)"
                            for s in ("r", "l"))
        raise DataError(f"{grf_file}: no full or half gait cycle during which both feet's GRF is recorded "
                        f"(a foot in stance off the plates) within the IK's {ik.time[0]:.2f}-{ik.time[-1]:.2f} s; {ev_text}")
    say(f"{kind}, stride time {stride_time:.3f} s")
    t0 = np.array([a for a, _ in spans])
    t1 = np.array([b for _, b in spans])
    pelvis_speed = float((np.interp(t1, ik.time, pelvis_x) - np.interp(t0, ik.time, pelvis_x)).sum() / (t1 - t0).sum())
    speed = options.speed if options.speed is not None else pelvis_speed
    if not 0.1 < speed < 4.0:
        raise DataError(f"walking speed {speed:.2f} m/s (pelvis_tx of {ik_file}) is outside 0.1-4 m/s; give --speed")
    grf_mass, mass_method, measured_stride = fi.mean_weight_mass(feet, spans), "mean vertical GRF over the cycles", None
    by_impulse = None if cycles else fi.stance_impulse_mass(feet, ev)
    if by_impulse is not None:
        grf_mass, measured_stride = by_impulse
        mass_method = "vertical impulse of one plate stance per foot / (g x stride time)"
    if options.mass is not None and abs(grf_mass - options.mass) > MASS_TOLERANCE * options.mass:
        raise DataError(f"--mass is {options.mass:g} kg but the vertical GRF averages {grf_mass:.1f} kg over the "
                        "cycles; check the mass (kg, not lb) and the force units")
    mass = options.mass if options.mass is not None else grf_mass
    height, leg, height_source = options.height, options.leg_length, "--height"
    if height is None:
        k = float(np.mean(ik.coordinate("pelvis_ty"))) / fi.standing_pelvis_height(base)
        a0 = base.anthropometry
        height, leg, height_source = a0.height * k, leg or a0.leg_length * k, "mean pelvis_ty of the IK vs the model's"
        say(f"height {height:.2f} m estimated from the pelvis height in the IK (give --height to set it)")
    say("scaling the model to mass and height ...")
    desc = scale(base, mass=mass, height=height, leg_length=leg,
                 refit_paths=fit_paths if options.refit_paths else None, strength=options.strength)
    _write_reference(folder, stride_time, coords, coords_sd, desc, grf, grf_sd)
    write_table(folder / "ik.sto", ik.time, ik.coordinate_names,
                np.column_stack([np.degrees(ik.q[:, j]) if desc.coordinate(n).kind == "rotational" else ik.q[:, j]
                                 for j, n in enumerate(ik.coordinate_names)]), in_degrees=True)
    desc.save(folder / "model.json")
    a = desc.anthropometry
    task = {
        "speed": float(speed), "stride_time": stride_time, "stride_time_sd": stride_sd,
        "n_cycles": len(spans), "cycle_kind": "full" if cycles else "half",
        "cycles": [list(c) for c in spans], "half_cycles": [list(h) for h in halves], "rejected_cycles": [],
        "heel_strikes": {s: [float(t) for t in v] for s, v in ev.hs.items()}, "events": fi.describe_events(ev),
        "treadmill": False, "belt_speed": None, "pelvis_speed": pelvis_speed,
        "mass": float(a.mass), "height": float(a.height), "leg_length": float(a.leg_length), "mass_from_grf": grf_mass,
        "mass_source": "--mass" if options.mass is not None else mass_method, "stride_time_heel_to_heel": measured_stride,
        "height_source": height_source,
        "dimensionless_speed": dimensionless_speed(speed, a.leg_length),
        "dimensionless_stride_time": dimensionless_stride_time(stride_time, a.leg_length),
        "subject": options.name or ik_file.stem, "model": desc.name, "preset": options.preset, "strength": options.strength,
        "lab_frame": frame, "foot_assignment": feet.info,
        "ik": {"source": str(ik_file), "rms_error_m": None, "marker_rms_m": {},
               "dropped_out_of_plane": imported.out_of_plane, "unusable_columns": imported.unusable,
               "notes": imported.notes},
        "static": None, "emg": None,
        "sources": {"markers": None, "ik": str(ik_file), "grf": str(grf_file),
                    "external_loads": str(external_loads) if external_loads else None},
    }
    atomic_write_text(folder / "task.json", json.dumps(plain_values(task), indent=1) + "\n")
    return task
