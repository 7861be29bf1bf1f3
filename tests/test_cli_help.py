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

from cauto_opt.cli.main import build_parser, main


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


# ---------------------------------------------------------------------------------------------------------------
# calibrate: two modes on one command line ('calibrate LOG.csv ...' fits, 'calibrate plan' writes a trajectory)

#: The options each mode alone takes (the fit's: how logs are read and fitted; the plan's: the trajectory).
_FIT_ONLY = ("--report", "--plot", "--no-tensions", "--fix", "--min-hold-s", "--settle-s", "--gyro-quiet", "--no-dynamics")
_PLAN_ONLY = ("--directions", "--radius-fraction", "--hold-s", "--window-s", "--imu-rate-hz", "--with-tensions", "--rate")
_SHARED = ("--design", "--model", "--json", "--out", "--imu-noise-deg", "--tension-noise-n")


def _help(argv, capsys) -> str:
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 0
    return capsys.readouterr().out


def _options_listed(text: str) -> set[str]:
    """The options of an argparse help text (lines indented by two spaces; wrapped text is indented further)."""
    return set(re.findall(r"^ {2}(?:-\w, )?(--[a-z-]+)", text, flags=re.M)) - {"--help"}


@pytest.mark.parametrize("argv", [["calibrate", "plan", "--help"], ["calibrate", "log.csv", "--help"]], ids=" ".join)
def test_both_modes_of_calibrate_have_a_description_and_an_example(argv, capsys):
    flat = " ".join(_help(argv, capsys).split())
    assert "Example: cauto-opt calibrate" in flat
    if argv[1] == "plan":
        assert "usage: cauto-opt calibrate plan" in flat
    else:
        assert "usage: cauto-opt calibrate LOG.csv" in flat


def test_calibrate_plan_help_lists_only_the_plans_options(capsys):
    listed = _options_listed(_help(["calibrate", "plan", "--help"], capsys))
    assert listed == {*_PLAN_ONLY, *_SHARED}


@pytest.mark.parametrize("argv", [["calibrate", "log.csv", "--help"], ["calibrate", "a.csv", "b.csv", "--out", "c.json", "-h"],
                                  ["calibrate", "--help"]], ids=" ".join)  # fmt: skip
def test_calibrate_log_help_lists_only_the_fits_options(argv, capsys):
    listed = _options_listed(_help(argv, capsys))
    assert listed == {*_FIT_ONLY, *_SHARED}


def test_the_two_help_views_cover_every_option_the_parser_reads():
    """A test of the lists above: every option of the real calibrate parser is one mode's, or both's."""
    top = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    parsed = {a.option_strings[0] for a in top.choices["calibrate"]._actions if a.option_strings} - {"-h"}
    assert parsed == {*_FIT_ONLY, *_PLAN_ONLY, *_SHARED}


@pytest.mark.parametrize("option", _FIT_ONLY)
def test_a_fit_option_given_to_the_plan_is_refused_naming_it(option, tmp_path, capsys):
    out = tmp_path / "x.csv"
    value = [] if option.startswith("--no-") else [{"--report": str(tmp_path / "r.json"), "--plot": str(tmp_path / "p.png"),
                                                    "--fix": "bending_stiffness_Nm_per_rad"}.get(option, "1")]  # fmt: skip
    assert main(["calibrate", "plan", "--out", str(out), option, *value]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"cauto-opt calibrate: error: {option} = ") and "calibrate plan --help" in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


@pytest.mark.parametrize("option", _PLAN_ONLY)
def test_a_plan_option_given_to_the_fit_is_refused_naming_it(option, tmp_path, capsys):
    log = tmp_path / "log.csv"
    log.write_text("time_s\n")  # refused before the log is read
    value = [] if option == "--with-tensions" else ["4"]
    assert main(["calibrate", str(log), "--out", str(tmp_path / "c.json"), option, *value]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"cauto-opt calibrate: error: {option} = ") and "calibrate LOG.csv --help" in err
    assert "Traceback" not in err


@pytest.mark.parametrize("argv", [["calibrate", "--no-dynamics", "plan", "--out", "x.csv"],  # before 'plan'
                                  ["calibrate", "plan", "--out", "x.csv", "--no-dyn"]],  # an abbreviation
                         ids=["before plan", "abbreviated"])  # fmt: skip
def test_a_fit_option_anywhere_on_a_plan_line_is_refused(argv, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    assert "--no-dynamics = True is invalid" in capsys.readouterr().err
    assert not (tmp_path / "x.csv").exists()


@pytest.mark.parametrize("argv", [["calibrate", "plan", "--out", "x.csv", "--design", "larmbot", "--directions", "4",
                                   "--with-tensions", "--imu-noise-deg", "0.2", "--tension-noise-n", "0.1", "--json"],
                                  ["calibrate", "--design", "larmbot", "--out", "x.csv", "plan", "--rate", "20"]],
                         ids=["after plan", "before plan"])  # fmt: skip
def test_the_plans_own_and_shared_options_still_reach_the_plan(argv, tmp_path, monkeypatch):
    from cauto_opt.cli import cmd_calibrate

    seen = []
    monkeypatch.setattr(cmd_calibrate, "run_plan", lambda args: seen.append(args) or 0)
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 0
    (args,) = seen
    assert args.out == "x.csv" and args.design == "larmbot"
    if "--directions" in argv:
        assert (args.directions, args.with_tensions, args.imu_noise_deg, args.tension_noise_n) == (4, True, 0.2, 0.1)
    else:
        assert args.rate == 20.0
