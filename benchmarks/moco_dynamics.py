"""Our dynamics against OpenSim's at the points of saved Moco iterates; prints JSON.

    python benchmarks/moco_dynamics.py /tmp/moco_bench/moco_from_ours_moco_scale_50.json [more.json ...]

Each file is a ``bench_predict.py --compare`` save (key ``trajectory``: time, q, qdot, activation, excitation,
our coordinate and muscle order; gait11dof18musc). At every point the exported .osim is evaluated in the
OpenSim worker and compared with our CasADi model: contact force per sphere, passive joint torques, muscle
forces, the generalised force of all of them (gravity excluded), and the forward-dynamics accelerations q̈ (OpenSim:
``realizeAcceleration``; ours: the q̈ that zeroes our implicit residual) and activation derivatives. Then the
trajectory's trapezoidal defects are computed with each model's q̈ and ȧ: Moco's own constraints are the
OpenSim ones, so these say whether its iterate satisfies OpenSim's dynamics; ``missing_generalised_force`` is
M(q)·(defect/h), the generalised force that would have to be added over an interval to close it. Runs in seconds (no solve).
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from gaitioc.model import load_preset
from gaitioc.ocp.evaluate import accelerations_from_dynamics
from gaitioc.ocp.solve import gait_model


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


def main(paths) -> dict:
    desc = load_preset("gait11dof18musc")
    model = gait_model(desc)
    c0, w0 = time.process_time(), time.perf_counter()
    res: dict = {"preset": desc.name}
    with tempfile.TemporaryDirectory() as tmp:
        from gaitioc.opensim_backend import client

        osim = client.export_osim(desc, Path(tmp) / "model.osim")
        for p in paths:
            d = json.loads(Path(p).read_text())
            res[Path(p).name] = {"moco_status": d.get("status"), "moco_iterations": d.get("iterations"),
                                 **compare(model, osim, d["trajectory"])}
    res["cpu_s_this_process"] = round(time.process_time() - c0, 2)
    res["wall_s"] = round(time.perf_counter() - w0, 2)
    return res


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("paths", nargs="+")
    print(json.dumps(main(ap.parse_args().paths), indent=1, ensure_ascii=False))
