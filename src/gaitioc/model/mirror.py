"""Left/right mirroring: one function for symmetry constraints, full-cycle rebuild and data.

In the sagittal plane, mirroring a half gait cycle swaps every ``*_r`` name with its ``*_l``
counterpart (coordinates, speeds, activations, muscles, feet); side-free quantities (pelvis tilt and
height, lumbar) are kept. ``pelvis_tx`` is kept too: the symmetry constraint excludes it and the
full-cycle rebuild shifts it by the distance walked.
"""
from __future__ import annotations

from typing import Sequence


def mirror_name(name: str) -> str:
    """The name of the other side's counterpart (``hip_flexion_r`` ↔ ``hip_flexion_l``)."""
    if name.endswith("_r"):
        return name[:-2] + "_l"
    if name.endswith("_l"):
        return name[:-2] + "_r"
    return name


def mirror_permutation(names: Sequence[str]) -> list[int]:
    """Indices p such that ``mirrored[i] = values[p[i]]`` for a vector ordered like ``names``."""
    index = {n: i for i, n in enumerate(names)}
    missing = [n for n in names if mirror_name(n) not in index]
    if missing:
        raise ValueError(f"no mirror counterpart for {missing}")
    return [index[mirror_name(n)] for n in names]
