"""``cauto-opt COMMAND SUBCOMMAND --help``: every sub-subcommand says what it does and shows an example.

tests/test_hardening.py checks the top-level commands; here every leaf below them (twin, study,
firmware, docs, ... and the two modes of calibrate) is walked from the real parser, and each
example is parsed by that same parser, so an example that no longer matches the options fails.
"""

from __future__ import annotations

import argparse
import re
import shlex

import pytest

from cauto_opt.cli.main import build_parser


def _sub_subcommands() -> dict[tuple[str, str], argparse.ArgumentParser]:
    parser = build_parser()
    top = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    out = {}
    for name, p in top.choices.items():
        for a in p._actions:
            if isinstance(a, argparse._SubParsersAction):
                for sub_name, sp in a.choices.items():
                    out[(name, sub_name)] = sp
    return out


LEAVES = _sub_subcommands()


def _examples(text: str, path: str) -> list[str]:
    """The command lines after 'Example: cauto-opt PATH' (up to '&&', ';', '|' or the end)."""
    flat = " ".join(text.split())
    return [m.group(1).strip() for m in re.finditer(r"Example[^:]*: (cauto-opt " + re.escape(path) + r"\b[^;&|]*)", flat)]


def test_the_walk_sees_the_sub_subcommands():
    """A test of the test: the leaves of the commands that have sub-subcommands are found."""
    names = {" ".join(k) for k in LEAVES}
    assert {"twin export", "twin statics", "twin modes", "twin replay", "twin errors", "study run", "study list",
            "study compare", "firmware build", "firmware flash", "firmware header", "docs measure", "docs render"} <= names  # fmt: skip


@pytest.mark.parametrize("path", sorted(LEAVES), ids=" ".join)
def test_every_sub_subcommand_has_a_description_and_an_example_that_parses(path):
    p = LEAVES[path]
    text = p.format_help()
    assert p.description, f"cauto-opt {' '.join(path)} has no description"
    # the description says what the command does, not only its name
    assert len(p.description.split()) >= 6, p.description
    examples = _examples((p.description or "") + " " + (p.epilog or ""), " ".join(path))
    assert examples, f"cauto-opt {' '.join(path)} --help has no 'Example: cauto-opt {' '.join(path)} ...' line"
    assert "Example" in text
    for example in examples:
        argv = shlex.split(example)[1:]
        try:
            args = build_parser().parse_args(argv)
        except SystemExit as e:  # pragma: no cover - the failure message is the point
            pytest.fail(f"the example {example!r} does not parse (exit {e.code})")
        assert callable(args.func)
