"""A batch plan: the IOC problems of several subjects and conditions, read from ``PLAN.toml``.

Format (TOML; paths relative to the plan file's folder)::

    [defaults]                      # any job parameter, for every job (optional)
    preset = "gait11dof18musc"
    nodes = 15
    method = "arioc"                # arioc | ga
    init = [1.0, 1.0, 1.0, 1.0]     # or "1,1,1,1"
    tunable = ["torso", "com_acc", "slide", "stability"]   # or "torso,com_acc,..."
    max_updates = 100

    [[subject]]
    name = "S1"                     # letters, digits, '.', '_', '-'
    mass = 64.9                     # kg      (required)
    height = 1.71                   # m       (required)
    leg_length = 0.87               # m, hip joint centre to floor (required)
    static = "S1/static.trc"        # optional static trial
    max_updates = 50                # a job parameter here overrides [defaults] for this subject

    [[subject.trial]]               # or [[subject.condition]] (not both in one subject)
    name = "v1_normal"
    trc = "S1/v1.trc"               # markers (.trc, .c3d, .csv)
    # coordinates = "S1/v1_ik.mot"  # optional: OpenSim IK to use instead of ours; without trc, IK + grf alone
    grf = "S1/v1_grf.mot"           # required with trc or coordinates
    # external_loads = "S1/v1.xml"  # optional: OpenSim ExternalLoads naming the feet
    emg = "S1/v1_emg.sto"           # optional
    # reference = "S1/v1_ref"       # instead: a prepared reference folder (no trc/coordinates/grf/emg)
    speed = 1.2                     # m/s, optional
    stride_time = 1.1               # s, optional
    stride_group = "normal"         # normal (default) | longer  (Tables 4.7 / 4.8)
    nodes = 20                      # a job parameter here overrides the subject's and [defaults]

Job parameters (:data:`PARAMETERS`): preset, description (a model description JSON), nodes,
scheme, init, tunable, method, max_updates, learning_rate, momentum, population, workers (inner
solve processes per job; 0 = in the job's process), seed, report, refit_paths, strength. Add an entry there
when a job function needs a new one: an unknown key anywhere is an error, so typos do not pass
silently.

Each trial becomes one :class:`Job` with id ``{subject}/{condition}`` (also its folder under the
batch's ``jobs/``) and a flat ``params`` dict: ``subject``, ``condition``, the subject's
anthropometry and ``static``, the trial's files (absolute paths as strings), ``speed``,
``stride_time``, ``stride_group`` and the job parameters (trial over subject over defaults; init as
a list of floats, tunable as a list of names). Keys not given are absent. Every problem — missing
file, TOML syntax, unknown key, wrong type, missing required key, duplicate job id, no jobs —
raises :class:`GaitiocError` with a one-line message naming the plan file and the place.
"""
from __future__ import annotations

import hashlib
import json
import os
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

from gaitioc.errors import GaitiocError
from gaitioc.io.files import plain_values

__all__ = ["Job", "PARAMETERS", "load_plan", "parse_plan", "validate_jobs", "plan_fingerprint"]

_SAFE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*\Z")
STRIDE_GROUPS = ("normal", "longer")


@dataclass(frozen=True)
class Job:
    """One IOC problem of a batch: ``id`` = ``{subject}/{condition}``, ``params`` for the job function."""

    id: str
    subject: str
    condition: str
    params: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"id": self.id, "subject": self.subject, "condition": self.condition, "params": self.params}

    @classmethod
    def from_dict(cls, data: Mapping) -> "Job":
        return cls(str(data["id"]), str(data["subject"]), str(data["condition"]), dict(data.get("params", {})))


@dataclass(frozen=True)
class _Where:
    """Where in the plan a value is: for messages, and the folder relative paths start from."""

    label: str
    base: Path

    def error(self, key: str, problem: str) -> GaitiocError:
        return GaitiocError(_one_line(f"{self.label}: '{key}' {problem}"))


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _kind(value: Any) -> str:
    return {bool: "boolean", int: "integer", float: "number", str: "string", list: "array",
            dict: "table"}.get(type(value), type(value).__name__)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


