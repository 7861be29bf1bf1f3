"""Entry point of ``cauto-opt``: discovers the subcommand modules ``cauto_opt/cli/cmd_*.py``.

Each module defines ``register(subparsers)``, which adds its parser and sets ``func`` to a callable
``(args) -> int``. Input errors exit with status 2 and a one-line message, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
from collections.abc import Sequence

from cauto_opt.errors import InputError

__all__ = ["build_parser", "main"]

EXIT_USAGE = 2


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser with every discovered subcommand."""
    parser = argparse.ArgumentParser(prog="cauto-opt", description="Tendon-driven compliant torso design suite")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    import cauto_opt.cli as pkg

    names = sorted(m.name for m in pkgutil.iter_modules(pkg.__path__) if m.name.startswith("cmd_"))
    for name in names:
        importlib.import_module(f"cauto_opt.cli.{name}").register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the process exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except InputError as e:
        print(f"cauto-opt {args.command}: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:  # output piped into e.g. `head`
        sys.stderr.close()
        return 0
    except KeyboardInterrupt:
        print(f"cauto-opt {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
