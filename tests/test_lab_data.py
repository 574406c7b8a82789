"""The data labs have (issue 11, item 5): IK + GRF without markers, half-cycle references, lab marker names,
.trc headers as OpenSim reads them, columns the model cannot use; malformed inputs end in one line, exit 2."""
import json
from pathlib import Path

import numpy as np
import pytest

from gaitioc.analysis.gait import GaitChecks
from gaitioc.data.marker_names import read_marker_map, rename_markers, split_side
from gaitioc.data.recording import Markers
from gaitioc.data.trc import read_trc, write_trc
from gaitioc.errors import DataError
from gaitioc.io.storage import read_table, write_table
from gaitioc.ioc.reference import fold_half_cycle
from gaitioc.ocp.reference import Reference

FALISSE = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "falisse-subject2-overground"
if not FALISSE.is_dir():
    FALISSE = Path("/work/shared/data/falisse-subject2-overground")
needs_falisse = pytest.mark.skipif(not FALISSE.is_dir(), reason="shared falisse-subject2 data absent")


def _cli(capsys, *args) -> tuple[int, str]:
    from gaitioc.cli import main

    capsys.readouterr()
    try:
        main([str(a) for a in args])
        code = 0
    except SystemExit as exc:
        code = exc.code
    return code, capsys.readouterr().err


def _assert_refused(capsys, out: Path, message: str, *args) -> None:
    code, err = _cli(capsys, *args, "--out", out)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and message.lower() in lines[0].lower(), err
    assert not out.exists() and not [p for p in out.parent.iterdir() if p.name.startswith(f".{out.name}.")]


# -- IK + GRF without markers, on the real trials ----------------------------------------------------
@needs_falisse
@pytest.mark.parametrize("trial", ["14", "27", "65"])
def test_falisse_trial_gives_an_ioc_ready_reference_folder(trial, tmp_path, capsys):
    from gaitioc.ioc.setup import resolve_reference

    out = tmp_path / f"gait_{trial}"
    code, err = _cli(capsys, "prepare", "--ik", FALISSE / f"IK_gait_{trial}.mot", "--grf", FALISSE / f"GRF_gait_{trial}.mot",
                     "--external-loads", FALISSE / f"External_Loads_gait_{trial}.xml", "--no-refit-paths", "--out", out)
    assert code == 0, err
    task = json.loads((out / "task.json").read_text())
    assert task["cycle_kind"] == "half" and "hip_adduction_r" in task["ik"]["dropped_out_of_plane"]
    assert 0.9 < task["stride_time"] < 1.2 and 1.1 < task["speed"] < 1.6 and 50 < task["mass"] < 65
    sources = {e["from"] for side in task["events"]["heel_strikes"].values() for e in side}
    assert sources == {"grf", "kinematics"}  # one foot's second heel strike is off the plates
    t0, t1, lead = task["half_cycles"][0]
    # oracle: the IK file itself at the half cycle's ends (the second half is the mirror image)
    ik = read_table(FALISSE / f"IK_gait_{trial}.mot")
    ref = read_table(out / "coordinates.sto")
    other = "l" if lead == "r" else "r"
    assert ref.column("hip_flexion_r")[0] == pytest.approx(np.interp(t0, ik.time, ik.column(f"hip_flexion_{lead}")), abs=1e-6)
    assert ref.column("knee_angle_r")[100] == pytest.approx(np.interp(t1, ik.time, ik.column(f"knee_angle_{other}")), abs=1e-6)
    grf = read_table(out / "grf.sto")
    assert grf.column("ground_force_r_vy")[1:50].min() > 50.0  # the right foot is on its plate through the first half
    ready = resolve_reference([out])
    assert ready.check() == "full"  # 101 points over the stride, fine for gaitioc ioc / track


@needs_falisse
def test_without_external_loads_the_feet_come_from_the_kinematics(tmp_path, capsys):
    """The plates' sides found from the COP against the model's feet give the ExternalLoads file's half cycle."""
    half = {}
    for name, extra in (("xml", ["--external-loads", FALISSE / "External_Loads_gait_65.xml"]), ("fk", [])):
        out = tmp_path / name
        code, err = _cli(capsys, "prepare", "--ik", FALISSE / "IK_gait_65.mot", "--grf", FALISSE / "GRF_gait_65.mot",
                         "--no-refit-paths", "--out", out, *extra)
        assert code == 0, err
        half[name] = json.loads((out / "task.json").read_text())["half_cycles"]
    assert half["fk"] == half["xml"] and len(half["fk"]) == 1


