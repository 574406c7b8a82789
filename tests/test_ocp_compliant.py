"""Compliant tendons in the collocation (tendon-force states, De Groote et al. 2016), checked against
formulations the transcription does not use:

- every mesh interval is re-simulated with the *explicit* compliant-tendon ODE (OpenSim's explicit
  mode: dF̃_T/dt from the inverted force–velocity curve), while the collocation imposes the *implicit*
  equilibrium residual with dF̃_T/dt as a slack control;
- the mirrored end state equals the start state in the tendon forces too (recomputed from the result);
- as tendons stiffen, the compliant equilibrium residual of a rigid-tendon optimum vanishes.
"""
from __future__ import annotations

import numpy as np
import pytest

from gaitioc.errors import GaitiocError
from gaitioc.model import load_preset
from gaitioc.model.description import ModelDescription
from gaitioc.model.mirror import mirror_permutation
from gaitioc.ocp.evaluate import evaluate
from gaitioc.ocp.problem import GaitProblem, Guess
from gaitioc.ocp.solution import Solution
from gaitioc.ocp.solve import gait_model, gait_problem, predict
from gaitioc.ocp.task import GaitTask
from resimulation import interval_ends

WEIGHTS = {"effort": 1.0, "passive": 1.0, "torso": 0.5, "com_acc": 0.5, "slide": 0.5, "stability": 0.5}
TASK = GaitTask(speed=1.2, stride_time=1.0)


@pytest.fixture(scope="module")
def rigid_solution():
    sol = predict(gait_model(load_preset("gait11dof18musc")), TASK, WEIGHTS)
    assert sol.success, sol.message
    return sol


@pytest.fixture(scope="module")
def model():
    return gait_model(load_preset("gait11dof18musc"), "compliant")


@pytest.fixture(scope="module")
def solution(model, rigid_solution):
    """The compliant optimum, started from the rigid one (its tendon forces estimated by equilibrium)."""
    sol = predict(model, TASK, WEIGHTS, guess=rigid_solution)
    assert sol.success, sol.message
    assert sol.tendon_force is not None and sol.tendon_force.shape == (sol.n_nodes, model.nm)
    return sol


def test_each_mesh_interval_resimulates_with_the_explicit_tendon_ode(model, solution):
    """Explicit ODE x = [q, q̇, a, F̃_T] (SciPy Radau, excitations interpolated) from the collocated
    state at each interval's start: joint angles within 5° (as for rigid tendons, test_ocp) and
    normalised tendon forces within 0.1 at the interval's end."""
    s = solution
    ends = interval_ends(model, s, np.hstack([s.q, s.qdot, s.activation, s.tendon_force]))
    rot = [i for i, c in enumerate(model.desc.coordinates) if c.kind == "rotational"]
    worst_q = float(np.degrees(np.max(np.abs(ends[:, rot] - s.q[1:, rot]))))
    worst_f = float(np.max(np.abs(ends[:, 2 * model.nq + model.nm:] - s.tendon_force[1:])))
    assert worst_q < 5.0, f"worst one-interval joint-angle error {worst_q:.2f}°"
    assert worst_f < 0.1, f"worst one-interval tendon-force error {worst_f:.3f} F_iso"


def test_tendon_forces_are_symmetric_and_survive_files(model, solution, tmp_path):
    s = solution
    pm = mirror_permutation(model.muscle_names)
    assert np.max(np.abs(s.tendon_force[-1, pm] - s.tendon_force[0])) < 1e-6
    assert np.all(s.tendon_force > -1e-6)
    back = Solution.load(s.save(tmp_path / "sol").parent)
    assert np.allclose(back.tendon_force, s.tendon_force, rtol=1e-9, atol=1e-12)
    assert np.array_equal(Solution.from_dict(s.to_dict()).tendon_force, s.tendon_force)
    full = s.full_cycle()
    assert np.array_equal(full.tendon_force[s.n_nodes - 1:], s.tendon_force[:, pm])


def test_stiff_tendons_reduce_to_rigid_tendons(rigid_solution):
    """The rigid-tendon optimum, its tendon forces taken from the rigid-tendon force law, evaluated in
    compliant problems of ever stiffer tendons: the multibody residual stays at the rigid solve's
    tolerance and the equilibrium residual shrinks in proportion to the tendon strain at F_iso (the
    rigid limit of the compliant formulation, two independently written force laws)."""
    residuals = []
    for strain in (0.049, 0.0049, 0.00049):
        d = load_preset("gait11dof18musc").to_dict()
        for m in d["muscles"]:
            m["tendon_strain_at_one_norm_force"] = strain
        problem = gait_problem(gait_model(ModelDescription.from_dict(d), "compliant"), TASK, tuple(WEIGHTS))
        groups = evaluate(problem, WEIGHTS, Guess.from_solution(rigid_solution))["constraint_groups"]
        assert groups["dynamics"] < 1e-6
        residuals.append(groups["tendon equilibrium"])
    assert residuals[0] > 1e-3
    assert residuals[1] < 0.15 * residuals[0] and residuals[2] < 0.15 * residuals[1], residuals


def test_rigid_tendon_quantities_are_refused_on_a_compliant_model(model):
    with pytest.raises(GaitiocError, match="assume rigid tendons"):
        GaitProblem(model, TASK, ("metabolic",))
