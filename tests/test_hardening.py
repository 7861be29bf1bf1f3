"""Hardening: no traceback on any input; output paths checked before computing; bounded sizes.

Every case runs the CLI in process (``cauto_opt.cli.main.main``) and asserts exit status 2, one
line on stderr naming the option or key, the offending value and what is allowed, and no traceback.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from cauto_opt.cli.main import main

LONG = "a" * 300
REPO = Path(__file__).resolve().parents[1]
STUDY = str(REPO / "studies" / "radius_sweep.toml")


def run_cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    try:
        code = main(argv)
    except SystemExit as e:  # argparse errors
        code = int(e.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


def assert_refused(code: int, err: str, *needles: str) -> None:
    assert code == 2, err
    assert "Traceback" not in err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    for n in needles:
        assert n in lines[0], (n, lines[0])


@pytest.fixture
def files(tmp_path: Path) -> Path:
    (tmp_path / "big.json").write_text('{"preset": "larmbot", "carried_mass_kg": 1' + "0" * 400 + "}")
    (tmp_path / "huge.json").write_text('{"preset": "larmbot", "carried_mass_kg": 1' + "0" * 5000 + "}")
    (tmp_path / "deep.json").write_text("[" * 100000)
    (tmp_path / "deep.toml").write_text("a = " + "[" * 100000)
    (tmp_path / "dup.json").write_text('{"preset": "larmbot", "carried_mass_kg": 1, "carried_mass_kg": 2}')
    (tmp_path / "bin.json").write_bytes(b'{"preset": "larmbot", "name": "\xff"}')
    (tmp_path / "s.toml").write_bytes(b"\xff")
    text = Path(STUDY).read_bytes()
    (tmp_path / "flip.toml").write_bytes(text[:10] + bytes([text[10] ^ 0x80]) + text[11:])
    (tmp_path / "long_name.toml").write_text(Path(STUDY).read_text().replace('name = "radius_sweep"', f'name = "{"x" * 300}"', 1))
    (tmp_path / "afile").write_text("x")
    return tmp_path


# (argv with {d} for the fixture directory, strings the one error line must contain)
CASES = [
    (["design", "--design", LONG + ".json"], ["--design", "File name too long"]),
    (["design", "--design", "{d}/big.json"], ["carried_mass_kg", "401 digits", "finite"]),
    (["design", "--design", "{d}/huge.json"], ["--design", "huge.json", "fit a float"]),
    (["design", "--design", "{d}/deep.json"], ["--design", "deep.json", "nested"]),
    (["design", "--design", "{d}/deep.toml"], ["--design", "deep.toml", "nested"]),
    (["design", "--design", "{d}/dup.json"], ["carried_mass_kg", "each key once"]),
    (["design", "--design", "{d}/bin.json"], ["--design", "bin.json", "UTF-8"]),
    (["study", "check", "{d}/s.toml"], ["STUDY", "s.toml", "UTF-8"]),
    (["study", "check", "{d}/flip.toml"], ["STUDY", "flip.toml", "UTF-8"]),
    (["study", "check", LONG + ".toml"], ["STUDY", "File name too long"]),
    (["study", "check", "{d}/long_name.toml"], ["study.name", "300 characters", "at most 100"]),
    (["study", "report", LONG], ["NAME", "255"]),
    (["statics", "--tensions", "1e300,0,0,0"], ["--tensions", "1e300,0,0,0", "6450 N"]),
    (["statics", "--tensions", "1e6,0,0,0", "--json"], ["--tensions", "1e6,0,0,0", "below"]),
    (["statics", "--tensions", "1000,0,0,0", "--json"], ["--tensions", "1000,0,0,0", "180 deg"]),
    (["statics", "--tensions", "4,0.5,0.5,0.5", "--wrench", "1e300,0,0,0,0,0"], ["--wrench", "1e300", "below"]),
    (["ik", "--theta", "5", "--phi", "0", "--payload-kg", "1e308"], ["--payload-kg", "1e+308", "10000] kg"]),
    (["feasible", "--theta", "5", "--phi", "0", "--payload-kg", "1e308"], ["--payload-kg", "1e+308", "10000] kg"]),
    (["fk", "--theta=--", "--phi", "0"], ["--theta", "'--'", "expected a value"]),
    (["fk", "--theta", "5", "--phi", "0", "--dl", "-200"], ["--dl", "-200", "(-129, 129) mm"]),
    (["ik", "--theta", "5", "--phi", "0", "--objective", "fast"], ["--objective", "fast", "min_max_tension"]),
    (["workspace", "--plot", "/sys/x.svg"], ["--plot", "/sys/x.svg", "writable"]),
    (["workspace", "--plot", LONG + ".svg"], ["--plot", "255"]),
    (["workspace", "--plot", "{d}/missing/x.svg"], ["--plot", "missing", "existing directory"]),
    (["workspace", "--plot", "{d}"], ["--plot", "not a directory"]),
    (["workspace", "--plot="], ["--plot", "''", "a value"]),
    (["workspace", "--dl", "1e300"], ["--dl", "1e+300", "(-129, 129) mm"]),
    (["workspace", "--n-theta", "1000000"], ["--n-theta", "1000000", "[2, 2000]"]),
    (["map", "--theta-step", "1e-300", "--out", "{d}/m"], ["--theta-step", "1e-300", "[0.01, 15] deg"]),
    (["map", "--out", "{d}/afile"], ["--out", "afile", "directory"]),
    (["map", "--out", LONG], ["--out", "255"]),
    (["trajectory", "--path", "experiment", "--speed-fraction", "1e-300"], ["--speed-fraction", "1e-300", "[0.001, 1]"]),
    (["trajectory", "--path", "experiment", "--csv", "/sys/x.csv"], ["--csv", "/sys/x.csv", "writable"]),
    (["trajectory", "--path", "experiment", "--json", "{d}"], ["--json", "not a directory"]),
    (["trajectory", "--path", LONG + ".csv"], ["--path"]),
    (["study", "run", STUDY, "--results", "/dev/null"], ["--results", "/dev/null", "directory"]),
    (["study", "run", STUDY, "--scheduler", "garbage"], ["--scheduler", "garbage", "tcp://HOST:PORT"]),
    (["study", "run", STUDY, "--scheduler", "ucx://x:1"], ["--scheduler", "ucx://x:1", "not supported"]),
    (["study", "run", STUDY, "--scheduler-timeout", "inf"], ["--scheduler-timeout", "inf", "ASCII digits"]),
    (["study", "run", STUDY, "--scheduler="], ["--scheduler", "''", "a value"]),
    (["statics", "--tensions", "4,0.5,0.5,0.5", "--wrench="], ["--wrench", "''", "a value"]),
]


@pytest.mark.parametrize(("argv", "needles"), CASES, ids=[" ".join(a)[:60] for a, _ in CASES])
def test_refused_with_one_line(argv: list[str], needles: list[str], files: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = [a.replace("{d}", str(files)) for a in argv]
    code, _out, err = run_cli(argv, capsys)
    assert_refused(code, err, *needles)


def test_output_checked_before_computing(tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    """An unwritable --plot is refused before the workspace is computed."""
    import cauto_opt.cli.cmd_workspace as cw

    def boom(*a: object, **k: object) -> None:
        raise AssertionError("computed before the output path was checked")

    monkeypatch.setattr(cw, "geometric_workspace", boom)
    code, _out, err = run_cli(["workspace", "--plot", str(tmp_path / "no" / "x.png")], capsys)
    assert_refused(code, err, "--plot")


def test_negative_numbers_in_lists(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run_cli(["statics", "--tensions", "4,0.5,0.5,0.5", "--base-tilt-deg", "-5,0", "--json"], capsys)
    assert code == 0, err
    tilted = json.loads(out)["position_mm"]
    code, out, err = run_cli(["statics", "--tensions", "4,0.5,0.5,0.5", "--json"], capsys)
    assert json.loads(out)["position_mm"] != tilted  # the tilt changed the gravity direction


def test_statics_inside_model_still_answers(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run_cli(["statics", "--tensions", "100,0.5,0.5,0.5", "--json"], capsys)
    assert code == 0, err
    data = json.loads(out)
    assert 0 < data["configuration"]["theta_deg"] < 180
    assert "tension_max[1]" in data["violations"]


def test_unexpected_error_is_one_line_and_debug_shows_traceback(capsys: pytest.CaptureFixture[str],
                                                                monkeypatch: pytest.MonkeyPatch) -> None:  # fmt: skip
    import cauto_opt.cli.cmd_design as cd

    def bug(*a: object, **k: object) -> None:
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(cd, "design_to_dict", bug)
    code, _out, err = run_cli(["design"], capsys)
    assert code == 1
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 2 and "ZeroDivisionError: a bug" in lines[0] and "--debug" in lines[1]
    with pytest.raises(ZeroDivisionError):
        main(["--debug", "design"])


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _err = run_cli(["--version"], capsys)
    assert code == 0 and out.startswith("cauto-opt ")


def test_subprocess_no_traceback() -> None:
    """The installed entry point behaves the same (one line, exit 2)."""
    r = subprocess.run([sys.executable, "-m", "cauto_opt", "design", "--design", LONG + ".json"],
                       capture_output=True, text=True, timeout=60, env={**os.environ, "CI": "1"})  # fmt: skip
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_stream_port_checked_before_planning(capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    import cauto_opt.cli.cmd_stream as cs

    monkeypatch.setattr(cs, "run", lambda args: (_ for _ in ()).throw(AssertionError("planned before the port check")))
    code, _out, err = run_cli(["stream", "--port", "/dev/cauto-opt-no-such-port"], capsys)
    assert_refused(code, err, "--port", "/dev/cauto-opt-no-such-port", "existing serial device")


def test_every_subcommand_has_a_description_and_an_example():
    """`cauto-opt COMMAND --help` describes the command and shows an example."""
    import argparse

    from cauto_opt.cli.main import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    assert len(sub.choices) >= 14
    for name, p in sub.choices.items():
        text = p.format_help()
        assert p.description, name
        assert "Example" in text, name
