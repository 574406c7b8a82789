"""Our collocation against OpenSim Moco on the same exported model; prints JSON.

    python benchmarks/bench_predict.py                  # ours only: solve times and node scaling
    python benchmarks/bench_predict.py --moco --runs 3  # side by side with Moco (takes hours)
    python benchmarks/bench_predict.py --runs 0 --no-scaling --warm   # warm re-solves only
    python benchmarks/bench_predict.py --compare --moco-dir /tmp/moco_bench --moco-max-iterations 1000
        # both effort optima under one cost, each solver warm-started from the other's optimum

``--compare`` evaluates every trajectory under our NLP (:mod:`gaitioc.ocp.evaluate`; accelerations solved
from our implicit dynamics, and, to show why that is needed, finite differences of q̇), reports the largest
constraint violation by group, Moco's goal value from the arrays (10·∫Σu³dt/d = 18 × ours at a feasible
point), and re-solves ours from its own optimum, with IPOPT's L-BFGS Hessian (Moco's default), a tighter
tolerance and Moco's objective scale. Moco guesses carry states and excitations.

Both solve the half gait cycle of gait11dof18musc at 1.2 m/s, 1 s stride, with the goals Moco can
express: effort (excitations cubed, divided by distance) + average speed + left/right symmetry
(predictive), and joint-angle tracking + squared excitations (tracking). Ours: trapezoidal
collocation with exact derivatives; Moco: MocoCasADiSolver (trapezoidal as well, finite-difference
derivatives of the OpenSim model) in its own process. Both start from the same guess: our
cold-start solution (states and excitations; before 2026-12-20 Moco's guess had states only). The
predictive effort weight is n_muscles = 18, so that our objective equals Moco's goal value (weight 10,
Σu³ not averaged) and IPOPT's absolute tolerance means the same on both sides. Ours runs on one
thread; Moco by default on all hardware threads (its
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
import hashlib
import json
import os
import resource
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from gaitioc.model import load_preset
from gaitioc.ocp.evaluate import accelerations_from_dynamics, evaluate, pack
from gaitioc.ocp.problem import Guess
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
        # effort weight n_muscles: our objective then equals Moco's goal value, so IPOPT's absolute
        # tolerance stops both at the same point (with weight 1 ours stops 18× earlier; docs/benchmarks.md)
        pred = [_ours(model, task, mesh, EFFORT_ONLY, {"effort": float(model.nm)}, guess) for _ in range(runs)]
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
                                              guess.qdot, model.muscle_names, guess.activation,
                                              excitation=guess.excitation)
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


# -- one cost for both optima, cross-warm-starts ---------------------------------------------------
#: Moco's effort goal is 10·∫Σ_i u_i³ dt / d over the 18 muscles; ours is (10/18)·∫Σ_i u_i³ dt / d
#: with weight 1 (d = v·T for both at a feasible point): Moco's value = n_muscles × ours.
MOCO_EFFORT_WEIGHT = 10.0
#: Our re-solves run by ``compare`` beside the cold-start one (labels of its ``controls``).
OURS_CONTROLS = ("from_own_optimum", "lbfgs_from_own_optimum", "lbfgs_from_cold_start", "from_lbfgs_optimum",
                 "tol_1e-7_from_cold_start", "tol_1e-7_from_own_optimum", "moco_scale_from_cold_start",
                 "moco_scale_from_own_optimum", "moco_scale_lbfgs_from_cold_start")


def _cpu_children() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def _traj_from_moco(model, r) -> dict:
    """A Moco result's arrays in our coordinate and muscle order."""
    ci = [list(r["coordinates"]).index(n) for n in model.coordinate_names]
    mi = [list(r["muscles"]).index(n) for n in model.muscle_names]
    return {"time": np.asarray(r["time"], float), "q": np.asarray(r["q"], float)[:, ci],
            "qdot": np.asarray(r["qdot"], float)[:, ci], "activation": np.asarray(r["activation"], float)[:, mi],
            "excitation": np.asarray(r["excitation"], float)[:, mi]}