@needs_falisse
def test_kinematic_heel_strikes_predict_the_plate_ones():
    """Leave one out: Zeni heel strikes shifted by the other foot's plate offset land within 25 ms of the plate's."""
    from gaitioc.data import from_ik as fi
    from gaitioc.data.events import heel_strikes
    from gaitioc.data.filters import smooth_forces
    from gaitioc.data.prepare import _read_forces
    from gaitioc.model import load_preset

    base = load_preset("gait12dof18musc")
    for trial in ("14", "25", "61"):
        imported = fi.import_ik(FALISSE / f"IK_gait_{trial}.mot", base)
        forces, _ = fi.check_forces_frame(_read_forces(FALISSE / f"GRF_gait_{trial}.mot",
                                                       FALISSE / f"External_Loads_gait_{trial}.xml"), imported.reversed)
        feet = fi.assign(smooth_forces(forces), base, imported.ik)
        kin = fi.kinematic_events(base, imported.ik)
        d = {}
        for s in ("r", "l"):
            plate = heel_strikes(feet.time, feet.force[s][:, 1])[0]
            d[s] = kin[s]["hs"][np.argmin(np.abs(kin[s]["hs"] - plate))] - plate
        assert abs(d["r"] - d["l"]) < 0.025, (trial, d)


def _ik_file(path: Path, columns: dict, n: int = 50) -> Path:
    t = np.linspace(0.0, 0.49, n)
    write_table(path, t, list(columns), np.column_stack([np.full(n, v, dtype=float) for v in columns.values()]),
                in_degrees=True)
    return path


def test_imported_ik_reports_what_the_model_cannot_use(tmp_path):
    from gaitioc.data.from_ik import import_ik
    from gaitioc.model import load_preset

    desc = load_preset("gait11dof18musc")
    cols = {n: 0.0 for n in desc.coordinate_names} | {"hip_adduction_r": 3.0, "lumbar_extension": -5.0}
    imported = import_ik(_ik_file(tmp_path / "ik.mot", cols), desc)
    assert imported.out_of_plane == ["hip_adduction_r"] and imported.unusable == ["lumbar_extension"]
    assert any("lumbar_extension" in n for n in imported.notes)


@needs_falisse
def test_strength_preset_keeps_the_preset_forces_scaled_by_mass(tmp_path, capsys):
    """--strength preset: every F_iso is the preset's × (m/m₀)^(2/3) (what a ScaleTool-scaled OpenSim model
    keeps, up to the mass rule); the default (Handsfield volumes) gives other forces; a bad name is one line."""
    from gaitioc.model import load_preset

    args = ["prepare", "--ik", FALISSE / "IK_gait_14.mot", "--grf", FALISSE / "GRF_gait_14.mot",
            "--external-loads", FALISSE / "External_Loads_gait_14.xml", "--no-refit-paths"]
    code, err = _cli(capsys, *args, "--strength", "preset", "--out", tmp_path / "preset")
    assert code == 0, err
    task = json.loads((tmp_path / "preset" / "task.json").read_text())
    assert task["strength"] == "preset"
    scaled = json.loads((tmp_path / "preset" / "model.json").read_text())
    base = load_preset("gait12dof18musc")
    factor = (scaled["anthropometry"]["mass"] / base.anthropometry.mass) ** (2.0 / 3.0)
    forces = {m["name"]: m["max_isometric_force"] for m in scaled["muscles"]}
    for m in base.muscles:
        assert forces[m.name] == pytest.approx(m.max_isometric_force * factor, rel=1e-12)
    code, err = _cli(capsys, *args, "--out", tmp_path / "handsfield")
    assert code == 0, err
    handsfield = json.loads((tmp_path / "handsfield" / "model.json").read_text())
    other = {m["name"]: m["max_isometric_force"] for m in handsfield["muscles"]}
    assert abs(other["tib_ant_r"] / forces["tib_ant_r"] - 1) > 0.5
    _assert_refused(capsys, tmp_path / "bad", "--strength must be one of handsfield, preset", *args, "--strength", "strong")


