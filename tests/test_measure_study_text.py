"""The README measurement of the backbone models runs the main job's study without its report extras: the
study file's extras list, written over several lines, is emptied and the rest of the file still parses alike."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from cauto_opt.errors import CautoOptError
from cauto_opt.report.measure import study_text_without_extras

STUDY = Path(__file__).resolve().parents[1] / "studies" / "larmbot_paper.toml"


def test_the_main_jobs_extras_are_emptied_and_nothing_else_changes():
    original = tomllib.loads(STUDY.read_text())
    assert len(original["report"]["extras"]) > 1
    emptied = tomllib.loads(study_text_without_extras(STUDY.read_text()))
    assert emptied["report"]["extras"] == []
    original["report"]["extras"] = []
    assert emptied == original


def test_a_list_over_several_lines_and_a_missing_list():
    text = '[report]\nextras = ["a",\n          "b"]\nother = 1\n'
    assert tomllib.loads(study_text_without_extras(text)) == {"report": {"extras": [], "other": 1}}
    with pytest.raises(CautoOptError, match="extras"):
        study_text_without_extras("[report]\nother = 1\n")
