"""Issue 11: which model choices shape the predicted gait on a measured reference (docs/ioc_real.md §9).

Every variant is one prediction at the given weights, on the fitted IOC setup of REF_FOLDER, started from
the same solution folder START (e.g. an AR-IOC run's ``last/track``), so that only the variant differs.
Prints one JSON line per variant: status, iterations, CPU time, J_inner, cost vector, RMSE / r against
the J_t reconstruction, and the knee and ankle every 5 % of the cycle (degrees).

    python benchmarks/ioc_real_variants.py REF_FOLDER START --weights 0.094,0.65,1.345,0.293 \\
        --variant none --variant compliant --variant achilles_strain=0.08 --variant preset_strength \\
        --variant preset_strength=tib_ant --variant strength_scale=0.5 --variant contact_stiffness=3.07e6 \\
        --variant passive_strain=0.9

Variants: ``none``; ``compliant`` (compliant tendons); ``achilles_strain=S`` (compliant, soleus and
gastrocnemius tendon strain S at F_iso); ``preset_strength[=MUSCLE+MUSCLE…]`` (the preset's F_iso, for all
or the named side-free muscles); ``strength_scale=F`` (every F_iso × F); ``contact_stiffness=K``;
``passive_strain=E`` (passive fibre strain at F_iso).
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np

from gaitioc.analysis.metrics import cycle_curves, gait_metrics
from gaitioc.ioc.setup import resolve_reference, setup_from_reference
from gaitioc.model import load_preset
from gaitioc.model.description import ModelDescription
from gaitioc.ocp.solution import Solution
from gaitioc.ocp.solve import gait_model, predict
from gaitioc.ocp.task import Transcription

TUNABLE = ("torso", "com_acc", "slide", "stability")


def variant_model(desc: ModelDescription, spec: str, preset: str):
    """(description, tendon) of one variant ``spec`` of ``desc``."""
    name, _, value = spec.partition("=")
    d = desc.to_dict()
    tendon = "rigid"
    if name == "none":
        pass
    elif name == "compliant":
        tendon = "compliant"
    elif name == "achilles_strain":
        tendon = "compliant"
        for m in d["muscles"]:
            if m["name"].startswith(("soleus", "gastroc")):
                m["tendon_strain_at_one_norm_force"] = float(value)
    elif name == "preset_strength":
        base = {m.name: m.max_isometric_force for m in load_preset(preset).muscles}
        groups = tuple(value.split("+")) if value else None
        for m in d["muscles"]:
            if groups is None or m["name"].rsplit("_", 1)[0] in groups:
                m["max_isometric_force"] = base[m["name"]]
    elif name == "strength_scale":
        for m in d["muscles"]:
            m["max_isometric_force"] *= float(value)
    elif name == "contact_stiffness":
        for c in d["contacts"]:
            c["stiffness"] = float(value)
    elif name == "passive_strain":
        for m in d["muscles"]:
            m["passive_fiber_strain_at_one_norm_force"] = float(value)
    else:
        raise SystemExit(f"unknown variant '{spec}'")
    return ModelDescription.from_dict(d), tendon


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("reference")
    ap.add_argument("start", help="solution folder every prediction starts from")
    ap.add_argument("--weights", default="1,1,1,1", help="torso,com_acc,slide,stability")
    ap.add_argument("--variant", action="append", default=[])
    ap.add_argument("--nodes", type=int, default=15)
    args = ap.parse_args()
    ref = resolve_reference([args.reference])
    desc = ModelDescription.load(ref.model)
    setup = setup_from_reference(ref, desc, TUNABLE, Transcription(args.nodes), fit_subject=True)
    start = Solution.load(args.start)
    weights = setup.weights([float(w) for w in args.weights.split(",")])
    bw = setup.body_mass * 9.81
    every5 = np.arange(0, 101, 5)
    preset = desc.name.split("_")[0] if desc.name.startswith("gait") else "gait12dof18musc"
    for spec in args.variant or ["none"]:
        vdesc, tendon = variant_model(setup.model, spec, preset)
        t0 = time.process_time()
        sol = predict(gait_model(vdesc, tendon), setup.task, weights, guess=start, terms=setup.inner_terms,
                      transcription=setup.transcription, ipopt={"max_iter": 1500})
        cpu = time.process_time() - t0
        m = gait_metrics(sol, setup.reference, setup.body_mass).to_dict()
        curves = cycle_curves(sol, bw)
        print(json.dumps({
            "variant": spec, "tendon": tendon, "status": sol.status, "iterations": sol.iterations, "cpu_s": round(cpu, 2),
            "j_inner": sum(weights[n] * sol.cost_vector[n] for n in weights), "cost_vector": sol.cost_vector,
            "vs_jt": m, "knee_deg": np.degrees(curves["knee"][every5]).round(1).tolist(),
            "ankle_deg": np.degrees(curves["ankle"][every5]).round(1).tolist()}), flush=True)


if __name__ == "__main__":
    main()
