"""Our collocation against OpenSim Moco on the same exported model; prints JSON.

    python benchmarks/bench_predict.py                  # ours only: solve times and node scaling
    python benchmarks/bench_predict.py --moco --runs 3  # side by side with Moco (takes hours)
    python benchmarks/bench_predict.py --runs 0 --no-scaling --warm   # warm re-solves only

Both solve the half gait cycle of gait11dof18musc at 1.2 m/s, 1 s stride, with the goals Moco can
express: effort (excitations cubed, divided by distance) + average speed + left/right symmetry
(predictive), and joint-angle tracking + squared excitations (tracking). Ours: trapezoidal
collocation with exact derivatives; Moco: MocoCasADiSolver (trapezoidal as well, finite-difference
derivatives of the OpenSim model) in its own process. Both start from the same guess: our
cold-start solution. Ours runs on one thread; Moco by default on all hardware threads (its
finite-difference Jacobians parallelise over mesh points), which favours Moco; ``--moco-parallel 0``
makes it single-threaded too (about 45 minutes per capped prediction here). Keep the machine idle
while timing. Wall times are of the solve only (ours: IPOPT; Moco: ``study.solve()``).

The node scaling predicts with the eq. 4.1 weights at each N from the same guess, cold and with the
15 → N mesh-refinement continuation (``predict(..., continuation=True)``; its ``total_s`` includes the
15-interval solve), and reports status, iterations, objective, CasADi's per-function CPU times
(``t_proc_s``: nlp_f, nlp_g, nlp_grad_f, nlp_jac_g, nlp_hess_l; the rest of a solve is IPOPT and
MUMPS) and the load average at the end of the solve. ``--warm`` adds re-solves of a 15-interval
prediction after 5 % weight changes (primal–dual warm start vs primal only, against a 10⁻⁹ solve).
"""
from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from gaitioc.model import load_preset
from gaitioc.ocp.reference import Reference
from gaitioc.ocp.solve import CONTINUATION_NODES, cold_start, gait_model, gait_problem, inner_terms, predict
from gaitioc.ocp.task import GaitTask, Transcription
from gaitioc.ocp.terms.tracking import TrackKinematics

SPEED, STRIDE = 1.2, 1.0
EFFORT_ONLY = ("effort",)
TRACK_TERMS = ("control", "track_kinematics")
#: Moco at 50 intervals costs seconds per iteration here; a run that hits this cap is reported as
#: not converged (its time is then a lower bound).
MOCO_MAX_ITERATIONS = 500
#: The eq. 4.1 weights of the scaling and warm re-solve runs (effort and passive at 1).
EQ41_WEIGHTS = {"torso": 0.5, "com_acc": 0.5, "slide": 0.5, "stability": 0.5}
#: Weight changes of the warm re-solve runs: every tunable weight ×(1 ± 5 %), then one at a time.
WARM_CHANGES = ([("all", 1.05), ("all", 0.95)] + [(n, 1.05) for n in EQ41_WEIGHTS])
#: Moco's tracking problem: 10·Σ(q − q_ref)² [rad²] + 0.1·Σu². Ours tracks degrees with coefficient
#: 0.01, so this weight gives the same tracking/effort ratio (0.01·w·(180/π)² = 10/0.1).
TRACK_WEIGHT = 100.0 / (0.01 * (180.0 / np.pi) ** 2)


def _ours(model, task, mesh, terms, weights, guess, reference=None):
    if reference is not None:
        terms = [TrackKinematics(tuple(reference.coordinates)) if t == "track_kinematics" else t for t in terms]
    return gait_problem(model, task, terms, mesh).solve(weights, guess, reference=reference)


def _load() -> float:
    """The 1-minute load average (this machine is shared: wall times scale with it)."""
    try:
        return float(Path("/proc/loadavg").read_text().split()[0])
    except OSError:
        return float("nan")


def _similarity(a_time, a_q, b_time, b_q):
    t = np.linspace(0, min(a_time[-1], b_time[-1]), 101)
    a = np.stack([np.interp(t, a_time, a_q[:, j]) for j in range(a_q.shape[1])], axis=1)
    b = np.stack([np.interp(t, b_time, b_q[:, j]) for j in range(b_q.shape[1])], axis=1)
    rmse = float(np.degrees(np.sqrt(np.mean((a - b) ** 2))))
    r = float(np.mean([np.corrcoef(a[:, j], b[:, j])[0, 1] for j in range(a.shape[1])]))
    return rmse, r


