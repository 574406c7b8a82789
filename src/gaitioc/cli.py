"""Command-line interface: each command parses its options, calls the library, writes one folder.

Nothing here decides anything a notebook user would miss: the work is in the library functions
each command names. Each command imports its part of the library when it runs, so that starting
the tool (``--help``, ``model show``) does not load CasADi, matplotlib and OpenSim clients at once.
User mistakes (bad files, impossible anthropometry, unknown presets) end with a one-line message on
stderr and exit code 2; no traceback.
"""
from __future__ import annotations

import sys
from pathlib import Path
from typing import Optional

import typer

from gaitioc.errors import GaitiocError
from gaitioc.io.outputs import check_input_file, check_output, check_output_file

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  help="Inverse optimal control of human gait with musculoskeletal models.")
model_app = typer.Typer(no_args_is_help=True, help="Model presets, scaling and OpenSim export.")
app.add_typer(model_app, name="model")

PresetOpt = typer.Option("gait11dof18musc", "--preset", help="gait9dof18musc | gait11dof18musc | gait12dof18musc")
DescOpt = typer.Option(None, "--description", help="A model description JSON file (instead of --preset).")
MassOpt = typer.Option(None, "--mass", help="Subject body mass (kg).")
HeightOpt = typer.Option(None, "--height", help="Subject height (m).")
LegOpt = typer.Option(None, "--leg-length", help="Subject leg length (m): hip joint centre to floor.")
SpeedOpt = typer.Option(..., "--speed", help="Average walking speed (m/s).")
StrideOpt = typer.Option(1.0, "--stride-time", help="Stride time (s); the problem covers half of it.")
NodesOpt = typer.Option(15, "--nodes", help="Mesh intervals over the half cycle.")
SchemeOpt = typer.Option("trapezoidal", "--scheme", help="trapezoidal | hermite-simpson")
WeightsOpt = typer.Option("", "--weights", help="Cost weights name=value,... (every term defaults to its "
                          "default weight, 1 for the terms of eq. 4.1).")
OutOpt = typer.Option(..., "--out", help="Output folder.")
FullOpt = typer.Option(False, "--full-cycle", help="Also write the mirrored full gait cycle.")
ReferenceOpt = typer.Option(None, "--reference", help="A reference folder (gaitioc prepare), or a coordinates "
                            ".sto/.mot then a GRF .sto/.mot (repeat the option).")


def _model(preset: str, description: Optional[Path], mass, height, leg_length):
    from gaitioc.data.subject import subject_model

    return subject_model(preset, description, mass, height, leg_length)


# -- model ------------------------------------------------------------------------------------------
@model_app.command("show")
def model_show(preset: str = PresetOpt, description: Optional[Path] = DescOpt, mass: Optional[float] = MassOpt,
               height: Optional[float] = HeightOpt, leg_length: Optional[float] = LegOpt) -> None:
    """Print a summary of a model: DoFs, muscles, contacts, total mass."""
    from gaitioc.model.summary import summary

    typer.echo(summary(_model(preset, description, mass, height, leg_length)))


@model_app.command("export")
def model_export(out: Path = typer.Option(..., "--out", help="The .osim (or .xml MJCF) file to write."),
                 preset: str = PresetOpt, description: Optional[Path] = DescOpt,
                 mass: Optional[float] = MassOpt, height: Optional[float] = HeightOpt,
                 leg_length: Optional[float] = LegOpt,
                 paths: str = typer.Option("polynomial", "--paths",
                                           help="polynomial (the smooth paths we optimise) | geometry (published path points)"),
                 save_description: Optional[Path] = typer.Option(None, "--save-description",
                                                                 help="Also write the (scaled) description JSON."),
                 fmt: str = typer.Option("osim", "--format", help="osim | mjcf (MuJoCo; muscles are applied by "
                                         "gaitioc.mujoco_backend.twin, see docs/rl.md)"),
                 exo: Optional[str] = typer.Option(None, "--exo", help="Attach an exoskeleton: a bundled device "
                                                   "(indego) or a device JSON; its segments are exported as "
                                                   "bodies welded to the human's.")) -> None:
    """Write an OpenSim .osim model (built with the opensim API in a worker process) or a MuJoCo MJCF."""
    if fmt not in ("osim", "mjcf"):
        raise GaitiocError(f"--format must be 'osim' or 'mjcf', got '{fmt}'")
    if paths not in ("polynomial", "geometry"):
        raise GaitiocError(f"--paths must be 'polynomial' or 'geometry', got '{paths}'")
    check_output_file(out)
    desc = _model(preset, description, mass, height, leg_length)
    if exo:
        from gaitioc.exo.device import attach, load_device

        desc = attach(desc, load_device(exo), lumped=False)
    out.parent.mkdir(parents=True, exist_ok=True)
    if fmt == "mjcf":
        from gaitioc.io.files import atomic_write_text
        from gaitioc.mujoco_backend.mjcf import to_mjcf

        atomic_write_text(out, to_mjcf(desc))
    else:
        from gaitioc.opensim_backend.client import export_osim

        export_osim(desc, str(out), paths=paths)
    if save_description:
        desc.save(save_description)
    typer.echo(f"wrote {out} ({desc.name}, {desc.total_mass:.2f} kg)")


