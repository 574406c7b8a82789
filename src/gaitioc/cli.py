"""Command-line interface: each command parses options, calls one library function, writes output.

User mistakes (bad files, impossible anthropometry, unknown presets) end with a one-line message on
stderr and exit code 2; no traceback.
"""
from __future__ import annotations

import sys
from pathlib import Path
from typing import Optional

import typer

from gaitioc.errors import GaitiocError

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  help="Inverse optimal control of human gait with musculoskeletal models.")
model_app = typer.Typer(no_args_is_help=True, help="Model presets, scaling and OpenSim export.")
app.add_typer(model_app, name="model")

PresetOpt = typer.Option("gait11dof18musc", "--preset", help="gait9dof18musc | gait11dof18musc | gait12dof18musc")
DescOpt = typer.Option(None, "--description", help="A model description JSON file (instead of --preset).")
MassOpt = typer.Option(None, "--mass", help="Subject body mass (kg).")
HeightOpt = typer.Option(None, "--height", help="Subject height (m).")
LegOpt = typer.Option(None, "--leg-length", help="Subject leg length (m): hip joint centre to floor.")


def resolve_model(preset: str, description: Optional[Path], mass: Optional[float], height: Optional[float],
                  leg_length: Optional[float]):
    """The description named by the options, scaled to the subject when anthropometry is given."""
    from gaitioc.model import ModelDescription, load_preset

    desc = ModelDescription.load(description) if description else load_preset(preset)
    if mass is None and height is None and leg_length is None:
        return desc
    from gaitioc.model.pathfit import fit_paths
    from gaitioc.model.scaling import scale

    base = desc.anthropometry
    return scale(desc, mass=mass if mass is not None else base.mass,
                 height=height if height is not None else base.height,
                 leg_length=leg_length, refit_paths=fit_paths)


@model_app.command("show")
def model_show(preset: str = PresetOpt, description: Optional[Path] = DescOpt, mass: Optional[float] = MassOpt,
               height: Optional[float] = HeightOpt, leg_length: Optional[float] = LegOpt) -> None:
    """Print a summary of a model: DoFs, muscles, contacts, total mass."""
    from gaitioc.model.summary import summary

    typer.echo(summary(resolve_model(preset, description, mass, height, leg_length)))


@model_app.command("export")
def model_export(out: Path = typer.Option(..., "--out", help="The .osim file to write."),
                 preset: str = PresetOpt, description: Optional[Path] = DescOpt,
                 mass: Optional[float] = MassOpt, height: Optional[float] = HeightOpt,
                 leg_length: Optional[float] = LegOpt,
                 paths: str = typer.Option("polynomial", "--paths",
                                           help="polynomial (the smooth paths we optimise) | geometry (published path points)"),
                 save_description: Optional[Path] = typer.Option(None, "--save-description",
                                                                 help="Also write the (scaled) description JSON.")) -> None:
    """Write an OpenSim .osim model built with the opensim API (in a worker process)."""
    from gaitioc.opensim_backend.client import export_osim

    if paths not in ("polynomial", "geometry"):
        raise GaitiocError(f"--paths must be 'polynomial' or 'geometry', got '{paths}'")
    desc = resolve_model(preset, description, mass, height, leg_length)
    out.parent.mkdir(parents=True, exist_ok=True)
    export_osim(desc, str(out), paths=paths)
    if save_description:
        desc.save(save_description)
    typer.echo(f"wrote {out} ({desc.name}, {desc.total_mass:.2f} kg)")


@model_app.command("verify")
def model_verify(preset: str = PresetOpt, description: Optional[Path] = DescOpt, mass: Optional[float] = MassOpt,
                 height: Optional[float] = HeightOpt, leg_length: Optional[float] = LegOpt,
                 states: int = typer.Option(50, "--states", min=1, help="Random states to compare.")) -> None:
    """Compare our CasADi dynamics with OpenSim evaluating the exported model."""
    from gaitioc.model.verify import compare_with_opensim

    errors = compare_with_opensim(resolve_model(preset, description, mass, height, leg_length), n=states)
    for name, err in errors.items():
        typer.echo(f"{name:<24} max relative difference {err:.2e}")