def warm_resolves(model, task, nodes=15) -> dict:
    """Re-solves of an eq. 4.1 prediction after a 5 % weight change, from the previous optimum.

    Three ways, each from the optimum at the eq. 4.1 weights: ``primal_dual`` (variables and
    multipliers, ``GaitProblem.solve(warm_start=...)``), ``primal`` (variables only, as a Solution
    guess: what AR-IOC's inner solves do), and ``tight`` (primal–dual at tolerance 1e-9: the
    optimum the others are compared with: cost gap in %, joint-angle RMS in degrees).
    """
    from gaitioc.ocp.problem import Guess

    mesh = Transcription(nodes)
    problem = gait_problem(model, task, inner_terms(model), mesh)
    base = problem.solve(EQ41_WEIGHTS, cold_start(model, task, mesh))
    point = dict(problem.last_point)
    rot = [i for i, c in enumerate(model.desc.coordinates) if c.kind == "rotational"]
    rows = []
    for which, factor in WARM_CHANGES:
        weights = {k: v * factor if which in ("all", k) else v for k, v in EQ41_WEIGHTS.items()}
        row = {"change": f"{which} x{factor}"}
        sols = {}
        for how in ("primal_dual", "primal", "tight"):
            c0 = time.process_time()
            if how == "primal":
                sol = problem.solve(weights, Guess.from_solution(base))
            else:
                sol = problem.solve(weights, warm_start=point,
                                    ipopt={"tol": 1e-9, "acceptable_iter": 0, "mu_init": 1e-4} if how == "tight" else None)
            sols[how] = sol
            row[how] = {"status": sol.status, "iterations": sol.iterations, "wall_s": round(sol.solve_time_s, 3),
                        "cpu_s": round(time.process_time() - c0, 3), "objective": round(sol.objective, 6)}
        for how in ("primal_dual", "primal"):
            gap = (sols[how].objective - sols["tight"].objective) / sols["tight"].objective
            rms = np.degrees(np.sqrt(np.mean((sols[how].q[:, rot] - sols["tight"].q[:, rot]) ** 2)))
            row[how].update(cost_gap_pct=round(100 * float(gap), 3), rms_deg_to_tight=round(float(rms), 4))
        rows.append(row)
    summary = {how: {"median_wall_s": statistics.median(r[how]["wall_s"] for r in rows),
                     "median_iterations": statistics.median(r[how]["iterations"] for r in rows),
                     "all_succeeded": all(r[how]["status"] == "Solve_Succeeded" for r in rows)}
               for how in ("primal_dual", "primal")}
    return {"nodes": nodes, "base": {"status": base.status, "iterations": base.iterations,
                                     "objective": round(base.objective, 6)},
            "runs": rows, "summary": summary, "load_1min": _load()}


