"""A foreign trajectory under a GaitProblem's NLP (gaitioc.ocp.evaluate), checked on our own optimum."""
import numpy as np
import pytest

from conftest import WALK_TASK, WALK_WEIGHTS
from gaitioc.ocp.evaluate import accelerations_from_dynamics, evaluate
from gaitioc.ocp.problem import Guess
from gaitioc.ocp.solve import gait_model, gait_problem, inner_terms
from gaitioc.ocp.task import Transcription


@pytest.fixture(scope="module")
def problem(walk_model):
    model = gait_model(walk_model)
    return gait_problem(model, WALK_TASK, inner_terms(model), Transcription())


def test_evaluate_reproduces_the_solvers_objective_and_feasibility(problem, walk_solution):
    ev = evaluate(problem, WALK_WEIGHTS, Guess.from_solution(walk_solution))
    assert ev["objective"] == pytest.approx(walk_solution.objective, rel=1e-9)
    for name, value in walk_solution.cost_vector.items():
        assert ev["cost_vector"][name] == pytest.approx(value, rel=1e-9, abs=1e-12)
    assert max(ev["constraint_groups"].values()) < 1e-5
    assert ev["bound_violation_scaled"] < 1e-8


def test_evaluate_does_not_clip_to_the_bounds(problem, walk_solution):
    guess = Guess.from_solution(walk_solution)
    k = walk_solution.coordinate_names.index("knee_angle_r")
    guess.q = guess.q.copy()
    guess.q[:, k] += 0.5  # knee hyperextended beyond its 5° bound
    ev = evaluate(problem, WALK_WEIGHTS, guess)
    upper = problem.task.coordinate_bounds(problem.model.desc)[1][k]  # q is not scaled
    assert ev["bound_violation_scaled"] == pytest.approx(np.max(guess.q[:, k]) - upper, rel=1e-9)
    assert ev["constraint_groups"]["defects"] < 1e-5  # a constant shift keeps q̇ = dq/dt


def test_accelerations_from_dynamics_zero_the_residual_and_match_the_optimum(problem, walk_model, walk_solution):
    model = gait_model(walk_model)
    sol = walk_solution
    qdd = accelerations_from_dynamics(model, sol.q, sol.qdot, sol.activation)
    guess = Guess.from_solution(sol)
    guess.qddot = qdd
    assert evaluate(problem, WALK_WEIGHTS, guess)["constraint_groups"]["dynamics"] < 1e-10
    # IPOPT's optimum satisfies the scaled residual to ~1e-6: its q̈ differs from the exact one by little
    assert np.max(np.abs(qdd - sol.qddot)) < 1e-2 * np.max(np.abs(sol.qddot))
