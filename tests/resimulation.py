"""Forward re-simulation of collocated mesh intervals (SciPy Radau on a model's explicit ODE)."""
from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp


def interval_ends(model, sol, states: np.ndarray) -> np.ndarray:
    """The explicit ODE ``model.explicit`` integrated over each mesh interval of ``sol`` from the row of
    ``states`` (the ODE's state at each point) at its start, the solution's excitations interpolated:
    the states reached at the intervals' ends, (N − 1, n_states)."""
    f = model.explicit
    jac = f.factory("explicit_jacobian", ["x", "u"], ["jac:xdot:x"])

    def excitation(t):
        return np.array([np.interp(t, sol.time, sol.excitation[:, j]) for j in range(model.nm)])

    ends = []
    for k in range(len(sol.time) - 1):
        sim = solve_ivp(lambda t, x: np.asarray(f(x, excitation(t))).ravel(), (sol.time[k], sol.time[k + 1]),
                        states[k], method="Radau", rtol=1e-8, atol=1e-10,
                        jac=lambda t, x: np.asarray(jac(x, excitation(t))))
        assert sim.success, sim.message
        ends.append(sim.y[:, -1])
    return np.array(ends)
