"""Errors a user can cause. The CLI prints their message on one line and exits with code 2."""


class GaitiocError(Exception):
    """A problem with the user's input (file, option, model) — reported without a traceback."""


class ModelError(GaitiocError):
    """A model description that is malformed or physically impossible."""


class DataError(GaitiocError):
    """A data file that is malformed, incomplete or in the wrong units."""


class WorkerError(GaitiocError):
    """The OpenSim worker process failed."""