def _guess(model, traj, qddot: str = "dynamics") -> Guess:
    """A Guess from a foreign trajectory; q̈ solved from our dynamics or finite differences of q̇."""
    if qddot == "dynamics":
        qdd = accelerations_from_dynamics(model, traj["q"], traj["qdot"], traj["activation"])
    else:
        qdd = np.gradient(traj["qdot"], traj["time"], axis=0)
    n = len(traj["time"])
    return Guess(traj["time"] - traj["time"][0], traj["q"], traj["qdot"], qdd, traj["activation"],
                 traj["excitation"], np.zeros((n, 0)))


def _moco_effort(model, traj) -> float:
    """Moco's effort goal (trapezoidal quadrature, divided by the pelvis displacement) from arrays."""
    i_tx = model.coordinate_names.index("pelvis_tx")
    d = traj["q"][-1, i_tx] - traj["q"][0, i_tx]
    return float(MOCO_EFFORT_WEIGHT * np.trapezoid(np.sum(traj["excitation"] ** 3, axis=1), traj["time"]) / d)


def _active_bounds(problem, x, tol=1e-6) -> dict[str, int]:
    """How many variables lie at a bound, by kind (pelvis_tx's fixed start excluded)."""
    P, nz, nq, nm = problem.n_points, problem.nz, problem.model.nq, problem.model.nm
    at = (np.minimum(x - problem.lbx, problem.ubx - x) <= tol)[:nz * P].reshape(P, nz)
    at[0, problem.i_tx] = False
    kinds = {"q": slice(0, nq), "qdot": slice(nq, 2 * nq), "qddot": slice(2 * nq, 3 * nq),
             "activation": slice(3 * nq, 3 * nq + nm), "excitation": slice(3 * nq + nm, 3 * nq + 2 * nm)}
    return {k: int(at[:, sl].sum()) for k, sl in kinds.items()}


def _summary(problem, weights, model, traj, sol=None) -> dict:
    """A trajectory under our cost (q̈ from our dynamics, and from finite differences) and Moco's."""
    out = {}
    for how in ("dynamics", "finite_differences"):
        g = Guess.from_solution(sol) if (sol is not None and how == "dynamics") else _guess(model, traj, how)
        ev = evaluate(problem, weights, g)
        ev["constraint_groups"] = {k: float(f"{v:.3g}") for k, v in ev["constraint_groups"].items()}
        out["ours_cost_qddot_" + ("solution" if sol is not None and how == "dynamics" else how)] = ev
    out["moco_cost_from_arrays"] = _moco_effort(model, traj)
    out["active_bounds"] = _active_bounds(problem, pack(problem, Guess.from_solution(sol) if sol is not None
                                                        else _guess(model, traj)))
    return out


def _sol_traj(sol) -> dict:
    return {"time": sol.time, "q": sol.q, "qdot": sol.qdot, "activation": sol.activation, "excitation": sol.excitation}


def _similarity_all(model, a, b) -> dict:
    joints = [i for i, n in enumerate(model.coordinate_names) if n.startswith(("hip_flexion", "knee_angle", "ankle_angle"))]
    rmse, r = _similarity(a["time"], a["q"][:, joints], b["time"], b["q"][:, joints])
    return {"rmse_deg": round(rmse, 3), "pearson_r": round(r, 4),
            "excitation_rmse": round(float(np.sqrt(np.mean((a["excitation"] - b["excitation"]) ** 2))), 4)}


def _inputs_key(guess_sto, *arrays) -> str:
    """Fingerprint of a Moco solve's inputs: its guess file and any arrays it tracks."""
    h = hashlib.sha1(Path(guess_sto).read_bytes())
    for a in arrays:
        h.update(np.ascontiguousarray(a, dtype=float).tobytes())
    return h.hexdigest()


