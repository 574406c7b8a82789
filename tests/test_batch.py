"""Batches on Ray: plan parsing, exactly-once results, a killed worker resuming, the batch analysis.

The jobs are :mod:`batch_fake_job` (this folder): checkpointed 0.2 s steps, no optimisation. One
local Ray instance with 2 CPUs serves the whole module.
"""
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from gaitioc.analysis import batch as analysis
from gaitioc.batch import Job, connect_ray, load_plan, load_results, run_batch
from gaitioc.batch.runner import claim_result, run_attempt
from gaitioc.errors import DataError, GaitiocError
from gaitioc.reports import batch as batch_report
from gaitioc.units import dimensionless_speed, dimensionless_stride_time

ray = pytest.importorskip("ray")

JOB_FN = "batch_fake_job:run"
TESTS = str(Path(__file__).resolve().parent)


@pytest.fixture(scope="module")
def ray_local():
    started = connect_ray(None, workers=2)
    yield
    if started:
        ray.shutdown()


def lines(path: Path) -> list[str]:
    return path.read_text().split() if path.exists() else []


def starts(folder: Path) -> list[tuple[int, int]]:
    """(pid, steps already done) of each start of the fake job in ``folder``."""
    return [tuple(int(v) for v in line.split()) for line in (folder / "starts.log").read_text().splitlines()]


def write_data(root: Path, subjects=("S1", "S2", "S3", "S4"), conditions=("slow", "fast")) -> Path:
    """Empty data files and a PLAN.toml with one trial per subject and condition."""
    plan = ["[defaults]", 'preset = "gait11dof18musc"', "max_updates = 3", 'init = "1,1,1,1"', ""]
    for i, s in enumerate(subjects):
        (root / s).mkdir(parents=True, exist_ok=True)
        plan += ["[[subject]]", f'name = "{s}"', f"mass = {60 + 5 * i}", "height = 1.7",
                 f"leg_length = {0.85 + 0.02 * i}", ""]
        for j, c in enumerate(conditions):
            for ext in ("trc", "mot"):
                (root / s / f"{c}.{ext}").write_text("x\n")
            plan += ["[[subject.trial]]", f'name = "{c}"', f'trc = "{s}/{c}.trc"', f'grf = "{s}/{c}.mot"',
                     f"speed = {1.0 + 0.3 * j}", f"stride_time = {1.1 - 0.1 * j}",
                     f'stride_group = "{"normal" if j == 0 else "longer"}"', ""]
    path = root / "PLAN.toml"
    path.write_text("\n".join(plan))
    return path


def fake_jobs(n: int, steps: int, **extra) -> list[Job]:
    return [Job(f"P{i}/c", f"P{i}", "c", {"subject": f"P{i}", "condition": "c", "steps": steps,
                                            "speed": 1.0 + 0.1 * i, **extra}) for i in range(n)]


