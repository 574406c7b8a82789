"""Building an IOC inner-loop setup from a measured reference (files or a ``gaitioc prepare`` folder).

Shared by ``gaitioc ioc`` and batch jobs: fold the full-cycle reference onto the half cycle, make it
dynamically consistent (J_t, eq. 4.11), and fix the weights that are not tuned.
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable, Optional, Sequence

from gaitioc.errors import GaitiocError
from gaitioc.ioc.inner import InnerSetup, make_consistent
from gaitioc.model.description import ModelDescription
from gaitioc.ocp.task import GaitTask


def reference_files(reference: Sequence[Path]) -> tuple[Path, Path]:
    """(coordinates, GRF) files of ``--reference``: one reference folder, or the two files."""
    reference = [Path(r) for r in reference]
    if len(reference) == 1 and reference[0].is_dir():
        from gaitioc.data.reference_folder import read_task

        read_task(reference[0])
        return reference[0] / "coordinates.sto", reference[0] / "grf.sto"
    if len(reference) != 2:
        raise GaitiocError("--reference takes a reference folder (from gaitioc prepare), or a coordinates "
                           ".sto/.mot and a GRF .sto/.mot (repeat the option)")
    for f in reference:
        if not f.is_file():
            raise GaitiocError(f"reference file not found: {f}")
    return reference[0], reference[1]


def setup_from_reference(reference: Sequence[Path], desc: ModelDescription, speed: float, stride_time: float,
                         nodes: int, tunable: Sequence[str],
                         say: Callable[[str], None] = lambda msg: None) -> InnerSetup:
    """The inner-loop setup for a measured full-cycle reference; GaitiocError when J_t fails."""
    from gaitioc.ioc.reference import fold_half_cycle
    from gaitioc.ocp.reference import Reference
    from gaitioc.ocp.solve import gait_model
    from gaitioc.ocp.terms import TERMS

    unknown = [n for n in tunable if n not in TERMS]
    if unknown:
        raise GaitiocError(f"unknown tunable term(s) {unknown} (known: {', '.join(TERMS)})")
    task = GaitTask(speed=speed, stride_time=stride_time, nodes=nodes, scheme="trapezoidal").validate()
    coords, grf = reference_files(reference)
    raw = fold_half_cycle(Reference.from_files(coords, grf), stride_time)
    model = gait_model(desc)
    say("making the reference dynamically consistent (J_t, eq. 4.11) ...")
    consistent = make_consistent(model, task, raw)
    if not consistent.success:
        raise GaitiocError(f"the reference tracking problem J_t failed ({consistent.status}); check the "
                           "reference's speed, stride time and units")
    fixed = {"effort": 1.0, "passive": 1.0}
    if model.n_actuators and "torso_effort" not in tunable:
        fixed["torso_effort"] = 1.0
    return InnerSetup(desc, task, consistent, tuple(tunable), fixed)


def reference_model(reference: Sequence[Path]) -> Optional[Path]:
    """The scaled model of a reference folder, if ``reference`` is one and has it."""
    if len(reference) == 1 and Path(reference[0]).is_dir() and (Path(reference[0]) / "model.json").is_file():
        return Path(reference[0]) / "model.json"
    return None