@model_app.command("verify")
def model_verify(preset: str = PresetOpt, description: Optional[Path] = DescOpt, mass: Optional[float] = MassOpt,
                 height: Optional[float] = HeightOpt, leg_length: Optional[float] = LegOpt,
                 states: int = typer.Option(50, "--states", min=1, help="Random states to compare.")) -> None:
    """Compare our CasADi dynamics with OpenSim evaluating the exported model."""
    from gaitioc.opensim_backend.verify import compare_with_opensim

    errors = compare_with_opensim(_model(preset, description, mass, height, leg_length), n=states)
    for name, err in errors.items():
        typer.echo(f"{name:<24} max relative difference {err:.2e}")


# -- collocation ------------------------------------------------------------------------------------
def _report_solution(sol, model, out: Path, full_cycle: bool) -> None:
    """Write the solution folder (a failed solve never replaces an earlier output), then say what it
    is (or exit 1 when the solver failed)."""
    from gaitioc.analysis.gait import gait_checks
    from gaitioc.io.outputs import replace_folder

    keep = not sol.success and out.is_dir() and any(out.iterdir())
    if not keep:
        with replace_folder(out, "solution") as tmp:
            sol.save_folder(tmp, full_cycle=full_cycle)
    if not sol.success:
        where = f"the earlier output in {out} is kept" if keep else f"{out}/summary.json records it"
        typer.echo(f"gaitioc: solver failed: {sol.message} (after {sol.iterations} iterations, max constraint "
                   f"violation {sol.max_constraint_violation:.2e}); {where}", err=True)
        raise typer.Exit(1)
    checks = gait_checks(sol, model)
    typer.echo(f"{sol.status}: {sol.iterations} iterations, {sol.solve_time_s:.2f} s, objective {sol.objective:.4g}")
    typer.echo("cost vector: " + ", ".join(f"{k}={v:.4g}" for k, v in sol.cost_vector.items()))
    typer.echo(f"stance r/l {checks.stance_fraction['r']:.2f}/{checks.stance_fraction['l']:.2f} of the cycle, "
               f"peak vertical GRF {checks.peak_vertical_grf_bw:.2f} BW, walking: {checks.is_walking()}"
               + (f" ({'; '.join(checks.failures())})" if checks.failures() else ""))
    typer.echo(f"wrote {out}")


@app.command("predict")
def predict_cmd(speed: float = SpeedOpt, stride_time: float = StrideOpt, nodes: int = NodesOpt,
                scheme: str = SchemeOpt, weights: str = WeightsOpt, out: Path = OutOpt,
                preset: str = PresetOpt, description: Optional[Path] = DescOpt, mass: Optional[float] = MassOpt,
                height: Optional[float] = HeightOpt, leg_length: Optional[float] = LegOpt,
                full_cycle: bool = FullOpt,
                weights_from: Optional[Path] = typer.Option(None, "--weights-from",
                                                           help="A batch folder: take the tunable weights from its "
                                                                "fit ω(v̂, t̂_s) at this speed and stride time.")) -> None:
    """Predict a half gait cycle by direct collocation (eq. 4.1 with the given weights)."""
    from gaitioc.analysis.batch import weights_for_task
    from gaitioc.ocp.solve import gait_model, predict
    from gaitioc.ocp.task import GaitTask, Transcription
    from gaitioc.ocp.terms import default_weights, parse_weights

    check_output(out)
    task, mesh = GaitTask(speed=speed, stride_time=stride_time).validate(), Transcription(nodes, scheme)
    w = default_weights(**parse_weights(weights))
    desc = _model(preset, description, mass, height, leg_length)
    if weights_from is not None:
        fitted = weights_for_task(weights_from, speed, stride_time, desc.anthropometry.leg_length)
        w.update(fitted)
        typer.echo("weights from the batch fit: " + ", ".join(f"{k}={v:.3f}" for k, v in fitted.items()))
    model = gait_model(desc)
    _report_solution(predict(model, task, w, transcription=mesh), model, out, full_cycle)


