"""A cheap job function for the batch tests: checkpointed steps, a pid file, deterministic weights.

Each step sleeps ``delay`` s (params, default 0.2), appends the step number to ``steps.log`` (so
executions can be counted), then commits the step counter atomically to ``counter.json``. Each
start appends ``<pid> <steps already done>`` to ``starts.log`` and writes ``pid``. The step count
is ``steps`` or ``max_updates`` (default 5); ``fail`` raises a GaitiocError with that message.
"""
import json
import os
import time
from pathlib import Path

from gaitioc.errors import GaitiocError
from gaitioc.io.files import atomic_write_text


def _append(path: Path, line: str) -> None:
    with open(path, "a") as fh:
        fh.write(line + "\n")
        fh.flush()
        os.fsync(fh.fileno())


def weights_for(params: dict) -> dict:
    """Weights linear in speed and stride time: known coefficients for the analysis tests."""
    v, t = params.get("speed", 1.0), params.get("stride_time", 1.0)
    return {"torso": 0.5 + 0.2 * v, "com_acc": 1.0 - 0.3 * t, "slide": 0.1 + 0.1 * v + 0.2 * t,
            "stability": 0.25}


def run(params: dict, folder: Path) -> dict:
    folder = Path(folder)
    steps = int(params.get("steps", params.get("max_updates", 5)))
    delay = float(params.get("delay", 0.2))
    state = folder / "counter.json"
    done = json.loads(state.read_text())["done"] if state.exists() else 0
    _append(folder / "starts.log", f"{os.getpid()} {done}")
    atomic_write_text(folder / "pid", str(os.getpid()))
    if params.get("fail"):
        raise GaitiocError(params["fail"])
    for i in range(done, steps):
        time.sleep(delay)
        _append(folder / "steps.log", str(i))  # the step's work, then its checkpoint (a kill between re-runs it)
        atomic_write_text(state, json.dumps({"done": i + 1}))
    return {"weights": weights_for(params), "rmse": {"hip": 0.01 * steps}, "dc_evaluations": steps,
            "wall_time_s": steps * delay}