# -- value checks: (value, key, where) -> normalised value ------------------------------------
def _string(value, key, where):
    if not isinstance(value, str) or not value.strip():
        raise where.error(key, f"must be a non-empty string, got {_kind(value)} {value!r}")
    return value.strip()


def _name(value, key, where):
    value = _string(value, key, where)
    if not _SAFE_NAME.match(value):
        raise where.error(key, f"{value!r} is not a safe folder name (letters, digits, '.', '_', '-'; "
                               "starting with a letter or digit)")
    return value


def _positive(value, key, where):
    if not _is_number(value) or not value > 0 or value == float("inf"):
        raise where.error(key, f"must be a positive number, got {_kind(value)} {value!r}")
    return float(value)


def _fraction(value, key, where):
    if not _is_number(value) or not 0 <= value < 1:
        raise where.error(key, f"must be a number in [0, 1), got {_kind(value)} {value!r}")
    return float(value)


def _count(value, key, where):
    if not isinstance(value, int) or isinstance(value, bool) or value < 1:
        raise where.error(key, f"must be a positive integer, got {_kind(value)} {value!r}")
    return value


def _non_negative(value, key, where):
    if not isinstance(value, int) or isinstance(value, bool) or value < 0:
        raise where.error(key, f"must be a non-negative integer, got {_kind(value)} {value!r}")
    return value


def _integer(value, key, where):
    if not isinstance(value, int) or isinstance(value, bool):
        raise where.error(key, f"must be an integer, got {_kind(value)} {value!r}")
    return value


def _boolean(value, key, where):
    if not isinstance(value, bool):
        raise where.error(key, f"must be true or false, got {_kind(value)} {value!r}")
    return value


def _choice(*options: str) -> Callable:
    def check(value, key, where):
        if value not in options:
            raise where.error(key, f"must be one of {', '.join(options)}, got {value!r}")
        return value
    return check


def _items(value, key, where) -> list:
    if isinstance(value, str):
        return [v.strip() for v in value.split(",") if v.strip()]
    if isinstance(value, list):
        return value
    raise where.error(key, f"must be an array or a comma-separated string, got {_kind(value)} {value!r}")


def _numbers(value, key, where):
    items = _items(value, key, where)
    try:
        out = [float(v) for v in items if not isinstance(v, bool)]
    except (TypeError, ValueError):
        raise where.error(key, f"must be numbers, got {value!r}") from None
    if not out or len(out) != len(items) or any(not 0 <= v < float("inf") for v in out):
        raise where.error(key, f"must be non-negative finite numbers, got {value!r}")
    return out


def _names(value, key, where):
    items = _items(value, key, where)
    if not items or not all(isinstance(v, str) and v.strip() for v in items):
        raise where.error(key, f"must be non-empty names, got {value!r}")
    return [v.strip() for v in items]


def _path(value, key, where, folder: bool) -> str:
    text = _string(value, key, where)
    path = Path(text).expanduser()
    path = (path if path.is_absolute() else where.base / path).resolve()
    ok = path.is_dir() if folder else path.is_file()
    if not ok:
        what = "folder" if folder else "file"
        found = " (it is a file)" if folder and path.exists() else " (it is a folder)" if path.is_dir() else ""
        raise where.error(key, f"{what} not found: {path}{found}")
    return str(path)


def _file(value, key, where):
    return _path(value, key, where, folder=False)


def _folder(value, key, where):
    return _path(value, key, where, folder=True)


#: Job parameters allowed in [defaults], a subject or a trial, with their check.
PARAMETERS: dict[str, Callable] = {
    "preset": _string, "description": _file, "nodes": _count,
    "scheme": _choice("trapezoidal", "hermite-simpson"), "init": _numbers, "tunable": _names,
    "method": _choice("arioc", "ga"), "max_updates": _count, "learning_rate": _positive,
    "momentum": _fraction, "population": _count, "workers": _non_negative, "seed": _integer, "report": _boolean,
    "refit_paths": _boolean, "strength": _choice("handsfield", "preset"),
}
SUBJECT_KEYS: dict[str, Callable] = {"name": _name, "mass": _positive, "height": _positive,
                                     "leg_length": _positive, "static": _file}
