"""The GA baseline: generations, checkpoints, resuming, failed predicts.

Real predicts use the smallest model on an 8-interval mesh with weights near the reference's
(bounds 0.45–0.55), so each solve is a short warm start. Resume determinism and failure handling
are checked with a stand-in solve pool (the reference with other weights) and a stand-in fitness.
"""
from __future__ import annotations

import dataclasses
import json
import shutil
from types import SimpleNamespace
from typing import ClassVar

import numpy as np
import pytest

from gaitioc.ioc import ga
from gaitioc.ioc import runfolder as rf
from gaitioc.ioc.ga import GeneticIOC
from gaitioc.ioc.inner import InnerSetup
from gaitioc.ioc.runfolder import IOCError, RunFolder
from gaitioc.model import load_preset
from gaitioc.ocp.solve import predict
from gaitioc.ocp.task import GaitTask, Transcription
from gaitioc.ocp.terms import default_weights

SMALL = dict(population=4, bounds=(0.45, 0.55), workers=0)


def run_ga(setup, out, estimator, resume=False, progress=None):
    """Fit the GA into the run folder ``out`` and return the result."""
    return estimator.fit(setup, None, RunFolder(out), resume=resume, progress=progress).result_


def _state(out):
    return json.loads((out / rf.STATE_FILE).read_text())["state"]


@pytest.fixture(scope="module")
def setup():
    desc = load_preset("gait9dof18musc")
    task, mesh = GaitTask(speed=1.2, stride_time=1.0), Transcription(8)
    ref = predict(desc, task, default_weights(torso=0.5, com_acc=0.5, slide=0.5, stability=0.5), transcription=mesh)
    assert ref.success, ref.message
    # a cap on iterations so an unlucky failing predict stays cheap
    return InnerSetup(desc, task, ref, ipopt={"max_iter": 400}, transcription=mesh)


@pytest.fixture(scope="module")
def run2(setup, tmp_path_factory):
    out = tmp_path_factory.mktemp("ga") / "run"
    records = []
    result = run_ga(setup, out, GeneticIOC(generations=2, **SMALL), progress=records.append)
    return SimpleNamespace(out=out, result=result, records=records,
                           history=json.loads((out / rf.HISTORY_FILE).read_text()))


def test_two_generations_write_the_run_folder(setup, run2):
    out, history = run2.out, run2.history
    for name in (rf.STATE_FILE, rf.HISTORY_FILE, rf.RESULT_FILE, rf.RUN_FILE):
        assert (out / name).is_file(), name
    assert (out / "last" / "predict").is_dir()
    assert [h["update"] for h in history] == [1, 2] and run2.records == history
    attempts = sum(sum(h["population_attempts"]) for h in history)
    assert history[-1]["dc_evaluations"] == run2.result.dc_evaluations == attempts
    if not any(h["failed"] for h in history):
        assert attempts == 8
    for h in history:
        assert len(h["population_fitness"]) == len(h["population_weights"]) == 4
        assert h["failed"] == sum(f >= 1e3 for f in h["population_fitness"])
        assert set(h["weights"]) == set(setup.tunable)
        assert all(0.45 <= w <= 0.55 for w in h["weights"].values())
    best = min(f for h in history for f in h["population_fitness"])
    assert history[-1]["fitness"] == pytest.approx(best) and best < 1e3
    assert history[1]["wall_time_s"] > history[0]["wall_time_s"] > 0
    result = json.loads((out / rf.RESULT_FILE).read_text())
    assert result["method"] == "ga" and result["updates"] == 2 and result["weights"] == history[-1]["weights"]
    run = json.loads((out / rf.RUN_FILE).read_text())
    assert run["method"] == "ga" and run["init"] == {n: 0.5 for n in setup.tunable}
    state = _state(out)
    assert state["best_solution"]["success"] and state["algorithm"]["initialized"]
    assert state["algorithm"]["n_iter"] == 3  # pymoo counts the generation to come


