"""The batch job: prepare one recording (unless given a reference folder), then run IOC on it.

``run_job(params, folder)`` follows the runner's contract (:mod:`gaitioc.batch.runner`): it works
only inside ``folder``, and every stage resumes from what is there — ``reference/`` is prepared once
(written atomically by :func:`gaitioc.data.prepare.prepare`), ``ioc/`` is an IOC run folder whose
checkpoint is continued with ``resume``. A worker killed mid-job therefore loses at most the update
in progress.
"""
from __future__ import annotations

from pathlib import Path

from gaitioc.io.files import read_json
from gaitioc.ioc.arioc import ARIOC
from gaitioc.ioc.runfolder import RUN_FILE, RunFolder

#: Inner solves run in the job's own process: Ray already runs one job per core.
DEFAULT_INNER_WORKERS = 0


def _reference(params: dict, folder: Path) -> Path:
    if params.get("reference"):
        return Path(params["reference"])
    ref = folder / "reference"
    if (ref / "task.json").is_file():
        return ref
    from gaitioc.data.prepare import PrepareOptions, prepare
    from gaitioc.errors import GaitiocError

    if not params.get("trc") and not (params.get("coordinates") and params.get("grf")):
        raise GaitiocError("a trial needs its markers (trc) or OpenSim IK (coordinates) with grf to be prepared, "
                           "or a prepared reference folder")
    options = PrepareOptions(mass=float(params["mass"]), height=params.get("height"),
                             leg_length=params.get("leg_length"), preset=params.get("preset", PrepareOptions.preset),
                             speed=params.get("speed"), refit_paths=bool(params.get("refit_paths", True)),
                             strength=params.get("strength", PrepareOptions.strength),
                             name=f"{params.get('subject')}/{params.get('condition')}")
    prepare(ref, Path(params["trc"]) if params.get("trc") else None, Path(params["grf"]) if params.get("grf") else None,
            options, external_loads=Path(params["external_loads"]) if params.get("external_loads") else None,
            static_file=Path(params["static"]) if params.get("static") else None,
            emg_file=Path(params["emg"]) if params.get("emg") else None,
            ik_file=Path(params["coordinates"]) if params.get("coordinates") else None, overwrite=True)
    return ref


def run_job(params: dict, folder: Path) -> dict:
    """Prepare + IOC for one subject × condition; the result row of the batch summary."""
    from gaitioc.data.reference_folder import copy_measured, read_task
    from gaitioc.ioc.setup import resolve_reference, setup_from_reference
    from gaitioc.model.description import ModelDescription
    from gaitioc.ocp.task import Transcription
    from gaitioc.units import dimensionless_speed, dimensionless_stride_time

    folder = Path(folder)
    ref = _reference(params, folder)
    task = read_task(ref)
    run_dir = folder / "ioc"
    tunable = tuple(params.get("tunable", ("torso", "com_acc", "slide", "stability")))
    init = [float(w) for w in params.get("init", [1.0] * len(tunable))]
    estimator = ARIOC(max_updates=int(params.get("max_updates", 100)),
                      workers=int(params.get("workers", DEFAULT_INNER_WORKERS)),
                      **{k: float(params[k]) for k in ("learning_rate", "momentum") if params.get(k) is not None})
    run_folder = RunFolder(run_dir)
    resume = run_folder.file(RUN_FILE).is_file() and run_folder.has_checkpoint()
    if resume:
        setup = run_folder.load_setup()
    else:
        desc = ModelDescription.load(params["description"] if params.get("description") else ref / "model.json")
        reference = resolve_reference([ref], params.get("speed"), params.get("stride_time"))
        setup = setup_from_reference(reference, desc, tunable, Transcription(int(params.get("nodes", 15))))
        copy_measured(ref, run_dir)
    result = estimator.fit(setup, init, run_folder, resume=resume).result_
    metrics = _metrics(run_dir)
    leg = float(task["leg_length"])
    speed, stride = float(task["speed"]), float(task["stride_time"])
    return {"subject": params.get("subject"), "condition": params.get("condition"),
            "stride_group": params.get("stride_group", "normal"), "mass": float(task["mass"]), "leg_length": leg,
            "speed": speed, "stride_time": stride, "v_hat": dimensionless_speed(speed, leg),
            "t_hat": dimensionless_stride_time(stride, leg), "weights": dict(result.weights),
            "converged": bool(result.converged), "updates": int(result.updates),
            "dc_evaluations": int(result.dc_evaluations), "wall_time_s": float(result.wall_time_s), **metrics}


def _metrics(run_dir: Path) -> dict:
    """RMSE / r of the final prediction against the measured mean cycle (the thesis's Table 4.4 figures)."""
    from gaitioc.analysis.metrics import compare_curves, cycle_curves, measured_curves
    from gaitioc.ocp.solution import Solution
    from gaitioc.units import G

    bw = float(read_json(run_dir / RUN_FILE)["body_mass"]) * G
    mean, _ = measured_curves(run_dir / "measured", bw)
    gait = Solution.load(RunFolder(run_dir).result_gait())
    return {"metrics": compare_curves(cycle_curves(gait, bw), mean).to_dict()}
