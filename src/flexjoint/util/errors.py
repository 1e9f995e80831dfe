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
        super().__init__(_one_line(f"{field}: {problem}" if field else problem))


def _one_line(text: str) -> str:
    """``text`` with line breaks and other unprintable characters written as escapes: a key or a
    value the user gave may hold them."""
    return "".join(ch if ch.isprintable() else repr(ch)[1:-1] for ch in text)
