"""The result of a gait collocation problem: trajectories, costs and solver report, with file I/O.

A :class:`Solution` holds one half (or full) gait cycle on the collocation mesh. Units are SI, angles
in radians. ``grf[side]`` is (N, 3): horizontal force Fx (N), vertical force Fy (N) and centre of
pressure x (m, ground frame) of foot ``'r'`` / ``'l'``.

Files written by :meth:`Solution.save` (all atomically: temporary name, then rename)::

    summary.json          solver status, objective, cost vector, weights, task, names (always)
    states.sto            Moco states: /jointset/<joint>/<coord>/value|speed, /forceset/<m>/activation
    controls.sto          /forceset/<muscle> (excitation), /forceset/<actuator> (control)
    grf.sto               ExternalLoads columns ground_force_<s>_v[xyz], ground_force_<s>_p[xyz],
                          ground_torque_<s>_[xyz] (s = r, l; vz, py, pz and torques are zero)
    accelerations.sto     /jointset/<joint>/<coord>/accel (q̈, kept apart so states.sto stays a
                          clean Moco states table that plays on the exported model in the GUI)

A solution whose ``success`` is false is still saved — summary.json records the failure — but its
trajectories go to ``failed_states.sto``, ``failed_controls.sto``, ``failed_grf.sto`` and
``failed_accelerations.sto`` so they cannot be mistaken for a valid result (non-finite values are
allowed there). Saving removes trajectory files of the other kind left in the folder by an earlier
save, so the folder never pairs a summary with another solution's trajectories. summary.json is
written last: a folder without it holds no complete solution.
"""
from __future__ import annotations

import copy
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional, Union

import numpy as np

from gaitioc.errors import DataError
from gaitioc.io.files import atomic_write_text, plain_values
from gaitioc.io.storage import read_table, write_table
from gaitioc.model.mirror import mirror_permutation

__all__ = ["Solution", "SUMMARY_FILE", "trajectory_files", "coordinate_joints_of"]

SUMMARY_FILE = "summary.json"
FORMAT = "gaitioc.solution/1"
_TRAJECTORIES = ("states", "controls", "grf", "accelerations")
#: Column name (after /forceset/<muscle>/) of the normalised tendon force state, as Moco names it.
TENDON_FORCE_STATE = "normalized_tendon_force"
_SIDES = ("r", "l")
_GRF_PARTS = {"fx": 0, "fy": 1, "cop": 2}


def trajectory_files(success: bool) -> dict[str, str]:
    """File names of the trajectory tables for a successful or a failed solution."""
    prefix = "" if success else "failed_"
    return {kind: f"{prefix}{kind}.sto" for kind in _TRAJECTORIES}


def coordinate_joints_of(description) -> list[str]:
    """The joint name of each coordinate of a :class:`~gaitioc.model.description.ModelDescription`,
    in coordinate order (the value for ``Solution.coordinate_joints``)."""
    return [j.name for j in description.joints for _ in j.coordinates]