def _timed_moco(model, save: Path | None, call, key: str) -> dict:
    """Run one Moco solve ``call()`` (or reuse the one saved at ``save`` if it was solved from the same
    inputs, ``key``): its result, CPU time and our-order arrays, written atomically to ``save``."""
    if save is not None and save.exists():
        saved = json.loads(save.read_text())
        if saved.get("inputs_sha1") == key:
            return saved | {"reused_from": str(save)}
    cpu0, t0 = _cpu_children(), time.perf_counter()
    r = call()
    data = {k: r[k] for k in ("wall_s", "solver_duration_s", "iterations", "success", "status", "objective",
                              "objective_terms")}
    data |= {"inputs_sha1": key, "cpu_s": _cpu_children() - cpu0, "call_wall_s": time.perf_counter() - t0,
             "load_1min_end": _load(),
             "trajectory": {k: np.asarray(v).tolist() for k, v in _traj_from_moco(model, r).items()}}
    if save is not None:
        save.parent.mkdir(parents=True, exist_ok=True)
        part = save.with_suffix(".part")
        part.write_text(json.dumps(data))
        os.replace(part, save)
    return data


def _moco_solve(model, osim, guess_sto, tmp, nodes, max_iterations, parallel, timeout, save: Path | None,
                verbosity=0) -> dict:
    """One Moco prediction (or the one saved at ``save``); returns its result with our-order arrays."""
    from gaitioc.opensim_backend import client

    return _timed_moco(model, save, lambda: client.moco_predict(
        str(osim), SPEED, 0.5 * STRIDE, nodes, tmp, effort_weight=MOCO_EFFORT_WEIGHT, guess_states_sto=str(guess_sto),
        transcription="trapezoidal", coordinates=model.coordinate_names, max_iterations=max_iterations,
        parallel=parallel, timeout=timeout, verbosity=verbosity), _inputs_key(guess_sto))