def main(nodes=50, runs=3, moco=False, scaling=(15, 25, 50, 100), moco_parallel=None,
         moco_max_iterations=MOCO_MAX_ITERATIONS, warm=False) -> dict:
    desc = load_preset("gait11dof18musc")
    model = gait_model(desc)
    task, mesh = GaitTask(speed=SPEED, stride_time=STRIDE), Transcription(nodes)
    guess = cold_start(model, task, mesh) if runs > 0 or scaling else None
    joints = [n for n in model.coordinate_names if n.startswith(("hip_flexion", "knee_angle", "ankle_angle"))]
    out: dict = {"preset": desc.name, "speed": SPEED, "stride_time": STRIDE, "nodes": nodes, "runs": runs,
                 "moco_parallel": moco_parallel, "moco_max_iterations": moco_max_iterations}

    if runs > 0:
        pred = [_ours(model, task, mesh, EFFORT_ONLY, {"effort": 1.0}, guess) for _ in range(runs)]
        ref_sol = pred[0]
        reference = Reference(ref_sol.time, {n: ref_sol.q[:, ref_sol.coordinate_names.index(n)] for n in joints})
        trk = [_ours(model, task, mesh, TRACK_TERMS, {"control": 1.0, "track_kinematics": TRACK_WEIGHT}, guess, reference)
               for _ in range(runs)]
        for name, sols in (("predictive", pred), ("tracking", trk)):
            out[name] = {"ours_s": statistics.median(s.solve_time_s for s in sols),
                         "ours_iterations": int(statistics.median(s.iterations for s in sols)),
                         "ours_status": sols[0].status}

        if moco:
            from gaitioc.opensim_backend import client

            idx = [model.coordinate_names.index(n) for n in joints]
            with tempfile.TemporaryDirectory() as tmp:
                osim = Path(tmp) / "model.osim"
                client.export_osim(desc, osim)
                guess_sto = Path(tmp) / "guess.sto"
                client.moco_guess_from_arrays(str(osim), str(guess_sto), guess.time, model.coordinate_names, guess.q,
                                              guess.qdot, model.muscle_names, guess.activation)
                for name in ("predictive", "tracking"):
                    res = []
                    for _ in range(runs):
                        if name == "predictive":
                            r = client.moco_predict(str(osim), SPEED, 0.5 * STRIDE, nodes, tmp, effort_weight=10.0,
                                                    guess_states_sto=str(guess_sto), transcription="trapezoidal",
                                                    coordinates=joints, max_iterations=moco_max_iterations,
                                                    parallel=moco_parallel)
                        else:
                            r = client.moco_track(str(osim), SPEED, 0.5 * STRIDE, nodes, tmp,
                                                  reference={"time": reference.time, "coordinates": joints,
                                                             "q": np.stack([reference.coordinates[n] for n in joints], 1)},
                                                  guess_states_sto=str(guess_sto), transcription="trapezoidal",
                                                  coordinates=joints, max_iterations=moco_max_iterations,
                                                  parallel=moco_parallel)
                        res.append(r)
                    ours = (pred if name == "predictive" else trk)[0]
                    rmse, r_ = _similarity(ours.time, ours.q[:, idx], res[0]["time"], np.asarray(res[0]["q"]))
                    o = out[name]
                    o.update(moco_s=statistics.median(r["wall_s"] for r in res),
                             moco_iterations=int(statistics.median(r["iterations"] for r in res)),
                             moco_success=bool(res[0]["success"]), rmse_deg=rmse, pearson_r=r_,
                             moco_runs_s=[r["wall_s"] for r in res], ours_runs_s=[s.solve_time_s for s in
                                                                                   (pred if name == "predictive" else trk)])
                    o["ratio"] = o["moco_s"] / o["ours_s"]

    if warm:
        out["warm_resolve"] = warm_resolves(model, task)
    scaling_out = {}
    weights = EQ41_WEIGHTS
    for n in scaling:
        row = {}
        for cont in (False, True) if n > CONTINUATION_NODES else (False,):
            t0, c0 = time.perf_counter(), time.process_time()
            sol = predict(model, task, weights, guess=guess, transcription=Transcription(n), continuation=cont)
            stats = gait_problem(model, task, inner_terms(model), Transcription(n)).last_stats
            row["continuation" if cont else "cold"] = {
                "status": sol.status, "iterations": sol.iterations, "objective": round(sol.objective, 6),
                "solve_s": round(sol.solve_time_s, 3), "total_s": round(time.perf_counter() - t0, 3),
                "cpu_s": round(time.process_time() - c0, 3),
                "t_proc_s": {k[len("t_proc_"):]: round(v, 3) for k, v in stats.items() if k.startswith("t_proc_")},
                "load_1min": _load()}
        scaling_out[str(n)] = row
    out["scaling"] = scaling_out
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--nodes", type=int, default=50)
    ap.add_argument("--runs", type=int, default=3, help="runs of the 50-interval effort/tracking solves (0: skip them)")
    ap.add_argument("--moco", action="store_true", help="also run OpenSim Moco (tens of minutes per solve)")
    ap.add_argument("--no-scaling", action="store_true", help="skip the node-count scaling runs")
    ap.add_argument("--scaling", type=int, nargs="+", default=[15, 25, 50, 100], help="interval counts of the scaling runs")
    ap.add_argument("--moco-parallel", type=int, default=None,
                    help="Moco's thread setting: default all hardware threads; 0 one thread, like ours")
    ap.add_argument("--moco-max-iterations", type=int, default=MOCO_MAX_ITERATIONS,
                    help="IPOPT iteration cap of Moco's solves (a capped run's time is a lower bound)")
    ap.add_argument("--warm", action="store_true", help="also time warm re-solves of a 15-interval prediction")
    args = ap.parse_args()
    print(json.dumps(main(args.nodes, args.runs, args.moco, () if args.no_scaling else tuple(args.scaling),
                          args.moco_parallel, args.moco_max_iterations, args.warm), indent=1))
