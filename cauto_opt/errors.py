"""Exceptions raised by cauto_opt.

Every error caused by user input names the field, the offending value and what is allowed, so the
CLI can print it verbatim and exit with status 2.
"""

from __future__ import annotations

from typing import Any

__all__ = ["CautoOptError", "CompileError", "InputError"]


class CautoOptError(Exception):
    """Base class of every error raised on purpose by cauto_opt."""


class CompileError(CautoOptError):
    """Generated C code could not be built: no C compiler, the compiler failed, timed out, or the
    library did not load (see :mod:`cauto_opt.model.compile_cache`).

    Parameters
    ----------
    reason : str
        What went wrong, with the tail of the compiler's output when there is one.
    command : tuple of str, optional
        The compiler command that was run.
    """

    def __init__(self, reason: str, command: tuple[str, ...] | None = None) -> None:
        self.reason = reason
        self.command = command
        super().__init__(reason)


class InputError(CautoOptError, ValueError):
    """A user-supplied value is invalid.

    Parameters
    ----------
    field : str
        Name of the offending key, option or argument.
    value : Any
        The value that was given.
    allowed : str
        Human-readable description of what is allowed.
    source : str, optional
        Where the value came from (a file name, a CLI option).
    """

    def __init__(self, field: str, value: Any, allowed: str, source: str | None = None) -> None:
        self.field = field
        self.value = value
        self.allowed = allowed
        self.source = source
        where = f"{source}: " if source else ""
        super().__init__(f"{where}{field} = {value!r} is invalid; allowed: {allowed}")
