"""Reliability and security (issue 12): faults, signals, crafted folders, bad inputs.

- Fault injection on a tiny IOC (10 intervals, 2 updates): SIGTERM (2 worker processes), SIGINT
  (in-process solves) and kill -9 at random points, each followed by ``--resume``, end with the
  same result as an uninterrupted run; a second ``--resume`` while one runs is refused; no process
  of the interrupted command's process group survives it.
- Security: a run folder with pickles (and a ``gaitioc/`` package) in it executes nothing on
  ``--resume``; a ``gaitioc/`` package in the working directory does not replace the OpenSim worker.
- Bad inputs across the commands: one line on stderr, exit code 2, no file deleted or changed, no
  output written (the table in docs/reliability.md).

The CLI runs in subprocesses (``python -m gaitioc.cli``) with this checkout's ``src`` first on
PYTHONPATH. Random kill times are drawn from a logged seed.
"""
from __future__ import annotations

import fcntl
import json
import os
import pickle
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import gaitioc
from gaitioc.io.outputs import MARKER
from gaitioc.io.storage import read_table, write_table

SRC = str(Path(gaitioc.__file__).resolve().parents[1])
ENV = {**os.environ, "PYTHONPATH": SRC + os.pathsep + os.environ.get("PYTHONPATH", ""), "GAITIOC_LOG_DIR": ""}
IOC = ["--speed", 1.2, "--stride-time", 1.0, "--nodes", 10, "--init", "0.6,0.6,0.6,0.6", "--max-updates", 2,
       "--no-report"]


def _cmd(*args, python=()):
    return [sys.executable, *python, "-m", "gaitioc.cli", *map(str, args)]


def _cli(*args, cwd=None, python=(), timeout=300):
    return subprocess.run(_cmd(*args, python=python), capture_output=True, text=True, env=ENV, cwd=cwd,
                          timeout=timeout)


