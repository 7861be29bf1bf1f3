"""Entry point of ``cauto-opt``: discovers the subcommand modules ``cauto_opt/cli/cmd_*.py``.

Each module defines ``register(subparsers)``, which adds its parser and sets ``func`` to a callable
``(args) -> int``. Input errors exit with status 2 and a one-line message, never a traceback:
:class:`~cauto_opt.errors.InputError`, argparse errors, unreadable or unwritable files (``OSError``),
input nested too deeply (``RecursionError``), files that are not UTF-8, numbers too large, requests
too large for memory. Output paths, sizes and empty values are checked before any computation
(:func:`cauto_opt.cli.common.precheck_args`). Any other exception is a bug: one line, exit 1, and
a hint to rerun with ``--debug`` (which shows the traceback).
"""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import re
import sys
from collections.abc import Sequence
from typing import Any, NoReturn

from cauto_opt.errors import CautoOptError, InputError

__all__ = ["build_parser", "main"]

EXIT_USAGE = 2
EXIT_FAILURE = 1
#: Commands that may draw figures (matplotlib's mathtext is turned off for them).
_PLOTTING_COMMANDS = frozenset({"workspace", "map", "study", "trajectory", "twin", "calibrate", "experiment"})
#: Longest offending value quoted in a message.
_QUOTE_MAX = 60


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("cauto-opt")
    except PackageNotFoundError:  # a source tree that is not installed
        return "unknown (not installed)"


class _VersionAction(argparse.Action):
    """``--version``: the installed version, looked up only when asked (importlib.metadata is slow to import)."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any, option_string: str | None = None) -> None:
        print(f"cauto-opt {_version()}")
        parser.exit()


def _strict(text: str, integer: bool) -> int | float:
    from cauto_opt.inputs import number_problem

    problem = number_problem(text, integer=integer)
    if problem is not None:
        shown = text if len(text) <= 40 else f"{text[:20]}...{text[-8:]} ({len(text)} characters)"
        raise argparse.ArgumentTypeError(f"{shown!r} is invalid; allowed: {problem}")
    return int(text) if integer else float(text)


def _strict_int(text: str) -> int:
    """``type=int`` of every option: :func:`cauto_opt.inputs.number_problem` (ASCII digits, bounded length)."""
    return int(_strict(text, True))


def _strict_float(text: str) -> float:
    """``type=float`` of every option: the project's number grammar (:mod:`cauto_opt.inputs`)."""
    return float(_strict(text, False))


class CliParser(argparse.ArgumentParser):
    """argparse with one-line errors, ``--opt=--`` refused and negative numbers in comma lists.

    * An error prints ``PROG: error: MESSAGE (see PROG --help)`` on one line and exits 2.
    * ``--theta=--`` is refused (argparse 3.11 would silently turn it into an empty list).
    * ``--base-tilt-deg -5,0`` or ``--wrench -1,0,0,0,0,0`` are values, not unknown options.
    * ``type=int`` and ``type=float`` options follow the strict number grammar of
      :mod:`cauto_opt.inputs` (ASCII digits only, bounded length, no underflow to 0).
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        # a leading '-' followed by a number list: "-5", "-.5", "-5,0", "-1e-3,2"
        self._negative_number_matcher = re.compile(r"^-\.?\d[\d.eE+\-]*(,\s*[-+]?[\d.eE+\-]*)*$")
        # every ``type=int`` / ``type=float`` option parses by the project's one number grammar
        self.register("type", int, _strict_int)
        self.register("type", float, _strict_float)

    def _get_values(self, action: argparse.Action, arg_strings: list[str]) -> Any:
        if action.nargs is None and arg_strings == ["--"]:
            raise argparse.ArgumentError(action, "expected a value, got '--'")
        return super()._get_values(action, arg_strings)

    def error(self, message: str) -> NoReturn:
        message = " ".join(str(message).split())
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser with every discovered subcommand."""
    parser = CliParser(
        prog="cauto-opt",
        description="Tendon-driven compliant torso design suite: design, kinematics, statics, feasibility maps, "
        "trajectories, studies and the servo link. Every subcommand has --help with an example.",
        epilog="Example: cauto-opt fk --theta 15 --phi 0 --json",
    )
    parser.add_argument("--version", action=_VersionAction, nargs=0, help="print the version and exit")
    parser.add_argument("--debug", action="store_true", help="show the Python traceback of an unexpected error")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    import cauto_opt.cli as pkg

    names = sorted(m.name for m in pkgutil.iter_modules(pkg.__path__) if m.name.startswith("cmd_"))
    for name in names:
        importlib.import_module(f"cauto_opt.cli.{name}").register(sub)
    return parser


def _short(value: Any) -> str:
    s = str(value)
    return repr(s if len(s) <= _QUOTE_MAX else s[:_QUOTE_MAX] + "...")


def _option_of_path(args: argparse.Namespace, filename: Any) -> str | None:
    """The option whose value is (or contains) ``filename``, e.g. ``--design``."""
    if filename is None:
        return None
    target = os.fsdecode(filename) if isinstance(filename, (str, bytes)) else str(filename)
    best = None
    for dest, value in vars(args).items():
        if isinstance(value, (str, os.PathLike)) and str(value) and str(value) in target:
            best = dest if dest not in ("file", "name", "servo_csv") else dest.upper()
            if str(value) == target:
                break
    if best is None:
        return None
    return best if best.isupper() else "--" + best.replace("_", "-")


