"""IOC on measured (non-synthetic) gait, issue 11: fitting the problem to the subject, honest results.

- :mod:`gaitioc.ioc.subject`: widened bounds contain the reference; the lumbar spring's torque is
  checked against its definition (−k (q − q_rest)) through the CasADi model, and the passive term
  of eq. 4.1 does not charge it.
- AR-IOC's result says "NOT converged" when its mean settled with weights on a lower bound that
  kept halving, or with J_outer far from 0 (a fake history: no solver needed).
- On the shared subject01 recording (skipped without ../shared): a short AR-IOC run (outer="ratio")
  must not drive every weight down to its bound.
"""
from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from gaitioc.errors import GaitiocError
from gaitioc.ioc.arioc import ARIOC, ARIOCState
from gaitioc.ioc.subject import SPRING_NAME, bounds_containing, mean_lumbar_angle, with_lumbar_spring
from gaitioc.model import load_preset
from gaitioc.model.bounds import gait_bounds
from gaitioc.ocp.task import Transcription

NAMES = ("torso", "com_acc", "slide", "stability")
SUBJECT01 = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "opensim-subject01-walk"
needs_subject01 = pytest.mark.skipif(not SUBJECT01.is_dir(), reason="../shared/data/opensim-subject01-walk absent")


def test_bounds_containing_widens_only_what_the_data_leaves():
    desc = load_preset("gait12dof18musc")
    lo, hi = gait_bounds("ankle_angle_r")
    t = np.linspace(0, 1, 11)
    coords = {"ankle_angle_r": np.where(t < 0.5, lo - 0.1, 0.0), "ankle_angle_l": np.full(11, 0.1),
              "hip_flexion_r": np.full(11, 0.2), "pelvis_tx": np.linspace(0, 2.0, 11)}
    b = bounds_containing(coords, desc, margin=0.01)
    # the right ankle's data leaves the table: both sides get the same, wider bound
    assert b["ankle_angle_r"] == pytest.approx((lo - 0.11, hi)) and b["ankle_angle_l"] == b["ankle_angle_r"]
    assert "hip_flexion_r" not in b and "pelvis_tx" not in b
    assert bounds_containing({"hip_flexion_r": np.full(3, 0.1)}, desc) == {}
    hip = gait_bounds("hip_flexion_r")
    assert bounds_containing({"hip_flexion_r": np.array([hip[0], hip[1]])}, desc) == {}  # touching is inside


def test_lumbar_spring_torque_and_not_a_ligament():
    from gaitioc.model.dynamics import GaitModel

    desc = load_preset("gait12dof18musc")
    rest = math.radians(-12.0)
    sprung = with_lumbar_spring(desc, rest, stiffness=250.0)
    assert sum(p.name == SPRING_NAME for p in with_lumbar_spring(sprung, 0.1).passive_torques) == 1
    model = GaitModel(sprung)
    i = sprung.coordinate_names.index("lumbar_extension")
    q, qd = np.zeros(len(sprung.coordinate_names)), np.zeros(len(sprung.coordinate_names))
    names = [p.name for p in sprung.passive_torques]
    k = names.index(SPRING_NAME)
    for angle in (rest, rest + 0.1, rest - 0.2):
        q[i] = angle
        tau = float(np.asarray(model.passive_torques(q, qd)).ravel()[k])
        assert tau == pytest.approx(-250.0 * (angle - rest), abs=1e-9)
    assert sprung.passive_torques[k].kind == "linear"  # the passive term counts double-exponential ones only
    with pytest.raises(GaitiocError, match="no lumbar_extension"):
        with_lumbar_spring(load_preset("gait11dof18musc"), 0.0)
    assert mean_lumbar_angle({"lumbar_extension": np.array([-0.2, -0.4])}) == pytest.approx(-0.3)