def _start(*args):
    """The CLI in a new session (its own process group, as a shell's job)."""
    return subprocess.Popen(_cmd(*args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV,
                            start_new_session=True)


def _group_alive(pgid: int) -> list[str]:
    """Processes (not zombies) of process group ``pgid``."""
    alive = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            text = stat.read_text()
        except OSError:
            continue
        fields = text[text.rindex(")") + 2:].split()
        if int(fields[2]) == pgid and fields[0] != "Z":
            try:
                alive.append((stat.parent / "cmdline").read_bytes().replace(b"\0", b" ").decode())
            except OSError:
                continue
    return alive


def _orphans(pgid: int, grace: float = 5.0) -> list[str]:
    """Processes of group ``pgid`` left once its leader ended: a worker at once, anything (the
    resource tracker needs a moment to see its pipe close) after ``grace`` seconds."""
    workers = [c for c in _group_alive(pgid) if "spawn_main" in c]
    if workers:
        return workers
    t0 = time.monotonic()
    while (alive := _group_alive(pgid)) and time.monotonic() - t0 < grace:
        time.sleep(0.2)
    return alive


def _finish(proc, timeout=60):
    out, err = proc.communicate(timeout=timeout)
    return proc.returncode, out, err


def _wait_for(predicate, proc, timeout=120):
    t0 = time.monotonic()
    while not predicate():
        assert proc.poll() is None, f"the run ended early: {proc.communicate()}"
        assert time.monotonic() - t0 < timeout, "timed out waiting"
        time.sleep(0.2)


def _lock_held(folder: Path) -> bool:
    path = folder / ".lock"
    if not path.exists():
        return False
    fd = os.open(path, os.O_RDWR)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        fcntl.flock(fd, fcntl.LOCK_UN)
        return False
    except BlockingIOError:
        return True
    finally:
        os.close(fd)


def _snapshot(*roots: Path) -> dict:
    """Every path under ``roots`` with its size and modification time."""
    snap = {}
    for root in roots:
        for p in [root, *root.rglob("*")]:
            st = p.lstat()
            snap[str(p)] = (p.is_dir(), st.st_size, st.st_mtime_ns)
    return snap


@pytest.fixture(scope="module")
def reference(walk_solution, tmp_path_factory):
    d = tmp_path_factory.mktemp("reference")
    walk_solution.full_cycle().save(d)
    return d


@pytest.fixture(scope="module")
def uninterrupted(reference, tmp_path_factory):
    out = tmp_path_factory.mktemp("base") / "run"
    r = _cli("ioc", "--reference", reference / "states.sto", "--reference", reference / "grf.sto", *IOC,
             "--workers", 0, "--out", out)
    assert r.returncode == 0, r.stderr
    return out


# -- fault injection -----------------------------------------------------------------------------
def test_signals_and_kills_then_resume_give_the_uninterrupted_result(reference, uninterrupted, tmp_path):
    seed = int(time.time())
    rng = random.Random(seed)
    print(f"kill times from seed {seed}")
    run = tmp_path / "run"
    start = ["ioc", "--reference", reference / "states.sto", "--reference", reference / "grf.sto", *IOC, "--out", run]
    resume = ["ioc", "--resume", "--out", run, "--max-updates", 2, "--no-report"]

    # SIGTERM to the main process only, two worker processes solving: exit 143, no orphan, resume hint
    proc = _start(*start, "--workers", 2)
    _wait_for(lambda: (run / "state.json").is_file(), proc)
    time.sleep(rng.uniform(0.5, 6.0))
    proc.send_signal(signal.SIGTERM)
    code, _, err = _finish(proc)
    assert code in (143, 0), err  # 0 only if the run finished before the signal
    if code == 143:
        assert "gaitioc ioc --resume --out" in err and "Traceback" not in err, err
    assert not _orphans(proc.pid)

    # SIGINT with in-process solves (--workers 0): exit 130; a second resume meanwhile is refused
    proc = _start(*resume, "--workers", 0)
    _wait_for(lambda: _lock_held(run), proc)
    second = _cli(*resume, "--workers", 0, timeout=120)
    assert second.returncode == 2 and "another IOC run" in second.stderr, second.stderr
    time.sleep(rng.uniform(0.0, 6.0))
    proc.send_signal(signal.SIGINT)
    code, _, err = _finish(proc)
    assert code in (130, 0), err
    assert not _orphans(proc.pid)

    # kill -9 of the whole process group at random points
    for _ in range(2):
        proc = _start(*resume, "--workers", 0)
        time.sleep(rng.uniform(2.0, 12.0))
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()

    r = _cli(*resume, "--workers", 0)
    assert r.returncode == 0, r.stderr
    one = json.loads((uninterrupted / "result.json").read_text())
    two = json.loads((run / "result.json").read_text())
    assert two["updates"] == one["updates"] == 2
    assert two["dc_evaluations"] == one["dc_evaluations"]
    for name, w in one["weights"].items():
        assert two["weights"][name] == pytest.approx(w, abs=1e-6), (name, seed)
    hist = json.loads((run / "history.json").read_text())
    assert [h["update"] for h in hist] == [1, 2]
    # a checkpointed folder: data files only, every one of them readable, no temporaries left
    for p in run.rglob("*"):
        assert not p.name.endswith((".pkl", ".tmp", ".old")), p
        if p.suffix == ".json":
            json.loads(p.read_text())
        elif p.suffix in (".sto", ".mot"):
            read_table(p)
    latest = json.loads((run / "last" / "predict" / "summary.json").read_text())
    assert latest["weights"]["torso"] == pytest.approx(hist[-1]["weights"]["torso"])


def test_sigterm_to_a_ga_run_ends_it_and_its_workers(reference, tmp_path):
    """The GA solves in the same worker pool: SIGTERM mid-generation → 143, no process of the group left."""
    run = tmp_path / "ga"
    proc = _start("ioc", "--reference", reference / "states.sto", "--reference", reference / "grf.sto", *IOC,
                  "--method", "ga", "--population", 4, "--workers", 2, "--out", run)
    _wait_for(lambda: (run / "state.json").is_file(), proc, timeout=240)
    time.sleep(random.uniform(0.5, 3.0))
    proc.send_signal(signal.SIGTERM)
    code, _, err = _finish(proc)
    assert code in (143, 0), err
    if code == 143:
        assert "interrupted by SIGTERM" in err and "Traceback" not in err, err
    assert not _orphans(proc.pid)


def test_interrupted_predict_leaves_the_earlier_output(tmp_path):
    out = tmp_path / "pred"
    out.mkdir()
    (out / MARKER).write_text("{}")
    (out / "summary.json").write_text('{"earlier": true}')
    before = _snapshot(tmp_path)
    proc = _start("predict", "--speed", 1.2, "--nodes", 10, "--out", out)
    time.sleep(6.0)
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(signal.SIGINT)
    code, _, err = _finish(proc)
    assert code == 130 and err.strip().splitlines()[-1] == "gaitioc: interrupted by SIGINT", err
    assert _snapshot(tmp_path) == before  # no temporary sibling left, the earlier output untouched
    assert not _orphans(proc.pid)


# -- security ----------------------------------------------------------------------------------------
class _Payload:
    """Unpickling this creates ``path``: proof that a pickle was loaded."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (os.system, (f"touch {self.path}",))


def _plant_package(folder: Path, marker: Path) -> None:
    """A ``gaitioc`` package whose import (of any module) creates ``marker``."""
    code = f"import pathlib\npathlib.Path({str(marker)!r}).touch()\n"
    for sub in ("", "opensim_backend", "ioc", "ocp"):
        d = folder / "gaitioc" / sub
        d.mkdir(parents=True, exist_ok=True)
        (d / "__init__.py").write_text(code)
    for name in ("cli.py", "opensim_backend/worker.py", "opensim_backend/client.py"):
        (folder / "gaitioc" / name).write_text(code)


def test_a_crafted_run_folder_executes_nothing(uninterrupted, tmp_path):
    crafted = tmp_path / "crafted"
    shutil.copytree(uninterrupted, crafted)
    marker = tmp_path / "PWNED"
    for name in ("setup.pkl", "state.pkl", "algorithm.pkl", "last/state.pkl"):
        (crafted / name).write_bytes(pickle.dumps(_Payload(marker)))
    _plant_package(crafted, marker)
    before = json.loads((crafted / "result.json").read_text())
    # -P as the ``gaitioc`` console script (``-m`` would put the working directory on sys.path)
    r = _cli("ioc", "--resume", "--out", crafted, "--max-updates", 2, "--workers", 0, "--no-report", cwd=crafted,
             python=("-P",), timeout=120)
    assert r.returncode == 0, r.stderr
    assert not marker.exists()
    assert json.loads((crafted / "result.json").read_text())["weights"] == before["weights"]
    pickle.loads((crafted / "state.pkl").read_bytes())  # the control: loading the planted pickle does run code
    assert marker.exists()


def test_a_package_in_the_working_directory_does_not_replace_the_opensim_worker(tmp_path):
    from gaitioc.opensim_backend import client

    if not client.installed():
        pytest.skip("OpenSim is not installed")
    marker = tmp_path / "PWNED"
    _plant_package(tmp_path, marker)
    code = ("from gaitioc.opensim_backend import client\n"
            "try:\n    client.call('no_such_task', timeout=120)\n"
            "except client.WorkerError as exc:\n    print(exc)\n")
    r = subprocess.run([sys.executable, "-P", "-c", code], capture_output=True, text=True, env=ENV, cwd=tmp_path,
                       timeout=180)
    assert "unknown task" in r.stdout, (r.stdout, r.stderr)
    assert not marker.exists()
    # the control: a worker started without -P (the working directory first on sys.path) imports the plant
    subprocess.run([sys.executable, "-m", "gaitioc.opensim_backend.worker"], capture_output=True, env=ENV,
                   cwd=tmp_path, timeout=60)
    assert marker.exists()


# -- bad inputs --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def inputs(reference, walk_model, walk_solution, tmp_path_factory):
    """Input files and folders the bad-input cases point at (never changed by them)."""
    from gaitioc.ioc.arioc import ARIOC
    from gaitioc.ioc.inner import InnerSetup
    from gaitioc.ocp.task import GaitTask

    d = tmp_path_factory.mktemp("inputs")
    states, grf = read_table(reference / "states.sto"), read_table(reference / "grf.sto")
    angles = [i for i, c in enumerate(states.columns)
              if c.endswith("/value") and not any(f"_t{a}/" in c for a in "xyz")]
    rad = states.data.copy()
    write_table(d / "rad_as_deg.sto", states.time, states.columns, rad, in_degrees=True)
    deg = states.data.copy()
    deg[:, angles] = np.degrees(deg[:, angles])
    write_table(d / "deg_as_rad.sto", states.time, states.columns, deg, in_degrees=False)
    write_table(d / "grf_kN.sto", grf.time, grf.columns, grf.data / 1000.0)
    rec = d / "recordings"
    rec.mkdir()
    for name in ("walk.trc", "walk.mot", "loads.xml"):
        (rec / name).write_text("my recording\n")
    (d / "not_a_reference").mkdir()
    (d / "prepared").mkdir()
    (d / "prepared" / MARKER).write_text(json.dumps({"tool": "gaitioc", "kind": "prepare"}))
    (d / "prepared" / "task.json").write_text("{}")
    (d / "a_file").write_text("x")
    (d / "loop.toml").symlink_to(d / "loop.toml")
    # run folders for --resume
    setup = InnerSetup(walk_model, GaitTask(speed=1.2, stride_time=1.0), walk_solution)
    run = {"method": "arioc", "config": ARIOC(max_updates=3, workers=0).get_params(), "tunable": list(setup.tunable),
           "init": {n: 1.0 for n in setup.tunable}, "desired": None}
    for case in ("no_key", "state_dir", "state_bad", "state_version", "pickle_only"):
        f = d / f"run_{case}"
        f.mkdir()
        (f / "run.json").write_text(json.dumps({"method": "arioc"} if case == "no_key" else run))
        (f / "setup.json").write_text(json.dumps(setup.to_dict()))
    (d / "run_state_dir" / "state.json").mkdir()
    (d / "run_state_bad" / "state.json").write_text('{"format": "gaitioc.ioc-state", ')
    (d / "run_state_version" / "state.json").write_text(json.dumps({"format": "gaitioc.ioc-state", "version": 99}))
    (d / "run_pickle_only" / "state.pkl").write_bytes(pickle.dumps({"omega": [1, 1, 1, 1]}))
    return d


def _ref(i, coords="states", grf="grf"):
    c = i["ref"] / f"{coords}.sto" if coords in ("states",) else i["in"] / f"{coords}.sto"
    g = i["ref"] / f"{grf}.sto" if grf == "grf" else i["in"] / f"{grf}.sto"
    return ["--reference", c, "--reference", g]


PREDICT = ["predict", "--speed", 1.2, "--nodes", 10]
TRACK = ["track", "--speed", 1.2, "--stride-time", 1.0, "--nodes", 10]
IOC_NEW = ["ioc", "--speed", 1.2, "--stride-time", 1.0, "--nodes", 10]
PREPARE = ["prepare", "--mass", 70]

#: (case, arguments (inputs -> list), expected words of the one-line error, out argument or None)
CASES = [
    ("weights NaN", lambda i: [*PREDICT, "--weights", "torso=nan"], "must be finite", True),
    ("weights inf", lambda i: [*PREDICT, "--weights", "torso=inf"], "must be finite", True),
    ("weights negative", lambda i: [*PREDICT, "--weights", "torso=-1"], "non-negative", True),
    ("weights unknown term", lambda i: [*PREDICT, "--weights", "nope=1"], "unknown cost term", True),
    ("weights not a number", lambda i: [*PREDICT, "--weights", "torso=abc"], "not a number", True),
    ("predict --out is a file", lambda i: [*PREDICT, "--out", i["in"] / "a_file"], "is not a folder", False),
    ("predict --out under a file", lambda i: [*PREDICT, "--out", i["in"] / "a_file" / "sub"], "is a file", False),
    ("predict --out holds recordings", lambda i: [*PREDICT, "--out", i["in"] / "recordings"], "did not write", False),
    ("predict negative speed", lambda i: [*PREDICT[:1], "--speed", -1, "--nodes", 10], "speed", True),
    ("predict --description is a folder", lambda i: [*PREDICT, "--description", i["in"] / "not_a_reference"],
     "directory", True),
    ("predict --description missing", lambda i: [*PREDICT, "--description", i["in"] / "nope.json"], "not found", True),
    ("track radians labelled degrees", lambda i: [*TRACK, *_ref(i, coords="rad_as_deg")], "inDegrees=no", True),
    ("track degrees labelled radians", lambda i: [*TRACK, *_ref(i, coords="deg_as_rad")], "inDegrees=yes", True),
    ("track GRF in kN", lambda i: [*TRACK, *_ref(i, grf="grf_kN")], "body weights", True),
    ("track --reference folder without task.json", lambda i: [*TRACK, "--reference", i["in"] / "not_a_reference"],
     "not a reference folder", True),
    ("track --reference missing", lambda i: [*TRACK, "--reference", i["in"] / "nope.sto"], "not found", True),
    ("ioc --init NaN", lambda i: [*IOC_NEW, *_ref(i), "--init", "1,nan,1,1"], "finite", True),
    ("ioc --init count", lambda i: [*IOC_NEW, *_ref(i), "--init", "1,1"], "tunable terms", True),
    ("ioc --tunable effort", lambda i: [*IOC_NEW, *_ref(i), "--tunable", "effort", "--init", "1"], "fixed", True),
    ("ioc --method unknown", lambda i: [*IOC_NEW, *_ref(i), "--method", "sgd"], "--method", True),
    ("ioc --out is a reference folder", lambda i: [*IOC_NEW, *_ref(i), "--out", i["in"] / "prepared"],
     "did not write", False),
    ("ioc --out holds recordings", lambda i: [*IOC_NEW, *_ref(i), "--out", i["in"] / "recordings"],
     "did not write", False),
    ("ioc radians labelled degrees", lambda i: [*IOC_NEW, *_ref(i, coords="rad_as_deg")], "inDegrees=no", True),
    ("ioc GRF in kN", lambda i: [*IOC_NEW, *_ref(i, grf="grf_kN")], "body weights", True),
    ("resume: no folder", lambda i: ["ioc", "--resume", "--out", i["in"] / "no_run"], "no such run folder", False),
    ("resume: run.json lacks keys", lambda i: ["ioc", "--resume", "--out", i["in"] / "run_no_key"], "missing", False),
    ("resume: state.json is a folder", lambda i: ["ioc", "--resume", "--out", i["in"] / "run_state_dir"],
     "is a directory", False),
    ("resume: state.json truncated", lambda i: ["ioc", "--resume", "--out", i["in"] / "run_state_bad"],
     "not valid JSON", False),
    ("resume: checkpoint of another version", lambda i: ["ioc", "--resume", "--out", i["in"] / "run_state_version"],
     "checkpoint version 99, this gaitioc reads", False),
    ("resume: only a pickled state", lambda i: ["ioc", "--resume", "--out", i["in"] / "run_pickle_only"],
     "no checkpoint", False),
    ("prepare --overwrite onto recordings", lambda i: [*PREPARE, "--trc", i["in"] / "recordings" / "walk.trc",
                                                       "--overwrite", "--out", i["in"] / "recordings"],
     "did not write", False),
    ("prepare onto its own output without --overwrite",
     lambda i: [*PREPARE, "--trc", i["in"] / "recordings" / "walk.trc", "--out", i["in"] / "prepared"],
     "--overwrite", False),
    ("prepare --trc is a folder", lambda i: [*PREPARE, "--trc", i["in"] / "recordings"], "is a folder", True),
    ("prepare --trc missing", lambda i: [*PREPARE, "--trc", i["in"] / "nope.trc"], "not found", True),
    ("batch plan missing", lambda i: ["batch", i["in"] / "nope.toml"], "not found", True),
    ("batch plan is a folder", lambda i: ["batch", i["in"] / "recordings"], "is a folder", True),
    ("batch plan is a symlink loop", lambda i: ["batch", i["in"] / "loop.toml"], "symbolic links", True),
    ("export --out is a folder", lambda i: ["model", "export", "--out", i["in"] / "recordings"], "is a folder", False),
    ("export --paths unknown", lambda i: ["model", "export", "--paths", "splines"], "--paths", True),
    ("report of a missing run", lambda i: ["report", i["in"] / "no_run"], "not found", False),
    ("missing option", lambda i: ["predict", "--nodes", 10], "missing option '--speed'", True),
    ("malformed number", lambda i: [*PREDICT[:1], "--speed", "fast"], "invalid value for '--speed'", True),
    ("unknown option", lambda i: [*PREDICT, "--bogus"], "no such option: --bogus", True),
    ("unknown command", lambda i: ["predcit"], "no such command 'predcit'", False),
]


def _cli_in_process(capsys, *args) -> tuple[int, str]:
    """(exit code, stderr) of ``gaitioc.cli.main`` in this process: the same code path as the
    console script without an interpreter start-up per case (5 s each on a loaded machine)."""
    from gaitioc.cli import main

    capsys.readouterr()
    with pytest.raises(SystemExit) as exit_info:
        main([str(a) for a in args])
    return exit_info.value.code, capsys.readouterr().err


@pytest.mark.parametrize("case, args, words, new_out", CASES, ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_exit_2_and_changes_nothing(case, args, words, new_out, inputs, reference, tmp_path,
                                                          capsys):
    out = tmp_path / "out"
    argv = args({"in": inputs, "ref": reference})
    if new_out:
        argv += ["--out", out.with_suffix(".osim") if argv[:2] == ["model", "export"] else out]
    before = _snapshot(inputs, reference, tmp_path)
    code, err = _cli_in_process(capsys, *argv)
    lines = err.strip().splitlines()
    if os.environ.get("GAITIOC_SHOW_MESSAGES"):  # for docs/reliability.md's table
        with capsys.disabled():
            print(f"\n{case}: {err.strip()}")
    assert code == 2 and len(lines) == 1 and words.lower() in lines[0].lower(), (code, err)
    assert lines[0].startswith("gaitioc: error: ") and "np.float64" not in lines[0]
    assert _snapshot(inputs, reference, tmp_path) == before


def test_bad_inputs_cover_every_command():
    commands = {args({"in": Path("i"), "ref": Path("r")})[0] for _, args, _, _ in CASES}
    resumes = sum(1 for case, *_ in CASES if case.startswith("resume"))
    assert len(CASES) >= 25 and {"predict", "track", "ioc", "prepare", "batch", "model"} <= commands and resumes >= 5


def test_an_internal_error_is_one_line_naming_its_log(tmp_path, monkeypatch, capsys):
    import gaitioc.cli as cli

    def broken(*args, **kwargs):
        raise ZeroDivisionError("a bug")

    monkeypatch.setenv("GAITIOC_LOG_DIR", str(tmp_path / "logs"))
    monkeypatch.setattr("gaitioc.model.summary.summary", broken)
    before = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    code, err = _cli_in_process(capsys, "model", "show")
    lines = err.strip().splitlines()
    assert code == 1 and len(lines) == 1 and "internal error: ZeroDivisionError: a bug" in lines[0], err
    log = Path(lines[0].split("traceback in ")[1].rstrip(")"))
    assert log.parent == tmp_path / "logs" and "Traceback" in log.read_text() and "ZeroDivisionError" in log.read_text()
    # main() put back the handlers it found (SIG_IGN for SIGINT when the suite runs as a background job)
    assert {sig: signal.getsignal(sig) for sig in before} == before and cli


def test_messages_print_numbers_plainly(monkeypatch, capsys):
    from gaitioc.errors import GaitiocError

    def refuse(*args, **kwargs):
        raise GaitiocError(f"bound {np.float64(0.2)!r}, weights {[np.float64(1.5)]!r}")

    monkeypatch.setattr("gaitioc.model.summary.summary", refuse)
    code, err = _cli_in_process(capsys, "model", "show")
    assert code == 2 and err.strip() == "gaitioc: error: bound 0.2, weights [1.5]", err
    assert repr(np.float64(0.2)) == "np.float64(0.2)"  # main() put the print options back
