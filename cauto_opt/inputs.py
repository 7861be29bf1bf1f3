"""The two rules every user input passes: the number grammar and the output-path rule.

Both raise :class:`~cauto_opt.errors.InputError` naming the field, the value and what is allowed;
they sit below every layer so that the model (design files), the study store and the CLI apply the
same rule.

**Numbers** (:func:`parse_number`): ASCII only, ``[+-]digits[.digits][(e|E)[+-]digits]`` (also
``.5`` and ``5.``), at most :data:`NUMBER_TEXT_MAX` characters. Python's ``float``/``int`` accept
much more -- digits of any script (``１２``, ``٣``), underscores (``1_0``), ``inf``/``nan``, any
length -- and turn ``1e-400`` silently into 0 and ``1e400`` into infinity; here each of those is
refused. A nonzero literal whose value is below the smallest normal double (it would be 0 or lose
its precision) and one beyond the largest double are refused too. Integers are digits only.

**Output paths** (:func:`check_output_path`): nothing is written *through* a symbolic link. See the
function for the rule and the two exemptions.
"""

from __future__ import annotations

import math
import os
import re
import sys
from pathlib import Path
from typing import Any

from cauto_opt.errors import InputError

__all__ = ["NUMBER_TEXT_MAX", "check_output_path", "number_problem", "parse_number"]

#: Longest number text accepted: a double needs 17 significant digits, a sign, a point and an exponent.
NUMBER_TEXT_MAX = 64
_FLOAT_RE = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?", re.ASCII)
_INT_RE = re.compile(r"[+-]?[0-9]+", re.ASCII)
_MANTISSA_NONZERO_RE = re.compile(r"[1-9]")
_FLOAT_TEXT = f"a number written with ASCII digits, e.g. 12, -0.5 or 1.5e-3 (at most {NUMBER_TEXT_MAX} characters)"
_INT_TEXT = f"an integer written with ASCII digits, e.g. 12 (at most {NUMBER_TEXT_MAX} characters)"


def number_problem(text: str, *, integer: bool = False) -> str | None:
    """What is wrong with the number ``text`` (see the module docstring), or None if it is one."""
    s = text.strip(" \t")
    if len(s) > NUMBER_TEXT_MAX:
        return f"{_INT_TEXT if integer else _FLOAT_TEXT}; this one has {len(s)} characters"
    if not (_INT_RE if integer else _FLOAT_RE).fullmatch(s):
        return _INT_TEXT if integer else _FLOAT_TEXT
    if integer:
        return None
    v = float(s)
    if math.isinf(v):
        return f"a number of magnitude at most {sys.float_info.max:.4g} (this one overflows to infinity)"
    mantissa = re.split(r"[eE]", s)[0]
    if abs(v) < sys.float_info.min and _MANTISSA_NONZERO_RE.search(mantissa):
        what = "underflows to 0" if v == 0.0 else "is below the smallest normal double and loses its digits"
        return f"0 or a number of magnitude at least {sys.float_info.min:.4g} (this one {what})"
    return None


def parse_number(field: str, text: Any, *, integer: bool = False) -> float | int:
    """Parse the number ``text`` by the project's grammar; raise :class:`InputError` naming ``field``.

    Returns a float (an int with ``integer=True``). ``text`` must be a string: numbers that already
    are numbers (from a JSON or TOML parser) are checked where they are parsed.
    """
    if not isinstance(text, str):
        raise InputError(field, text, _INT_TEXT if integer else _FLOAT_TEXT)
    problem = number_problem(text, integer=integer)
    if problem is not None:
        shown = text if len(text) <= 40 else f"{text[:20]}...{text[-8:]} ({len(text)} characters)"
        raise InputError(field, shown, problem)
    s = text.strip(" \t")
    return int(s) if integer else float(s)


# --------------------------------------------------------------------------------------------------
# Output paths


def _logical_cwd() -> Path:
    """The working directory as the user reached it (``$PWD`` when it names it), else the physical one."""
    physical = os.getcwd()
    pwd = os.environ.get("PWD")
    if pwd and os.path.isabs(pwd):
        try:
            if os.path.samefile(pwd, physical):
                return Path(pwd)
        except OSError:
            pass
    return Path(physical)


def _system_link(path: Path, st: os.stat_result) -> bool:
    """A link directly in the file-system root, owned by root: the system's layout (``/tmp`` ->
    ``private/tmp`` on macOS, ``/home`` -> ``usr/home``, merged ``/bin``), made by the administrator."""
    return len(path.parts) == 2 and path.parent == Path(path.anchor) and getattr(st, "st_uid", 0) == 0


def check_output_path(field: str, path: str | Path, *, owned_dir: bool = False) -> Path:
    """Refuse an output path that would write through a symbolic link; return the path.

    The rule: **no component of the path may be a symbolic link** -- neither the file or directory
    written (a link there sends the output onto whatever it points to: ``results/x/study.sqlite ->
    ~/.bashrc``), nor any folder above it (``plots/ -> /etc`` moves a ``--plot plots/a.png``
    just as well, so checking the last part only is not enough). The path is taken as written, made
    absolute against the working directory, and each existing component is looked at with
    ``lstat`` (components from the first missing one on are created by the command, so hold no
    link). Two kinds of link are exempt because the user did not name them and nobody else can
    have planted them:

    - the components of the **current working directory's own path** (the user is already there: a
      symlinked home or project folder one works in is theirs; a relative path starts below it,
      and an absolute path through it names the same place);
    - links **directly in the file-system root owned by root**: the system's layout (``/tmp`` on
      macOS, ``/home`` on FreeBSD, merged-``/usr`` systems), which only the administrator changes.

    With ``owned_dir`` the path is a directory the command writes its own files into by name
    (``map --out``, ``twin replay --out``): an entry of it that is a symbolic link is refused as
    well. The check runs before anything is written; the message names the link and its target.

    Raises
    ------
    InputError
        Naming ``field``, the path, the link found and what to do.
    """
    given = Path(path)
    cwd = _logical_cwd()
    absolute = given if given.is_absolute() else cwd / given
    cwd_parts = cwd.parts
    parts = absolute.parts
    for i in range(1, len(parts) + 1):
        if parts[:i] == cwd_parts[:i] and i <= len(cwd_parts):
            continue  # the working directory's own path
        prefix = Path(*parts[:i])
        try:
            st = os.lstat(prefix)
        except FileNotFoundError:
            break  # created by the command from here on
        except OSError:
            break  # not accessible: the write itself reports it
        if not os.path.islink(prefix) or _system_link(prefix, st):
            continue
        try:
            target = os.readlink(prefix)
        except OSError:
            target = "?"
        what = "the output itself" if i == len(parts) else f"the folder {str(prefix)!r}"
        raise InputError(
            field, str(path),
            f"a path without symbolic links ({what} is a symbolic link to {target!r}; "
            "give the real path or remove the link)",
        )  # fmt: skip
    if owned_dir and absolute.is_dir():
        try:
            entries = sorted(os.scandir(absolute), key=lambda e: e.name)
        except OSError:
            entries = []
        for entry in entries:
            if entry.is_symlink():
                raise InputError(
                    field, str(path),
                    f"a directory without symbolic links in it (the command writes its files there; "
                    f"{entry.name!r} is a link to {os.readlink(entry.path)!r}; remove it)",
                )  # fmt: skip
    return given
