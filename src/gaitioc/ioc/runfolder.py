"""Run folders of IOC methods: the checkpoint collaborator an estimator's ``fit`` writes through.

A run folder holds data only (JSON and OpenSim .sto files), so sharing one never runs code:

- ``run.json``     — method, settings, task, tunable/fixed weights, initial (and, for synthetic
  runs, desired) weights; written once at the start.
- ``setup.json``   — the exact inner-loop setup (model, task, mesh, the reference with full float
  precision), so ``--resume DIR`` needs no other option; ``model.json`` and ``reference/`` are
  its human-readable parts.
- ``state.json``   — the checkpoint: everything needed to continue (weights, momentum, bounds, warm
  starts at full precision, the method's own state, the history), replaced atomically after every
  update: one commit per update, so a killed run loses nothing finished and never a half state.
- ``history.json`` — one record per update, rewritten from the checkpoint after each commit.
- ``last/predict/``, ``last/track/`` — the latest solutions as OpenSim files; ``first/predict/`` —
  the prediction at the initial weights (the "before IOC" gait of the report).
- ``measured/`` — with a reference folder from ``gaitioc prepare``: its mean cycle, what the report
  compares the gait before and after IOC with.
- ``result.json``  — written when the run ends, after ``result/predict/``: the gait of the result's
  weights (AR-IOC: solved once more at the mean weights it reports; GA and bilevel: the best
  individual's prediction). The report shows this gait as "after IOC".

Loading validates the checkpoint's format and version; a folder is locked (``flock`` on ``.lock``)
while a run writes to it, so a second run on it is refused.
"""
from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import re
import shutil
import tempfile
from pathlib import Path
from typing import Any, Iterator, Optional, Sequence

import numpy as np

from gaitioc.errors import GaitiocError
from gaitioc.io import files, outputs
from gaitioc.ocp.solution import Solution

RUN_FILE = "run.json"
SETUP_FILE = "setup.json"
MODEL_FILE = "model.json"
STATE_FILE = "state.json"
HISTORY_FILE = "history.json"
RESULT_FILE = "result.json"
RESULT_PREDICT = "result/predict"
LOCK_FILE = ".lock"
STATE_FORMAT = "gaitioc.ioc-state"
STATE_VERSION = 1


class IOCError(GaitiocError):
    """An IOC run that cannot start or continue (mismatched resume, failing inner loop, bad folder)."""


