"""AR-IOC (Alg. 2): gradient, weight recovery, checkpoint/resume, failure handling, CLI input checks.

The gradient is checked against finite differences of J_outer(ω) = ωᵀC(y_ref) − min_y ωᵀC(y), with
the inner minimum re-solved to tight tolerance at each perturbed ω (envelope theorem: the
derivative is C(y_ref) − C(y')). Recovery is the synthetic experiment of Ch. 4.3.1 on the preset
model (CI-sized: one initialisation).
"""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from clitools import run_cli
from gaitioc.ioc import inner as inner_mod
from gaitioc.ioc.arioc import ARIOC, ARIOCState, outer_gradient
from gaitioc.ioc.inner import InnerSetup, inner_objective
from gaitioc.ioc.reference import fold_half_cycle
from gaitioc.ioc.runfolder import IOCError, RunFolder
from gaitioc.ioc.synthetic import SyntheticExperiment
from gaitioc.model import load_preset
from gaitioc.ocp.reference import Reference
from gaitioc.ocp.solve import predict
from gaitioc.ocp.task import GaitTask

TASK = GaitTask(speed=1.2, stride_time=1.0)
DESIRED = np.array([0.5, 0.5, 0.5, 0.5])


def run_arioc(setup, init, out, estimator, resume=False, **kw):
    """Fit AR-IOC into the run folder ``out`` and return the result."""
    return estimator.fit(setup, init, RunFolder(out), resume=resume, **kw).result_


@pytest.fixture(scope="module")
def desc():
    return load_preset("gait11dof18musc")


@pytest.fixture(scope="module")
def synthetic(desc):
    setup, info = SyntheticExperiment(desc, TASK).setup()
    assert info["truth_status"] == "Solve_Succeeded"
    return setup


def test_update_direction_is_the_gradient_of_j_outer(desc, synthetic):
    """C(y_ref) − C(y') equals the central finite difference of J_outer(ω) in every tunable weight.

    The inner problem has neighbouring local optima (re-solving from a converged solution can
    land in a slightly better one), so y' is first polished by re-solving from itself until J_inner
    stops decreasing, and every perturbed solve starts from it and must stay on its branch.
    """
    tight = {"tol": 1e-9, "constr_viol_tol": 1e-10, "acceptable_iter": 0, "max_iter": 1000}
    y_ref = synthetic.reference
    omega = np.array([0.8, 0.3, 0.6, 0.7])
    weights = synthetic.weights(omega)
    y_opt = predict(desc, TASK, weights, guess=y_ref, ipopt=tight)
    for _ in range(4):
        again = predict(desc, TASK, weights, guess=y_opt, ipopt=tight)
        assert again.success
        improved = inner_objective(again, weights) < inner_objective(y_opt, weights) - 1e-9
        y_opt = again
        if not improved:
            break
    assert not improved

    def j_outer(w):
        w_map = synthetic.weights(w)
        y = predict(desc, TASK, w_map, guess=y_opt, ipopt=tight)
        assert y.success, y.status
        return inner_objective(y_ref, w_map) - inner_objective(y, w_map)

    grad = outer_gradient(y_ref, y_opt, synthetic.tunable)
    h = 0.01
    fd = np.array([(j_outer(omega + h * e) - j_outer(omega - h * e)) / (2 * h) for e in np.eye(4)])
    assert np.all(np.abs(grad) > 1e-4)  # every term is informative at this ω
    np.testing.assert_allclose(grad, fd, rtol=0.05, atol=2e-5)


def test_arioc_recovers_synthetic_weights(synthetic, tmp_path):
    res = run_arioc(synthetic, [1.0, 1.0, 1.0, 1.0], tmp_path / "run", ARIOC(max_updates=40),
                    desired=DESIRED)
    err = np.abs(np.array([res.weights[n] for n in synthetic.tunable]) - DESIRED)
    assert err.max() < 0.1, res.weights
    hist = json.loads((tmp_path / "run" / "history.json").read_text())
    assert len(hist) == res.updates and all(h["ok"] for h in hist)
    assert res.result_predict_dc >= 1
    assert res.dc_evaluations == res.result_predict_dc + sum(h["track_attempts"] + h["predict_attempts"]
                                                             + h["predict_restarts"] for h in hist)
    for name in ("result.json", "run.json", "model.json", "reference/states.sto", "last/predict/states.sto",
                 "last/track/states.sto", "result/predict/states.sto"):
        assert (tmp_path / "run" / name).is_file(), name
    # the gait of the result is solved at the result's (mean) weights, not at the last update's
    gait = RunFolder(tmp_path / "run").load_solution("result/predict")
    assert gait.success
    last = hist[-1]["weights"]
    assert any(abs(res.weights[n] - last[n]) > 1e-6 for n in synthetic.tunable)
    for n in synthetic.tunable:
        assert gait.weights[n] == pytest.approx(res.weights[n], rel=1e-12)