def test_malformed_ik_inputs_are_refused(tmp_path, capsys):
    from gaitioc.model import load_preset

    names = load_preset("gait12dof18musc").coordinate_names
    ik = _ik_file(tmp_path / "ik.mot", {n: 1.0 for n in names})
    out = tmp_path / "ref"
    _assert_refused(capsys, out, "needs the ground reaction forces (--grf)", "prepare", "--ik", ik)
    _assert_refused(capsys, out, "give a marker file", "prepare", "--grf", ik)
    short = _ik_file(tmp_path / "short.mot", {n: 1.0 for n in names if n != "knee_angle_l"})
    grf = tmp_path / "grf.mot"
    write_table(grf, np.linspace(0, 0.49, 50), [f"ground_force_v{a}" for a in "xyz"] + [f"ground_force_p{a}" for a in "xyz"],
                np.column_stack([np.zeros(50), np.full(50, 600.0), np.zeros((50, 4))]))
    _assert_refused(capsys, out, "lacks coordinate(s) knee_angle_l", "prepare", "--ik", short, "--grf", grf)
    nan = tmp_path / "nan.mot"
    nan.write_text(ik.read_text().replace("\t1\t", "\tnan\t", 1).replace("\t1.0\t", "\tnan\t", 1))
    _assert_refused(capsys, out, "non-finite value 'nan'", "prepare", "--ik", nan, "--grf", grf)
    sideways = tmp_path / "sideways.mot"
    write_table(sideways, np.linspace(0, 0.49, 50), [f"ground_force_v{a}" for a in "xyz"] + [f"ground_force_p{a}" for a in "xyz"],
                np.column_stack([np.zeros((50, 2)), np.full(50, 600.0), np.zeros((50, 3))]))
    _assert_refused(capsys, out, "not y", "prepare", "--ik", ik, "--grf", sideways)
    # standing still: no gait events at all
    _assert_refused(capsys, out, "no full or half gait cycle", "prepare", "--ik", ik, "--grf", grf)


# -- half-cycle references (OpenSim Moco style) -------------------------------------------------------
def _moco_reference(tmp_path: Path, duration: float) -> tuple[Path, Path]:
    t = np.linspace(0.0, duration, 40)
    cols = {"/jointset/groundPelvis/pelvis_tilt/value": -0.05 + 0.02 * t, "/jointset/groundPelvis/pelvis_tx/value": 1.2 * t,
            "/jointset/groundPelvis/pelvis_ty/value": 0.94 + 0 * t, "/jointset/hip_r/hip_flexion_r/value": 0.4 - t,
            "/jointset/hip_r/hip_flexion_r/speed": -1.0 + 0 * t, "/jointset/hip_l/hip_flexion_l/value": -0.2 + t,
            "/forceset/soleus_r/activation": 0.1 + 0 * t}
    coords = write_table(tmp_path / "referenceCoordinates.sto", t, list(cols), np.column_stack(list(cols.values())))
    grf = write_table(tmp_path / "referenceGRF.sto", t,
                      ["ground_force_r_vx", "ground_force_r_vy", "ground_force_l_vx", "ground_force_l_vy"],
                      np.column_stack([0 * t, 600 + 0 * t, 0 * t, 100 * (1 - t)]))
    return coords, grf


def test_a_moco_half_cycle_is_the_half_cycle_reference(tmp_path):
    coords, grf = _moco_reference(tmp_path, 0.5)
    ref = Reference.from_files(coords, grf)
    assert set(ref.coordinates) == {"pelvis_tilt", "pelvis_tx", "pelvis_ty", "hip_flexion_r", "hip_flexion_l"}
    half = fold_half_cycle(ref, 1.0)
    assert half.duration == pytest.approx(0.5)
    assert half.coordinates["hip_flexion_r"] == pytest.approx(0.4 - half.time)  # as given, not folded
    assert half.grf["l"][:, 1] == pytest.approx(100 * (1 - half.time))
    with pytest.raises(DataError, match="shorter than half a gait cycle"):
        fold_half_cycle(ref, 1.2)


def test_ioc_refuses_a_too_short_half_cycle_or_a_whole_trial_before_any_slow_step(tmp_path, capsys):
    coords, grf = _moco_reference(tmp_path, 0.3)
    _assert_refused(capsys, tmp_path / "run", "shorter than half a gait cycle", "ioc", "--reference", coords,
                    "--reference", grf, "--speed", 1.2, "--stride-time", 1.0)
    coords, grf = _moco_reference(tmp_path, 3.0)
    _assert_refused(capsys, tmp_path / "run", "a whole trial", "ioc", "--reference", coords,
                    "--reference", grf, "--speed", 1.2, "--stride-time", 1.0)


# -- markers as labs name them ------------------------------------------------------------------------
def test_side_styles_of_marker_names():
    for label in ("R.Heel", "r_heel", "R_Heel", "RightHeel", "Right.Heel", "heel_r", "Heel.R", "heel_right", "RHeel"):
        assert split_side(label) == ("r", "heel"), label
    assert split_side("LASI") == ("l", "asi") and split_side("Sternum") == (None, "sternum")


