"""Our dynamics against OpenSim's at the points of saved Moco iterates; prints JSON.

    python benchmarks/moco_dynamics.py /tmp/moco_bench/moco_from_ours_moco_scale_50.json [more.json ...]
    python benchmarks/moco_dynamics.py --moco-zero-iterations ...   # also Moco's own violation (≈ 20 CPU s a file)

Each file is a ``bench_predict.py --compare`` save (key ``trajectory``: time, q, qdot, activation, excitation,
our coordinate and muscle order; gait11dof18musc). At every point the exported .osim is evaluated in the
OpenSim worker and compared with our CasADi model: contact force per sphere, passive joint torques, muscle
forces, the generalised force of all of them (gravity excluded), and the forward-dynamics accelerations q̈ (OpenSim:
``realizeAcceleration``; ours: the q̈ that zeroes our implicit residual) and activation derivatives. Then the
trajectory's trapezoidal defects are computed with each model's q̈ and ȧ: Moco's own constraints are the
OpenSim ones, so these say whether its iterate satisfies OpenSim's dynamics; ``missing_generalised_force`` is
M(q)·(defect/h), the generalised force that would have to be added over an interval to close it. Runs in
seconds (no solve).

``--moco-zero-iterations`` also hands each trajectory to Moco as its guess (same problem as the bench's:
trapezoidal, 50 intervals, effort weight 10, one thread) with ``max_iterations`` 0 and an ``ipopt.opt`` in
Moco's working directory that turns off IPOPT's push of the initial point into the bounds (``bound_push``,
``bound_frac`` 1e-14; with the default 0.01 the activations near their 0.01 bound move and the point is
another one), and reads IPOPT's iteration-0 report from the worker's output: Moco's objective and its
unscaled constraint violation at exactly that point, and the L2 norm over the mesh of each speed defect.
"""
from __future__ import annotations

import argparse
import json
import os
import pickle
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from gaitioc.model import load_preset
from gaitioc.ocp.evaluate import accelerations_from_dynamics
from gaitioc.ocp.solve import gait_model

SPEED, HALF_STRIDE = 1.2, 0.5  # m/s, s: bench_predict.py's walking task


def _ours(fn, *args) -> np.ndarray:
    out = fn.map(args[0].shape[0])(*[np.asarray(x).T for x in args])
    return np.asarray(out).T


def _worst(ours, ref, t, names, unit: str) -> dict:
    """Largest |ours − OpenSim| over points and entries, where, and the scale of the quantity."""
    d = np.abs(np.asarray(ours) - np.asarray(ref))
    k, j = np.unravel_index(np.argmax(d), d.shape)
    return {"max_abs": float(f"{d.max():.3g}"), "unit": unit, "at": names[j], "time_s": round(float(t[k]), 4),
            "max_abs_value": float(f"{np.abs(ref).max():.4g}")}


def _defects(t, q, qd, qdd, a, adot) -> dict:
    h = np.diff(t)[:, None]
    return {"q": q[1:] - q[:-1] - h / 2 * (qd[1:] + qd[:-1]),
            "qdot": qd[1:] - qd[:-1] - h / 2 * (qdd[1:] + qdd[:-1]),
            "activation": a[1:] - a[:-1] - h / 2 * (adot[1:] + adot[:-1])}


def _defect_summary(d: dict, coords, t) -> dict:
    qd = np.abs(d["qdot"])
    k, j = np.unravel_index(np.argmax(qd), qd.shape)
    return {"max_abs_q_rad": float(f"{np.abs(d['q']).max():.3g}"),
            "max_abs_qdot_rad_s": float(f"{qd.max():.3g}"),
            "worst_qdot": {"coordinate": coords[j], "interval_start_s": round(float(t[k]), 4)},
            "max_abs_qdot_by_coordinate": {c: float(f"{v:.3g}") for c, v in zip(coords, qd.max(axis=0))},
            "max_abs_activation": float(f"{np.abs(d['activation']).max():.3g}")}


def compare(model, osim: Path, traj: dict) -> dict:
    from gaitioc.opensim_backend import client

    t, q, qd, a, e = (np.asarray(traj[k], float) for k in ("time", "q", "qdot", "activation", "excitation"))
    n, coords, muscles = len(t), model.coordinate_names, model.muscle_names
    ref = client.evaluate(osim, coords, muscles, q, qd, np.zeros_like(q), a)
    fd = client.forward_dynamics(osim, coords, muscles, q, qd, a, e)
    contact = np.stack([np.asarray(model.contact_forces(q[k], qd[k])).T for k in range(n)])  # (n, spheres, 3)
    spheres = [f"{s}/{ax}" for s in ref["contact_force_names"] for ax in "xyz"]
    qdd_ours = accelerations_from_dynamics(model, q, qd, a)
    adot_ours = np.stack([np.asarray(model.activation_dot(e[k], a[k])).ravel() for k in range(n)])
    e_act = np.zeros((n, model.n_actuators))
    out = {"points": n, "max_abs_qdot_rad_s": round(float(np.abs(qd).max()), 3), "discrepancy": {
        "contact_force": _worst(contact.reshape(n, -1), ref["contact_force"].reshape(n, -1), t, spheres, "N"),
        "passive_torque": _worst(_ours(model.passive_torques, q, qd), ref["passive_torque"], t,
                                 ref["passive_torque_names"], "N·m"),
        "muscle_force": _worst(_ours(model.muscle_forces, a, q, qd), ref["muscle_force"], t, muscles, "N"),
        "generalised_force": _worst(_ours(model.generalised_forces, q, qd, a, e_act), ref["generalized_force_all"], t,
                                    coords, "N·m or N"),
        "qddot": _worst(qdd_ours, fd["qddot"], t, coords, "rad/s² or m/s²"),
        "activation_dot": _worst(adot_ours, fd["activation_dot"], t, muscles, "1/s")}}
    out["defects_under_ours"] = _defect_summary(_defects(t, q, qd, qdd_ours, a, adot_ours), coords, t)
    out["defects_under_opensim"] = _defect_summary(_defects(t, q, qd, fd["qddot"], a, fd["activation_dot"]), coords, t)
    # the interval-mean q̈ Moco's q̇ implies minus OpenSim's, and the generalised force that would close it
    dq = _defects(t, q, qd, fd["qddot"], a, fd["activation_dot"])["qdot"] / np.diff(t)[:, None]
    tau = np.abs(np.einsum("kij,kj->ki", 0.5 * (ref["mass_matrix"][1:] + ref["mass_matrix"][:-1]), dq))
    out["implied_minus_opensim_qddot_max_abs"] = {c: round(float(v), 2) for c, v in zip(coords, np.abs(dq).max(axis=0))}
    out["missing_generalised_force_max_abs"] = {c: float(f"{v:.3g}") for c, v in zip(coords, tau.max(axis=0))}
    big = np.abs(fd["qddot"]).max(axis=0)
    out["opensim_max_abs_qddot"] = {c: round(float(v), 1) for c, v in zip(coords, big)}
    return out