def _history(n, weights, grad, j_outer, j_inner):
    """``n`` updates from ω = 1 (the first) that settled at ``weights``, with Ĉ_ref − C′ = ``grad``."""
    return [{"ok": True, "weights": dict(zip(NAMES, [1.0] * 4 if i == 0 else weights)),
             "next_weights": dict(zip(NAMES, weights)), "gradient": dict(zip(NAMES, grad)), "j_outer": j_outer,
             "j_inner_predict": j_inner, "cost_predict": dict.fromkeys(NAMES, 0.1),
             "cost_track": {nm: 0.1 + g for nm, g in zip(NAMES, grad)}} for i in range(n)]


def _finish(history, omega, lower_bound, estimator=None):
    estimator = estimator or ARIOC()
    state = ARIOCState(omega=np.array(omega), velocity=np.zeros(4), lower_bound=np.array(lower_bound),
                       bound_count=np.zeros(4, int), warm_track=None, warm_predict=None, history=history,
                       converged=True)
    setup = SimpleNamespace(tunable=NAMES, transcription=Transcription(15))
    estimator._finish(state, setup, None, estimator._recovered(state), (None, 0, None))
    return estimator.result_


def test_settled_on_halving_bounds_is_not_converged():
    # every weight drifted from 1 to a bound halved twice (0.1 → 0.025), gradients all positive
    res = _finish(_history(20, [0.025] * 4, [0.01, 0.2, 0.03, 0.004], 0.05, 0.5), [0.025] * 4, [0.025] * 4)
    assert not res.converged
    assert res.message.startswith("NOT converged") and "4 of 4 weights on their lower bound (still halving" in res.message
    assert "J_outer = 0.05 is not near 0" in res.message and "15 mesh intervals" in res.message and res.nodes == 15
    assert any("Pareto-dominated" in n for n in res.notes)


def test_settled_away_from_bounds_with_small_j_outer_is_converged():
    res = _finish(_history(20, [0.5, 0.6, 1.1, 0.3], [0.01, -0.02, 0.003, -0.001], 1e-3, 0.5),
                  [0.5, 0.6, 1.1, 0.3], [0.1] * 4)
    assert res.converged and res.message.startswith("converged") and not res.notes
    # on the initial bound (never halved) is not "still halving"; a large J_outer still fails
    res = _finish(_history(20, [0.1, 0.6, 1.1, 0.3], [0.01, -0.02, 0.003, -0.001], 0.2, 0.5),
                  [0.1, 0.6, 1.1, 0.3], [0.1] * 4)
    assert not res.converged and "still halving" not in res.message and "40.0 % of J_inner" in res.message