TRIAL_KEYS: dict[str, Callable] = {"name": _name, "trc": _file, "coordinates": _file, "grf": _file,
                                   "emg": _file, "reference": _folder, "external_loads": _file, "speed": _positive,
                                   "stride_time": _positive, "stride_group": _choice(*STRIDE_GROUPS)}
_SUBJECT_REQUIRED = ("name", "mass", "height", "leg_length")
_TRIAL_LISTS = ("trial", "condition")


def _table(value, label: str) -> dict:
    if not isinstance(value, dict):
        raise GaitiocError(_one_line(f"{label} must be a table, got {_kind(value)}"))
    return value


def _check_keys(table: Mapping, allowed: Iterable[str], where: _Where) -> None:
    allowed = set(allowed)
    for key in table:
        if key not in allowed:
            near = min(allowed, key=lambda k: (_distance(k, key), -len(os.path.commonprefix([k, key])), k))
            hint = f" (did you mean '{near}'?)" if _distance(near, key) <= 2 else ""
            raise GaitiocError(_one_line(f"{where.label}: unknown key '{key}'{hint}; "
                                         f"allowed: {', '.join(sorted(allowed))}"))


def _distance(a: str, b: str) -> int:
    """Levenshtein distance, for the 'did you mean' hint."""
    row = list(range(len(b) + 1))
    for i, ca in enumerate(a, 1):
        prev, row[0] = row[0], i
        for j, cb in enumerate(b, 1):
            prev, row[j] = row[j], min(row[j] + 1, row[j - 1] + 1, prev + (ca != cb))
    return row[-1]


def _checked(table: Mapping, checks: Mapping[str, Callable], where: _Where) -> dict:
    return {key: checks[key](value, key, where) for key, value in table.items() if key in checks}


def _trial_params(trial: dict, where: _Where) -> dict:
    _check_keys(trial, [*TRIAL_KEYS, *PARAMETERS], where)
    if "name" not in trial:
        raise GaitiocError(f"{where.label}: missing 'name'")
    values = _checked(trial, {**TRIAL_KEYS, **PARAMETERS}, where)
    if "reference" in values:
        extra = [k for k in ("trc", "coordinates", "grf", "emg", "external_loads") if k in values]
        if extra:
            raise where.error("reference", f"excludes {', '.join(extra)} (a prepared reference folder "
                                           "holds the data already)")
    elif "trc" not in values and "coordinates" not in values:
        raise GaitiocError(f"{where.label}: no data: give trc (markers) or coordinates (OpenSim IK) with grf, "
                           "or reference")
    elif "grf" not in values:
        raise GaitiocError(f"{where.label}: missing 'grf' (the ground reaction forces go with "
                           f"{'trc' if 'trc' in values else 'coordinates: IK without markers needs them'})")
    values.setdefault("stride_group", "normal")
    return values


def _subject_jobs(subject: dict, index: int, defaults: dict, plan_where: _Where) -> list[Job]:
    label = f"{plan_where.label}: [[subject]] #{index + 1}"
    if isinstance(subject.get("name"), str):
        label = f"{plan_where.label}: subject '{subject['name']}'"
    where = _Where(label, plan_where.base)
    _check_keys(subject, [*SUBJECT_KEYS, *PARAMETERS, *_TRIAL_LISTS], where)
    missing = [k for k in _SUBJECT_REQUIRED if k not in subject]
    if missing:
        raise GaitiocError(f"{label}: missing {', '.join(repr(k) for k in missing)}")
    values = _checked(subject, {**SUBJECT_KEYS, **PARAMETERS}, where)
    lists = [k for k in _TRIAL_LISTS if k in subject]
    if len(lists) > 1:
        raise GaitiocError(f"{label}: use either [[subject.trial]] or [[subject.condition]], not both")
    trials = subject.get(lists[0]) if lists else None
    if not trials:
        raise GaitiocError(f"{label}: no [[subject.trial]] tables (a subject needs at least one trial)")
    if not isinstance(trials, list):
        raise GaitiocError(f"{label}: '{lists[0]}' must be an array of tables ([[subject.{lists[0]}]])")
    subject_params = {k: v for k, v in values.items() if k in PARAMETERS}
    person = {k: v for k, v in values.items() if k in SUBJECT_KEYS and k != "name"}
    jobs = []
    for j, raw in enumerate(trials):
        trial = _table(raw, f"{label}: trial #{j + 1}")
        tlabel = f"{label}, trial '{trial['name']}'" if isinstance(trial.get("name"), str) else \
            f"{label}, trial #{j + 1}"
        tvalues = _trial_params(trial, _Where(tlabel, plan_where.base))
        condition = tvalues.pop("name")
        params = {"subject": values["name"], "condition": condition, **person,
                  **{k: v for k, v in tvalues.items() if k in TRIAL_KEYS},
                  **defaults, **subject_params, **{k: v for k, v in tvalues.items() if k in PARAMETERS}}
        jobs.append(Job(f"{values['name']}/{condition}", values["name"], condition, params))
    return jobs


