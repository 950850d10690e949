"""Errors the command line reports as one line and exit code 2 (bad input) or 1 (design failed)."""


class InputError(Exception):
    """Bad user input: a file, field or value. ``where`` names the file or field."""

    def __init__(self, where: str, problem: str):
        super().__init__(f"{where}: {problem}")
        self.where = where
        self.problem = problem


class DesignFailure(Exception):
    """The method ran but produced no usable design (infeasible, solver failure, assumption fails)."""
