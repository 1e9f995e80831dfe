"""Errors a user can act on, each with its own CLI exit code."""

from __future__ import annotations

EXIT_INPUT = 2
EXIT_DIVERGED = 3


class FlexjointError(Exception):
    """Base class of every error flexjoint raises on purpose."""

    exit_code = 1


class InputError(FlexjointError, ValueError):
    """Bad user input: a scenario, an override, a model parameter or a step size.

    The message is one line that names the field and says what would be valid.
    """

    exit_code = EXIT_INPUT

    def __init__(self, field: str, problem: str):
        self.field = field
        self.problem = problem
        super().__init__(f"{field}: {problem}" if field else problem)
