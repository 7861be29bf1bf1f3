"""The README's measured figures come from files, never from typing.

Every figure the README quotes sits in a generated block rendered from ``docs/measured/``
(:mod:`cauto_opt.report.readme`); these tests fail when the README differs from that rendering,
when a measurement is typed in outside the blocks, or when a block has no renderer. The renderers
are checked on synthetic measured files: what they print is what the files hold.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cauto_opt.cli.main import main
from cauto_opt.report.readme import (
    BLOCK,
    RENDERERS,
    Measured,
    dated_prose,
    load_measured,
    readme_problems,
    render_block,
    render_readme,
)

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"


def test_readme_equals_the_rendering_of_its_measured_files():
    text = README.read_text(encoding="utf-8")
    problems = readme_problems(text, load_measured(REPO / "docs" / "measured"))
    assert problems == [], "\n".join(problems)


def test_every_block_has_a_renderer_and_every_renderer_a_block():
    names = [m[2] for m in BLOCK.finditer(README.read_text(encoding="utf-8"))]
    assert len(names) == len(set(names)), "a block appears twice"
    assert set(names) == set(RENDERERS), (set(names) ^ set(RENDERERS))


def test_every_block_is_measured():
    """The committed files hold every measurement (no block says 'not measured yet')."""
    measured = load_measured(REPO / "docs" / "measured")
    missing = [name for name in RENDERERS if "Not measured yet" in render_block(name, measured)]
    assert missing == []


def test_typed_in_measurements_are_found_outside_the_blocks():
    text = ("Intro.\n<!-- begin generated: firmware -->\nMeasured on 2026-12-16 at 08:40 UTC.\n<!-- end generated -->\n"
            "The run took 5 min 25 s on the idle machine.\nMeasured on the development machine: fast.\nNo figures here.\n")  # fmt: skip
    found = dated_prose(text)
    assert found == ["The run took 5 min 25 s on the idle machine.", "Measured on the development machine: fast."]


def _meta(command: str) -> dict:
    return {"command": command, "started_utc": "2030-01-02T03:04:05+00:00", "git_commit": "0123456789abcdef",
            "machine": {"cpus_usable": 2, "cpu": "Test CPU"}, "load_average_start": [0.5, 0.4, 0.3]}  # fmt: skip


def test_a_block_prints_what_its_file_holds_and_names_the_missing_command():
    """The firmware block against a synthetic measured file (numbers no real build gives)."""
    figures = {"firmware": {"meta": _meta("cauto-opt firmware build --json"), "command": "cauto-opt firmware build",
                            "build": {"flash_bytes": 12345, "flash_fraction_with_bootloader": 0.3827,
                                      "ram_bytes": 678, "ram_fraction": 0.331}}}  # fmt: skip
    text = render_block("firmware", Measured(figures=figures, bench={}))
    assert "12345 bytes" in text and "678" in text and "38.3 %" in text and "2030-01-02 03:04:05 UTC" in text
    assert "0123456789" in text and "load average 0.5" in text
    empty = render_block("firmware", Measured(figures={}, bench={}))
    assert "Not measured yet" in empty and "cauto-opt docs measure --only firmware" in empty


def test_render_replaces_only_the_blocks_and_keeps_their_indentation():
    text = "a\n  <!-- begin generated: firmware -->\n  old\n  <!-- end generated -->\nb\n"
    out = render_readme(text, Measured(figures={}, bench={}))
    assert out.startswith("a\n  <!-- begin generated: firmware -->\n  *Not measured yet") and out.endswith("  <!-- end generated -->\nb\n")
    assert "old" not in out
    assert render_readme(out, Measured(figures={}, bench={})) == out  # rendering is idempotent


def test_docs_render_check_fails_on_a_stale_readme(tmp_path, capsys):
    readme = tmp_path / "README.md"
    readme.write_text("x\n<!-- begin generated: firmware -->\nflash 4430 bytes\n<!-- end generated -->\n", encoding="utf-8")
    assert main(["docs", "render", "--readme", str(readme), "--dir", str(tmp_path), "--check", "--json"]) == 1
    assert json.loads(capsys.readouterr().out)["ok"] is False
    assert main(["docs", "render", "--readme", str(readme), "--dir", str(tmp_path), "--json"]) == 0
    capsys.readouterr()
    assert "4430" not in readme.read_text(encoding="utf-8")
    assert main(["docs", "render", "--readme", str(readme), "--dir", str(tmp_path), "--check", "--json"]) == 0


@pytest.mark.parametrize("argv", [["docs", "measure", "--only", "nonsense"], ["docs", "render", "--readme", "/nonexistent/README.md"]])
def test_docs_refuses_bad_input(argv, capsys):
    try:
        code = main(argv)
    except SystemExit as e:
        code = e.code
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_bench_out_writes_results_with_provenance(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert main(["bench", "--quick", "--select", "model_fk_batch", "--json", "--out", str(out)]) == 0
    printed = json.loads(capsys.readouterr().out)
    data = json.loads(out.read_text())
    assert data["results"].keys() == printed.keys() and data["results"]
    meta = data["meta"]
    assert meta["git_commit"] and meta["machine"]["cpus_usable"] >= 1 and meta["wall_s"] > 0 and meta["started_utc"]