def compare(nodes=50, moco_dir: Path | None = None, moco_starts=("ours", "cold"), moco_parallel=None,
            moco_max_iterations=1000, moco_timeout=3600.0, ours_controls=OURS_CONTROLS, moco_verbosity=0,
            max_acceleration: float | None = None) -> dict:
    """Both optima under one cost, and each solver started from the other's optimum (see docs/benchmarks.md).

    ``max_acceleration``: our |q̈| bound (``GaitTask.max_acceleration``; None: the default). Moco's explicit
    dynamics has none; a bound that no optimum reaches makes the two problems the same."""
    from gaitioc.opensim_backend import client

    desc = load_preset("gait11dof18musc")
    model = gait_model(desc)
    task, mesh = GaitTask(speed=SPEED, stride_time=STRIDE), Transcription(nodes)
    cold = cold_start(model, task, mesh)
    if max_acceleration is not None:
        task = GaitTask(speed=SPEED, stride_time=STRIDE, max_acceleration=max_acceleration)
    weights = {"effort": 1.0}
    problem = gait_problem(model, task, EFFORT_ONLY, mesh)
    out: dict = {"preset": desc.name, "nodes": nodes, "transcription": "trapezoidal", "weights": weights,
                 "max_acceleration": task.max_acceleration,
                 "moco_effort_weight": MOCO_EFFORT_WEIGHT, "moco_max_iterations": moco_max_iterations,
                 "moco_parallel": moco_parallel, "expected_moco_over_ours": model.nm}

    def ours_from(guess, label, ipopt=None, scale=1.0):
        c0 = time.process_time()
        sol = problem.solve({"effort": scale}, guess, ipopt=ipopt)
        res = {"status": sol.status, "iterations": sol.iterations, "objective": sol.objective / scale,
               "max_constraint_violation": sol.max_constraint_violation,
               "solve_s": round(sol.solve_time_s, 3), "cpu_s": round(time.process_time() - c0, 3), "load_1min": _load()}
        if ipopt:
            res["ipopt"] = dict(ipopt)
        if scale != 1.0:
            res["effort_weight"] = scale  # objective above: divided by it (our weight-1 scale)
        out.setdefault("ours", {})[label] = res
        return sol

    ours = ours_from(cold, "from_cold_start")
    ours_traj = _sol_traj(ours)
    out["ours"]["from_cold_start"] |= _summary(problem, weights, model, ours_traj, ours)
    out["self_check"] = {"sol_objective": ours.objective,
                         "evaluated": out["ours"]["from_cold_start"]["ours_cost_qddot_solution"]["objective"]}
    out["self_check"]["rel_diff"] = abs(out["self_check"]["evaluated"] / ours.objective - 1)

    # what IPOPT does from an optimum without its multipliers, with the exact and with Moco's L-BFGS
    # Hessian, with a tighter tolerance, and with Moco's objective scale (effort weight n_muscles)
    lbfgs = {"hessian_approximation": "limited-memory", "max_iter": moco_max_iterations}
    tight = {"tol": 1e-7, "max_iter": 1000}
    sols = {}
    controls = {"from_own_optimum": (lambda: Guess.from_solution(ours), None, 1.0),
                "lbfgs_from_own_optimum": (lambda: Guess.from_solution(ours), lbfgs, 1.0),
                "lbfgs_from_cold_start": (lambda: cold, lbfgs, 1.0),
                "from_lbfgs_optimum": (lambda: Guess.from_solution(sols["lbfgs_from_cold_start"]), None, 1.0),
                "tol_1e-7_from_cold_start": (lambda: cold, tight, 1.0),
                "tol_1e-7_from_own_optimum": (lambda: Guess.from_solution(ours), tight, 1.0),
                "moco_scale_from_cold_start": (lambda: cold, None, float(model.nm)),
                "moco_scale_from_own_optimum": (lambda: Guess.from_solution(ours), None, float(model.nm)),
                "moco_scale_lbfgs_from_cold_start": (lambda: cold, lbfgs, float(model.nm))}
    for label in ours_controls:
        g, ipopt, scale = controls[label]
        sols[label] = sol = ours_from(g(), label, ipopt, scale)
        out["ours"][label]["vs_ours_optimum"] = _similarity_all(model, _sol_traj(sol), ours_traj)
        out["ours"][label]["active_bounds"] = _active_bounds(problem, pack(problem, Guess.from_solution(sol)))
        lb = sols.get("lbfgs_from_cold_start")
        out["ours"][label]["vs_lbfgs_optimum"] = None if lb is None else _similarity_all(model, _sol_traj(sol),
                                                                                          _sol_traj(lb))

    cold_traj = {"time": cold.time, "q": cold.q, "qdot": cold.qdot, "activation": cold.activation,
                 "excitation": cold.excitation}
    moco: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        osim = Path(tmp) / "model.osim"
        client.export_osim(desc, osim)
        for start in moco_starts:
            src = {"ours": lambda: ours_traj, "cold": lambda: cold_traj,
                   "ours_moco_scale": lambda: _sol_traj(sols["moco_scale_from_cold_start"])}[start]()
            sto = Path(tmp) / f"guess_{start}.sto"
            client.moco_guess_from_arrays(str(osim), str(sto), src["time"], model.coordinate_names, src["q"], src["qdot"],
                                          model.muscle_names, src["activation"], excitation=src["excitation"])
            save = None if moco_dir is None else Path(moco_dir) / f"moco_from_{start}_{nodes}.json"
            try:
                r = _moco_solve(model, osim, sto, tmp, nodes, moco_max_iterations, moco_parallel, moco_timeout, save,
                                moco_verbosity)
            except Exception as exc:  # a timeout: report it and go on with what there is
                moco[f"from_{start}"] = {"error": str(exc)}
                continue
            traj = {k: np.asarray(v) for k, v in r.pop("trajectory").items()}
            r["guess_has_excitations"] = True
            r |= _summary(problem, weights, model, traj)
            r["moco_over_ours"] = r["objective"] / r["ours_cost_qddot_dynamics"]["objective"]
            r["vs_ours_optimum"] = _similarity_all(model, traj, ours_traj)
            r["vs_its_guess"] = _similarity_all(model, traj, src)
            moco[f"from_{start}"] = r
            # our solver from Moco's optimum
            sol = ours_from(_guess(model, traj), f"from_moco_{start}",
                            scale=float(model.nm) if start == "ours_moco_scale" else 1.0)
            out["ours"][f"from_moco_{start}"]["vs_ours_optimum"] = _similarity_all(model, _sol_traj(sol), ours_traj)
            out["ours"][f"from_moco_{start}"]["vs_its_guess"] = _similarity_all(model, _sol_traj(sol), traj)
    out["moco"] = moco
    out["ours"]["from_cold_start"]["moco_cost_over_ours"] = (out["ours"]["from_cold_start"]["moco_cost_from_arrays"]
                                                             / ours.objective)
    return out


