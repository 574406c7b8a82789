"""Call the OpenSim worker in a subprocess (this module imports neither opensim nor casadi).

The ``opensim`` wheel bundles a libcasadi that clashes with the ``casadi`` wheel, so everything
OpenSim runs in ``python -m gaitioc.opensim_backend.worker IN.pkl OUT.pkl``; this module pickles
the request, runs the worker and unpickles the answer. See :mod:`gaitioc.opensim_backend.worker`
for the tasks and their sign conventions.
"""
from __future__ import annotations

import importlib.util
import os
import pickle
import subprocess
import sys
import tempfile
from functools import lru_cache
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from gaitioc.errors import WorkerError

DEFAULT_TIMEOUT = 600.0


#: How a missing OpenSim is reported (the end of OpenSimMissing's message).
MISSING_HINT = "which is not installed: pip install 'gaitioc[opensim]'"


class OpenSimMissing(WorkerError):
    """OpenSim is not installed in this environment (the ``opensim`` extra)."""


def installed() -> bool:
    """Whether the ``opensim`` package is installed (found, not imported: importing it here would
    load its libcasadi into this process)."""
    return importlib.util.find_spec("opensim") is not None


def _env() -> dict[str, str]:
    """The child's environment: make sure it imports the same ``gaitioc`` as this process."""
    env = dict(os.environ)
    src = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = src + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def call(task: str, timeout: float = DEFAULT_TIMEOUT, **payload: Any) -> dict:
    """Run one worker task and return its result dict; raise WorkerError on any failure."""
    if not installed():
        raise OpenSimMissing(f"this needs OpenSim 4.6 (task '{task}'), {MISSING_HINT}")
    with tempfile.TemporaryDirectory(prefix="gaitioc-osim-") as tmp:
        in_path, out_path = Path(tmp) / "in.pkl", Path(tmp) / "out.pkl"
        with open(in_path, "wb") as fh:
            pickle.dump({"task": task, **payload}, fh, protocol=pickle.HIGHEST_PROTOCOL)
        # -P: the working directory does not go on sys.path, so no gaitioc/ folder there can replace the worker
        cmd = [sys.executable, "-P", "-m", "gaitioc.opensim_backend.worker", str(in_path), str(out_path)]
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=_env())
        except subprocess.TimeoutExpired:
            raise WorkerError(f"OpenSim worker task '{task}' timed out after {timeout:g} s") from None
        result = None
        if out_path.exists():
            try:
                with open(out_path, "rb") as fh:
                    result = pickle.load(fh)
            except Exception:  # a truncated file: fall through to the stderr message
                result = None
    if isinstance(result, dict) and "error" in result:
        raise WorkerError(f"OpenSim worker task '{task}' failed: {result['error']}")
    if proc.returncode != 0 or not isinstance(result, dict):
        lines = [ln for ln in (proc.stderr or "").strip().splitlines() if ln.strip()]
        last = lines[-1].strip() if lines else "no output"
        raise WorkerError(f"OpenSim worker task '{task}' exited with code {proc.returncode}: {last}")
    return result


@lru_cache(maxsize=1)
def is_available() -> bool:
    """Whether ``opensim`` imports in a subprocess (the result is cached)."""
    if not installed():
        return False
    try:
        proc = subprocess.run([sys.executable, "-P", "-c", "import opensim"], capture_output=True,
                              timeout=120, env=_env())
    except (OSError, subprocess.TimeoutExpired):
        return False
    return proc.returncode == 0


# -- convenience wrappers ----------------------------------------------------------------------
def export_osim(desc, path: str | Path, paths: str = "polynomial", timeout: float = DEFAULT_TIMEOUT) -> Path:
    """Write the OpenSim model of a ModelDescription (or its dict) to ``path``; return the path."""
    data = desc if isinstance(desc, dict) else desc.to_dict()
    out = call("export", timeout=timeout, description=data, path=str(Path(path).resolve()), paths=paths)
    return Path(out["path"])


