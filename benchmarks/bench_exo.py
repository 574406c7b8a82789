"""Exoskeleton chapter timings (issue 14): the three Ch. 5.2 cases from a cold start, then trials 1–5; prints JSON.

    python benchmarks/bench_exo.py                    # 50 mesh intervals (Ch. 5), default weights
    python benchmarks/bench_exo.py --nodes 10 --no-trials

Each case is solved cold: the built-in cold start and a fixed-stride-time solve on the 15-interval
mesh, the same on this mesh from it, then the free final time by the stride-time search of
``assist.optimise`` (fixed-time solves; ``--free-time nlp``: one NLP with the final time free). The
active case is also solved from the passive case's optimum (motors zero): a continuation, whose
total time is its own plus the passive case's. The trials start from the cases' solutions (trial 1
from the passive case). Reported per solve: wall and CPU time including the NLP builds, IPOPT
iterations summed over the stages and per stage, status, and the load average (the machine is shared).
"""
from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

from gaitioc.exo import assist
from gaitioc.exo import trials as tr
from gaitioc.exo.device import load_device
from gaitioc.exo.study import _write_case, load_case
from gaitioc.model import load_preset
from gaitioc.ocp.terms import parse_weights


def _timed(fn, *args, **kwargs):
    c0, p0, load0 = time.perf_counter(), time.process_time(), os.getloadavg()[0]
    result = fn(*args, **kwargs)
    return result, {"wall_s": round(time.perf_counter() - c0, 2), "cpu_s": round(time.process_time() - p0, 2),
                    "load_1min": [round(load0, 2), round(os.getloadavg()[0], 2)]}


def _record(sol, timing, log=None) -> dict:
    out = timing | {"status": sol.status, "success": sol.success, "objective": sol.objective,
                    "stride_time_s": 2 * sol.duration, "iterations_last_solve": sol.iterations}
    if log is not None:
        out["iterations"] = sum(r["iterations"] for r in log)
        out["stages"] = [{k: (round(v, 6) if isinstance(v, float) else v) for k, v in r.items()} for r in log]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nodes", type=int, default=50)
    ap.add_argument("--weights", default="")
    ap.add_argument("--free-time", default="search", choices=("search", "nlp"))
    ap.add_argument("--no-trials", action="store_true")
    ap.add_argument("--cases", nargs="+", default=list(assist.CASES), choices=list(assist.CASES),
                    help="cold cases to solve (the continuation and the trials need all three)")
    ap.add_argument("--out", default="", help="also keep the cases' folders here")
    args = ap.parse_args()
    human, exo = load_preset("gait12dof18musc"), load_device("indego")
    weights = {n: 1.0 for n in assist.HUMAN_TERMS} | parse_weights(args.weights)
    task = assist.assisted_task(human)
    out = {"nodes": args.nodes, "speed_m_s": task.speed, "free_time": args.free_time, "cpu_count": os.cpu_count(),
           "cases": {}, "trials": {}}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(args.out or tmp)
        sols = {}
        for case in args.cases:
            log: list = []
            (sol, model), timing = _timed(assist.optimise, human, exo, case, weights, task, args.nodes,
                                          free_time=args.free_time, log=log)
            out["cases"][case] = _record(sol, timing, log) | {"start": "cold"}
            sols[case] = (sol, model)
            print(json.dumps({case: out["cases"][case]}), flush=True)
        if set(args.cases) != set(assist.CASES):
            print(json.dumps(out, indent=1))
            return
        log = []
        (sol, model), timing = _timed(assist.optimise, human, exo, "active", weights, task, args.nodes,
                                      guess=sols["passive"][0], free_time=args.free_time, log=log)
        rec = _record(sol, timing, log) | {"start": "passive optimum (continuation)"}
        rec["total_wall_s_incl_passive"] = round(rec["wall_s"] + out["cases"]["passive"]["wall_s"], 2)
        rec["total_cpu_s_incl_passive"] = round(rec["cpu_s"] + out["cases"]["passive"]["cpu_s"], 2)
        out["cases"]["active_from_passive"] = rec
        print(json.dumps({"active_from_passive": rec}), flush=True)
        if sol.success and (not sols["active"][0].success or sol.objective < sols["active"][0].objective):
            sols["active"] = (sol, model)
        out["reference_for_trials"] = {"active": "cold" if sols["active"][0] is not sol else "active_from_passive"}
        for case, (s, m) in sols.items():
            out["cases"]["active_from_passive" if s is sol else case]["summary"] = _summary(m, s, case)
            _write_case(folder / case, m, s, case)
        if not args.no_trials:
            refs = {"human+exo": load_case(folder, human, exo, "active"), "human": load_case(folder, human, exo, "natural")}
            _, passive = load_case(folder, human, exo, "passive")
            for trial in tr.TABLE_5_1:
                (s, _, _), timing = _timed(tr.run_trial, human, exo, trial, weights, task, refs, args.nodes,
                                           guess=None if trial.powered else passive)
                out["trials"][trial.number] = _record(s, timing) | {"label": trial.label}
                print(json.dumps({f"trial{trial.number}": out["trials"][trial.number]}), flush=True)
    print(json.dumps(out, indent=1))


def _summary(model, sol, case) -> dict:
    s = assist.summary(model, sol, case)
    keys = ("walking", "rom_deg", "stance_knee_flexion_deg", "midstance_knee_flexion_deg", "ankle_rom_deg",
            "peak_motor_torque_Nm", "total_mass_kg", "cost_vector")
    return {k: s[k] for k in keys} | {"activation_integral_sum_s": sum(s["activation_integral"].values())}


if __name__ == "__main__":
    main()
