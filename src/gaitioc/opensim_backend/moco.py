"""OpenSim Moco baseline problems (predictive and tracking half-stride walking).

Imported only by :mod:`gaitioc.opensim_backend.worker`: it imports ``opensim`` and must never
import casadi (the opensim wheel bundles a clashing libcasadi, which Moco's CasADi solver uses).

The problems follow OpenSim Moco's ``example2DWalking`` (Falisse et al. 2019) on the exported
model as it is (no reserves, no ModOps):

* time fixed to [0, T] (T = half-stride time);
* bounds: pelvis_tx [0, max(1, 2·speed·T)] with initial value 0; every other coordinate that
  :mod:`gaitioc.model.bounds` has (the table our problems use: Ch. 4.2.1 plus mtp and lumbar);
  other coordinates keep Moco's default (their model range); muscle activations in
  [min_control, 1] (excitations are bounded by the muscles'
  min/max control, [0.01, 1] for our presets);
* ``MocoPeriodicityGoal`` "symmetry" (endpoint constraint): value and speed of every coordinate
  except pelvis_tx value, ``*_r`` at t=0 with ``*_l`` at t=T and vice versa, unsided coordinates
  (pelvis_tilt, pelvis_ty, lumbar, pelvis_tx speed) with themselves; muscle activations ``*_r``
  with ``*_l``; controls of non-muscle actuators mirrored the same way;
* ``MocoAverageSpeedGoal`` "speed" (endpoint constraint) on the desired average speed;
* predict: ``MocoControlGoal`` "effort" (weight effort_weight, exponent effort_exponent, divided
  by displacement); track: ``MocoStateTrackingGoal`` "tracking" (weight tracking_weight,
  coordinate values only) + ``MocoControlGoal`` "effort" (weight effort_weight, exponent 2).
"""
from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import opensim as osim

from gaitioc.model.bounds import gait_bounds
from gaitioc.model.mirror import mirror_name

osim.Logger.removeFileSink()  # no opensim.log in the caller's directory

STOP_FILE_PREFIX = "delete_this_to_stop_optimization_"


def _side(name: str) -> str | None:
    if name.endswith("_r"):
        return "r"
    if name.endswith("_l"):
        return "l"
    return None


def _mirror(path: str) -> str:
    """Swap the side of every ``_r``/``_l`` name in a state/control path."""
    return "/".join(mirror_name(part) for part in path.split("/"))


class _Info:
    """Names and paths of the model's coordinates, muscles and other actuators."""

    def __init__(self, model: osim.Model):
        model.initSystem()
        self.coord_path: dict[str, str] = {}
        cs = model.getCoordinateSet()
        for i in range(cs.getSize()):
            c = cs.get(i)
            self.coord_path[c.getName()] = c.getAbsolutePathString()
        self.muscle_path: dict[str, str] = {}
        self.muscle_min: dict[str, float] = {}
        self.other_actuators: list[str] = []
        fs = model.getForceSet()
        for i in range(fs.getSize()):
            f = fs.get(i)
            mus = osim.Muscle.safeDownCast(f)
            if mus is not None:
                self.muscle_path[mus.getName()] = mus.getAbsolutePathString()
                self.muscle_min[mus.getName()] = float(mus.getMinControl())
                continue
            act = osim.ScalarActuator.safeDownCast(f)
            if act is not None:
                self.other_actuators.append(act.getAbsolutePathString())


def _load_model(osim_path: str):
    processor = osim.ModelProcessor(str(Path(osim_path).resolve()))
    model = processor.process()
    return processor, model


def _set_bounds(problem: osim.MocoProblem, info: _Info, speed: float, T: float) -> None:
    problem.setTimeBounds(osim.MocoInitialBounds(0.0), osim.MocoFinalBounds(float(T)))
    for name, path in info.coord_path.items():
        vpath = path + "/value"
        if name == "pelvis_tx":
            hi = max(1.0, 2.0 * float(speed) * float(T))
            problem.setStateInfo(vpath, osim.MocoBounds(0.0, hi), osim.MocoInitialBounds(0.0))
        elif gait_bounds(name) is not None:
            problem.setStateInfo(vpath, osim.MocoBounds(*gait_bounds(name)))
    for name, path in info.muscle_path.items():
        lo = min(max(info.muscle_min[name], 0.0), 1.0)
        problem.setStateInfo(path + "/activation", osim.MocoBounds(lo, 1.0))
        problem.setControlInfo(path, osim.MocoBounds(lo, 1.0))