def evaluate(osim: str | Path, coordinates: Sequence[str], muscles: Sequence[str], q, qdot, qddot,
             activation, timeout: float = DEFAULT_TIMEOUT) -> dict[str, np.ndarray]:
    """Evaluate dynamics quantities at n samples (arrays (n, nq) / (n, nm)); see the worker doc.

    Returns mass_matrix (n, nq, nq), inverse_dynamics (n, nq), mt_length (n, nm),
    mt_lengthening_speed (n, nm), moment_arm (n, nm, nq), muscle_force (n, nm),
    passive_torque (n, n_passive), contact_force (n, n_spheres, 3), generalized_force_all (n, nq),
    plus passive_torque_names and contact_force_names (OpenSim force names, model order).
    """
    nq, nm = len(coordinates), len(muscles)
    q = np.atleast_2d(np.asarray(q, dtype=float))
    n = q.shape[0]
    qdot = np.zeros((n, nq)) if qdot is None else np.atleast_2d(np.asarray(qdot, dtype=float))
    qddot = np.zeros((n, nq)) if qddot is None else np.atleast_2d(np.asarray(qddot, dtype=float))
    activation = (np.zeros((n, nm)) if activation is None
                  else np.atleast_2d(np.asarray(activation, dtype=float)).reshape(n, nm))
    return call("evaluate", timeout=timeout, osim=str(osim), coordinates=list(coordinates),
                muscles=list(muscles), q=q, qdot=qdot, qddot=qddot, activation=activation)


def simulate(osim: str | Path, coordinates: Sequence[str], muscles: Sequence[str], q0, qdot0,
             activation0, excitation, t_final: float, accuracy: float = 1e-8, report_dt: float = 0.01,
             integrator: str = "CPodes", timeout: float = DEFAULT_TIMEOUT) -> dict[str, np.ndarray]:
    """Forward simulation under constant muscle excitations (torque actuators at zero control).

    Returns time (T,), q (T, nq), qdot (T, nq), activation (T, nm) at multiples of report_dt.
    ``integrator``: "CPodes" (default, implicit BDF) or "RungeKuttaMerson".
    """
    return call("simulate", timeout=timeout, osim=str(osim), coordinates=list(coordinates),
                muscles=list(muscles), q0=np.asarray(q0, dtype=float), qdot0=np.asarray(qdot0, dtype=float),
                activation0=np.asarray(activation0, dtype=float), excitation=np.asarray(excitation, dtype=float),
                t_final=float(t_final), accuracy=float(accuracy), report_dt=float(report_dt),
                integrator=integrator)


def path_lengths(osim: str | Path, coordinates: Sequence[str], q, muscles: Sequence[str],
                 timeout: float = DEFAULT_TIMEOUT) -> dict[str, np.ndarray]:
    """Muscle–tendon lengths (n, nm) and moment arms r = −∂l/∂q (n, nm, k) at q (n, k); others 0."""
    return call("path_lengths", timeout=timeout, osim=str(osim), coordinates=list(coordinates),
                q=np.atleast_2d(np.asarray(q, dtype=float)), muscles=list(muscles))


def actuator_forces(osim: str | Path, coordinates: Sequence[str], actuators: Sequence[str], q, qdot, actuation,
                    timeout: float = DEFAULT_TIMEOUT) -> np.ndarray:
    """Generalised force (n, n_act, nq) of each named actuator applying ``actuation`` (n, n_act; N·m) alone."""
    out = call("actuator_forces", timeout=timeout, osim=str(osim), coordinates=list(coordinates),
               actuators=list(actuators), q=np.atleast_2d(np.asarray(q, dtype=float)),
               qdot=np.atleast_2d(np.asarray(qdot, dtype=float)),
               actuation=np.atleast_2d(np.asarray(actuation, dtype=float)))
    return out["generalized_force"]


