"""The project's preset models (its own files: numbers from publications, cited inside)."""
from __future__ import annotations

from importlib import resources

from gaitioc.errors import ModelError
from gaitioc.model.description import ModelDescription

NAMES = ("gait9dof18musc", "gait11dof18musc", "gait12dof18musc")


def load_preset(name: str) -> ModelDescription:
    """Load a preset by name; raise ModelError for an unknown one."""
    if name not in NAMES:
        raise ModelError(f"unknown preset '{name}' (choose from {', '.join(NAMES)})")
    with resources.as_file(resources.files(__package__) / f"{name}.json") as path:
        return ModelDescription.load(path)