def _symmetry_pairs(info: _Info) -> tuple[list[tuple[str, str]], list[tuple[str, str]]]:
    """(state pairs, control pairs) of the half-stride symmetry, as in example2DWalking."""
    states: list[tuple[str, str]] = []
    for name, path in info.coord_path.items():
        for var in ("value", "speed"):
            if name == "pelvis_tx" and var == "value":
                continue
            p = f"{path}/{var}"
            states.append((p, _mirror(p)) if _side(name) else (p, p))
    for name, path in info.muscle_path.items():
        p = path + "/activation"
        states.append((p, _mirror(p)) if _side(name) else (p, p))
    controls = [(p, _mirror(p)) if _side(p.rsplit("/", 1)[-1]) else (p, p)
                for p in info.other_actuators]
    return states, controls


def _add_common_goals(problem: osim.MocoProblem, info: _Info, speed: float, symmetry: bool) -> dict:
    pairs: dict[str, list] = {"states": [], "controls": []}
    if symmetry:
        sym = osim.MocoPeriodicityGoal("symmetry")
        states, controls = _symmetry_pairs(info)
        for a, b in states:
            sym.addStatePair(osim.MocoPeriodicityGoalPair(a, b))
        for a, b in controls:
            sym.addControlPair(osim.MocoPeriodicityGoalPair(a, b))
        problem.addGoal(sym)
        pairs = {"states": states, "controls": controls}
    speed_goal = osim.MocoAverageSpeedGoal("speed")
    speed_goal.set_desired_average_speed(float(speed))
    problem.addGoal(speed_goal)
    return pairs


def _configure_solver(study: osim.MocoStudy, nodes: int, transcription: str, max_iterations: int,
                      tolerance: float, constraint_tolerance: float, verbosity: int,
                      parallel: int | None = None):
    """``parallel``: None keeps Moco's default (all hardware threads, or the
    OPENSIM_MOCO_PARALLEL environment variable); 0 solves on one thread."""
    solver = study.initCasADiSolver()
    if parallel is not None:
        solver.set_parallel(int(parallel))
    solver.set_num_mesh_intervals(int(nodes))
    if transcription:
        solver.set_transcription_scheme(str(transcription))
    solver.set_optim_solver("ipopt")
    solver.set_optim_convergence_tolerance(float(tolerance))
    solver.set_optim_constraint_tolerance(float(constraint_tolerance))
    solver.set_optim_max_iterations(int(max_iterations))
    solver.set_verbosity(int(verbosity))
    return solver


def _table_from_sto(path: str) -> osim.TimeSeriesTable:
    return osim.TimeSeriesTable(str(path))


def _apply_guess(solver, guess_sto: str) -> None:
    """Initial guess: Moco's bounds-midpoint guess overwritten by the states (and controls) of
    ``guess_sto`` (interpolated onto the guess's time grid; missing columns keep the default)."""
    guess = solver.createGuess()
    table = _table_from_sto(guess_sto)
    labels = list(table.getColumnLabels())
    t_src = np.array(table.getIndependentColumn())
    state_names = set(guess.getStateNames())
    control_names = list(guess.getControlNames())
    keep_states = [label for label in labels if label in state_names]
    if keep_states:
        st = osim.TimeSeriesTable(str(guess_sto))
        for label in labels:
            if label not in state_names:
                st.removeColumn(label)
        guess.insertStatesTrajectory(st, True)
    t_dst = np.array(guess.getTimeMat()).ravel()
    for c in control_names:
        if c in labels:
            col = table.getDependentColumn(c).to_numpy()
            guess.setControl(c, osim.Vector.createFromMat(np.interp(t_dst, t_src, col)))
    solver.setGuess(guess)