def forward_dynamics(osim: str | Path, coordinates: Sequence[str], muscles: Sequence[str], q, qdot, activation,
                     excitation=None, timeout: float = DEFAULT_TIMEOUT) -> dict[str, np.ndarray]:
    """OpenSim's own forward dynamics (``realizeAcceleration``) at n samples: ``qddot`` (n, nq) and, where
    ``excitation`` (n, nm) is given, the muscles' ``activation_dot`` (n, nm); torque actuators at zero control."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    n = q.shape[0]
    return call("forward_dynamics", timeout=timeout, osim=str(osim), coordinates=list(coordinates),
                muscles=list(muscles), q=q, qdot=np.atleast_2d(np.asarray(qdot, dtype=float)),
                activation=np.asarray(activation, dtype=float).reshape(n, len(muscles)),
                excitation=None if excitation is None else np.asarray(excitation, dtype=float).reshape(n, len(muscles)))


# -- OpenSim Moco baseline ---------------------------------------------------------------------
MOCO_TIMEOUT = 3600.0


def _moco_common(osim, speed, half_stride_time, nodes, out_dir, max_iterations, tolerance,
                 constraint_tolerance, transcription, symmetry, guess_states_sto, coordinates,
                 verbosity, parallel) -> dict:
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    return dict(osim=str(Path(osim).resolve()), speed=float(speed),
                half_stride_time=float(half_stride_time), nodes=int(nodes),
                out_dir=str(Path(out_dir).resolve()), max_iterations=int(max_iterations),
                tolerance=float(tolerance),
                constraint_tolerance=None if constraint_tolerance is None else float(constraint_tolerance),
                transcription=transcription, symmetry=bool(symmetry),
                guess_states_sto=None if guess_states_sto is None else str(Path(guess_states_sto).resolve()),
                coordinates=None if coordinates is None else list(coordinates), verbosity=int(verbosity),
                parallel=None if parallel is None else int(parallel))


def moco_predict(osim: str | Path, speed: float, half_stride_time: float, nodes: int,
                 out_dir: str | Path, effort_weight: float = 10.0, effort_exponent: int = 3,
                 symmetry: bool = True, guess_states_sto: str | Path | None = None,
                 max_iterations: int = 1000, tolerance: float = 1e-4,
                 constraint_tolerance: float | None = None, transcription: str | None = None,
                 coordinates: Sequence[str] | None = None, verbosity: int = 0,
                 parallel: int | None = None, timeout: float = MOCO_TIMEOUT) -> dict:
    """Moco predictive half-stride walking (effort^exponent / distance at ``speed``, time fixed to
    ``half_stride_time``, symmetry and average-speed endpoint constraints; see
    :mod:`gaitioc.opensim_backend.moco`). ``nodes``: mesh intervals; ``transcription``:
    None (Moco default, hermite-simpson) or "trapezoidal"; ``constraint_tolerance`` defaults to
    ``tolerance``; ``parallel``: Moco's thread setting (None: its default, all hardware threads;
    0: one thread).

    Returns wall_s (``study.solve()`` only), solver_duration_s, iterations, success, status,
    objective, states_sto (the written solution), time (n,), coordinates, q (n, k), qdot (n, k),
    muscles, activation (n, nm), excitation (n, nm), symmetry_state_pairs, symmetry_control_pairs.
    """
    payload = _moco_common(osim, speed, half_stride_time, nodes, out_dir, max_iterations, tolerance,
                           constraint_tolerance, transcription, symmetry, guess_states_sto,
                           coordinates, verbosity, parallel)
    return call("moco_predict", timeout=timeout, effort_weight=float(effort_weight),
                effort_exponent=int(effort_exponent), **payload)


def moco_track(osim: str | Path, speed: float, half_stride_time: float, nodes: int,
               out_dir: str | Path, reference, tracking_weight: float = 10.0,
               effort_weight: float = 0.1, effort_exponent: int = 2, symmetry: bool = True,
               guess_states_sto: str | Path | None = None, guess_from_reference: bool = True,
               max_iterations: int = 1000, tolerance: float = 1e-4,
               constraint_tolerance: float | None = None, transcription: str | None = None,
               coordinates: Sequence[str] | None = None, verbosity: int = 0,
               parallel: int | None = None, timeout: float = MOCO_TIMEOUT) -> dict:
    """Moco tracking half-stride walking: MocoStateTrackingGoal on coordinate values (weight
    ``tracking_weight``) + MocoControlGoal (``effort_weight``, exponent ``effort_exponent``), with
    the bounds, symmetry and speed constraints of :func:`moco_predict`.

    ``reference``: a .sto path (coordinate ``/value`` columns used) or a dict
    {time (n,), coordinates [k], q (n, k)}. Without ``guess_states_sto`` the reference (values and
    finite-difference speeds) is the initial guess unless ``guess_from_reference`` is False.
    Returns the fields of :func:`moco_predict`.
    """
    payload = _moco_common(osim, speed, half_stride_time, nodes, out_dir, max_iterations, tolerance,
                           constraint_tolerance, transcription, symmetry, guess_states_sto,
                           coordinates, verbosity, parallel)
    if isinstance(reference, (str, Path)):
        ref = str(Path(reference).resolve())
    else:
        ref = {"time": np.asarray(reference["time"], dtype=float),
               "coordinates": list(reference["coordinates"]),
               "q": np.asarray(reference["q"], dtype=float)}
    return call("moco_track", timeout=timeout, reference=ref, tracking_weight=float(tracking_weight),
                effort_weight=float(effort_weight), effort_exponent=int(effort_exponent),
                guess_from_reference=bool(guess_from_reference), **payload)


def moco_guess_from_arrays(osim: str | Path, path: str | Path, time, coordinates: Sequence[str], q,
                           qdot=None, muscles: Sequence[str] = (), activation=None, excitation=None,
                           timeout: float = DEFAULT_TIMEOUT) -> Path:
    """Write a Moco states .sto (coordinate values/speeds, muscle activations, and with ``excitation``
    the muscle controls) from arrays; ``qdot`` defaults to finite differences of ``q``. Returns the path."""
    out = call("moco_guess_from_arrays", timeout=timeout, osim=str(Path(osim).resolve()),
               path=str(Path(path).resolve()), time=np.asarray(time, dtype=float),
               coordinates=list(coordinates), q=np.asarray(q, dtype=float),
               qdot=None if qdot is None else np.asarray(qdot, dtype=float), muscles=list(muscles),
               activation=None if activation is None else np.asarray(activation, dtype=float),
               excitation=None if excitation is None else np.asarray(excitation, dtype=float))
    return Path(out["path"])


# -- metabolics --------------------------------------------------------------------------------
def metabolics(osim: str | Path, coordinates: Sequence[str], muscles: Sequence[str], q, qdot,
               activation, excitation, muscle_masses=None, ratio_slow_twitch=0.5,
               timeout: float = DEFAULT_TIMEOUT) -> dict[str, np.ndarray]:
    """OpenSim's Bhargava2004SmoothedMuscleMetabolics (tanh smoothing, defaults otherwise) at the
    given states (rows): ``rate`` (n, nm) per-muscle rates (W), ``total`` (n,) incl. the basal
    rate ``basal``, component totals, ``muscle_mass`` (nm,) and the read-back ``control`` and
    ``activation`` (see :func:`gaitioc.opensim_backend.worker.task_metabolics`)."""
    return call("metabolics", timeout=timeout, osim=str(osim), coordinates=list(coordinates),
                muscles=list(muscles), q=np.atleast_2d(np.asarray(q, dtype=float)),
                qdot=np.atleast_2d(np.asarray(qdot, dtype=float)),
                activation=np.atleast_2d(np.asarray(activation, dtype=float)),
                excitation=np.atleast_2d(np.asarray(excitation, dtype=float)),
                muscle_masses=None if muscle_masses is None else np.asarray(muscle_masses, dtype=float),
                ratio_slow_twitch=np.asarray(ratio_slow_twitch, dtype=float))