@dataclass
class Solution:
    """A collocation result on N mesh nodes (see the module docstring for units and files)."""

    time: np.ndarray  # (N,)
    coordinate_names: list[str]
    muscle_names: list[str]
    actuator_names: list[str]
    q: np.ndarray  # (N, nq)
    qdot: np.ndarray  # (N, nq)
    qddot: np.ndarray  # (N, nq)
    activation: np.ndarray  # (N, nm)
    excitation: np.ndarray  # (N, nm)
    actuator_controls: np.ndarray  # (N, na)
    grf: dict[str, np.ndarray]  # 'r', 'l': (N, 3) = Fx, Fy, COP x
    cost_vector: dict[str, float]
    weights: dict[str, float]
    objective: float
    status: str
    success: bool
    iterations: int
    solve_time_s: float
    max_constraint_violation: float
    task: dict  # speed, stride_time, nodes, scheme (plain JSON values); 'cycle': 'half' | 'full'
    model_name: str
    message: str = ""
    coordinate_joints: list[str] = field(default_factory=list)  # joint of each coordinate (for save)
    tendon_force: Optional[np.ndarray] = None  # (N, nm) normalised tendon forces F_T/F_iso (compliant tendons)

    def __post_init__(self) -> None:
        self.time = np.asarray(self.time, dtype=float).reshape(-1)
        n = self.time.size
        self.coordinate_names = list(self.coordinate_names)
        self.muscle_names = list(self.muscle_names)
        self.actuator_names = list(self.actuator_names)
        self.coordinate_joints = list(self.coordinate_joints)
        nq, nm, na = len(self.coordinate_names), len(self.muscle_names), len(self.actuator_names)
        if n < 2:
            raise ValueError(f"a solution needs at least 2 nodes, got {n}")
        if not np.all(np.diff(self.time) > 0):
            raise ValueError("solution time must increase strictly")
        for attr, width in (("q", nq), ("qdot", nq), ("qddot", nq), ("activation", nm),
                            ("excitation", nm), ("actuator_controls", na)):
            value = np.asarray(getattr(self, attr), dtype=float)
            if value.size == 0 and width == 0:
                value = value.reshape(n, 0)
            if value.shape != (n, width):
                raise ValueError(f"solution.{attr} has shape {value.shape}, expected {(n, width)}")
            setattr(self, attr, value)
        if self.tendon_force is not None:
            self.tendon_force = np.asarray(self.tendon_force, dtype=float)
            if self.tendon_force.shape != (n, nm):
                raise ValueError(f"solution.tendon_force has shape {self.tendon_force.shape}, expected {(n, nm)}")
        grf = {}
        for side in _SIDES:
            if side not in self.grf:
                raise ValueError(f"solution.grf lacks side '{side}' (keys must be 'r' and 'l')")
            value = np.asarray(self.grf[side], dtype=float)
            if value.shape != (n, 3):
                raise ValueError(f"solution.grf['{side}'] has shape {value.shape}, expected {(n, 3)}")
            grf[side] = value
        extra = set(self.grf) - set(_SIDES)
        if extra:
            raise ValueError(f"solution.grf has unknown keys {sorted(extra)} (keys must be 'r' and 'l')")
        self.grf = grf
        for names, what in ((self.coordinate_names, "coordinate"), (self.muscle_names, "muscle"),
                            (self.actuator_names, "actuator")):
            if len(set(names)) != len(names):
                raise ValueError(f"duplicate {what} names")
        if self.coordinate_joints and len(self.coordinate_joints) != nq:
            raise ValueError(f"coordinate_joints has {len(self.coordinate_joints)} entries for {nq} coordinates")
        self.cost_vector = {str(k): float(v) for k, v in self.cost_vector.items()}
        self.weights = {str(k): float(v) for k, v in self.weights.items()}
        self.objective = float(self.objective)
        self.success = bool(self.success)
        self.iterations = int(self.iterations)
        self.solve_time_s = float(self.solve_time_s)
        self.max_constraint_violation = float(self.max_constraint_violation)
        self.task = plain_values(dict(self.task))  # tuples -> lists, numpy -> Python: as JSON gives back

    # -- queries -------------------------------------------------------------------------------
    @property
    def n_nodes(self) -> int:
        return int(self.time.size)

    @property
    def duration(self) -> float:
        return float(self.time[-1] - self.time[0])

    def sample_names(self) -> list[str]:
        """Every name :meth:`sample` accepts."""
        names = list(self.coordinate_names)
        names += [f"speed:{c}" for c in self.coordinate_names]
        names += [f"accel:{c}" for c in self.coordinate_names]
        names += [f"activation:{m}" for m in self.muscle_names]
        names += [f"excitation:{m}" for m in self.muscle_names]
        names += [f"control:{a}" for a in self.actuator_names]
        names += [f"grf_{s}_{p}" for s in _SIDES for p in _GRF_PARTS]
        return names

    def series(self, name: str) -> np.ndarray:
        """The node values (N,) of one named column (names as for :meth:`sample`)."""
        kind, _, item = name.partition(":")
        if item:
            table = {"speed": (self.qdot, self.coordinate_names),
                     "accel": (self.qddot, self.coordinate_names),
                     "activation": (self.activation, self.muscle_names),
                     "excitation": (self.excitation, self.muscle_names),
                     "control": (self.actuator_controls, self.actuator_names)}.get(kind)
            if table is not None and item in table[1]:
                return table[0][:, table[1].index(item)]
        elif name in self.coordinate_names:
            return self.q[:, self.coordinate_names.index(name)]
        elif name.startswith("grf_"):
            parts = name.split("_")
            if len(parts) == 3 and parts[1] in _SIDES and parts[2] in _GRF_PARTS:
                return self.grf[parts[1]][:, _GRF_PARTS[parts[2]]]
        raise KeyError(f"unknown solution column '{name}' (a coordinate name, speed:<coord>, "
                       f"accel:<coord>, activation:<muscle>, excitation:<muscle>, control:<actuator>, "
                       f"grf_<r|l>_<fx|fy|cop>)")

    def sample(self, name: str, time_grid) -> np.ndarray:
        """Linear interpolation of column ``name`` at ``time_grid`` (same shape as ``time_grid``).

        Names: a coordinate (``hip_flexion_r``), ``speed:<coord>``, ``accel:<coord>``,
        ``activation:<muscle>``, ``excitation:<muscle>``, ``control:<actuator>``,
        ``grf_<r|l>_<fx|fy|cop>``. Times outside [time[0], time[-1]] raise ValueError (no
        extrapolation; use :meth:`full_cycle` and shift times for periodic sampling).
        """
        values = self.series(name)
        grid = np.asarray(time_grid, dtype=float)
        tol = 1e-9 * max(1.0, abs(self.duration))
        if grid.size and (np.nanmin(grid) < self.time[0] - tol or np.nanmax(grid) > self.time[-1] + tol):
            raise ValueError(f"sample times must lie in [{self.time[0]}, {self.time[-1]}], "
                             f"got [{np.nanmin(grid)}, {np.nanmax(grid)}]")
        if grid.size and not np.all(np.isfinite(grid)):
            raise ValueError("sample times must be finite")
        return np.interp(grid, self.time, values)

    # -- mirroring -------------------------------------------------------------------------------
    def full_cycle(self) -> "Solution":
        """The half cycle followed by its left/right mirror (2N − 1 nodes).

        The mirrored half swaps ``*_r``/``*_l`` coordinates, speeds, accelerations, activations,
        excitations, actuator controls and GRF sides; ``pelvis_tx`` and the COP x of both feet are
        shifted forward by the distance walked (q[-1, pelvis_tx] − q[0, pelvis_tx]) and time by the
        half-cycle duration. Its first node, the junction, duplicates the half's last node and is
        dropped. ``task['cycle']`` becomes ``'full'``; a solution already marked full is refused.
        """
        if self.task.get("cycle") == "full":
            raise ValueError("solution is already a full gait cycle")
        pq = mirror_permutation(self.coordinate_names)
        pm = mirror_permutation(self.muscle_names)
        pa = mirror_permutation(self.actuator_names)
        tx = self.coordinate_names.index("pelvis_tx") if "pelvis_tx" in self.coordinate_names else None
        shift = float(self.q[-1, tx] - self.q[0, tx]) if tx is not None else 0.0

        def join(first: np.ndarray, second: np.ndarray) -> np.ndarray:
            return np.concatenate([first, second[1:]], axis=0)

        q_m = self.q[:, pq].copy()
        if tx is not None:
            q_m[:, tx] += shift
        grf_m = {}
        for side in _SIDES:
            other = self.grf["l" if side == "r" else "r"].copy()
            other[:, 2] += shift
            grf_m[side] = other
        task = copy.deepcopy(self.task)
        task["cycle"] = "full"
        return Solution(
            time=join(self.time, self.time + self.duration),
            coordinate_names=list(self.coordinate_names),
            muscle_names=list(self.muscle_names),
            actuator_names=list(self.actuator_names),
            q=join(self.q, q_m),
            qdot=join(self.qdot, self.qdot[:, pq]),
            qddot=join(self.qddot, self.qddot[:, pq]),
            activation=join(self.activation, self.activation[:, pm]),
            excitation=join(self.excitation, self.excitation[:, pm]),
            actuator_controls=join(self.actuator_controls, self.actuator_controls[:, pa]),
            grf={s: join(self.grf[s], grf_m[s]) for s in _SIDES},
            cost_vector=dict(self.cost_vector),
            weights=dict(self.weights),
            objective=self.objective,
            status=self.status,
            success=self.success,
            iterations=self.iterations,
            solve_time_s=self.solve_time_s,
            max_constraint_violation=self.max_constraint_violation,
            task=task,
            model_name=self.model_name,
            message=self.message,
            coordinate_joints=list(self.coordinate_joints),
            tendon_force=None if self.tendon_force is None else join(self.tendon_force, self.tendon_force[:, pm]),
        )

    # -- files ---------------------------------------------------------------------------------
    def _labels(self) -> dict[str, list[str]]:
        if len(self.coordinate_joints) != len(self.coordinate_names):
            raise ValueError("Solution.coordinate_joints (the joint of each coordinate) is needed to save "
                             "OpenSim /jointset/<joint>/<coord> columns")
        paths = [f"/jointset/{j}/{c}" for j, c in zip(self.coordinate_joints, self.coordinate_names)]
        tendon = [f"/forceset/{m}/{TENDON_FORCE_STATE}" for m in self.muscle_names]
        return {
            "states": [f"{p}/value" for p in paths] + [f"{p}/speed" for p in paths]
                      + [f"/forceset/{m}/activation" for m in self.muscle_names]
                      + (tendon if self.tendon_force is not None else []),
            "tendon": tendon,
            "controls": [f"/forceset/{m}" for m in self.muscle_names]
                        + [f"/forceset/{a}" for a in self.actuator_names],
            "grf": [f"ground_force_{s}_{p}{a}" for s in _SIDES for p in "vp" for a in "xyz"]
                   + [f"ground_torque_{s}_{a}" for s in _SIDES for a in "xyz"],
            "accelerations": [f"{p}/accel" for p in paths],
        }

    def _tables(self) -> dict[str, np.ndarray]:
        n = self.n_nodes
        zeros = np.zeros((n, 1))
        grf_cols = []
        for s in _SIDES:
            g = self.grf[s]
            grf_cols += [g[:, 0:1], g[:, 1:2], zeros, g[:, 2:3], zeros, zeros]
        grf_cols += [np.zeros((n, 6))]
        return {
            "states": np.hstack([self.q, self.qdot, self.activation]
                                + ([self.tendon_force] if self.tendon_force is not None else [])),
            "controls": np.hstack([self.excitation, self.actuator_controls]),
            "grf": np.hstack(grf_cols),
            "accelerations": self.qddot,
        }

    def summary(self) -> dict[str, Any]:
        """The JSON-ready record written to summary.json."""
        return {
            "format": FORMAT,
            "status": self.status,
            "success": self.success,
            "objective": _enc(self.objective),
            "cost_vector": {k: _enc(v) for k, v in self.cost_vector.items()},
            "weights": {k: _enc(v) for k, v in self.weights.items()},
            "solve_time_s": _enc(self.solve_time_s),
            "iterations": self.iterations,
            "max_constraint_violation": _enc(self.max_constraint_violation),
            "task": _jsonable(self.task),
            "model_name": self.model_name,
            "message": self.message,
            "n_nodes": self.n_nodes,
            "coordinate_names": self.coordinate_names,
            "coordinate_joints": self.coordinate_joints,
            "muscle_names": self.muscle_names,
            "actuator_names": self.actuator_names,
            "files": trajectory_files(self.success),
        }

    _ARRAYS = ("time", "q", "qdot", "qddot", "activation", "excitation", "actuator_controls")

    def to_dict(self) -> dict[str, Any]:
        """Every field as plain JSON values, floats exact (JSON keeps their shortest round-trip
        form; NaN and infinities as strings): what checkpoints store, unlike the 12-digit .sto files."""
        d = self.summary()
        d.pop("files"), d.pop("n_nodes")
        d["format"] = FORMAT + "+data"
        for name in self._ARRAYS:
            d[name] = _jsonable(np.asarray(getattr(self, name)))
        d["grf"] = {side: _jsonable(self.grf[side]) for side in _SIDES}
        if self.tendon_force is not None:
            d["tendon_force"] = _jsonable(self.tendon_force)
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "Solution":
        """The inverse of :meth:`to_dict`; a malformed record raises DataError."""
        try:
            if data.get("format") != FORMAT + "+data":
                raise DataError(f"not a gaitioc solution record (format must be '{FORMAT}+data')")
            arrays = {name: np.array(_decode_array(data[name]), dtype=float) for name in cls._ARRAYS}
            n = arrays["time"].size
            for name in cls._ARRAYS[1:]:
                arrays[name] = arrays[name].reshape(n, -1) if arrays[name].size else np.zeros((n, 0))
            if "tendon_force" in data:
                arrays["tendon_force"] = np.array(_decode_array(data["tendon_force"]), dtype=float).reshape(n, -1)
            return cls(coordinate_names=[str(c) for c in data["coordinate_names"]],
                       muscle_names=[str(m) for m in data["muscle_names"]],
                       actuator_names=[str(a) for a in data["actuator_names"]],
                       coordinate_joints=[str(j) for j in data["coordinate_joints"]],
                       grf={side: np.array(_decode_array(data["grf"][side]), dtype=float) for side in _SIDES},
                       cost_vector={str(k): _dec(v) for k, v in data["cost_vector"].items()},
                       weights={str(k): _dec(v) for k, v in data["weights"].items()},
                       objective=_dec(data["objective"]), status=str(data["status"]), success=bool(data["success"]),
                       iterations=int(data["iterations"]), solve_time_s=_dec(data["solve_time_s"]),
                       max_constraint_violation=_dec(data["max_constraint_violation"]), task=dict(data["task"]),
                       model_name=str(data["model_name"]), message=str(data.get("message", "")), **arrays)
        except DataError:
            raise
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise DataError(f"malformed solution record ({type(exc).__name__}: {exc})") from None

    def save(self, directory: Union[str, Path]) -> Path:
        """Write the solution into ``directory`` (created if needed) and return summary.json's path.

        Successful: states.sto, controls.sto, grf.sto, accelerations.sto, summary.json. Not
        successful: failed_*.sto and summary.json; if even those trajectories cannot be written,
        summary.json is still written (with ``files`` empty and the reason appended to
        ``trajectory_error``) and the DataError is re-raised.
        """
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        names = trajectory_files(self.success)
        summary = self.summary()
        error: Optional[Exception] = None
        try:
            labels = self._labels()
            tables = self._tables()
            for kind in _TRAJECTORIES:
                write_table(directory / names[kind], self.time, labels[kind], tables[kind],
                            name=("" if self.success else "failed_") + kind, in_degrees=False,
                            allow_nonfinite=not self.success)
        except (DataError, ValueError) as exc:
            if self.success:
                raise
            error = exc
            summary["files"] = {}
            summary["trajectory_error"] = str(exc)
        if error is not None:  # no partial set of trajectories next to the summary
            for kind in _TRAJECTORIES:
                (directory / names[kind]).unlink(missing_ok=True)
        path = directory / SUMMARY_FILE
        atomic_write_text(path, json.dumps(summary, indent=1, allow_nan=False) + "\n")
        # only now that the new summary is in place: drop trajectories of the other kind
        for stale in trajectory_files(not self.success).values():
            (directory / stale).unlink(missing_ok=True)
        if error is not None:
            raise DataError(f"{directory}: failed solution's trajectories not saved "
                            f"(summary.json written): {error}") from None
        return path

    FULL_CYCLE_DIR = "full_cycle"

    def save_folder(self, directory: Union[str, Path], full_cycle: bool = False) -> Path:
        """:meth:`save` into ``directory`` and, for a successful solution with ``full_cycle``, its
        mirrored full cycle into ``directory/full_cycle``; a full cycle an earlier save left there
        is removed otherwise (only if it is a gaitioc solution folder), so the folder never mixes runs."""
        directory = Path(directory)
        path = self.save(directory)
        full = directory / self.FULL_CYCLE_DIR
        if full_cycle and self.success:
            self.full_cycle().save(full)
        elif (full / SUMMARY_FILE).is_file() and _is_solution_summary(full / SUMMARY_FILE):
            for name in [SUMMARY_FILE, *trajectory_files(True).values(), *trajectory_files(False).values()]:
                (full / name).unlink(missing_ok=True)
            if not any(full.iterdir()):
                full.rmdir()
        return path

    @classmethod
    def load(cls, directory: Union[str, Path]) -> "Solution":
        """Read a solution written by :meth:`save`; malformed or missing files raise DataError."""
        directory = Path(directory)
        path = directory / SUMMARY_FILE
        try:
            summary = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise DataError(f"{path}: file not found (no saved solution in {directory})") from None
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise DataError(f"{path}: not a valid summary ({exc})") from None
        if not isinstance(summary, dict) or summary.get("format") != FORMAT:
            raise DataError(f"{path}: not a gaitioc solution summary (format must be '{FORMAT}')")
        try:
            success = bool(summary["success"])
            files = summary["files"]
            if not files:
                raise DataError(f"{path}: the solution's trajectories were not saved "
                                f"({summary.get('trajectory_error', 'no files listed')})")
            coords = [str(c) for c in summary["coordinate_names"]]
            joints = [str(j) for j in summary["coordinate_joints"]]
            muscles = [str(m) for m in summary["muscle_names"]]
            actuators = [str(a) for a in summary["actuator_names"]]
            scalars = dict(
                cost_vector={str(k): _dec(v) for k, v in summary["cost_vector"].items()},
                weights={str(k): _dec(v) for k, v in summary["weights"].items()},
                objective=_dec(summary["objective"]),
                status=str(summary["status"]),
                success=success,
                iterations=int(summary["iterations"]),
                solve_time_s=_dec(summary["solve_time_s"]),
                max_constraint_violation=_dec(summary["max_constraint_violation"]),
                task=dict(summary["task"]),
                model_name=str(summary["model_name"]),
                message=str(summary.get("message", "")),
            )
        except DataError:
            raise
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise DataError(f"{path}: malformed summary ({type(exc).__name__}: {exc})") from None

        shell = _Shell(coords, joints, muscles, actuators)
        labels = Solution._labels(shell)  # type: ignore[arg-type]
        tables = {}
        time = None
        for kind in _TRAJECTORIES:
            tpath = directory / str(files.get(kind, trajectory_files(success)[kind]))
            table = read_table(tpath, allow_nonfinite=not success)
            missing = [lab for lab in labels[kind] if lab not in table.columns]
            if missing:
                raise DataError(f"{tpath}: missing column(s) {missing[:3]}"
                                + (f" and {len(missing) - 3} more" if len(missing) > 3 else ""))
            if time is None:
                time = table.time
            elif table.time.shape != time.shape or not np.array_equal(table.time, time):
                raise DataError(f"{tpath}: time column differs from {files['states']}")
            tables[kind] = np.column_stack([table.column(lab) for lab in labels[kind]]) \
                if labels[kind] else np.zeros((table.n_rows, 0))
            if kind == "states" and labels["tendon"] and all(lab in table.columns for lab in labels["tendon"]):
                tables["tendon"] = np.column_stack([table.column(lab) for lab in labels["tendon"]])
        nq, nm = len(coords), len(muscles)
        st, ct, gt = tables["states"], tables["controls"], tables["grf"]
        grf = {s: gt[:, [6 * i + 0, 6 * i + 1, 6 * i + 3]] for i, s in enumerate(_SIDES)}
        try:
            return cls(time=time, coordinate_names=coords, muscle_names=muscles, actuator_names=actuators,
                       q=st[:, :nq], qdot=st[:, nq:2 * nq], qddot=tables["accelerations"],
                       activation=st[:, 2 * nq:2 * nq + nm], excitation=ct[:, :nm],
                       actuator_controls=ct[:, nm:], grf=grf, coordinate_joints=joints,
                       tendon_force=tables.get("tendon"), **scalars)
        except ValueError as exc:
            raise DataError(f"{directory}: inconsistent solution files ({exc})") from None