def _table(t, cols: dict) -> "osim.TimeSeriesTable":
    """A TimeSeriesTable (radians) from times and a label → values mapping."""
    labels = list(cols)
    table = osim.TimeSeriesTable()
    table.setColumnLabels(labels)
    for k, tk in enumerate(t):
        row = osim.RowVector(len(labels), 0.0)
        for j, label in enumerate(labels):
            row[j] = float(cols[label][k])
        table.appendRow(float(tk), row)
    table.addTableMetaDataString("inDegrees", "no")
    return table


def _reference_table(info: _Info, reference) -> osim.TimeSeriesTable:
    """A TimeSeriesTable of coordinate values (columns ``<coordinate path>/value``).

    ``reference``: a path to a .sto (states or coordinates; only ``/value`` columns of model
    coordinates are kept, and bare coordinate names are mapped to their state paths) or a dict
    {time (n,), coordinates [k names], q (n, k)}.
    """
    if isinstance(reference, (str, os.PathLike)):
        src = _table_from_sto(str(reference))
        t = np.array(src.getIndependentColumn())
        cols: dict[str, np.ndarray] = {}
        by_value_path = {p + "/value": n for n, p in info.coord_path.items()}
        for label in src.getColumnLabels():
            if label in by_value_path:
                cols[label] = src.getDependentColumn(label).to_numpy()
            elif label in info.coord_path:
                cols[info.coord_path[label] + "/value"] = src.getDependentColumn(label).to_numpy()
        in_degrees = src.getTableMetaDataAsString("inDegrees") == "yes" if src.hasTableMetaDataKey("inDegrees") else False
        if in_degrees:
            rot = {p + "/value" for n, p in info.coord_path.items() if n not in ("pelvis_tx", "pelvis_ty", "pelvis_tz")}
            cols = {k: (np.deg2rad(v) if k in rot else v) for k, v in cols.items()}
    else:
        t = np.asarray(reference["time"], dtype=float).ravel()
        names = list(reference["coordinates"])
        q = np.asarray(reference["q"], dtype=float).reshape(len(t), len(names))
        unknown = [n for n in names if n not in info.coord_path]
        if unknown:
            raise ValueError(f"reference: model has no coordinate(s) {unknown}")
        cols = {info.coord_path[n] + "/value": q[:, i] for i, n in enumerate(names)}
    if not cols:
        raise ValueError("reference has no coordinate value columns of this model")
    return _table(t, cols)


def write_states_sto(osim_path: str, path: str, time_, coordinates, q, qdot=None,
                     muscles=(), activation=None, excitation=None) -> dict:
    """Write a states .sto (``<coordinate path>/value|speed``, ``<muscle path>/activation``); with
    ``excitation`` (n, nm) also the muscles' controls (columns ``<muscle path>``, read by the guess)."""
    model = osim.Model(str(osim_path))
    info = _Info(model)
    t = np.asarray(time_, dtype=float).ravel()
    n = len(t)
    q = np.asarray(q, dtype=float).reshape(n, len(coordinates))
    if qdot is None:
        qdot = np.gradient(q, t, axis=0) if n > 1 else np.zeros_like(q)
    qdot = np.asarray(qdot, dtype=float).reshape(n, len(coordinates))
    cols: dict[str, np.ndarray] = {}
    for i, c in enumerate(coordinates):
        if c not in info.coord_path:
            raise ValueError(f"model has no coordinate '{c}'")
        cols[info.coord_path[c] + "/value"] = q[:, i]
        cols[info.coord_path[c] + "/speed"] = qdot[:, i]
    if len(muscles):
        activation = np.asarray(activation, dtype=float).reshape(n, len(muscles))
        for j, m in enumerate(muscles):
            if m not in info.muscle_path:
                raise ValueError(f"model has no muscle '{m}'")
            cols[info.muscle_path[m] + "/activation"] = activation[:, j]
    if excitation is not None:
        excitation = np.asarray(excitation, dtype=float).reshape(n, len(muscles))
        for j, m in enumerate(muscles):
            cols[info.muscle_path[m]] = excitation[:, j]
    labels = list(cols)
    table = osim.TimeSeriesTable()
    table.setColumnLabels(labels)
    for k in range(n):
        row = osim.RowVector(len(labels), 0.0)
        for j, label in enumerate(labels):
            row[j] = float(cols[label][k])
        table.appendRow(float(t[k]), row)
    table.addTableMetaDataString("inDegrees", "no")
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    osim.STOFileAdapter.write(table, str(path))
    return {"path": str(path), "columns": labels}