@app.command("track")
def track_cmd(reference: list[Path] = ReferenceOpt,
              speed: Optional[float] = typer.Option(None, "--speed", help="Average walking speed (m/s); default "
                                                    "from a reference folder's task.json."),
              stride_time: Optional[float] = typer.Option(None, "--stride-time", help="Stride time (s); default "
                                                          "from a reference folder, else 1.0."),
              nodes: int = NodesOpt, scheme: str = SchemeOpt, weights: str = WeightsOpt, out: Path = OutOpt,
              preset: str = PresetOpt, description: Optional[Path] = DescOpt, mass: Optional[float] = MassOpt,
              height: Optional[float] = HeightOpt, leg_length: Optional[float] = LegOpt,
              full_cycle: bool = FullOpt) -> None:
    """Track reference joint angles and GRF (eq. 4.9-4.10) over a half gait cycle."""
    from gaitioc.ioc.reference import cycle_kind
    from gaitioc.ioc.setup import resolve_reference
    from gaitioc.ocp.solve import gait_model, track
    from gaitioc.ocp.task import GaitTask, Transcription
    from gaitioc.ocp.terms import default_weights, parse_weights

    check_output(out)
    ref = resolve_reference(reference, speed, stride_time, require_grf=False)
    if ref.speed is None:
        raise GaitiocError("--speed is required (or a reference folder with task.json)")
    cycle_kind(ref.read(), ref.stride_time or 1.0)  # at least half a stride, checked before any slow step
    if description is None and all(v is None for v in (mass, height, leg_length)):
        description = ref.model
    task = GaitTask(speed=ref.speed, stride_time=ref.stride_time or 1.0).validate()
    w = default_weights(**parse_weights(weights))
    model = gait_model(_model(preset, description, mass, height, leg_length))
    _report_solution(track(model, task, w, ref.read(model.desc.total_mass), transcription=Transcription(nodes, scheme)),
                     model, out, full_cycle)


# -- inverse optimal control ------------------------------------------------------------------------------
def _floats(text: str, what: str) -> list[float]:
    import math

    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise GaitiocError(f"{what} must be comma-separated numbers, got '{text}'") from None
    if not values or not all(math.isfinite(v) for v in values):
        raise GaitiocError(f"{what} must be finite numbers, got '{text}'")
    return values


