"""Batches of IOC problems (subjects x conditions) from a PLAN.toml, run as Ray tasks exactly once.

:mod:`gaitioc.batch.plan` reads the plan into :class:`Job` s; :mod:`gaitioc.batch.runner` runs
them (:func:`run_batch`); :mod:`gaitioc.analysis.batch` turns the results into the thesis's
tables, correlations and figure. Ray is imported only when a batch actually runs.
"""
from gaitioc.batch.plan import PARAMETERS, Job, load_plan, parse_plan, plan_fingerprint, validate_jobs
from gaitioc.batch.runner import DEFAULT_JOB_FN, BatchResult, connect_ray, job_folder, load_results, run_batch

__all__ = ["Job", "PARAMETERS", "load_plan", "parse_plan", "plan_fingerprint", "validate_jobs",
           "BatchResult", "run_batch", "load_results", "job_folder", "connect_ray", "DEFAULT_JOB_FN"]