# -- tracking: both optima under both costs, cross-warm-started ------------------------------------
#: Moco's tracking goals of :func:`gaitioc.opensim_backend.client.moco_track`'s defaults.
MOCO_TRACKING_WEIGHT, MOCO_TRACKING_EFFORT = 10.0, 0.1


#: Our tracking solve with other IPOPT settings than the defaults (docs/benchmarks.md). ``unscaled_amf``: the
#: defaults before 2026-12-21 (objective not scaled by N/15, MUMPS's own ordering), which stopped 5.5 % above
#: Moco's optimum; ``tol_1e-6`` and ``mu_adaptive``: does a tighter test or adaptive μ still go lower?
TRACKING_VARIANTS = {"unscaled_amf": {"obj_scaling_factor": 1.0, "mumps_pivot_order": 7}, "tol_1e-6": {"tol": 1e-6},
                     "mu_adaptive": {"mu_strategy": "adaptive"}}


def _moco_tracking_cost(model, traj, reference) -> float:
    """Moco's tracking objective from arrays: 10·∫Σ_j(q_j − q_j^ref)² dt + 0.1·∫Σ_i u_i² dt (rad; trapezoidal)."""
    t = traj["time"] - traj["time"][0]
    tt = reference.time - reference.time[0]
    err = sum((traj["q"][:, model.coordinate_names.index(n)] - np.interp(t, tt, np.asarray(ref))) ** 2
              for n, ref in reference.coordinates.items())
    return float(MOCO_TRACKING_WEIGHT * np.trapezoid(err, t)
                 + MOCO_TRACKING_EFFORT * np.trapezoid(np.sum(traj["excitation"] ** 2, axis=1), t))


def _moco_track_solve(model, osim, guess_sto, tmp, nodes, reference, max_iterations, parallel, timeout,
                      save: Path | None) -> dict:
    """One Moco tracking solve (or the one saved at ``save``); returns its result with our-order arrays."""
    from gaitioc.opensim_backend import client

    joints = list(reference.coordinates)
    ref = {"time": reference.time, "coordinates": joints, "q": np.stack([reference.coordinates[n] for n in joints], 1)}
    return _timed_moco(model, save, lambda: client.moco_track(
        str(osim), SPEED, 0.5 * STRIDE, nodes, tmp, reference=ref, guess_states_sto=str(guess_sto),
        transcription="trapezoidal", coordinates=model.coordinate_names, max_iterations=max_iterations,
        parallel=parallel, timeout=timeout), _inputs_key(guess_sto, reference.time, ref["q"]))


