"""Issue 11: a Table 4.4-style comparison of IOC run folders on one measured reference.

For each run folder (``gaitioc ioc --out RUN``): method, message, weights, DC evaluations, wall
time, the errors of the first prediction (``RUN/first/predict``, the initial weights; AR-IOC and
bilevel) and RMSE / Pearson r of hip, knee, ankle, GRFx, GRFy of the prediction at the reported
weights — against the J_t reconstruction (``RUN/reference``, what the thesis compares with) and
against the measured mean cycle (``RUN/measured``), and the J_t reconstruction's own errors against
the measured mean (the floor of any fit to it). The prediction is re-solved at the reported weights
(warm started from the run's last prediction, or with ``--start reference`` from the J_t
reconstruction, as Alg. 2's solves start); ``--no-resolve`` takes the run's own gait instead
(``result/predict``, solved at the reported weights, or ``last/predict`` of an unfinished run). A
run without result.json, or resumed and cut before it wrote a new one, is evaluated at its last
checkpointed update (bilevel: at its best evaluation). Ends with the
Pearson r between the runs' weight vectors. JSON on stdout.

    python benchmarks/ioc_real_table.py RUN_A RUN_B ...
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from gaitioc.analysis.metrics import compare_curves, cycle_curves, gait_metrics, measured_curves, pearson_r
from gaitioc.ioc.inner import solve_job
from gaitioc.ioc.runfolder import RunFolder
from gaitioc.ocp.solution import Solution
from gaitioc.units import G


def _rounded(m) -> dict:
    d = m.to_dict()
    return {k: {q: round(v, 4) for q, v in d[k].items()} for k in ("rmse", "pearson_r")}


def evaluate(path: Path, resolve: bool = True, start: str = "last") -> dict:
    folder = RunFolder(path)
    setup = folder.load_setup()
    result = json.loads((path / "result.json").read_text()) if (path / "result.json").is_file() else None
    history = folder.read_json("history.json")
    if result is not None and len(history) > result.get("updates", len(history)):
        result = None  # a resumed run cut before it finished: result.json is the earlier run's
    if result is None:
        method = folder.read_run()["method"]
        ok = [h for h in history if h.get("ok", True)]
        last = min(ok, key=lambda h: h["objective"]) if method == "bilevel" else ok[-1]
        result = {"method": method, "weights": last.get("next_weights") or last["weights"],
                  "message": f"(no result.json: stopped after {len(history)} updates)",
                  "dc_evaluations": history[-1].get("dc_evaluations"), "wall_time_s": history[-1].get("wall_time_s")}
    weights = [result["weights"][n] for n in setup.tunable]
    shown = folder.result_gait()  # result/predict of a finished run (solved at its weights), else last/predict
    if resolve:
        guess = folder.load_solution("last/predict") if start == "last" else setup.reference
        pred, attempts = solve_job(setup, "predict", weights, guess)
    else:
        pred, attempts = Solution.load(shown), 0
    bw = setup.body_mass * G
    measured, _ = measured_curves(path / "measured", bw)
    row = {"run": str(path), "method": result["method"], "message": result["message"],
           "nodes": setup.transcription.nodes, "weights": dict(zip(setup.tunable, weights)),
           "dc_evaluations": result["dc_evaluations"], "wall_time_s": result["wall_time_s"],
           "start": start if resolve else f"none ({shown.relative_to(path)})", "predict_status": pred.status,
           "extra_dc": attempts,
           "vs_jt": _rounded(gait_metrics(pred, setup.reference, setup.body_mass)),
           "vs_measured": _rounded(compare_curves(cycle_curves(pred, bw), measured)),
           "jt_vs_measured": _rounded(compare_curves(cycle_curves(setup.reference, bw), measured))}
    if not resolve:  # the weights the gait evaluated was solved at (last/predict: the last update's)
        row["predict_weights"] = {n: round(pred.weights[n], 4) for n in setup.tunable}
    if (path / "first" / "predict").is_dir():
        first = folder.load_solution("first/predict")
        row["initial"] = {"weights": {n: round(history[0]["weights"][n], 4) for n in setup.tunable},
                          "predict_status": first.status,
                          "vs_jt": _rounded(gait_metrics(first, setup.reference, setup.body_mass)),
                          "vs_measured": _rounded(compare_curves(cycle_curves(first, bw), measured))}
    return row


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--no-resolve", action="store_true", help="use last/predict as it is")
    ap.add_argument("--start", choices=("last", "reference"), default="last",
                    help="warm start of the re-solve: the run's last prediction, or the J_t reference")
    args = ap.parse_args()
    rows = [evaluate(p, not args.no_resolve, args.start) for p in args.runs]
    for row in rows:
        print(json.dumps(row), flush=True)
    for i in range(len(rows)):
        for j in range(i + 1, len(rows)):
            a, b = rows[i]["weights"], rows[j]["weights"]
            common = [n for n in a if n in b]
            r = pearson_r(np.array([a[n] for n in common]), np.array([b[n] for n in common]))
            print(json.dumps({"pearson_r_weights": [rows[i]["run"], rows[j]["run"]], "r": round(float(r), 4)}))


if __name__ == "__main__":
    main()