def moco_at(model, osim: Path, traj: dict, tmp: Path) -> dict:
    """Moco's objective, constraint violation and speed-defect L2 norms at ``traj`` (zero IPOPT iterations)."""
    from gaitioc.opensim_backend import client

    out_dir = tmp / "moco0"
    out_dir.mkdir(exist_ok=True)
    (out_dir / "ipopt.opt").write_text("bound_push 1e-14\nbound_frac 1e-14\n")
    sto = tmp / "guess.sto"
    client.moco_guess_from_arrays(str(osim), str(sto), traj["time"], model.coordinate_names, np.asarray(traj["q"]),
                                  np.asarray(traj["qdot"]), model.muscle_names, np.asarray(traj["activation"]),
                                  excitation=np.asarray(traj["excitation"]))
    req = {"task": "moco_predict", "effort_weight": 10.0,
           **client._moco_common(osim, SPEED, HALF_STRIDE, len(traj["time"]) - 1, out_dir, 0, 1e-4, None, "trapezoidal", True,
                                 sto, model.coordinate_names, 2, 0)}
    (tmp / "in.pkl").write_bytes(pickle.dumps(req))
    proc = subprocess.run([sys.executable, "-P", "-m", "gaitioc.opensim_backend.worker", str(tmp / "in.pkl"),
                           str(tmp / "out.pkl")], capture_output=True, text=True, env=client._env(), timeout=1800)
    log = proc.stdout
    if proc.returncode != 0 or "bound_push = 1e-14" not in " ".join(log.split()):
        raise RuntimeError(f"Moco's zero-iteration evaluation failed or ignored ipopt.opt: {proc.stderr[-500:]}")
    unscaled = {k: float(re.search(rf"^{k}\.+:\s+\S+\s+(\S+)", log, re.M).group(1))
                for k in ("Objective", "Constraint violation", "Dual infeasibility")}
    l2 = {m.group(1): float(m.group(2)) for m in re.finditer(r"^/jointset/\S+/(\w+)/speed\s+(\S+)", log, re.M)}
    return {"objective": unscaled["Objective"], "constraint_violation": unscaled["Constraint violation"],
            "dual_infeasibility": unscaled["Dual infeasibility"], "speed_defect_l2": l2}


def main(paths, moco_zero_iterations: bool = False) -> dict:
    desc = load_preset("gait11dof18musc")
    model = gait_model(desc)
    c0, w0 = time.process_time(), time.perf_counter()
    res: dict = {"preset": desc.name}
    with tempfile.TemporaryDirectory() as tmp:
        from gaitioc.opensim_backend import client

        osim = client.export_osim(desc, Path(tmp) / "model.osim")
        for p in paths:
            d = json.loads(Path(p).read_text())
            r = res[Path(p).name] = {"moco_status": d.get("status"), "moco_iterations": d.get("iterations"),
                                     "moco_objective_saved": d.get("objective"), **compare(model, osim, d["trajectory"])}
            if moco_zero_iterations:
                r["moco_at_this_point"] = moco_at(model, osim, d["trajectory"], Path(tmp))
                h = np.diff(np.asarray(d["trajectory"]["time"]))[:, None]
                tr = {k: np.asarray(v, float) for k, v in d["trajectory"].items()}
                qdd = accelerations_from_dynamics(model, tr["q"], tr["qdot"], tr["activation"])
                dqd = tr["qdot"][1:] - tr["qdot"][:-1] - h / 2 * (qdd[1:] + qdd[:-1])
                r["speed_defect_l2_ours"] = {c: float(f"{v:.3g}") for c, v in zip(model.coordinate_names,
                                                                                   np.linalg.norm(dqd, axis=0))}
    res["cpu_s_this_process"] = round(time.process_time() - c0, 2)
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    res["cpu_s_workers"] = round(ru.ru_utime + ru.ru_stime, 2)
    res["load_1min"] = round(os.getloadavg()[0], 2)
    res["wall_s"] = round(time.perf_counter() - w0, 2)
    return res


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("paths", nargs="+")
    ap.add_argument("--moco-zero-iterations", action="store_true")
    args = ap.parse_args()
    print(json.dumps(main(args.paths, args.moco_zero_iterations), indent=1, ensure_ascii=False))