def _write_guess_from_reference(ref: osim.TimeSeriesTable, path: Path) -> None:
    """The reference's coordinate values plus their finite-difference speeds, as a states .sto."""
    t = np.array(ref.getIndependentColumn())
    labels = list(ref.getColumnLabels())
    cols: dict[str, np.ndarray] = {}
    for label in labels:
        v = ref.getDependentColumn(label).to_numpy()
        cols[label] = v
        if label.endswith("/value"):
            cols[label[: -len("value")] + "speed"] = np.gradient(v, t) if len(t) > 1 else np.zeros_like(v)
    osim.STOFileAdapter.write(_table(t, cols), str(path))


def _result(solution: osim.MocoSolution, wall: float, info: _Info, coordinates, out_sto: Path,
            pairs: dict) -> dict:
    success = bool(solution.success())
    status = str(solution.getStatus())
    if solution.isSealed():
        solution.unseal()
    out_sto.parent.mkdir(parents=True, exist_ok=True)
    solution.write(str(out_sto))
    t = np.array(solution.getTimeMat()).ravel()
    names = list(coordinates) if coordinates is not None else list(info.coord_path)
    unknown = [c for c in names if c not in info.coord_path]
    if unknown:
        raise ValueError(f"model has no coordinate(s) {unknown}")
    q = np.column_stack([np.array(solution.getStateMat(info.coord_path[c] + "/value")).ravel()
                         for c in names]) if names else np.zeros((len(t), 0))
    qdot = np.column_stack([np.array(solution.getStateMat(info.coord_path[c] + "/speed")).ravel()
                            for c in names]) if names else np.zeros((len(t), 0))
    muscles = list(info.muscle_path)
    act = np.column_stack([np.array(solution.getStateMat(info.muscle_path[m] + "/activation")).ravel()
                           for m in muscles]) if muscles else np.zeros((len(t), 0))
    exc = np.column_stack([np.array(solution.getControlMat(info.muscle_path[m])).ravel()
                           for m in muscles]) if muscles else np.zeros((len(t), 0))
    try:
        solver_s = float(solution.getSolverDuration())
    except Exception:  # older Moco
        solver_s = float("nan")
    try:
        terms = {str(n): float(solution.getObjectiveTerm(n)) for n in solution.getObjectiveTermNames()}
    except Exception:  # older Moco
        terms = {}
    return {
        "wall_s": float(wall),
        "solver_duration_s": solver_s,
        "iterations": int(solution.getNumIterations()),
        "success": success,
        "status": status,
        "objective": float(solution.getObjective()),
        "objective_terms": terms,
        "states_sto": str(out_sto),
        "time": t,
        "coordinates": names,
        "q": q,
        "qdot": qdot,
        "muscles": muscles,
        "activation": act,
        "excitation": exc,
        "symmetry_state_pairs": pairs["states"],
        "symmetry_control_pairs": pairs["controls"],
    }


def _solve(study, solver, guess_states_sto, out_dir: Path):
    """Solve with ``out_dir`` as the working directory: Moco (verbosity > 0) drops a
    ``delete_this_to_stop_optimization_*.txt`` file there, removed after the solve."""
    if guess_states_sto:
        _apply_guess(solver, str(Path(guess_states_sto).resolve()))
    out_dir.mkdir(parents=True, exist_ok=True)
    before = set(out_dir.glob(STOP_FILE_PREFIX + "*"))
    cwd = os.getcwd()
    os.chdir(out_dir)
    try:
        t0 = time.perf_counter()
        solution = study.solve()
        wall = time.perf_counter() - t0
    finally:
        os.chdir(cwd)
        for f in set(out_dir.glob(STOP_FILE_PREFIX + "*")) - before:
            f.unlink(missing_ok=True)
    return solution, wall