# -- Ray batches -------------------------------------------------------------------------------
def test_plan_of_eight_jobs_runs_each_exactly_once_and_reruns_nothing(ray_local, tmp_path):
    plan = write_data(tmp_path / "data")
    out = tmp_path / "batch"
    events = []
    result = run_batch(plan, out, job_fn=JOB_FN, workers=2, progress=events.append)
    assert result.ok and len(result.results) == 8 and not result.skipped
    for job in load_plan(plan):
        folder = out / "jobs" / job.id
        assert lines(folder / "steps.log") == ["0", "1", "2"]
        assert [done for _, done in starts(folder)] == [0]
        record = json.loads((folder / "result.json").read_text())
        assert record["id"] == job.id and record["mass"] == job.params["mass"]
        assert record["weights"]["torso"] == pytest.approx(0.5 + 0.2 * job.params["speed"])
    assert sorted(e["id"] for e in events if e["status"] == "done") == sorted(result.results)
    doc = json.loads((out / "batch.json").read_text())
    assert {j["status"] for j in doc["jobs"].values()} == {"done"}
    assert all(j["attempts"] == 1 for j in doc["jobs"].values())
    assert "[[subject.trial]]" in doc["plan"]["text"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["done"] == 8 and summary["failed"] == 0 and len(summary["results"]) == 8

    before = {p: p.read_text() for p in out.glob("jobs/*/*/steps.log")}
    again = run_batch(plan, out, job_fn=JOB_FN, workers=2)
    assert again.ran == [] and len(again.skipped) == 8 and again.ok
    assert {p: p.read_text() for p in out.glob("jobs/*/*/steps.log")} == before
    assert load_results(out) == result.rows

    changed = plan.read_text().replace("max_updates = 3", "max_updates = 4")
    (tmp_path / "data" / "PLAN2.toml").write_text(changed)
    with pytest.raises(GaitiocError, match="different batch") as err:
        run_batch(tmp_path / "data" / "PLAN2.toml", out, job_fn=JOB_FN)
    assert "\n" not in str(err.value)


def test_killed_worker_is_retried_and_resumes_from_its_checkpoint(ray_local, tmp_path):
    # the kill lands in the 0.5 s sleep after a checkpoint, so no step is half done (the killer polls every 0.02 s)
    jobs = fake_jobs(4, steps=6, delay=0.5)
    out = tmp_path / "batch"
    target = out / "jobs" / jobs[0].id
    killed = []

    def kill_when_two_steps_done():
        deadline = time.time() + 120  # generous: Ray starts slowly on a loaded machine
        while time.time() < deadline:
            try:
                done = json.loads((target / "counter.json").read_text())["done"]
                pid = int((target / "pid").read_text())
            except (FileNotFoundError, ValueError, json.JSONDecodeError):
                done = 0
            if done >= 2:
                os.kill(pid, signal.SIGKILL)
                killed.append((pid, done))
                return
            time.sleep(0.02)

    killer = threading.Thread(target=kill_when_two_steps_done)
    killer.start()
    result = run_batch(jobs, out, job_fn=JOB_FN, workers=2)
    killer.join()
    assert killed, "the target job never got to step 2"
    assert result.ok and sorted(result.results) == sorted(j.id for j in jobs)
    (pid1, done1), (pid2, done2) = starts(target)
    assert (pid1, done1) == (killed[0][0], 0) and pid2 != pid1
    assert done2 >= 2  # resumed from the checkpoint, not from step 0
    assert lines(target / "steps.log") == [str(i) for i in range(6)]  # every step executed once
    assert json.loads((out / "batch.json").read_text())["jobs"][jobs[0].id]["attempts"] == 2
    for job in jobs[1:]:
        assert lines(out / "jobs" / job.id / "steps.log") == [str(i) for i in range(6)]


def test_gaitioc_error_fails_the_job_without_retry(ray_local, tmp_path):
    jobs = fake_jobs(2, steps=1)
    bad = Job(jobs[1].id, jobs[1].subject, jobs[1].condition, {**jobs[1].params, "fail": "bad reference: no GRF"})
    out = tmp_path / "batch"
    result = run_batch([jobs[0], bad], out, job_fn=JOB_FN, workers=2)
    assert not result.ok and result.errors == {bad.id: "bad reference: no GRF"}
    assert result.status == {jobs[0].id: "done", bad.id: "failed"}
    assert len(starts(out / "jobs" / bad.id)) == 1
    doc = json.loads((out / "batch.json").read_text())
    assert doc["jobs"][bad.id] == {"status": "failed", "error": "bad reference: no GRF", "attempts": 1}
    assert json.loads((out / "summary.json").read_text())["failed_jobs"] == {bad.id: "bad reference: no GRF"}
    again = run_batch([jobs[0], bad], out, job_fn=JOB_FN, workers=2)
    assert again.ran == [bad.id] and again.skipped == [jobs[0].id]


# -- exactly once without Ray ------------------------------------------------------------------
def test_attempt_on_a_done_folder_does_not_run_and_first_result_wins(tmp_path):
    job = fake_jobs(1, steps=1, delay=0.0)[0]
    folder = tmp_path / "jobs" / job.id
    first = run_attempt(JOB_FN, TESTS, job.params, str(folder), "t1")
    second = run_attempt(JOB_FN, TESTS, job.params, str(folder), "t2")
    assert first["fresh"] and not second["fresh"] and second["result"] == first["result"]
    assert len(starts(folder)) == 1  # the function ran once
    assert not claim_result(folder, {"id": "late"})
    assert json.loads((folder / "result.json").read_text()) == first["result"]
    assert not list(folder.glob(".result.json.*"))


def test_bad_job_function_is_a_one_line_error(tmp_path):
    with pytest.raises(GaitiocError, match="module:function"):
        run_batch(fake_jobs(1, 1), tmp_path, job_fn="nocolon")
    with pytest.raises(GaitiocError, match="cannot import") as err:
        run_batch(fake_jobs(1, 1), tmp_path, job_fn="no_such_module_xyz:run")
    assert "\n" not in str(err.value)
    with pytest.raises(GaitiocError, match="has no function"):
        run_batch(fake_jobs(1, 1), tmp_path, job_fn="batch_fake_job:nope")


def test_unreachable_cluster_address_fails_fast():
    import socket

    from gaitioc.batch import runner

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    start = time.perf_counter()
    with pytest.raises(GaitiocError, match="cannot reach the Ray cluster"):
        runner._check_reachable(f"127.0.0.1:{port}")
    assert time.perf_counter() - start < 6


# -- plan parsing ------------------------------------------------------------------------------
def test_plan_resolves_paths_and_layers_parameters(tmp_path):
    (tmp_path / "d").mkdir()
    for name in ("a.trc", "a.mot", "static.trc", "b.mot", "b.sto"):
        (tmp_path / "d" / name).write_text("x\n")
    (tmp_path / "ref").mkdir()
    (tmp_path / "PLAN.toml").write_text("""
[defaults]
nodes = 15
max_updates = 100
tunable = "torso, com_acc"
workers = 0
refit_paths = false

[[subject]]
name = "S1"
mass = 70
height = 1.8
leg_length = 0.9
static = "d/static.trc"
max_updates = 50

[[subject.condition]]
name = "v1"
trc = "d/a.trc"
grf = "d/a.mot"
nodes = 20

[[subject.condition]]
name = "v2"
trc = "d/a.trc"
coordinates = "d/b.sto"
grf = "d/b.mot"
stride_group = "longer"

[[subject]]
name = "S2"
mass = 60.5
height = 1.6
leg_length = 0.8

[[subject.trial]]
name = "v1"
reference = "ref"
speed = 1.2
init = [1, 2]
""")
    jobs = load_plan(tmp_path / "PLAN.toml")
    assert [j.id for j in jobs] == ["S1/v1", "S1/v2", "S2/v1"]
    a, b, c = (j.params for j in jobs)
    assert a["trc"] == str((tmp_path / "d" / "a.trc").resolve()) and a["static"].endswith("static.trc")
    assert (a["nodes"], a["max_updates"], b["nodes"], c["max_updates"]) == (20, 50, 15, 100)
    assert a["tunable"] == ["torso", "com_acc"] and a["mass"] == 70.0 and isinstance(a["mass"], float)
    assert (a["stride_group"], b["stride_group"]) == ("normal", "longer")
    assert c["reference"] == str((tmp_path / "ref").resolve()) and c["init"] == [1.0, 2.0]
    assert "speed" not in a and c["speed"] == 1.2
    assert (c["workers"], c["refit_paths"]) == (0, False)


SUBJECT = '[[subject]]\nname = "S1"\nmass = 70\nheight = 1.8\nleg_length = 0.9\n'
TRIAL = '[[subject.trial]]\nname = "v1"\ntrc = "a.trc"\ngrf = "a.mot"\n'


@pytest.mark.parametrize("text, message", [
    (SUBJECT + TRIAL.replace("a.trc", "missing.trc"), "file not found"),
    (SUBJECT + TRIAL + TRIAL, "duplicate job id 'S1/v1'"),
    (SUBJECT + TRIAL + "sped = 1.2\n", "unknown key 'sped' (did you mean 'speed'?)"),
    ("[defaults]\nmax_update = 3\n" + SUBJECT + TRIAL, "unknown key 'max_update'"),
    (SUBJECT + TRIAL + 'speed = "fast"\n', "'speed' must be a positive number"),
    (SUBJECT.replace("mass = 70", 'mass = "70"') + TRIAL, "'mass' must be a positive number"),
    ("[defaults]\nnodes = 15\n", "empty plan"),
    ("", "empty plan"),
    (SUBJECT, "no [[subject.trial]]"),
    (SUBJECT.replace("mass = 70\n", "") + TRIAL, "missing 'mass'"),
    (SUBJECT + TRIAL + 'stride_group = "long"\n', "must be one of normal, longer"),
    (SUBJECT + TRIAL + 'reference = "."\n', "excludes trc, grf"),
    (SUBJECT + TRIAL.replace('grf = "a.mot"\n', ""), "missing 'grf'"),
    (SUBJECT + TRIAL.replace('trc = "a.trc"\ngrf = "a.mot"', 'coordinates = "a.trc"'), "IK without markers needs them"),
    (SUBJECT.replace('"S1"', '"S 1"') + TRIAL, "not a safe folder name"),
    (SUBJECT + TRIAL + "method = 'ioc'\n", "must be one of arioc, ga"),
    (SUBJECT + TRIAL + "workers = -1\n", "'workers' must be a non-negative integer"),
    (SUBJECT + "[[subject.trial\n", "not valid TOML"),
    (SUBJECT + TRIAL + SUBJECT + TRIAL, "duplicate subject 'S1'"),
])
def test_plan_errors_are_one_line(tmp_path, text, message):
    for name in ("a.trc", "a.mot"):
        (tmp_path / name).write_text("x\n")
    (tmp_path / "PLAN.toml").write_text(text)
    with pytest.raises(GaitiocError) as err:
        load_plan(tmp_path / "PLAN.toml")
    assert message in str(err.value) and "\n" not in str(err.value)


def test_plan_trial_of_ik_and_grf_without_markers(tmp_path):
    for name in ("a.mot", "a_ik.mot", "a.xml"):
        (tmp_path / name).write_text("x\n")
    trial = '[[subject.trial]]\nname = "v1"\ncoordinates = "a_ik.mot"\ngrf = "a.mot"\nexternal_loads = "a.xml"\n'
    (tmp_path / "PLAN.toml").write_text(SUBJECT + trial)
    (job,) = load_plan(tmp_path / "PLAN.toml")
    assert "trc" not in job.params and job.params["external_loads"] == str(tmp_path / "a.xml")


def test_missing_plan_file(tmp_path):
    with pytest.raises(GaitiocError, match="plan file not found"):
        load_plan(tmp_path / "nope.toml")


# -- analysis ----------------------------------------------------------------------------------
COEF = {"torso": (0.2, 0.9, 0.1), "com_acc": (2.0, -1.5, 0.3), "slide": (0.5, 0.2, -0.05)}


def synthetic_rows(noise: float = 0.0, seed: int = 0) -> list[dict]:
    """5 subjects x 8 conditions (4 speeds x normal/longer strides), weights linear in v̂, t̂_s."""
    rng = np.random.default_rng(seed)
    rows = []
    for s in range(5):
        mass, leg = 55.0 + 6 * s, 0.82 + 0.03 * s
        for k, speed in enumerate((0.8, 1.0, 1.2, 1.4)):
            for group, extra in (("normal", 0.0), ("longer", 0.15)):
                stride = 1.25 - 0.2 * (speed - 0.8) + extra + 0.01 * s
                v, t = dimensionless_speed(speed, leg), dimensionless_stride_time(stride, leg)
                weights = {n: a + b * v + c * t + noise * rng.standard_normal() for n, (a, b, c) in COEF.items()}
                rows.append({"id": f"S{s + 1}/v{k + 1}_{group}", "subject": f"S{s + 1}",
                             "condition": f"v{k + 1}_{group}", "stride_group": group, "mass": mass,
                             "leg_length": leg, "speed": speed, "stride_time": stride, "weights": weights,
                             "rmse": {"hip": 0.05, "knee": 0.08}, "dc_evaluations": 100, "wall_time_s": 60.0})
    return rows


def test_correlations_match_scipy():
    rows = synthetic_rows(noise=0.3)
    corr = analysis.task_correlations(rows)
    assert corr.variables == ["M", "v_hat", "t_hat_s", "torso", "com_acc", "slide"] and corr.n == 40
    columns = {"M": [r["mass"] for r in rows],
               "v_hat": [dimensionless_speed(r["speed"], r["leg_length"]) for r in rows],
               "t_hat_s": [dimensionless_stride_time(r["stride_time"], r["leg_length"]) for r in rows],
               **{n: [r["weights"][n] for r in rows] for n in COEF}}
    data = np.column_stack([columns[v] for v in corr.variables])
    np.testing.assert_allclose(corr.r, np.corrcoef(data, rowvar=False), atol=1e-12)
    for i, a in enumerate(corr.variables):
        for j, b in enumerate(corr.variables):
            if i != j:
                ref = stats.pearsonr(columns[a], columns[b])
                assert corr.r[i, j] == pytest.approx(ref.statistic, abs=1e-12)
                assert corr.p[i, j] == pytest.approx(ref.pvalue, rel=1e-6, abs=1e-300)
    longer = analysis.task_correlations(rows, group="longer")
    chosen = [r for r in rows if r["stride_group"] == "longer"]
    assert longer.n == 20
    assert longer.value("M", "torso") == pytest.approx(stats.pearsonr([r["mass"] for r in chosen],
                                                                      [r["weights"]["torso"] for r in chosen])[0])
    assert "n = 20" in longer.table().text()
    with pytest.raises(DataError, match="at least 3"):
        analysis.task_correlations(rows[:2])


def test_fit_recovers_linear_coefficients_and_clips():
    rows = synthetic_rows()
    fit = analysis.fit_weights_vs_task(rows)
    for name, coef in COEF.items():
        np.testing.assert_allclose(fit.coefficients_[name], coef, atol=1e-9)
        assert fit.rms_residual_[name] < 1e-9
    assert fit.evaluate(10.0, 0.0)["com_acc"] == 0.0  # 2 - 15 < 0: clipped
    grid = fit.predict(np.array([[0.3, 3.5], [0.4, 3.6]]))[:, fit.names_.index("torso")]
    np.testing.assert_allclose(grid, 0.2 + 0.9 * np.array([0.3, 0.4]) + 0.1 * np.array([3.5, 3.6]))


def test_leave_one_condition_out_on_linear_data_has_no_error():
    loco = analysis.leave_one_condition_out(synthetic_rows())
    assert len(loco["conditions"]) == 8 and len(loco["predictions"]) == 40
    assert all(e < 1e-9 for e in loco["mean_abs_error"].values())
    noisy = analysis.leave_one_condition_out(synthetic_rows(noise=0.2))
    assert all(0.01 < e < 1.0 for e in noisy["mean_abs_error"].values())


def test_summary_table_figure_and_report(tmp_path):
    rows = synthetic_rows(noise=0.1)[::-1]
    table = analysis.summary_table(rows)
    assert [r[:2] for r in table.rows[:2]] == [["S1", "v1_longer"], ["S1", "v1_normal"]]
    assert "w_torso" in table.columns and "rmse_knee" in table.columns
    assert len(table.csv().splitlines()) == 41 and "S5" in table.text()
    png = batch_report.weight_vs_speed_figure(rows, tmp_path / "fig.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    report = batch_report.write_batch_report(tmp_path / "report", rows)
    for name in analysis.REPORT_FILES:
        assert (tmp_path / "report" / name).stat().st_size > 0
    correlations = json.loads((tmp_path / "report" / "correlations.json").read_text())
    assert set(correlations) == {"all", "normal", "longer"} and correlations["normal"]["n"] == 20
    fit = json.loads((tmp_path / "report" / "task_fit.json").read_text())
    assert set(fit["fit"]["coefficients"]) == set(COEF)
    assert "Not computed" not in report.read_text() and "Pearson correlations" in report.read_text()
    nested = [{**r, "metrics": {"rmse": r.pop("rmse")}} for r in (dict(r) for r in rows)]
    assert analysis.summary_table(nested).csv() == table.csv()
    few = batch_report.write_batch_report(tmp_path / "few", rows[:2])
    assert "Not computed" in few.read_text()


_DRIVER = """
import sys
from pathlib import Path
sys.path.insert(0, {tests!r})
from gaitioc import signals
from gaitioc.batch import Job, run_batch
signals.install()
jobs = [Job("P0/c", "P0", "c", {{"subject": "P0", "condition": "c", "steps": 200, "delay": 0.5}})]
try:
    run_batch(jobs, Path({out!r}), job_fn="batch_fake_job:run", workers=1)
except signals.Interrupted as exc:
    print(exc, file=sys.stderr)
    sys.exit(exc.exit_code)
"""


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_to_a_running_batch_ends_it_and_its_workers(tmp_path, sig, code):
    """SIGINT/SIGTERM to a batch driver (the handler the CLI installs): exit 128 + signal, the job's
    worker process gone, the job not recorded as done. (Without the runner's handling Ray turned
    SIGINT into a SystemError and SIGTERM into exit 1.)"""
    out = tmp_path / "batch"
    proc = subprocess.Popen([sys.executable, "-c", _DRIVER.format(tests=TESTS, out=str(out))], start_new_session=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    folder = out / "jobs" / "P0" / "c"
    t0 = time.monotonic()
    while not (folder / "steps.log").exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() - t0 < 180, "the job never started"
        time.sleep(0.2)
    worker = int((folder / "pid").read_text())
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == code, err
    t0 = time.monotonic()
    while time.monotonic() - t0 < 30:
        try:
            os.kill(worker, 0)
        except ProcessLookupError:
            break
        time.sleep(0.5)
    else:
        pytest.fail(f"the job's worker {worker} outlived the interrupted batch")
    assert json.loads((out / "batch.json").read_text())["jobs"]["P0/c"]["status"] != "done"
    assert not (folder / "result.json").exists()