def compare_tracking(nodes=50, moco_dir: Path | None = None, moco_parallel=None, moco_max_iterations=1000,
                     moco_timeout=3600.0, runs=3) -> dict:
    """The 50-interval tracking problem of :func:`main` solved by both, each trajectory under both costs.

    The reference is our effort optimum at Moco's scale (hip, knee, ankle of both legs), both start from
    the cold start, and each is then re-solved by the other from its optimum. Our cost is evaluated by
    :func:`gaitioc.ocp.evaluate.evaluate`, Moco's from the arrays (checked against Moco's own value).
    """
    from gaitioc.opensim_backend import client

    desc = load_preset("gait11dof18musc")
    model = gait_model(desc)
    task, mesh = GaitTask(speed=SPEED, stride_time=STRIDE), Transcription(nodes)
    cold = cold_start(model, task, mesh)
    pred = _ours(model, task, mesh, EFFORT_ONLY, {"effort": float(model.nm)}, cold)
    joints = [n for n in model.coordinate_names if n.startswith(("hip_flexion", "knee_angle", "ankle_angle"))]
    reference = Reference(pred.time, {n: pred.q[:, pred.coordinate_names.index(n)] for n in joints})
    weights = {"control": 1.0, "track_kinematics": TRACK_WEIGHT}
    problem = gait_problem(model, task, [TrackKinematics(tuple(joints)) if t == "track_kinematics" else t
                                         for t in TRACK_TERMS], mesh)

    def costs(traj, sol=None) -> dict:
        g = Guess.from_solution(sol) if sol is not None else _guess(model, traj)
        ev = evaluate(problem, weights, g, reference)
        return {"ours": ev["objective"], "ours_cost_vector": ev["cost_vector"],
                "ours_constraint_groups": {k: float(f"{v:.3g}") for k, v in ev["constraint_groups"].items()},
                "ours_bound_violation_scaled": ev["bound_violation_scaled"],
                "moco": _moco_tracking_cost(model, traj, reference)}

    def ours_from(guess, ipopt=None) -> tuple:
        c0 = time.process_time()
        sol = problem.solve(weights, guess, reference=reference, ipopt=ipopt)
        return sol, {"status": sol.status, "iterations": sol.iterations, "objective": sol.objective,
                     "max_constraint_violation": sol.max_constraint_violation, "solve_s": round(sol.solve_time_s, 3),
                     "cpu_s": round(time.process_time() - c0, 3), "load_1min": _load()}

    out: dict = {"preset": desc.name, "nodes": nodes, "transcription": "trapezoidal", "tracked": joints,
                 "ours_weights": weights, "moco_goals": {"tracking": MOCO_TRACKING_WEIGHT,
                                                         "effort_exponent_2": MOCO_TRACKING_EFFORT},
                 "reference": {"status": pred.status, "iterations": pred.iterations}}
    sols = [ours_from(cold) for _ in range(max(runs, 1))]
    ours, row = sols[0]
    row["runs_cpu_s"] = [r["cpu_s"] for _, r in sols]
    row["median_cpu_s"] = statistics.median(row["runs_cpu_s"])
    ours_traj = _sol_traj(ours)
    row["costs"] = costs(ours_traj, ours)
    out["ours_from_cold_start"] = row
    for label, ipopt in TRACKING_VARIANTS.items():
        variants = [ours_from(cold, ipopt) for _ in range(max(runs, 1))]
        sol, vrow = variants[0]
        vrow |= {"ipopt": ipopt, "runs_cpu_s": [r["cpu_s"] for _, r in variants],
                 "median_cpu_s": statistics.median(r["cpu_s"] for _, r in variants),
                 "costs": costs(_sol_traj(sol), sol), "vs_ours_optimum": _similarity_all(model, _sol_traj(sol), ours_traj)}
        out[f"ours_{label}_from_cold_start"] = vrow
    cold_traj = _sol_traj(cold)
    with tempfile.TemporaryDirectory() as tmp:
        osim = Path(tmp) / "model.osim"
        client.export_osim(desc, osim)
        for start, src in (("cold", cold_traj), ("ours", ours_traj)):
            sto = Path(tmp) / f"guess_{start}.sto"
            client.moco_guess_from_arrays(str(osim), str(sto), src["time"], model.coordinate_names, src["q"], src["qdot"],
                                          model.muscle_names, src["activation"], excitation=src["excitation"])
            save = None if moco_dir is None else Path(moco_dir) / f"moco_track_from_{start}_{nodes}.json"
            try:
                r = _moco_track_solve(model, osim, sto, tmp, nodes, reference, moco_max_iterations, moco_parallel,
                                      moco_timeout, save)
            except Exception as exc:  # a timeout: report it and go on
                out[f"moco_from_{start}"] = {"error": str(exc)}
                continue
            traj = {k: np.asarray(v) for k, v in r.pop("trajectory").items()}
            r["costs"] = costs(traj)
            r["vs_ours_optimum"] = _similarity_all(model, traj, ours_traj)
            r["vs_its_guess"] = _similarity_all(model, traj, src)
            out[f"moco_from_{start}"] = r
            if start == "cold":
                sol, back = ours_from(_guess(model, traj))
                back["costs"] = costs(_sol_traj(sol), sol)
                back["vs_its_guess"] = _similarity_all(model, _sol_traj(sol), traj)
                back["vs_ours_optimum"] = _similarity_all(model, _sol_traj(sol), ours_traj)
                out["ours_from_moco_optimum"] = back
    m = out.get("moco_from_cold", {})
    if "costs" in m:
        out["moco_own_objective_vs_formula"] = m["objective"] / m["costs"]["moco"] - 1.0
        out["ratio_cpu"] = m["cpu_s"] / row["median_cpu_s"]
        out["ratio_cpu_variants"] = {label: m["cpu_s"] / out[f"ours_{label}_from_cold_start"]["median_cpu_s"]
                                     for label in TRACKING_VARIANTS}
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
    ap.add_argument("--compare", action="store_true",
                    help="only the one-cost comparison with Moco and the cross-warm-starts (see docs/benchmarks.md)")
    ap.add_argument("--moco-dir", type=Path, default=None,
                    help="--compare: save each Moco solution here as JSON, and reuse one already saved")
    ap.add_argument("--moco-starts", nargs="*", default=["ours", "cold"], choices=["ours", "cold", "ours_moco_scale"],
                    help="--compare: Moco's guesses (our optimum, our cold start, our optimum at Moco's objective scale, "
                         "which needs --ours-controls moco_scale_from_cold_start), solved in this order")
    ap.add_argument("--ours-controls", nargs="*", default=list(OURS_CONTROLS), choices=list(OURS_CONTROLS),
                    help="--compare: our re-solves besides the cold-start one (none: skip them)")
    ap.add_argument("--moco-verbosity", type=int, default=0,
                    help="--compare: Moco's verbosity; > 0 also drops its stop file (delete it to end a solve early)")
    ap.add_argument("--max-acceleration", type=float, default=None,
                    help="--compare: our |q̈| bound in rad/s² (GaitTask.max_acceleration; default: the task's default)")
    ap.add_argument("--moco-timeout", type=float, default=3600.0, help="--compare: seconds per Moco solve")
    ap.add_argument("--compare-tracking", action="store_true",
                    help="only the tracking problem: both optima under both costs, cross-warm-started")
    args = ap.parse_args()
    if args.compare_tracking:
        print(json.dumps(compare_tracking(args.nodes, args.moco_dir, args.moco_parallel, args.moco_max_iterations,
                                          args.moco_timeout, max(args.runs, 1)), indent=1))
        raise SystemExit(0)
    if args.compare:
        print(json.dumps(compare(args.nodes, args.moco_dir, tuple(args.moco_starts), args.moco_parallel,
                                 args.moco_max_iterations, args.moco_timeout, tuple(args.ours_controls),
                                 args.moco_verbosity, args.max_acceleration), indent=1))
        raise SystemExit(0)
    print(json.dumps(main(args.nodes, args.runs, args.moco, () if args.no_scaling else tuple(args.scaling),
                          args.moco_parallel, args.moco_max_iterations, args.warm), indent=1))
