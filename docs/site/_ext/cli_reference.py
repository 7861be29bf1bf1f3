"""Sphinx extension: the CLI reference page, generated from the real argparse parsers.

``cli.rst`` in the source directory holds only a title and the marker line ``.. cli-reference-here``;
when Sphinx reads it (``source-read``), the marker is replaced by reStructuredText generated from
:func:`cauto_opt.cli.main.build_parser`: one section per command and sub-command with its
description, usage and every option (flags, metavar, default, choices, help). The page is re-read
on every build, so it always matches the installed parsers. :func:`cli_reference_rst` is usable on
its own (``python docs/site/_ext/cli_reference.py`` prints the generated text).
"""

from __future__ import annotations

import argparse
import os
import re
import textwrap
from typing import Any

MARKER = ".. cli-reference-here"
DOCNAME = "cli"
_HEADINGS = "=-~^\"'"
_RST_SPECIAL = re.compile(r"([\\*`|_\[\]])")
#: Width at which argparse wraps the usage lines (its default follows the terminal).
USAGE_COLUMNS = 78


def _escape(text: str) -> str:
    """Plain text for reStructuredText: markup characters are escaped, whitespace folded."""
    return _RST_SPECIAL.sub(r"\\\1", " ".join(str(text).split()))


def _paragraphs(text: str | None) -> list[str]:
    """Description or epilog text as escaped paragraphs (blank lines separate them)."""
    if not text:
        return []
    out: list[str] = []
    for block in re.split(r"\n\s*\n", text.strip()):
        out += [_escape(block), ""]
    return out


def _epilog(text: str | None) -> list[str]:
    """The epilog; an ``Example: COMMAND`` paragraph becomes a literal block of the command."""
    out: list[str] = []
    for block in re.split(r"\n\s*\n", (text or "").strip()):
        head, _, rest = block.strip().partition(":")
        if head in ("Example", "Examples") and rest.strip():
            out += [f"{head}:", "", ".. code-block:: text", ""]
            out += ["   " + line.strip() for line in rest.strip().splitlines()] + [""]
        elif block.strip():
            out += [_escape(block), ""]
    return out


def anchor(path: list[str]) -> str:
    """Label of the section of a command, e.g. ``cli-twin-replay`` (HTML id ``cli-twin-replay``)."""
    return "cli-" + "-".join(path)


def _usage(parser: argparse.ArgumentParser) -> list[str]:
    """The usage as argparse prints it (wrapped at :data:`USAGE_COLUMNS`), as a text block."""
    saved = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = str(USAGE_COLUMNS)
    try:
        usage = parser.format_usage().removeprefix("usage: ")
    finally:
        if saved is None:
            del os.environ["COLUMNS"]
        else:
            os.environ["COLUMNS"] = saved
    lines = textwrap.dedent(" " * 7 + usage).rstrip().splitlines()
    return [".. code-block:: text", ""] + ["   " + line for line in lines] + [""]


def _heading(title: str, level: int) -> list[str]:
    return [title, _HEADINGS[level] * max(len(title), 4), ""]


def _subparsers(parser: argparse.ArgumentParser) -> tuple[argparse._SubParsersAction, dict[str, str]] | None:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {a.dest: a.help or "" for a in action._choices_actions}
            return action, helps
    return None


def _option_lines(action: argparse.Action) -> list[str]:
    if action.option_strings:
        metavar = action.metavar or action.dest.upper() if action.nargs != 0 else None
        if isinstance(metavar, tuple):
            metavar = " ".join(metavar)
        term = ", ".join(f"{s} {metavar}" if metavar else s for s in action.option_strings)
    else:
        term = str(action.metavar or action.dest)
    help_text = action.help if action.help and action.help != argparse.SUPPRESS else ""
    help_text = help_text.replace("%(default)s", str(action.default)).replace("%(prog)s", "cauto-opt")
    details = []
    if action.choices is not None and not isinstance(action, argparse._SubParsersAction):
        details.append("choices: " + ", ".join(f"``{c}``" for c in action.choices))
    says_default = "default" in help_text.lower()
    if action.option_strings and action.nargs != 0 and action.default not in (None, argparse.SUPPRESS) and not says_default:
        details.append(f"default: ``{action.default}``")
    if action.required and action.option_strings:
        details.append("required")
    body = _escape(help_text) or "(no description)"
    if details:
        body += " (" + "; ".join(details) + ")"
    return [f"``{term}``", f"   {body}", ""]


def _command_rst(parser: argparse.ArgumentParser, path: list[str], level: int, summary: str) -> list[str]:
    lines = [f".. _{anchor(path)}:", ""]
    lines += _heading("cauto-opt " + " ".join(path), level)
    if summary:
        lines += [f"*{_escape(summary)}*", ""]
    lines += _paragraphs(parser.description)
    lines += _usage(parser)
    options = [a for a in parser._actions if not isinstance(a, (argparse._HelpAction, argparse._SubParsersAction))]
    if options:
        lines += ["**Options**", ""]
        for action in options:
            lines += _option_lines(action)
    lines += _epilog(parser.epilog)
    sub = _subparsers(parser)
    if sub is not None:
        action, helps = sub
        for name, child in action.choices.items():
            lines += _command_rst(child, [*path, name], level + 1, helps.get(name, ""))
    return lines


def command_paths(parser: argparse.ArgumentParser | None = None) -> list[list[str]]:
    """Every command and sub-command of the parser, e.g. ``[["twin"], ["twin", "replay"], ...]``."""
    if parser is None:
        from cauto_opt.cli.main import build_parser

        parser = build_parser()
    out: list[list[str]] = []

    def walk(p: argparse.ArgumentParser, path: list[str]) -> None:
        sub = _subparsers(p)
        if sub is None:
            return
        for name, child in sub[0].choices.items():
            out.append([*path, name])
            walk(child, [*path, name])

    walk(parser, [])
    return out


def cli_reference_rst(parser: argparse.ArgumentParser | None = None) -> str:
    """reStructuredText of the whole CLI: the top-level options, then each command in turn."""
    if parser is None:
        from cauto_opt.cli.main import build_parser

        parser = build_parser()
    lines = _paragraphs(parser.description)
    lines += _usage(parser)
    lines += ["**Global options**", ""]
    for action in parser._actions:
        if not isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)):
            lines += _option_lines(action)
    lines += ["Every command also takes ``-h``, ``--help``.", ""]
    sub = _subparsers(parser)
    if sub is not None:
        action, helps = sub
        for name, child in action.choices.items():
            lines += _command_rst(child, [name], 1, helps.get(name, ""))
    return "\n".join(lines) + "\n"


def _source_read(app: Any, docname: str, source: list[str]) -> None:
    if docname == DOCNAME and MARKER in source[0]:
        source[0] = source[0].replace(MARKER, cli_reference_rst())


def _always_outdated(app: Any, env: Any, added: set[str], changed: set[str], removed: set[str]) -> list[str]:
    return [DOCNAME] if DOCNAME in env.found_docs else []


def setup(app: Any) -> dict[str, Any]:
    app.connect("source-read", _source_read)
    app.connect("env-get-outdated", _always_outdated)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}


if __name__ == "__main__":
    print(cli_reference_rst())