def parse_plan(text: str, base: Path, source: str = "PLAN.toml") -> list[Job]:
    """The jobs of a plan given as TOML ``text``; relative paths start from ``base``."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise GaitiocError(_one_line(f"{source}: not valid TOML ({exc})")) from None
    where = _Where(source, Path(base))
    _check_keys(data, ("defaults", "subject"), where)
    defaults = _table(data.get("defaults", {}), f"{source}: [defaults]")
    dwhere = _Where(f"{source}: [defaults]", Path(base))
    _check_keys(defaults, PARAMETERS, dwhere)
    defaults = _checked(defaults, PARAMETERS, dwhere)
    subjects = data.get("subject", [])
    if not isinstance(subjects, list):
        raise GaitiocError(f"{source}: 'subject' must be an array of tables ([[subject]])")
    if not subjects:
        raise GaitiocError(f"{source}: empty plan (no [[subject]] tables)")
    jobs: list[Job] = []
    seen_subjects: set[str] = set()
    for i, raw in enumerate(subjects):
        subject = _table(raw, f"{source}: [[subject]] #{i + 1}")
        new = _subject_jobs(subject, i, defaults, where)
        name = new[0].subject
        if name in seen_subjects:
            raise GaitiocError(f"{source}: duplicate subject '{name}' (put all its trials in one [[subject]])")
        seen_subjects.add(name)
        jobs.extend(new)
    validate_jobs(jobs, source)
    return jobs


def load_plan(path: Path | str) -> list[Job]:
    """The jobs of the plan file ``path`` (see the module docstring for the format)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise GaitiocError(f"{path}: plan file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise GaitiocError(_one_line(f"{path}: cannot be read ({exc})")) from None
    return parse_plan(text, path.resolve().parent, str(path))


def validate_jobs(jobs: Iterable[Job], source: str = "plan") -> list[Job]:
    """Check a job list: not empty, safe names, ids ``subject/condition``, no duplicate ids."""
    jobs = list(jobs)
    if not jobs:
        raise GaitiocError(f"{source}: empty plan (no jobs)")
    seen: set[str] = set()
    for job in jobs:
        if not isinstance(job, Job):
            raise GaitiocError(f"{source}: not a Job: {job!r}"[:200])
        for part in (job.subject, job.condition):
            if not isinstance(part, str) or not _SAFE_NAME.match(part):
                raise GaitiocError(f"{source}: job name {part!r} is not a safe folder name")
        if job.id != f"{job.subject}/{job.condition}":
            raise GaitiocError(f"{source}: job id {job.id!r} must be '{job.subject}/{job.condition}'")
        if job.id in seen:
            raise GaitiocError(f"{source}: duplicate job id '{job.id}'")
        seen.add(job.id)
    return jobs


def plan_fingerprint(jobs: Iterable[Job]) -> str:
    """A digest of the jobs (ids and parameters): a batch folder belongs to one plan."""
    canonical = json.dumps(plain_values([job.to_dict() for job in jobs]), sort_keys=True,
                           separators=(",", ":"), default=str)
    return hashlib.sha256(canonical.encode()).hexdigest()[:16]