def test_resume_runs_exactly_the_missing_generations(run2, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(run2.out, out)
    records = []
    # the CLI's way: the settings from run.json (bounds come back as a list), a new generation limit
    result = GeneticIOC.resume(RunFolder(out), progress=records.append, generations=3).result_
    history = json.loads((out / rf.HISTORY_FILE).read_text())
    assert len(records) == 1 and [h["update"] for h in history] == [1, 2, 3]
    assert history[:2] == run2.history
    assert result.dc_evaluations == run2.result.dc_evaluations + sum(history[2]["population_attempts"])
    assert result.updates == 3 and history[2]["fitness"] <= history[1]["fitness"]


def test_resume_refuses_a_different_run(setup, run2):
    before = (run2.out / rf.STATE_FILE).read_bytes()
    for change in ({"seed": 2}, {"population": 5}, {"bounds": (0.4, 0.6)}):
        with pytest.raises(IOCError, match="different run"):
            run_ga(setup, run2.out, GeneticIOC(generations=3, **(SMALL | change)), resume=True)
    assert (run2.out / rf.STATE_FILE).read_bytes() == before


def test_new_run_into_an_existing_folder_refused(setup, run2, tmp_path):
    with pytest.raises(IOCError, match="already holds an IOC run"):
        run_ga(setup, run2.out, GeneticIOC(generations=2, **SMALL))
    with pytest.raises(IOCError, match="no checkpoint"):
        run_ga(setup, tmp_path / "empty", GeneticIOC(generations=2, **SMALL), resume=True)


def test_workers_evaluate_a_generation_in_parallel(setup, tmp_path):
    result = run_ga(setup, tmp_path / "run", GeneticIOC(population=2, generations=1, bounds=(0.45, 0.55), workers=2))
    history = json.loads((tmp_path / "run" / rf.HISTORY_FILE).read_text())
    assert result.updates == 1 and len(history[0]["population_fitness"]) == 2
    assert result.dc_evaluations == sum(history[0]["population_attempts"])


# -- with a stand-in solver --------------------------------------------------------------------
TARGET = np.array([1.3, 0.7, 2.1, 0.4])


class FakePool:
    """Returns the reference with the job's weights; fails where ``fails(omega)``; logs warm starts."""

    guesses: ClassVar[list] = []
    fails = staticmethod(lambda omega: False)

    def __init__(self, setup, workers=2):
        self.setup = setup

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        pass

    def solve(self, jobs):
        out = []
        for _kind, omega, guess in jobs:
            FakePool.guesses.append(guess)
            bad = FakePool.fails(np.asarray(omega))
            sol = dataclasses.replace(self.setup.reference, weights=self.setup.weights(omega), success=not bad,
                                      status="Maximum_Iterations_Exceeded" if bad else "Solve_Succeeded")
            out.append((sol, 2 if bad else 1))
        return out


@pytest.fixture
def fake(monkeypatch, setup):
    def metrics(sol, reference, mass):
        w = np.array([sol.weights[n] for n in setup.tunable])
        return SimpleNamespace(fitness=float(np.sum((w - TARGET) ** 2)))

    monkeypatch.setattr(ga, "SolvePool", FakePool)
    monkeypatch.setattr(ga, "gait_metrics", metrics)
    FakePool.guesses = []
    FakePool.fails = staticmethod(lambda omega: False)
    return FakePool


def _strip(history):
    return [{k: v for k, v in h.items() if k != "wall_time_s"} for h in history]


def test_resumed_run_continues_identically(setup, fake, tmp_path):
    config = GeneticIOC(population=6, seed=3, workers=0)
    straight = run_ga(setup, tmp_path / "a", dataclasses.replace(config, generations=5))
    run_ga(setup, tmp_path / "b", dataclasses.replace(config, generations=2))
    resumed = run_ga(setup, tmp_path / "b", dataclasses.replace(config, generations=5), resume=True)
    ha, hb = (json.loads((tmp_path / d / rf.HISTORY_FILE).read_text()) for d in "ab")
    assert len(ha) == 5 and _strip(ha) == _strip(hb)
    assert straight.weights == resumed.weights and straight.dc_evaluations == resumed.dc_evaluations == 30
    fitness = [h["fitness"] for h in ha]
    assert fitness == sorted(fitness, reverse=True)  # elitist: the best never gets worse


def test_a_resume_cut_short_leaves_no_result(setup, fake, tmp_path):
    """The finished run's result.json goes when it is resumed; a resume interrupted before it ends leaves
    a checkpoint and no result, so the folder does not look finished with the earlier generations."""
    config = GeneticIOC(population=4, seed=3, workers=0)
    first = run_ga(setup, tmp_path / "run", dataclasses.replace(config, generations=2))
    assert (tmp_path / "run" / rf.RESULT_FILE).is_file()
    gait = RunFolder(tmp_path / "run").load_solution(rf.RESULT_PREDICT)  # the best individual's gait
    assert gait.weights == setup.weights([first.weights[n] for n in setup.tunable])

    def stop(record):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_ga(setup, tmp_path / "run", dataclasses.replace(config, generations=4), resume=True, progress=stop)
    assert not (tmp_path / "run" / rf.RESULT_FILE).exists() and not (tmp_path / "run" / rf.RESULT_PREDICT).exists()
    assert RunFolder(tmp_path / "run").result_gait() == tmp_path / "run" / "last" / "predict"
    assert len(json.loads((tmp_path / "run" / rf.HISTORY_FILE).read_text())) == 3
    resumed = run_ga(setup, tmp_path / "run", dataclasses.replace(config, generations=4), resume=True)
    assert resumed.updates == 4 and (tmp_path / "run" / rf.RESULT_FILE).is_file()
    assert RunFolder(tmp_path / "run").result_gait() == tmp_path / "run" / rf.RESULT_PREDICT


def test_warm_start_from_the_best_so_far(setup, fake, tmp_path):
    run_ga(setup, tmp_path / "run", GeneticIOC(population=4, generations=2, workers=0))
    state = _state(tmp_path / "run")
    first, second = fake.guesses[:4], fake.guesses[4:]
    assert all(g is None for g in first)  # the reference, through the solve pool's fallback
    h1 = json.loads((tmp_path / "run" / rf.HISTORY_FILE).read_text())[0]
    best1 = next(w for w, f in zip(h1["population_weights"], h1["population_fitness"]) if f == h1["fitness"])
    assert all(g is not None and g.weights == setup.weights(best1) for g in second)
    assert state["best_solution"]["weights"] == setup.weights(list(state["best_weights"].values()))


def test_failed_predicts_get_the_penalty(setup, fake, tmp_path):
    fake.fails = staticmethod(lambda omega: omega[0] > 2.0)
    result = run_ga(setup, tmp_path / "run", GeneticIOC(population=8, generations=3, workers=0, penalty=500.0))
    history = json.loads((tmp_path / "run" / rf.HISTORY_FILE).read_text())
    assert sum(h["failed"] for h in history) > 0
    for h in history:
        for w, f, n in zip(h["population_weights"], h["population_fitness"], h["population_attempts"]):
            assert (f == 500.0) == (w[0] > 2.0) and n == (2 if w[0] > 2.0 else 1)
        assert [f["weights"][setup.tunable[0]] > 2.0 for f in h["failures"]] == [True] * h["failed"]
    assert result.weights[setup.tunable[0]] <= 2.0
    assert result.dc_evaluations == sum(sum(h["population_attempts"]) for h in history)


def test_all_predicts_failing_stops_the_run(setup, fake, tmp_path):
    fake.fails = staticmethod(lambda omega: True)
    with pytest.raises(IOCError, match="every predict of generation 1 failed"):
        run_ga(setup, tmp_path / "run", GeneticIOC(population=4, generations=3, workers=0))
    assert RunFolder(tmp_path / "run").updates_done() == 1


@pytest.mark.parametrize("bad", [dict(population=1), dict(generations=0), dict(workers=-1), dict(bounds=(2.0, 1.0)),
                                 dict(bounds=(-1.0, 1.0)), dict(bounds=(0.0, float("inf"))), dict(seed=-1),
                                 dict(seed=1.5), dict(crossover_prob=1.5), dict(mutation_eta=0.0),
                                 dict(penalty=float("nan"))])
def test_config_nonsense_refused(bad):
    with pytest.raises(IOCError):
        GeneticIOC(**bad).validate()


def test_config_from_json_matches():
    config = GeneticIOC(bounds=(0.0, 4.0))
    again = GeneticIOC(**json.loads(json.dumps(dataclasses.asdict(config)))).validate()
    assert again == config and again.bounds == (0.0, 4.0)
