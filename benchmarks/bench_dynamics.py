"""Speed of the CasADi dynamics: evaluations per second of the implicit residual and its Jacobian.

Prints JSON. Single calls go through the Python API (what an interactive user sees); ``map`` over
1000 states is what a collocation NLP evaluates per iteration (the call overhead is paid once).
"""
from __future__ import annotations

import json
import platform
import sys
import time

import casadi as ca
import numpy as np

from gaitioc.model import load_preset
from gaitioc.model.dynamics import GaitModel


def rate(fn, args, min_time=1.0, per_call=1):
    fn(*args)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < min_time:
        fn(*args)
        n += 1
    return n * per_call / (time.perf_counter() - t0)


def main(preset: str = "gait11dof18musc", n_map: int = 1000) -> dict:
    t0 = time.perf_counter()
    model = GaitModel(load_preset(preset))
    build_s = time.perf_counter() - t0
    f = model.implicit_residual
    names = f.name_in()
    rng = np.random.default_rng(0)
    sizes = [f.size1_in(i) for i in range(f.n_in())]
    args = [rng.uniform(-0.3, 0.3, s) for s in sizes]
    args[0][model.coordinate_names.index("pelvis_ty")] = 0.9
    jac = f.factory("implicit_residual_jacobian", names, [f"jac:residual:{n}" for n in names])
    fmap, jmap = f.map(n_map), jac.map(n_map)
    margs = [np.tile(a[:, None], (1, n_map)) for a in args]
    result = {
        "preset": preset,
        "nq": model.nq, "nm": model.nm, "n_spheres": model.n_spheres,
        "build_s": round(build_s, 3),
        "residual_nodes": f.n_instructions(),
        "jacobian_nodes": jac.n_instructions(),
        "jacobian_nnz": int(sum(jac.sparsity_out(i).nnz() for i in range(jac.n_out()))),
        "residual_single_evals_per_s": round(rate(f, args)),
        "jacobian_single_evals_per_s": round(rate(jac, args)),
        f"residual_map{n_map}_evals_per_s": round(rate(fmap, margs, per_call=n_map)),
        f"jacobian_map{n_map}_evals_per_s": round(rate(jmap, margs, per_call=n_map)),
        "casadi": ca.__version__, "python": sys.version.split()[0], "machine": platform.processor() or platform.machine(),
    }
    return result


if __name__ == "__main__":
    print(json.dumps(main(*sys.argv[1:2]), indent=1))