@dataclass
class _Shell:
    """Just the names, to build file labels while loading (tendon columns are looked up separately)."""

    coordinate_names: list[str]
    coordinate_joints: list[str]
    muscle_names: list[str]
    actuator_names: list[str]
    tendon_force: None = None


def _is_solution_summary(path: Path) -> bool:
    try:
        return json.loads(path.read_text(encoding="utf-8")).get("format") == FORMAT
    except (OSError, ValueError, AttributeError):
        return False


def _enc(v: float) -> Union[float, str]:
    """JSON has no NaN/inf: store those as strings."""
    v = float(v)
    if math.isfinite(v):
        return v
    return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")


def _decode_array(value: Any) -> Any:
    """Nested lists of numbers (NaN/inf as strings, see :func:`_enc`) back to floats."""
    if isinstance(value, list):
        return [_decode_array(v) for v in value]
    return _dec(value)


def _dec(v: Any) -> float:
    if isinstance(v, bool):
        raise ValueError(f"expected a number, got {v!r}")
    if isinstance(v, str):
        if v.lower() not in ("nan", "inf", "-inf"):
            raise ValueError(f"expected a number, got {v!r}")
    return float(v)


def _jsonable(value: Any) -> Any:
    """Plain JSON values from dicts/lists/tuples of numbers, strings and numpy scalars or arrays."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return _enc(float(value))
    if value is None or isinstance(value, str):
        return value
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"task value {value!r} of type {type(value).__name__} is not JSON-serialisable")