@pytest.fixture(scope="module")
def subject01_setup(tmp_path_factory):
    from gaitioc.ioc.setup import resolve_reference, setup_from_reference
    from gaitioc.model.description import ModelDescription

    out = tmp_path_factory.mktemp("s01") / "ref"
    r = subprocess.run([sys.executable, "-m", "gaitioc.cli", "prepare", "--trc", SUBJECT01 / "subject01_walk.trc",
                        "--grf", SUBJECT01 / "subject01_walk_grf.mot", "--static", SUBJECT01 / "subject01_static.trc",
                        "--mass", "72.6", "--out", out], capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr
    ref = resolve_reference([out])
    return setup_from_reference(ref, ModelDescription.load(ref.model), NAMES, Transcription(15))


@needs_subject01
def test_arioc_on_measured_gait_does_not_drift_every_weight_to_its_bound(subject01_setup, tmp_path):
    """With eq. 4.7's difference every gradient on subject01 is positive and all four weights slide down
    (docs/ioc_real.md); the scale-free ratio objective must give an informative direction."""
    setup = subject01_setup
    assert setup.reference.status == "Solve_Succeeded"
    lo, hi = setup.task.coordinate_bounds(setup.model)
    q = setup.reference.q
    assert np.all(q >= lo - 1e-6) and np.all(q <= hi + 1e-6)
    est = ARIOC(max_updates=3, workers=0, outer="ratio").fit(setup, [1.0] * 4)
    hist = est.history_
    assert all(h["ok"] for h in hist)
    assert all(h["track_status"] == "Solve_Succeeded" for h in hist)
    final = np.array(list(est.final_weights_.values()))
    # not all weights pushed down (at the bound or still falling in the last update)
    falling = [all(g > 0 for g in h["gradient"].values()) for h in hist]
    assert not all(falling), [h["gradient"] for h in hist]
    assert not np.all(final <= 0.1 + 1e-9), final


@needs_subject01
def test_the_reference_holds_its_trunk_as_predictions_must(subject01_setup):
    """J_t charges the lumbar actuator with eq. 4.13's torso effort, as J_inner does, so its trunk torque
    stays near zero and a prediction started from it at ω = 1 converges below the reference's own
    J_inner. Without it J_t held the trunk with ±80 N·m, which J_inner charges ~3·10⁷, and the prediction
    from there stopped at the acceptable level in a crouched gait (J_inner 2.6; docs/ioc_real.md §9)."""
    from gaitioc.ioc.inner import solve_job
    from gaitioc.ocp.evaluate import evaluate
    from gaitioc.ocp.problem import Guess
    from gaitioc.ocp.solve import gait_model, gait_problem

    setup = subject01_setup
    ref = setup.reference
    strength = np.array([a.optimal_force for a in setup.model.actuators])
    assert np.sqrt(np.mean((ref.actuator_controls * strength) ** 2)) < 1.0
    pred, attempts = solve_job(setup, "predict", [1.0] * 4, None)
    assert attempts == 1 and pred.status == "Solve_Succeeded", pred.status
    weights = setup.weights([1.0] * 4)
    problem = gait_problem(gait_model(setup.model), setup.task, setup.inner_terms, setup.transcription)
    assert pred.objective < evaluate(problem, weights, Guess.from_solution(ref))["objective"]


class _Costs:
    def __init__(self, values):
        self.cost_vector = dict(zip(("effort",) + NAMES, values))


def test_ratio_outer_gradient_is_the_derivative_of_the_relative_suboptimality():
    """outer="ratio": the step direction is ∇R · ωᵀC′ with R = ωᵀĈ_ref / ωᵀC′ − 1 (finite differences)."""
    ct = np.array([0.08, 0.28, 0.036, 0.03, 0.145])  # a measured gait: worse than the prediction in every term
    cp = np.array([0.04, 0.004, 0.008, 0.02, 0.01])
    omega = np.array([1.0, 0.7, 1.2, 0.4])
    setup = SimpleNamespace(tunable=NAMES, weights=lambda o: {"effort": 1.0} | dict(zip(NAMES, o)))

    def R(o):
        w = np.concatenate([[1.0], o])
        return w @ ct / (w @ cp) - 1

    fd = np.array([(R(omega + h) - R(omega - h)) / 2e-6 for h in np.eye(4) * 1e-6])
    w = np.concatenate([[1.0], omega])
    for outer, expected in (("ratio", fd * (w @ cp)), ("difference", ct[1:] - cp[1:])):
        state = ARIOCState(omega=omega.copy(), velocity=np.zeros(4), lower_bound=np.full(4, 0.1),
                           bound_count=np.zeros(4, int), warm_track=None, warm_predict=None)
        record = {}
        ARIOC(outer=outer)._gradient_step(state, _Costs(ct), _Costs(cp), NAMES, setup, record)
        np.testing.assert_allclose(list(record["gradient"].values()), expected, rtol=1e-5, atol=1e-9)
        assert record["cost_ratio"] == pytest.approx(w @ ct / (w @ cp))
    # the difference lowers every weight; the ratio raises those the data is relatively good in
    # (Ĉ_ref,i / C′_i below the overall ratio ρ = 6.2: com_acc 4.5, slide 1.5)
    assert np.all(ct[1:] - cp[1:] > 0) and list(fd < 0) == [False, True, True, False]
    with pytest.raises(Exception, match="outer must be one of"):
        ARIOC(outer="sum").validate()