def _trc(tmp_path: Path, labels: list[str]) -> Path:
    t = np.linspace(0.0, 0.1, 11)
    xyz = np.random.default_rng(0).normal(size=(11, len(labels), 3))
    return write_trc(tmp_path / "lab.trc", Markers(t, labels, xyz))


def test_lab_names_map_onto_the_model_and_unmatched_are_listed(tmp_path):
    from gaitioc.model import load_preset
    from gaitioc.model.markers import default_marker_set

    known = list(default_marker_set(load_preset("gait12dof18musc")))
    (tmp_path / "map.txt").write_text("# lab = model\nSACRUM = V.Sacral\nHEAD_TOP\tTop.Head\n")
    mapping = read_marker_map(str(tmp_path / "map.txt"))
    assert mapping == {"SACRUM": "V.Sacral", "HEAD_TOP": "Top.Head"}
    markers = read_trc(_trc(tmp_path, ["r_heel", "LeftHeel", "R_Toe_Tip", "SACRUM", "HEAD_TOP", "r_bicep"]))
    renamed, info = rename_markers(markers, known, mapping)
    assert renamed.labels == ["R.Heel", "L.Heel", "R.Toe.Tip", "V.Sacral", "Top.Head", "r_bicep"]
    assert info["unmatched"] == ["r_bicep"]
    with pytest.raises(DataError, match="not in the file: NOPE"):
        rename_markers(markers, known, {"NOPE": "R.Heel"})
    with pytest.raises(DataError, match="not markers of the model: R.Nose"):
        rename_markers(markers, known, {"SACRUM": "R.Nose"})


def test_prepare_refuses_markers_it_cannot_name(tmp_path, capsys):
    trc = _trc(tmp_path, ["foo", "bar", "r_heel"])
    grf = write_table(tmp_path / "grf.mot", np.linspace(0, 0.1, 11), ["ground_force_vy"], np.zeros((11, 1)))
    out = tmp_path / "ref"
    common = ("prepare", "--trc", trc, "--grf", grf, "--mass", 70)
    _assert_refused(capsys, out, "left foot; unmatched names: foo, bar", *common)
    _assert_refused(capsys, out, "not in the file: baz", *common, "--marker-map", "baz=R.Heel")
    _assert_refused(capsys, out, "file not found: nomap.txt", *common, "--marker-map", "nomap.txt")


def test_trc_header_with_runs_of_tabs_and_spaces(tmp_path):
    path = _trc(tmp_path, ["R.Heel", "L.Heel"])
    lines = path.read_text().splitlines()
    lines[1] = lines[1].replace("\t", "\t\t ")
    lines[2] = "  " + lines[2].replace("\t", " \t\t")
    lines[3] = lines[3].replace("\t", " \t")
    (tmp_path / "runs.trc").write_text("\n".join(lines) + "\n")
    a, b = read_trc(path), read_trc(tmp_path / "runs.trc")
    assert b.labels == a.labels and np.array_equal(b.xyz, a.xyz, equal_nan=True)


# -- walking checks --------------------------------------------------------------------------------------
def test_walking_checks_accept_real_gait_peaks_and_say_why_not():
    checks = GaitChecks({"r": 0.62, "l": 0.61}, 1.7, 0.22, 0.0, True, 0.004)
    assert checks.is_walking() and checks.failures() == []
    hopping = GaitChecks({"r": 0.40, "l": 0.62}, 2.3, 0.0, 0.1, False, 0.004)
    reasons = hopping.failures()
    assert not hopping.is_walking() and len(reasons) == 3
    assert "peak vertical GRF 2.30 BW" in reasons[1] and reasons[2].startswith("r stance 40%")


@needs_falisse
def test_a_batch_trial_of_ik_and_grf_is_prepared(tmp_path):
    from gaitioc.batch.jobs import _reference

    params = {"subject": "falisse2", "condition": "gait_23", "mass": 57.0, "height": 1.7, "leg_length": 0.87,
              "coordinates": str(FALISSE / "IK_gait_23.mot"), "grf": str(FALISSE / "GRF_gait_23.mot"),
              "external_loads": str(FALISSE / "External_Loads_gait_23.xml"), "refit_paths": False}
    task = json.loads((_reference(params, tmp_path) / "task.json").read_text())
    assert task["mass"] == pytest.approx(57.0) and task["height_source"] == "--height" and task["cycle_kind"] == "half"