def _walking_study(osim_path: str, name: str, speed: float, half_stride_time: float, symmetry: bool):
    """A MocoStudy of the half stride: model, bounds, speed and symmetry goals (no cost yet)."""
    processor, model = _load_model(osim_path)
    info = _Info(model)
    study = osim.MocoStudy()
    study.setName(name)
    problem = study.updProblem()
    problem.setModelProcessor(processor)
    _set_bounds(problem, info, speed, half_stride_time)
    pairs = _add_common_goals(problem, info, speed, symmetry)
    return study, problem, info, pairs


def predict(osim_path: str, speed: float, half_stride_time: float, nodes: int, out_dir: str,
            effort_weight: float = 10.0, effort_exponent: float = 3, symmetry: bool = True,
            guess_states_sto: str | None = None, max_iterations: int = 1000,
            tolerance: float = 1e-4, constraint_tolerance: float | None = None,
            transcription: str | None = None, coordinates=None, verbosity: int = 0,
            name: str = "moco_predict", parallel: int | None = None) -> dict:
    """Predictive half-stride walking: min effort^exponent / displacement at the given speed."""
    study, problem, info, pairs = _walking_study(osim_path, name, speed, half_stride_time, symmetry)
    effort = osim.MocoControlGoal("effort", float(effort_weight))
    effort.setExponent(int(effort_exponent))
    effort.setDivideByDisplacement(True)
    problem.addGoal(effort)
    solver = _configure_solver(study, nodes, transcription, max_iterations, tolerance,
                               tolerance if constraint_tolerance is None else constraint_tolerance,
                               verbosity, parallel)
    out_dir = Path(out_dir).resolve()
    solution, wall = _solve(study, solver, guess_states_sto, out_dir)
    out = out_dir / f"{name}_solution.sto"
    return _result(solution, wall, info, coordinates, out, pairs)


def track(osim_path: str, speed: float, half_stride_time: float, nodes: int, out_dir: str,
          reference, tracking_weight: float = 10.0, effort_weight: float = 0.1,
          effort_exponent: float = 2, symmetry: bool = True, guess_states_sto: str | None = None,
          guess_from_reference: bool = True, max_iterations: int = 1000, tolerance: float = 1e-4,
          constraint_tolerance: float | None = None, transcription: str | None = None,
          coordinates=None, verbosity: int = 0, name: str = "moco_track",
          parallel: int | None = None) -> dict:
    """Tracking half-stride walking: track coordinate values (+ small effort) with the same
    bounds, symmetry and speed constraints as :func:`predict`."""
    study, problem, info, pairs = _walking_study(osim_path, name, speed, half_stride_time, symmetry)
    ref = _reference_table(info, reference)
    tracking = osim.MocoStateTrackingGoal("tracking", float(tracking_weight))
    tracking.setReference(osim.TableProcessor(ref))
    tracking.setAllowUnusedReferences(True)
    problem.addGoal(tracking)
    effort = osim.MocoControlGoal("effort", float(effort_weight))
    effort.setExponent(int(effort_exponent))
    problem.addGoal(effort)
    solver = _configure_solver(study, nodes, transcription, max_iterations, tolerance,
                               tolerance if constraint_tolerance is None else constraint_tolerance,
                               verbosity, parallel)
    guess_path = guess_states_sto
    out_dir_p = Path(out_dir).resolve()
    if guess_path is None and guess_from_reference:
        out_dir_p.mkdir(parents=True, exist_ok=True)
        guess_path = out_dir_p / f"{name}_reference_guess.sto"
        _write_guess_from_reference(ref, guess_path)
    solution, wall = _solve(study, solver, guess_path, out_dir_p)
    out = out_dir_p / f"{name}_solution.sto"
    return _result(solution, wall, info, coordinates, out, pairs)