def _os_error_message(args: argparse.Namespace, e: OSError) -> str:
    option = _option_of_path(args, e.filename)
    reason = e.strerror or e.__class__.__name__
    what = f"{option} = {_short(e.filename)}" if option else f"file {_short(e.filename)}" if e.filename else "a file"
    allowed = {
        "File name too long": f"a path whose file names have at most 255 characters ({reason})",
        "Permission denied": f"a path you may read or write ({reason})",
        "No such file or directory": f"an existing file or directory ({reason})",
        "Is a directory": f"a file, not a directory ({reason})",
        "Read-only file system": f"a path on a writable file system ({reason})",
    }.get(reason, f"an accessible path ({reason})")
    return f"{what} is invalid; allowed: {allowed}"


def _error(args: argparse.Namespace, text: str) -> None:
    command = getattr(args, "command", None)
    prefix = f"cauto-opt {command}" if command else "cauto-opt"
    print(f"{prefix}: error: {' '.join(str(text).split())}", file=sys.stderr)


#: Library parameter names that differ from the ``dest`` of the option carrying them (most are equal:
#: ``speed_fraction`` is ``--speed-fraction``'s dest; a different case, ``pretension_N`` for
#: ``--pretension-n``, is matched without this table). Applied only when the command has that dest.
_DEST_OF_PARAMETER = {
    "rate_hz": "rate",
    "vertebra_count": "vertebrae",
    "damping_ratio": "mode_damping",
    "scheduler_timeout_s": "scheduler_timeout",
}
#: A field name and an optional index: ``tensions``, ``tensions[2]`` (a dotted ``study.name`` is a
#: file's key, not an option).
_FIELD_HEAD = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)(\[[^\]]*\])?", re.DOTALL)


def _options_of(parser: argparse.ArgumentParser, args: argparse.Namespace) -> dict[str, str]:
    """``dest`` -> the option as typed (``--speed-fraction``; a positional: its metavar or ``DEST``)
    of the command that ``args`` ran, from its argparse definitions (a subcommand's own options
    override its parent's)."""
    out: dict[str, str] = {}
    pending = [parser]
    while pending:
        p = pending.pop(0)
        own: dict[str, str] = {}
        for a in p._actions:
            if isinstance(a, argparse._SubParsersAction):
                chosen = getattr(args, a.dest, None) if a.dest != argparse.SUPPRESS else None
                if chosen in a.choices:
                    pending.append(a.choices[chosen])
            elif a.dest == argparse.SUPPRESS or a.dest in own:
                continue
            elif a.option_strings:
                longs = [o for o in a.option_strings if o.startswith("--")]
                own[a.dest] = (longs or a.option_strings)[0]
            else:
                own[a.dest] = a.metavar if isinstance(a.metavar, str) else a.dest.upper()
        out.update(own)
    return out


def option_of_field(field: str, options: dict[str, str]) -> str | None:
    """The option of a library field name (``speed_fraction`` -> ``--speed-fraction``, ``tensions[2]``
    -> ``--tensions[2]``), or None when the command has no option for it."""
    m = _FIELD_HEAD.fullmatch(field)
    if m is None:
        return None
    head, rest = m.group(1), m.group(2) or ""
    by_lower = {d.lower(): o for d, o in options.items()}
    for dest in (head, _DEST_OF_PARAMETER.get(head)):
        if dest is None:
            continue
        if dest in options:
            return options[dest] + rest
        if dest.lower() in by_lower:
            return by_lower[dest.lower()] + rest
    return None


def _as_option(e: InputError, args: argparse.Namespace, parser: argparse.ArgumentParser | None = None) -> InputError:
    """``e`` naming the option the user typed instead of the library's field name. A field of a
    file (``e.source`` set) or one already named as an option is left as it is."""
    if e.source is not None or e.field.startswith("-") or parser is None:
        return e
    option = option_of_field(e.field, _options_of(parser, args))
    if option is None or option == e.field:
        return e
    return InputError(option, e.value, e.allowed, e.source)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the process exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    debug = bool(getattr(args, "debug", False)) or bool(os.environ.get("CAUTO_OPT_DEBUG"))
    try:
        from cauto_opt.cli.common import precheck_args

        precheck_args(args)
        if args.command in _PLOTTING_COMMANDS:
            from cauto_opt.report.text import plain_matplotlib_text

            plain_matplotlib_text()  # user names (design, load case) in figures are shown as typed
        return int(args.func(args) or 0)
    except InputError as e:
        _error(args, str(_as_option(e, args, parser)))
        return EXIT_USAGE
    except BrokenPipeError:  # output piped into e.g. `head`
        sys.stderr.close()
        return 0
    except KeyboardInterrupt:
        print(f"cauto-opt {args.command}: interrupted", file=sys.stderr)
        return 130
    except OSError as e:
        if debug:
            raise
        _error(args, _os_error_message(args, e))
        return EXIT_USAGE
    except RecursionError:
        if debug:
            raise
        _error(args, "input is nested too deeply; allowed: JSON/TOML files with at most a few hundred nested levels")
        return EXIT_USAGE
    except UnicodeError as e:
        if debug:
            raise
        _error(args, f"input is not valid UTF-8 text ({e.__class__.__name__}); allowed: UTF-8 encoded files")
        return EXIT_USAGE
    except MemoryError:
        if debug:
            raise
        _error(args, "the request needs more memory than is available; allowed: smaller grids, files or durations")
        return EXIT_USAGE
    except CautoOptError as e:
        if debug:
            raise
        _error(args, f"{e.__class__.__name__}: {e}")
        return EXIT_FAILURE
    except Exception as e:
        if debug:
            raise
        first = (str(e).strip().splitlines() or [""])[0][:200]
        _error(args, f"unexpected {e.__class__.__name__}: {first}")
        print("hint: this is a bug or an input the checks do not cover yet; rerun with "
              f"'cauto-opt --debug {args.command} ...' for the traceback and report it", file=sys.stderr)  # fmt: skip
        return EXIT_FAILURE


if __name__ == "__main__":
    raise SystemExit(main())