def _write_solution(sol, model, out: Path, full_cycle: bool) -> None:
    out.mkdir(parents=True, exist_ok=True)
    sol.save(out)
    if full_cycle and sol.success:
        sol.full_cycle().save(out / "full_cycle")
    if sol.success:
        from gaitioc.analysis.gait import gait_checks

        checks = gait_checks(sol, model)
        typer.echo(f"{sol.status}: {sol.iterations} iterations, {sol.solve_time_s:.2f} s, objective {sol.objective:.4g}")
        typer.echo("cost vector: " + ", ".join(f"{k}={v:.4g}" for k, v in sol.cost_vector.items()))
        typer.echo(f"stance r/l {checks.stance_fraction['r']:.2f}/{checks.stance_fraction['l']:.2f} of the cycle, "
                   f"peak vertical GRF {checks.peak_vertical_grf_bw:.2f} BW, walking: {checks.is_walking()}")
        typer.echo(f"wrote {out}")
    else:
        typer.echo(f"gaitioc: solver failed: {sol.message} (after {sol.iterations} iterations, max constraint "
                   f"violation {sol.max_constraint_violation:.2e}); {out}/summary.json records it", err=True)
        raise typer.Exit(1)


def _task(speed: float, stride_time: Optional[float], nodes: int, scheme: str):
    from gaitioc.ocp.task import GaitTask

    return GaitTask(speed=speed, stride_time=stride_time, nodes=nodes, scheme=scheme).validate()


SpeedOpt = typer.Option(..., "--speed", help="Average walking speed (m/s).")
StrideOpt = typer.Option(1.0, "--stride-time", help="Stride time (s); the problem covers half of it.")
NodesOpt = typer.Option(15, "--nodes", help="Mesh intervals over the half cycle.")
SchemeOpt = typer.Option("trapezoidal", "--scheme", help="trapezoidal | hermite-simpson")
WeightsOpt = typer.Option("torso=0.5,com_acc=0.5,slide=0.5,stability=0.5", "--weights",
                          help="Cost weights name=value,... (effort and passive default to 1).")
OutOpt = typer.Option(..., "--out", help="Output folder.")
FullOpt = typer.Option(False, "--full-cycle", help="Also write the mirrored full gait cycle.")


@app.command("predict")
def predict_cmd(speed: float = SpeedOpt, stride_time: float = StrideOpt, nodes: int = NodesOpt,
                scheme: str = SchemeOpt, weights: str = WeightsOpt, out: Path = OutOpt,
                preset: str = PresetOpt, description: Optional[Path] = DescOpt, mass: Optional[float] = MassOpt,
                height: Optional[float] = HeightOpt, leg_length: Optional[float] = LegOpt,
                full_cycle: bool = FullOpt) -> None:
    """Predict a half gait cycle by direct collocation (eq. 4.1 with the given weights)."""
    from gaitioc.ocp.solve import gait_model, predict
    from gaitioc.ocp.terms import default_weights, parse_weights

    task = _task(speed, stride_time, nodes, scheme)
    w = default_weights(**parse_weights(weights))
    model = gait_model(resolve_model(preset, description, mass, height, leg_length))
    _write_solution(predict(model, task, w), model, out, full_cycle)