class _ProgressBar:
    """A rich progress bar over the updates (on a terminal); plain lines otherwise."""

    def __init__(self, total: int, done: int = 0):
        self.total, self.done = total, done
        self._bar = None

    def __enter__(self):
        if sys.stdout.isatty():
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

            self._bar = Progress(TextColumn("IOC"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                                 TextColumn("{task.description}"))
            self._bar.start()
            self._task = self._bar.add_task("", total=self.total, completed=self.done)
        return self

    def __call__(self, record: dict) -> None:
        from gaitioc.reports.progress import describe_update

        if self._bar is None:
            typer.echo(describe_update(record))
        else:
            self._bar.update(self._task, completed=record["update"], description=describe_update(record))

    def __exit__(self, *exc) -> None:
        if self._bar is not None:
            self._bar.stop()


@app.command("ioc")
def ioc_cmd(out: Path = OutOpt, reference: list[Path] = ReferenceOpt,
            speed: Optional[float] = typer.Option(None, "--speed", help="Average walking speed (m/s); "
                                                  "default from a reference folder's task.json."),
            stride_time: Optional[float] = typer.Option(None, "--stride-time", help="Stride time (s); "
                                                        "default from a reference folder's task.json."),
            nodes: int = NodesOpt, preset: str = PresetOpt, description: Optional[Path] = DescOpt,
            mass: Optional[float] = MassOpt, height: Optional[float] = HeightOpt,
            leg_length: Optional[float] = LegOpt,
            init: str = typer.Option("1,1,1,1", "--init", help="Initial tunable weights, comma-separated."),
            tunable: str = typer.Option("torso,com_acc,slide,stability", "--tunable",
                                        help="The tuned terms of J_inner (effort and passive stay 1)."),
            method: str = typer.Option("arioc", "--method", help="arioc | ga | bilevel"),
            max_updates: int = typer.Option(100, "--max-updates", help="AR-IOC updates / GA generations at most."),
            max_evaluations: int = typer.Option(30, "--max-evaluations",
                                                help="bilevel: DC solves (predicts) at most."),
            learning_rate: Optional[float] = typer.Option(None, "--learning-rate", help="AR-IOC η."),
            momentum: Optional[float] = typer.Option(None, "--momentum", help="AR-IOC momentum β."),
            population: Optional[int] = typer.Option(None, "--population", help="GA population (default 40)."),
            outer: Optional[str] = typer.Option(None, "--outer", help="AR-IOC outer objective: difference (eq. 4.6, "
                                                "default) | ratio (relative suboptimality; see docs/ioc_real.md)."),
            fit_subject: bool = typer.Option(True, "--fit-subject/--no-fit-subject",
                                             help="Widen the bounds to contain the reference and, with a lumbar "
                                                  "joint, add a lumbar spring at its mean angle."),
            workers: int = typer.Option(2, "--workers", help="Worker processes for the inner solves."),
            resume: bool = typer.Option(False, "--resume", help="Continue the run in --out from its checkpoint."),
            report: bool = typer.Option(True, "--report/--no-report", help="Write the report folder at the end.")) -> None:
    """Recover cost weights from a reference gait by AR-IOC (Alg. 2), the GA baseline, or the bilevel
    least-squares fit with exact sensitivities."""
    from gaitioc.data.reference_folder import copy_measured
    from gaitioc.ioc import methods
    from gaitioc.ioc.runfolder import RunFolder
    from gaitioc.ioc.setup import check_tunable, resolve_reference, setup_from_reference
    from gaitioc.ocp.task import Transcription
    from gaitioc.reports.ioc import build_report

    folder = RunFolder(out)
    try:
        if resume:
            kind = folder.read_run()["method"]
            limit = {"ga": "generations", "bilevel": "max_evaluations"}.get(kind, "max_updates")
            n = max_evaluations if kind == "bilevel" else max_updates
            extra = {} if kind == "bilevel" else {"workers": workers}
            with _ProgressBar(n, folder.updates_done()) as bar:
                fitted = methods.resume(folder, progress=bar, **extra, **{limit: n})
        else:
            if method == "bilevel":  # one solve at a time: each starts from the best optimum so far
                n = max_evaluations
                estimator = methods.estimator(method, learning_rate=learning_rate, momentum=momentum,
                                              population=population, outer=outer, max_evaluations=n)
            else:
                n, limit = max_updates, "generations" if method == "ga" else "max_updates"
                estimator = methods.estimator(method, workers=workers, learning_rate=learning_rate, momentum=momentum,
                                              population=population, outer=outer, **{limit: n})
            names = check_tunable([n.strip() for n in tunable.split(",") if n.strip()])
            omega0 = _floats(init, "--init")
            if len(omega0) != len(names):
                raise GaitiocError(f"--init has {len(omega0)} weights for {len(names)} tunable terms ({', '.join(names)})")
            if any(w < 0 for w in omega0):
                raise GaitiocError(f"initial weights must be non-negative, got {init}")
            if not reference:
                raise GaitiocError("--reference is required (a reference folder, or a coordinates file and a GRF "
                                   "file) unless --resume")
            folder.check_writable()
            if folder.has_checkpoint():
                raise GaitiocError(f"{out} already holds an IOC run; pass --resume to continue it or choose another --out")
            ref = resolve_reference(reference, speed, stride_time)
            ref.check()
            if description is None and all(v is None for v in (mass, height, leg_length)):
                description = ref.model
            desc = _model(preset, description, mass, height, leg_length)
            setup = setup_from_reference(ref, desc, names, Transcription(nodes), say=typer.echo,
                                         fit_subject=fit_subject)
            if ref.folder is not None:
                copy_measured(ref.folder, out)
            with _ProgressBar(n) as bar:
                fitted = estimator.fit(setup, omega0, folder, progress=bar)
    except BaseException as exc:
        if not isinstance(exc, Exception):  # SIGINT/SIGTERM: main() exits with 130/143
            typer.echo(f"interrupted; the last finished update is checkpointed: gaitioc ioc --resume --out {out}"
                       if folder.has_checkpoint() else "interrupted before the first checkpoint; nothing to resume",
                       err=True)
        raise
    result = fitted.result_
    typer.echo(result.message)
    for note in result.notes:
        typer.echo(f"note: {note}")
    typer.echo("weights: " + ", ".join(f"{k}={v:.3f}" for k, v in result.weights.items())
               + f"  ({result.dc_evaluations} DC evaluations, {result.wall_time_s:.0f} s)")
    if report:
        typer.echo(f"report: {build_report(out)}")


@app.command("report")
def report_cmd(run_dir: Path = typer.Argument(..., help="An IOC run folder (from gaitioc ioc or demo)."),
               out: Optional[Path] = typer.Option(None, "--out", help="Report folder (default RUN_DIR/report).")) -> None:
    """Rebuild the report (figures, animation, tables) of an IOC run."""
    from gaitioc.reports.ioc import build_report

    if not run_dir.is_dir():
        raise GaitiocError(f"run folder not found: {run_dir}")
    typer.echo(f"report: {build_report(run_dir, out)}")


# -- data -----------------------------------------------------------------------------------------------
def _mapping(text: str, what: str) -> dict[str, str]:
    mapping = {}
    for item in (i.strip() for i in text.split(",") if i.strip()):
        if "=" not in item:
            raise GaitiocError(f"{what} entries are name=name, got '{item}'")
        k, v = item.split("=", 1)
        mapping[k.strip()] = v.strip()
    return mapping


@app.command("prepare")
def prepare_cmd(out: Path = OutOpt,
                markers: Optional[Path] = typer.Option(None, "--trc", "--markers",
                                                       help="Walking trial markers: .trc, .c3d (with force platforms) "
                                                            "or .csv; without it, --ik and --grf alone."),
                grf: Optional[Path] = typer.Option(None, "--grf", help="GRF .mot/.sto (an ExternalLoads .xml beside it "
                                                   "is used), .c3d or .csv; default the marker file's platforms."),
                mass: Optional[float] = typer.Option(None, "--mass", help="Subject body mass (kg); with --ik alone "
                                                     "default the mean vertical GRF / g."),
                static: Optional[Path] = typer.Option(None, "--static", help="Static standing trial (.trc/.c3d/.csv): "
                                                      "scales the model and places its markers."),
                emg: Optional[Path] = typer.Option(None, "--emg", help="EMG (.sto/.mot/.csv/.c3d), same clock as the GRF."),
                emg_map: str = typer.Option("", "--emg-map", help="EMG channel=model muscle,... (e.g. TA=tib_ant_r)."),
                marker_map: str = typer.Option("", "--marker-map", help="Lab marker names -> the model's: a file of "
                                               "'lab = model' lines (or JSON), or lab=model,... inline; R/L, r_/l_, "
                                               "Right/Left and _r/_l side styles are recognised without it."),
                ik: Optional[Path] = typer.Option(None, "--ik", help="An OpenSim IK result (.mot): instead of our IK, "
                                                  "or without --trc the kinematics (3D: out-of-plane coordinates dropped)."),
                external_loads: Optional[Path] = typer.Option(None, "--external-loads",
                                                              help="OpenSim ExternalLoads .xml naming the feet."),
                height: Optional[float] = HeightOpt, leg_length: Optional[float] = LegOpt,
                preset: str = typer.Option("gait12dof18musc", "--preset",
                                           help="gait12dof18musc (lumbar joint: the trunk markers move the torso, "
                                                "not the pelvis) | gait11dof18musc | gait9dof18musc"),
                vertical: str = typer.Option("auto", "--vertical", help="Lab vertical axis: auto | x | y | z | -x ..."),
                forward: str = typer.Option("auto", "--forward", help="Walking direction in the lab: auto | +x | -y ..."),
                treadmill: Optional[bool] = typer.Option(None, "--treadmill/--overground",
                                                         help="Default: detected from the pelvis progression."),
                speed: Optional[float] = typer.Option(None, "--speed", help="Walking (belt) speed (m/s), if known."),
                threshold: float = typer.Option(50.0, "--threshold", help="Heel-strike threshold on vertical GRF (N)."),
                name: Optional[str] = typer.Option(None, "--name", help="Subject/trial name for task.json."),
                refit_paths: bool = typer.Option(True, "--refit-paths/--no-refit-paths",
                                                 help="Refit the polynomial muscle paths to the scaled geometry "
                                                      "(~15 s; without it their coefficients are scaled)."),
                strength: str = typer.Option("handsfield", "--strength",
                                             help="Muscle strength of the scaled model: handsfield (per-muscle "
                                                  "volumes from mass × height) | preset (the preset's forces × "
                                                  "(m/m₀)^(2/3), as a ScaleTool-scaled OpenSim model keeps them)."),
                overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing output folder.")) -> None:
    """Turn a lab recording into a reference folder for gaitioc track / ioc (thesis Fig. 4.9)."""
    from gaitioc.data.marker_names import read_marker_map
    from gaitioc.data.prepare import PrepareOptions, prepare

    options = PrepareOptions(mass=mass, height=height, leg_length=leg_length, preset=preset, vertical=vertical,
                             forward=forward, treadmill=treadmill, speed=speed, threshold=threshold,
                             emg_map=_mapping(emg_map, "--emg-map"), name=name, refit_paths=refit_paths, strength=strength,
                             marker_map=read_marker_map(marker_map) if marker_map else {})
    task = prepare(out, markers, grf, options, static_file=static, emg_file=emg, ik_file=ik,
                   external_loads=external_loads, overwrite=overwrite, progress=typer.echo)
    typer.echo(f"{task['n_cycles']} cycle(s): stride time {task['stride_time']:.3f} ± {task['stride_time_sd']:.3f} s, "
               f"speed {task['speed']:.3f} m/s ({'treadmill' if task['treadmill'] else 'overground'}), "
               f"v̂ = {task['dimensionless_speed']:.3f}, mass {task['mass']:.1f} kg"
               + (f", IK RMS marker error {task['ik']['rms_error_m']['mean'] * 100:.1f} cm" if task['ik']['rms_error_m'] else ""))
    typer.echo(f"wrote {out} (next: gaitioc ioc --reference {out} --out RUN)")


@app.command("emg-ratio")
def emg_ratio_cmd(trial: Path = typer.Option(..., "--trial", help="Raw EMG of the trial (.sto/.mot/.csv/.c3d)."),
                  baseline: Path = typer.Option(..., "--baseline", help="Raw EMG of the baseline condition."),
                  channels: str = typer.Option("", "--channels", help="Channels, comma-separated (default all)."),
                  out: Optional[Path] = typer.Option(None, "--out", help="Also write the ratios to this JSON file.")) -> None:
    """Muscle activity ratio (eq. 5.2): integrated rectified EMG of a trial over a baseline's."""
    from gaitioc.data.emg import activity_ratio_files

    ratios = activity_ratio_files(trial, baseline, [c.strip() for c in channels.split(",") if c.strip()] or None, out)
    for channel, ratio in ratios.items():
        typer.echo(f"{channel:<12} {ratio:.3f}")


@app.command("batch")
def batch_cmd(plan: Path = typer.Argument(..., help="PLAN.toml: subjects x conditions (see gaitioc.batch.plan)."),
              out: Path = OutOpt,
              workers: int = typer.Option(2, "--workers", help="Jobs at a time on the local Ray instance."),
              address: Optional[str] = typer.Option(None, "--address", help="Join this Ray cluster (e.g. auto or "
                                                    "host:6379) instead of starting a local one."),
              report: bool = typer.Option(True, "--report/--no-report", help="Write the batch report at the end.")) -> None:
    """Run prepare + IOC for every job of a plan on Ray; rerun to continue (done jobs are kept)."""
    try:
        from gaitioc.batch.runner import run_batch
    except ImportError as exc:
        raise GaitiocError(f"gaitioc batch needs Ray ({exc}); pip install 'gaitioc[batch]'") from None
    from gaitioc.reports.batch import write_batch_report

    check_input_file(plan, "plan")

    def show(event: dict) -> None:
        c = event["counts"]
        line = f"{event['id']}: {event['status']}" + (f" ({event['error']})" if event.get("error") else "")
        typer.echo(f"{line}  [{c.get('done', 0)}/{event['total']} done, {c.get('failed', 0)} failed]")

    result = run_batch(plan, out, address=address, workers=workers, progress=show)
    failed = [k for k, v in result.status.items() if v == "failed"]
    typer.echo(f"{len(result.results)} of {len(result.status)} jobs done, {len(failed)} failed "
               f"({result.wall_time_s:.0f} s); {out}/summary.json")
    if report and result.results:
        typer.echo(f"report: {write_batch_report(out)}")
    if failed:
        raise typer.Exit(1)


rl_app = typer.Typer(no_args_is_help=True, help="Deep RL walking (thesis Ch. 3) on the MuJoCo twin (needs the rl extra).")
app.add_typer(rl_app, name="rl")


@rl_app.command("train")
def rl_train(out: Path = OutOpt,
             config: Optional[Path] = typer.Option(None, "--config", help="CONFIG.toml (see gaitioc.rl.config)."),
             resume: bool = typer.Option(False, "--resume", help="Continue the run in --out from its checkpoint.")) -> None:
    """PPO: the phase-one curriculum (stand, step, move) and, when enabled, phase two (Alg. 1)."""
    import signal

    from gaitioc.rl.train import train

    # a SIGTERM (timeout, kill) unwinds normally, so the env worker processes are closed too
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    if config is None and not resume:
        raise GaitiocError("--config is required (or --resume to continue a run)")
    summary = train(config, out, resume=resume, say=typer.echo)
    typer.echo(f"done: {summary['timesteps']} steps in {summary['wall_s']:.0f} s ({summary['steps_per_s']:.0f} steps/s)")


@rl_app.command("eval")
def rl_eval(run: Path = typer.Argument(..., help="A run folder of gaitioc rl train."),
            episodes: int = typer.Option(20, "--episodes"), max_time: float = typer.Option(10.0, "--max-time"),
            stochastic: bool = typer.Option(False, "--stochastic", help="Sample actions instead of the mean.")) -> None:
    """Roll out the newest policy: survival, speed, steps, symmetry index, spatiotemporal table; RUN/eval.json."""
    from gaitioc.io.files import write_json
    from gaitioc.rl.evaluate import evaluate

    res = evaluate(run, episodes=episodes, max_time=max_time, deterministic=not stochastic)
    write_json(run / "eval.json", res)
    typer.echo(f"{res['walking_episodes']}/{episodes} episodes walk; mean duration {res['mean_duration_s']:.2f} s, "
               f"mean speed {res['mean_speed']:.2f} m/s; wrote {run / 'eval.json'}")


@rl_app.command("video")
def rl_video(run: Path = typer.Argument(..., help="A run folder of gaitioc rl train."),
             out: Path = typer.Option(Path("walk.gif"), "--out"), seconds: float = typer.Option(5.0, "--seconds")) -> None:
    """A GIF of one deterministic episode of the newest policy."""
    from gaitioc.rl.evaluate import video

    n = video(run, out, seconds=seconds)
    typer.echo(f"wrote {out} ({n} frames)")


@rl_app.command("report")
def rl_report(run: Path = typer.Argument(..., help="A run folder of gaitioc rl train."),
              episodes: int = typer.Option(20, "--episodes"),
              compare: list[Path] = typer.Option([], "--compare", help="Another run (e.g. a no-curriculum agent) "
                                                 "for the Friedman/Wilcoxon SI comparison; repeat."),
              dc: Optional[Path] = typer.Option(None, "--dc", help="A DC solution folder (gaitioc predict) of the "
                                                "same model and speed, for the joint-angle correlation."),
              measured: Optional[Path] = typer.Option(None, "--measured", help="A measured reference folder "
                                                      "(gaitioc prepare), for the joint-angle correlation.")) -> None:
    """Return per course, SI box plot, spatiotemporal table beside Table 3.4, SI statistics, joint-angle r; RUN/report/."""
    from gaitioc.reports.rl import build_rl_report

    path = build_rl_report(run, episodes=episodes, compare=compare, dc=dc, measured=measured)
    typer.echo(f"wrote {path}")


@app.command("demo")
def demo(out: Path = typer.Option(Path("out/demo"), "--out", help="Output folder."),
         quick: bool = typer.Option(False, "--quick", help="One initialisation, at most 40 updates (a few minutes)."),
         max_updates: int = typer.Option(100, "--max-updates", help="Updates per trial at most."),
         workers: int = typer.Option(2, "--workers", help="Worker processes for the two solves of an update."),
         check: bool = typer.Option(True, "--check/--no-check", help="Check our dynamics against OpenSim first.")) -> None:
    """The synthetic weight-recovery experiment of the thesis (Ch. 4.3.1, Table 4.1); see gaitioc.demo."""
    from gaitioc.demo import run_demo

    run_demo(out, quick=quick, max_updates=max_updates, workers=workers, check=check, say=typer.echo)


# -- exoskeleton (Ch. 5) -------------------------------------------------------------------------------
exo_app = typer.Typer(no_args_is_help=True, help="Human–exoskeleton gait (thesis Ch. 5).")
app.add_typer(exo_app, name="exo")
ExoOpt = typer.Option("indego", "--exo", help="A bundled device (indego) or a device JSON.")
ExoPresetOpt = typer.Option("gait12dof18musc", "--preset", help="The human model preset (eq. 5.1 needs the lumbar one).")
WeightsFromOpt = typer.Option(None, "--weights-from", help="An IOC run folder: the subject's fitted weights.")
ExoNodesOpt = typer.Option(50, "--nodes", help="Mesh intervals over the half cycle (Ch. 5: 50).")
ScaledSpeedOpt = typer.Option(0.2, "--scaled-speed", help="Walking speed as a scaled speed v/sqrt(g l) (eq. 4.12).")


def _exo_inputs(preset, description, weights_from, weights, exo):
    from gaitioc.exo.device import load_device
    from gaitioc.exo.study import weights_from_run
    from gaitioc.ocp.terms import parse_weights

    human = _model(preset, description, None, None, None)
    w = {"effort": 1.0, "passive": 1.0, "torso_effort": 1.0, "com_acc": 1.0, "slide": 1.0, "stability": 1.0}
    if weights_from is not None:
        w.update(weights_from_run(weights_from))
    w.update(parse_weights(weights))
    return human, load_device(exo), w


@exo_app.command("optimise")
def exo_optimise(out: Path = OutOpt, case: str = typer.Option("all", "--case", help="natural | passive | active | all "
                                                               "(or a comma-separated list)"),
                 weights_from: Optional[Path] = WeightsFromOpt, weights: str = WeightsOpt, exo: str = ExoOpt,
                 preset: str = ExoPresetOpt, description: Optional[Path] = DescOpt, nodes: int = ExoNodesOpt,
                 scaled_speed: float = ScaledSpeedOpt,
                 guess: Optional[Path] = typer.Option(None, "--guess", help="A solution folder to start the first "
                                                      "case from (e.g. a coarser mesh's); default: cold start.")) -> None:
    """Assisted-gait DC with eq. 5.1 for the cases of Ch. 5.2; per-% gait-cycle tables, device file, figures."""
    from gaitioc.exo.assist import CASES
    from gaitioc.exo.study import optimise_cases
    from gaitioc.reports.exo import case_figures

    cases = list(CASES) if case == "all" else [c.strip() for c in case.split(",") if c.strip()]
    unknown = [c for c in cases if c not in CASES]
    if unknown or not cases:
        raise GaitiocError(f"--case must be natural, passive, active or all, got '{case}'")
    human, device, w = _exo_inputs(preset, description, weights_from, weights, exo)
    start = None
    if guess is not None:
        from gaitioc.ocp.solution import Solution

        start = Solution.load(guess)
    optimise_cases(human, device, w, cases, out, nodes, scaled_speed, say=typer.echo, guess=start)
    for path in case_figures(out, cases):
        typer.echo(f"figure: {path}")
    typer.echo(f"wrote {out}")


@exo_app.command("trials")
def exo_trials(out: Path = OutOpt, weights_from: Optional[Path] = WeightsFromOpt, weights: str = WeightsOpt,
               exo: str = ExoOpt, preset: str = ExoPresetOpt, description: Optional[Path] = DescOpt,
               nodes: int = ExoNodesOpt, scaled_speed: float = ScaledSpeedOpt,
               cases: Optional[Path] = typer.Option(None, "--cases", help="An 'exo optimise --case all' folder to "
                                                    "take the references from (else they are solved first)."),
               shifts: str = typer.Option("", "--shifts", help="Phase shifts of trial 3's feedforward profile "
                                          "(fractions of the cycle), e.g. -0.1,-0.05,0.05,0.1.")) -> None:
    """In-silico trials 1-5 of Table 5.1 and the eq. 5.2 muscle-activity ratios (Table 5.2)."""
    from gaitioc.exo.study import run_trials
    from gaitioc.reports.exo import trial_figures

    human, device, w = _exo_inputs(preset, description, weights_from, weights, exo)
    shift_values = _floats(shifts, "--shifts") if shifts.strip() else []
    result = run_trials(human, device, w, out, cases, nodes, scaled_speed, shift_values, say=typer.echo)
    for row in result["table_5_2"]:
        typer.echo(f"{row['emg']:>4} ({row['muscle']}): " + "  ".join(
            f"T{k} {row[f'trial{k}']:.2f} (thesis {row[f'trial{k}_thesis']:.2f})" for k in (2, 3, 4, 5)))
    if result.get("trial6_ratios"):
        typer.echo("trial 6 (phase-based feedforward): " + ", ".join(
            f"{m} {v:.2f}" for m, v in result["trial6_ratios"].items()))
    for path in trial_figures(out, result):
        typer.echo(f"figure: {path}")
    typer.echo(f"wrote {out}")


def _is_usage_error(exc: Exception) -> bool:
    """Click's usage errors (typer vendors click, so they are matched by name)."""
    return any(c.__name__ == "UsageError" for c in type(exc).__mro__) and hasattr(exc, "format_message")


def _command_path(exc) -> str:
    ctx = getattr(exc, "ctx", None)
    words = ctx.command_path.split()[1:] if ctx is not None else []
    return " ".join(["gaitioc", *[w for w in words if w not in ("-m", "gaitioc.cli")]])


def main(argv: Optional[list[str]] = None) -> None:
    """Entry point: run the app, turning user errors into one line on stderr and exit code 2, SIGINT
    and SIGTERM into exit code 130 and 143, and any other error into one line naming the log file
    that holds its traceback (exit code 1)."""
    import numpy as np

    from gaitioc import signals
    from gaitioc.io.crashlog import write_crash_log

    printing = np.get_printoptions()
    np.set_printoptions(legacy="1.25")  # messages show 0.2, not np.float64(0.2)
    handlers = signals.install()
    try:
        code = app(args=argv, standalone_mode=False)
        if isinstance(code, int) and code:  # typer.Exit(code) in a command
            sys.exit(code)
    except typer.Abort:
        print("gaitioc: aborted", file=sys.stderr)
        sys.exit(1)
    except GaitiocError as exc:
        print(f"gaitioc: error: {exc}", file=sys.stderr)
        sys.exit(2)
    except signals.Interrupted as exc:
        print(f"gaitioc: {exc}", file=sys.stderr)
        sys.exit(exc.exit_code)
    except Exception as exc:
        if _is_usage_error(exc):  # an unknown command or option, a missing or malformed value
            if type(exc).__name__ == "NoArgsIsHelpError":
                exc.show()
            else:
                print(f"gaitioc: error: {exc.format_message()} (see {_command_path(exc)} --help)", file=sys.stderr)
            sys.exit(2)
        # an internal error: one line here, the traceback in the log
        log = write_crash_log(argv if argv is not None else sys.argv[1:])
        print(f"gaitioc: internal error: {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''} "
              f"(traceback in {log})", file=sys.stderr)
        sys.exit(1)
    finally:  # leave a calling process (a test, a notebook) as it was
        signals.restore(handlers)
        np.set_printoptions(**printing)


if __name__ == "__main__":
    main()