class _Stop(Exception):
    pass


def test_resume_after_interruption_matches_one_run(synthetic, tmp_path):
    config = ARIOC(max_updates=4, workers=0)
    one = run_arioc(synthetic, [2.5] * 4, tmp_path / "one", config)

    def interrupt(record):
        if record["update"] == 2:
            raise _Stop

    with pytest.raises(_Stop):
        run_arioc(synthetic, [2.5] * 4, tmp_path / "two", config, progress=interrupt)
    assert RunFolder(tmp_path / "two").updates_done() == 2  # the finished updates are kept
    with pytest.raises(IOCError, match="already holds"):
        run_arioc(synthetic, [2.5] * 4, tmp_path / "two", config)
    with pytest.raises(IOCError, match="different run"):
        run_arioc(synthetic, [2.0] * 4, tmp_path / "two", config, resume=True)
    two = run_arioc(synthetic, [2.5] * 4, tmp_path / "two", config, resume=True)
    assert two.updates == 4 and two.dc_evaluations == one.dc_evaluations
    for n in synthetic.tunable:
        assert two.weights[n] == pytest.approx(one.weights[n], abs=1e-6)


def test_failed_inner_solve_never_feeds_a_gradient(synthetic, tmp_path, monkeypatch):
    real = inner_mod.solve_job
    calls = {"n": 0}

    def flaky(setup, kind, omega, guess):
        sol, attempts = real(setup, kind, omega, guess)
        calls["n"] += 1
        if calls["n"] == 3:  # the tracking solve of update 2
            sol = dataclasses.replace(sol, success=False, status="Injected_Failure")
        return sol, attempts

    monkeypatch.setattr(inner_mod, "solve_job", flaky)
    run_arioc(synthetic, [2.5] * 4, tmp_path / "run", ARIOC(max_updates=3, workers=0))
    hist = json.loads((tmp_path / "run" / "history.json").read_text())
    assert [h["ok"] for h in hist] == [True, False, True]
    assert hist[1]["gradient"] is None and hist[1]["track_status"] == "Injected_Failure"
    w1, w2 = (np.array(list(hist[k]["weights"].values())) for k in (0, 1))
    np.testing.assert_allclose(list(hist[1]["next_weights"].values()), 0.5 * (w1 + w2))


def test_failure_at_the_initial_weights_stops_with_a_message(desc, synthetic, tmp_path):
    bad = dataclasses.replace(synthetic, ipopt={"max_iter": 1})
    with pytest.raises(IOCError, match="fail at the initial weights"):
        run_arioc(bad, [1.0] * 4, tmp_path / "run", ARIOC(max_updates=3, workers=0))
    hist = json.loads((tmp_path / "run" / "history.json").read_text())
    assert len(hist) == 1 and not hist[0]["ok"]


class _Fake:
    def __init__(self, costs):
        self.cost_vector = dict(zip(("torso", "com_acc", "slide", "stability"), costs))


def test_momentum_clipping_and_adaptive_lower_bound():
    setup = InnerSetup.__new__(InnerSetup)
    setup.fixed, setup.tunable = {}, ("torso", "com_acc", "slide", "stability")
    estimator = ARIOC(learning_rate=10.0, momentum=0.5, clip=0.3, bound_patience=5)
    init = np.array([1.0, 1.0, 1.0, 1.0])
    state = ARIOCState(omega=init.copy(), velocity=np.zeros(4), lower_bound=0.1 * init,
                       bound_count=np.zeros(4, int), warm_track=None, warm_predict=None)
    # ∇J_outer = (0.01, 0, 0, 0): step η·g = 0.1 (not clipped), ω_torso 1 → 0.9
    estimator._gradient_step(state, _Fake([0.01, 0, 0, 0]), _Fake([0, 0, 0, 0]), setup.tunable, setup, {})
    np.testing.assert_allclose(state.omega, [0.9, 1, 1, 1])
    # momentum: 0.5·(−0.1) − 0.1 = −0.15
    estimator._gradient_step(state, _Fake([0.01, 0, 0, 0]), _Fake([0, 0, 0, 0]), setup.tunable, setup, {})
    np.testing.assert_allclose(state.omega, [0.75, 1, 1, 1])
    # a huge gradient is clipped to a step of length 0.3 (plus momentum 0.5·(−0.15))
    record = {}
    estimator._gradient_step(state, _Fake([0, 1.0, 0, 0]), _Fake([0, 0, 0, 0]), setup.tunable, setup, record)
    assert record["clipped"]
    np.testing.assert_allclose(state.omega, [0.75 - 0.075, 0.7, 1, 1])
    # pushed below 1/10 of the initial weight: held at the bound; halved at the 6th consecutive hit
    hits = 0
    while state.lower_bound[3] == pytest.approx(0.1):
        estimator._gradient_step(state, _Fake([0, 0, 0, 1.0]), _Fake([0, 0, 0, 0]), setup.tunable, setup, {})
        hits += state.omega[3] == pytest.approx(0.1)
        assert hits <= 6
    assert hits == 6 and state.lower_bound[3] == pytest.approx(0.05)