def fingerprint(*parts: Any) -> str:
    """A digest of what a resumed run must share with the original (setup, init, settings)."""
    text = json.dumps(files.plain_values(_canonical(list(parts))), sort_keys=True, allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _canonical(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _canonical(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_canonical(v) for v in value]
    if isinstance(value, np.ndarray):
        return {"nd": list(value.shape), "v": [repr(float(x)) for x in value.ravel()]}
    if isinstance(value, float):
        return repr(value)
    return value


class RunFolder:
    """The files of one IOC run (see the module docstring); ``path`` need not exist yet."""

    def __init__(self, path: str | Path):
        self.path = Path(path)

    def __repr__(self) -> str:
        return f"RunFolder({str(self.path)!r})"

    def file(self, name: str) -> Path:
        return self.path / name

    # -- start ---------------------------------------------------------------------------------
    def has_checkpoint(self) -> bool:
        return self.file(STATE_FILE).is_file()

    def is_ours(self) -> bool:
        """The folder is an IOC run folder (its marker, or run.json): not, e.g., a reference folder."""
        return outputs.is_ours(self.path, "ioc") or self.file(RUN_FILE).is_file()

    def check_writable(self) -> None:
        """Refuse, before any work, a path that is a file, lies in a place we cannot write, or is a
        non-empty folder gaitioc did not make (a folder of recordings is never written into)."""
        self._check_place()
        try:
            outputs.check_output(self.path, ours=lambda _: self.is_ours())
        except GaitiocError as exc:
            raise IOCError(str(exc)) from None

    def _check_place(self) -> None:
        if self.path.exists() and not self.path.is_dir():
            raise IOCError(f"{self.path}: exists and is not a folder")
        parent = next((p for p in [self.path, *self.path.parents] if p.exists()), Path("."))
        if not os.access(parent, os.W_OK | os.X_OK):
            raise IOCError(f"{self.path}: cannot write there ({parent} is not writable)")

    def start(self, method: str, setup, init: Sequence[float], settings: dict,
              desired: Optional[Sequence[float]] = None) -> None:
        """Write the static part of the folder (run.json, setup.json, model.json, reference/)."""
        self._check_place()
        self.path.mkdir(parents=True, exist_ok=True)
        outputs.mark(self.path, "ioc")
        files.write_json(self.file(SETUP_FILE), setup.to_dict())
        setup.model.save(self.file(MODEL_FILE))
        self.save_solution("reference", setup.reference)
        files.write_json(self.file(RUN_FILE), {
            "method": method, "config": settings, "task": setup.task.to_dict(),
            "transcription": setup.transcription.to_dict(), "tunable": list(setup.tunable), "fixed": setup.fixed,
            "tracking_weights": setup.tracking_weights, "init": dict(zip(setup.tunable, map(float, init))),
            "desired": dict(zip(setup.tunable, map(float, desired))) if desired is not None else None,
            "body_mass": setup.body_mass, "leg_length": setup.model.anthropometry.leg_length,
            "model_name": setup.model.name})

    # -- reading -------------------------------------------------------------------------------
    def read_json(self, name: str) -> Any:
        return files.read_json(self.file(name), IOCError)

    def read_run(self) -> dict:
        """run.json, with the keys a resume needs checked."""
        if not self.path.is_dir():
            raise IOCError(f"{self.path}: no such run folder")
        run = self.read_json(RUN_FILE)
        missing = [k for k in ("method", "config", "tunable", "init") if not isinstance(run, dict) or k not in run]
        if missing:
            raise IOCError(f"{self.file(RUN_FILE)}: not an IOC run record (missing {', '.join(missing)})")
        return run

    def load_setup(self):
        """The inner-loop setup the run was started with (from setup.json; no code is executed)."""
        from gaitioc.ioc.inner import InnerSetup

        data = self.read_json(SETUP_FILE)
        try:
            return InnerSetup.from_dict(data)
        except GaitiocError as exc:
            raise IOCError(f"{self.file(SETUP_FILE)}: {exc}") from None

    # -- checkpoints -------------------------------------------------------------------------------
    def save_state(self, method: str, fp: str, state: dict) -> None:
        """Commit the checkpoint (one atomic file), then refresh history.json from it."""
        record = {"format": STATE_FORMAT, "version": STATE_VERSION, "method": method, "fingerprint": fp,
                  "state": state}
        files.write_json(self.file(STATE_FILE), record)
        files.write_json(self.file(HISTORY_FILE), state.get("history", []))

    def load_state(self, method: str, fp: str, required: Sequence[str] = ()) -> dict:
        """The checkpoint's state for a resume; IOCError when it is missing, malformed, of another version,
        method or run (fingerprint), or lacks a ``required`` key. An earlier result.json is removed: the
        resumed run writes its own when it ends, and one cut short must not look finished (the same for
        ``result/predict``)."""
        path = self.file(STATE_FILE)
        self.check_checkpoint()
        record = self.read_json(STATE_FILE)
        if record.get("method") != method or record.get("fingerprint") != fp:
            raise IOCError(f"{self.path}: the checkpoint is of a different run (method, reference, task, initial "
                           "weights or settings differ)")
        state = record.get("state")
        missing = [k for k in required if not isinstance(state, dict) or k not in state]
        if missing:
            raise IOCError(f"{path}: checkpoint lacks {', '.join(missing)}")
        self.file(RESULT_FILE).unlink(missing_ok=True)
        shutil.rmtree(self.file(RESULT_PREDICT), ignore_errors=True)
        return state

    def check_checkpoint(self) -> None:
        """Before a resume touches the folder: the checkpoint exists and is one of ours, of this
        version (IOCError otherwise); :meth:`load_state` checks the rest."""
        path = self.file(STATE_FILE)
        if not path.exists():
            raise IOCError(f"{self.path}: no checkpoint ({STATE_FILE}) to resume from")
        record = self.read_json(STATE_FILE)
        if not isinstance(record, dict) or record.get("format") != STATE_FORMAT:
            raise IOCError(f"{path}: not a gaitioc IOC checkpoint")
        if record.get("version") != STATE_VERSION:
            raise IOCError(f"{path}: checkpoint version {record.get('version')!r}, this gaitioc reads {STATE_VERSION}")

    def updates_done(self) -> int:
        """Updates (or generations) committed so far; 0 without a checkpoint."""
        if not self.has_checkpoint():
            return 0
        self.check_checkpoint()
        record = self.read_json(STATE_FILE)
        try:
            return len(record["state"]["history"])
        except (KeyError, TypeError):
            raise IOCError(f"{self.file(STATE_FILE)}: not a gaitioc IOC checkpoint") from None

    # -- outputs -------------------------------------------------------------------------------
    def save_solution(self, name: str, sol: Solution) -> None:
        """Write a Solution's files into ``name`` (e.g. ``last/predict``) through a temporary
        sibling swapped in; :meth:`recover` completes a swap a kill interrupted."""
        directory = self.file(name)
        directory.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{directory.name}.", suffix=".tmp", dir=directory.parent))
        try:
            sol.save(tmp)
            old = directory.with_name(f".{directory.name}.old")
            if directory.exists():
                shutil.rmtree(old, ignore_errors=True)
                directory.rename(old)
            tmp.rename(directory)
            shutil.rmtree(old, ignore_errors=True)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise

    def load_solution(self, name: str) -> Solution:
        return Solution.load(self.file(name))

    def write_result(self, result) -> None:
        """``result/predict`` (the gait of the result's weights, when it has one), then ``result.json``."""
        if result.predict is not None:
            self.save_solution(RESULT_PREDICT, result.predict)
        files.write_json(self.file(RESULT_FILE), result.to_dict())

    def result_gait(self) -> Path:
        """The folder of the gait to show for this run: ``result/predict`` of a finished run, else the
        latest solution (``last/predict``, or its swapped-out copy when a kill interrupted the swap)."""
        final = self.file(RESULT_PREDICT)
        if self.file(RESULT_FILE).exists() and final.is_dir():
            return final
        last = self.file("last/predict")
        old = last.with_name(".predict.old")
        return old if not last.exists() and old.exists() else last

    # -- housekeeping ------------------------------------------------------------------------------
    _TEMPORARY = re.compile(r"^\..+\.tmp$")

    def recover(self) -> None:
        """Finish what a killed run left half done: a solution folder swapped out but not yet
        replaced gets its previous version back; our own stale temporaries are removed."""
        if not self.path.is_dir():
            return
        for folder in [self.path, *(p for p in self.path.iterdir() if p.is_dir() and not p.name.startswith("."))]:
            for entry in list(folder.iterdir()):
                name = entry.name
                if name.endswith(".old") and name.startswith(".") and entry.is_dir():
                    target = entry.with_name(name[1:-4])
                    if not target.exists():
                        entry.rename(target)
                    else:
                        shutil.rmtree(entry, ignore_errors=True)
                elif self._TEMPORARY.match(name):
                    shutil.rmtree(entry, ignore_errors=True) if entry.is_dir() else entry.unlink(missing_ok=True)

    @contextlib.contextmanager
    def lock(self) -> Iterator[None]:
        """Hold the folder's exclusive lock; IOCError at once when another run holds it."""
        self.path.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.file(LOCK_FILE), os.O_RDWR | os.O_CREAT, 0o644)
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise IOCError(f"{self.path}: another IOC run is using this folder") from None
            yield
        finally:
            os.close(fd)
