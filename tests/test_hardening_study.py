"""Hardening: study stores are locked, result paths contained, report outputs never follow links,
and user names with matplotlib mathtext specials do not break figures."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cauto_opt.cli.main import main
from cauto_opt.errors import InputError
from cauto_opt.study.runner import study_directory
from cauto_opt.study.storage import RunLock

REPO = Path(__file__).resolve().parents[1]
STUDY = str(REPO / "studies" / "radius_sweep.toml")


def run_cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    try:
        code = main(argv)
    except SystemExit as e:
        code = int(e.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


def test_second_run_on_a_locked_study_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    results = tmp_path / "results"
    with RunLock(results / "radius_sweep"):
        code, _out, err = run_cli(["study", "run", STUDY, "--results", str(results), "--workers", "1", "--no-report",
                                   "--fresh"], capsys)  # fmt: skip
    assert code == 2, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert "--results" in err and "locked by pid" in err
    assert not (results / "radius_sweep" / "study.sqlite").exists()  # --fresh deleted nothing


def test_lock_is_released_and_reacquired(tmp_path: Path) -> None:
    lock = RunLock(tmp_path).acquire()
    with pytest.raises(InputError, match="locked"):
        RunLock(tmp_path).acquire()
    lock.release()
    RunLock(tmp_path).acquire().release()


@pytest.mark.parametrize("name", ["../outside", "a/b", "..", "", "x\x00"])
def test_study_directory_is_contained(tmp_path: Path, name: str) -> None:
    with pytest.raises(InputError):
        study_directory(name, tmp_path)


def test_design_name_cannot_escape_results(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    design = tmp_path / "evil.json"
    design.write_text(json.dumps({"preset": "larmbot", "name": "x/../../../../outside"}))
    code, out, err = run_cli(["study", "check", STUDY, "--design", str(design), "--json"], capsys)
    assert code == 0, err
    name = json.loads(out)["study"]
    assert "/" not in name and ".." not in name
    assert study_directory(name, tmp_path).parent == tmp_path


@pytest.mark.parametrize("link", ["report.html", "figures", "summary.json"])
def test_report_refuses_symlinked_outputs(tmp_path: Path, link: str, capsys: pytest.CaptureFixture[str]) -> None:
    study_dir = tmp_path / "s"
    study_dir.mkdir()
    target = tmp_path / "precious"
    target.write_text("keep me")
    (study_dir / link).symlink_to(target)
    code, _out, err = run_cli(["study", "report", str(study_dir)], capsys)
    assert code == 2, err
    assert "symbolic link" in err and link in err and "Traceback" not in err
    assert target.read_text() == "keep me"


def test_mathtext_design_name_plots(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    design = tmp_path / "d.json"
    design.write_text(json.dumps({"preset": "larmbot", "name": "a$\\frac{$b"}))
    plot = tmp_path / "ws.png"
    code, _out, err = run_cli(["workspace", "--design", str(design), "--plot", str(plot), "--n-theta", "8",
                               "--n-phi", "12"], capsys)  # fmt: skip
    assert code == 0, err
    assert plot.stat().st_size > 0


def test_mpl_text_escapes_when_mathtext_is_on() -> None:
    import matplotlib

    from cauto_opt.report.text import mpl_text

    with matplotlib.rc_context({"text.parse_math": True}):
        assert mpl_text("a$b$") == r"a\$b\$"
    with matplotlib.rc_context({"text.parse_math": False}):
        assert mpl_text("a$b$") == "a$b$"