def test_fold_half_cycle_recovers_the_half_cycle(synthetic):
    half = synthetic.reference
    full = Reference.from_solution(half.full_cycle())
    folded = fold_half_cycle(full, 2 * half.duration)
    for i, name in enumerate(half.coordinate_names):
        if name != "pelvis_tx":
            np.testing.assert_allclose(np.interp(folded.time, half.time - half.time[0], half.q[:, i]),
                                       folded.coordinates[name], atol=1e-9)
    np.testing.assert_allclose(folded.grf["r"][:, 1], np.interp(folded.time, half.time - half.time[0],
                                                                half.grf["r"][:, 1]), atol=1e-6)
    as_half = fold_half_cycle(Reference.from_solution(half), 2 * half.duration)  # a half cycle is taken as it is
    for name in folded.coordinates:
        np.testing.assert_allclose(as_half.coordinates[name], folded.coordinates[name], atol=1e-6, err_msg=name)
    np.testing.assert_allclose(as_half.grf["r"][:, 1], folded.grf["r"][:, 1], atol=1e-6)


def _cli(*args):
    return run_cli(*args)


@pytest.fixture(scope="module")
def reference_files(synthetic, tmp_path_factory):
    d = tmp_path_factory.mktemp("ref")
    synthetic.reference.full_cycle().save(d)
    return d


@pytest.mark.parametrize("case, message", [
    ("missing", "not found"),
    ("no_vertical", "vertical GRF"),
    ("too_short", "shorter than half a gait cycle"),
    ("negative", "non-negative"),
])
def test_cli_ioc_bad_input_is_one_line_exit_2(case, message, synthetic, reference_files, tmp_path):
    from gaitioc.io.storage import write_table

    coords, grf = reference_files / "states.sto", reference_files / "grf.sto"
    init, stride = "1,1,1,1", 1.0
    if case == "missing":
        coords = tmp_path / "nope.sto"
    elif case == "no_vertical":
        grf = tmp_path / "grf.sto"
        write_table(grf, np.linspace(0, 1, 11), ["ground_force_r_vx"], np.zeros((11, 1)))
    elif case == "too_short":  # a half cycle of a 1 s stride is too short for a 1.5 s one
        synthetic.reference.save(tmp_path / "half")
        coords, grf, stride = tmp_path / "half" / "states.sto", tmp_path / "half" / "grf.sto", 1.5
    else:
        init = "1,-1,1,1"
    r = _cli("ioc", "--reference", coords, "--reference", grf, "--speed", 1.2, "--stride-time", stride,
             "--init", init, "--out", tmp_path / "o")
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and message in lines[0], r.stderr
    assert not (tmp_path / "o").exists()


def test_cli_ioc_runs_resumes_and_reports(reference_files, tmp_path):
    out = tmp_path / "run"
    common = ["--reference", reference_files / "states.sto", "--reference", reference_files / "grf.sto",
              "--speed", 1.2, "--stride-time", 1.0, "--init", "0.6,0.6,0.6,0.6", "--out", out]
    r = _cli("ioc", *common, "--max-updates", 2, "--no-report")
    assert r.returncode == 0, r.stderr
    assert "update   2" in r.stdout and "J_outer=" in r.stdout
    r = _cli("ioc", "--resume", "--out", out, "--max-updates", 3)
    assert r.returncode == 0, r.stderr
    hist = json.loads((out / "history.json").read_text())
    assert [h["update"] for h in hist] == [1, 2, 3] and all(h["ok"] for h in hist)
    report = json.loads((out / "report" / "report.json").read_text())
    assert report["updates"] == 3 and report["metrics"]["rmse"]["knee"] < 0.1
    r = _cli("report", tmp_path / "nowhere")
    assert r.returncode == 2 and "not found" in r.stderr