@app.command("track")
def track_cmd(reference: list[Path] = typer.Option(..., "--reference",
                                                    help="Coordinates .sto/.mot, then a GRF .sto/.mot (repeat the option)."),
              speed: float = SpeedOpt, stride_time: float = StrideOpt, nodes: int = NodesOpt,
              scheme: str = SchemeOpt, weights: str = WeightsOpt, out: Path = OutOpt,
              preset: str = PresetOpt, description: Optional[Path] = DescOpt, mass: Optional[float] = MassOpt,
              height: Optional[float] = HeightOpt, leg_length: Optional[float] = LegOpt,
              full_cycle: bool = FullOpt) -> None:
    """Track reference joint angles and GRF (eq. 4.9-4.10) over a half gait cycle."""
    from gaitioc.ocp.reference import Reference
    from gaitioc.ocp.solve import gait_model, track
    from gaitioc.ocp.terms import default_weights, parse_weights

    if len(reference) not in (1, 2):
        raise GaitiocError("--reference takes a coordinates file and optionally a GRF file")
    for f in reference:
        if not f.is_file():
            raise GaitiocError(f"reference file not found: {f}")
    ref = Reference.from_files(reference[0], reference[1] if len(reference) > 1 else None)
    task = _task(speed, stride_time, nodes, scheme)
    w = default_weights(**parse_weights(weights))
    model = gait_model(resolve_model(preset, description, mass, height, leg_length))
    _write_solution(track(model, task, w, ref), model, out, full_cycle)


@app.command("demo")
def demo(out: Path = typer.Option(Path("out/demo"), "--out", help="Output folder.")) -> None:
    """Show what gaitioc does today on its embedded default: the thesis's synthetic subject.

    Scales gait11dof18musc to 64.9 kg, 1.71 m, leg 0.87 m (thesis Ch. 4.3.1), refits its muscle
    paths, exports it to OpenSim, checks our dynamics against OpenSim on random states, and predicts
    the synthetic reference gait of Ch. 4.3.1 (1.2 m/s, 1 Hz stride, all tunable weights 0.5).
    """
    import json
    import time

    from gaitioc.model.summary import summary
    from gaitioc.model.verify import compare_with_opensim
    from gaitioc.opensim_backend.client import export_osim

    t0 = time.perf_counter()
    desc = resolve_model("gait11dof18musc", None, 64.9, 1.71, 0.87)
    typer.echo(summary(desc))
    out.mkdir(parents=True, exist_ok=True)
    export_osim(desc, str(out / "model.osim"))
    desc.save(out / "model.json")
    errors = compare_with_opensim(desc, n=50)
    typer.echo("CasADi dynamics vs OpenSim 4.6 on 50 random states (max relative difference):")
    for name, err in errors.items():
        typer.echo(f"  {name:<24} {err:.2e}")
    from gaitioc.analysis.gait import gait_checks
    from gaitioc.ocp.solve import gait_model, predict
    from gaitioc.ocp.task import GaitTask
    from gaitioc.ocp.terms import default_weights

    model = gait_model(desc)
    sol = predict(model, GaitTask(speed=1.2, stride_time=1.0, nodes=15),
                  default_weights(torso=0.5, com_acc=0.5, slide=0.5, stability=0.5))
    sol.save(out / "predict")
    checks = gait_checks(sol, model) if sol.success else None
    typer.echo(f"predicted half gait cycle at 1.2 m/s: {sol.status}, {sol.iterations} iterations, "
               f"{sol.solve_time_s:.1f} s" + (f"; stance {checks.stance_fraction['r']:.0%}, peak vertical GRF "
                                               f"{checks.peak_vertical_grf_bw:.2f} BW, walking: {checks.is_walking()}"
                                               if checks else ""))
    summary_path = out / "summary.json"
    tmp = summary_path.with_suffix(".tmp")
    tmp.write_text(json.dumps({"model": desc.name, "total_mass": desc.total_mass, "oracle_max_rel_diff": errors,
                               "prediction": {"status": sol.status, "cost_vector": sol.cost_vector,
                                              "gait_checks": checks.to_dict() if checks else None},
                               "wall_time_s": time.perf_counter() - t0}, indent=1))
    tmp.replace(summary_path)
    typer.echo(f"wrote {out}/model.osim, model.json, predict/, summary.json")


def main(argv: Optional[list[str]] = None) -> None:
    """Entry point: run the app, turning user errors into one line on stderr and exit code 2."""
    try:
        app(args=argv)
    except GaitiocError as exc:
        print(f"gaitioc: error: {exc}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()
