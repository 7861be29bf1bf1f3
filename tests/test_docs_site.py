"""The API reference site (docs/site) builds with Sphinx without a warning, and it documents what
a user looks for: every command and sub-command of the CLI, and the key API objects.

Reference for the CLI: the parser itself (cauto_opt.cli.main.build_parser), walked here with
argparse independently of the site's generator; for the API: the objects' own module paths.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("sphinx")

ROOT = Path(__file__).resolve().parents[1]
SITE = ROOT / "docs" / "site"

pytestmark = pytest.mark.slow


def _commands(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    out = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, child in action.choices.items():
                out.append((*path, name))
                out += _commands(child, (*path, name))
    return out


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("docs_html")
    env = {**os.environ, "MPLBACKEND": "Agg"}
    cmd = [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-j", "1", "-q", "-b", "html",
           "-d", str(out / ".doctrees"), str(SITE), str(out)]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=ROOT, timeout=300)
    assert proc.returncode == 0, f"sphinx-build failed (warnings are errors):\n{proc.stdout}\n{proc.stderr}"
    return out


def test_site_builds_without_warnings(site: Path) -> None:
    assert (site / "index.html").is_file()
    assert (site / "cli.html").is_file()


def test_cli_page_lists_every_command_and_subcommand(site: Path) -> None:
    from cauto_opt.cli.main import build_parser

    parser = build_parser()
    commands = _commands(parser)
    assert len(commands) > 15 and ("twin", "replay") in commands and ("study", "run") in commands
    page = (site / "cli.html").read_text(encoding="utf-8")
    missing = [c for c in commands if f'id="cli-{"-".join(c)}"' not in page]
    assert not missing, f"commands without a section on the CLI page: {missing}"
    text = re.sub(r"<[^>]+>", "", page)
    for c in commands:
        assert "cauto-opt " + " ".join(c) in text
    # each option of a sub-command shows up (an option deep in the tree: twin replay --settle-s)
    replay = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices["twin"]
    replay = next(a for a in replay._actions if isinstance(a, argparse._SubParsersAction)).choices["replay"]
    for action in replay._actions:
        for opt in action.option_strings:
            assert opt in text, f"twin replay option {opt} not on the CLI page"


@pytest.mark.parametrize(
    ("page", "anchor"),
    [
        ("api/model.html", "cauto_opt.model.design.Design"),
        ("api/model.html", "cauto_opt.model.design.load_design"),
        ("api/ik.html", "cauto_opt.analysis.ik.inverse_statics"),
        ("api/wrench.html", "cauto_opt.analysis.wrench.wrench_feasibility"),
        ("api/wrench.html", "cauto_opt.analysis.wrench.wrench_feasible_workspace"),
        ("api/trajectory.html", "cauto_opt.analysis.trajectory.plan_waypoints"),
        ("api/trajectory.html", "cauto_opt.analysis.trajectory.experiment_path"),
        ("api/workspace.html", "cauto_opt.analysis.workspace.geometric_workspace"),
        ("api/study.html", "cauto_opt.study.run_study"),
        ("api/twin.html", "cauto_opt.twin.replay.replay"),
    ],
)
def test_key_api_objects_have_anchors(site: Path, page: str, anchor: str) -> None:
    html = (site / page).read_text(encoding="utf-8")
    assert f'id="{anchor}"' in html, f"{anchor} is not documented on {page}"


def test_top_level_page_links_every_export(site: Path) -> None:
    import cauto_opt

    html = (site / "api" / "toplevel.html").read_text(encoding="utf-8")
    for name, module in cauto_opt._EXPORTS.items():
        assert f"{module}.{name}" in html, f"cauto_opt.{name} is not linked from the top-level page"
