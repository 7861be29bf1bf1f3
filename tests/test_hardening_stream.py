"""``stream``'s summary is readable text (no dataclass or dict reprs); JSON keeps
the planner counters as numbers."""

from __future__ import annotations

import json

import pytest

from cauto_opt.analysis.trajectory.streaming import StreamingStats
from cauto_opt.cli.cmd_stream import print_summary
from cauto_opt.cli.main import main

SIM = ["stream", "--port", "sim", "--sim", "python", "--joystick", "experiment", "--no-realtime"]


def test_print_summary_flattens_tables(capsys: pytest.CaptureFixture[str]) -> None:
    stats = StreamingStats(cycles=10, replans=4, rejected=1, projected=2)
    print_summary({"port": "sim", "message": "", "violations": [], "planner": stats.summary(),
                   "statics": {"payload_kg": 0.8, "tension_range_N": [2.652871, 13.34243]}, "closed_loop": None},
                  planner=stats.describe())  # fmt: skip
    out = capsys.readouterr().out
    lines = dict(line.split(None, 1) for line in out.splitlines())
    assert lines["planner"] == "10 cycles, 4 re-targets accepted, 1 refused (would leave the workspace), 2 targets projected onto the border"
    assert lines["statics.payload_kg"] == "0.8" and lines["statics.tension_range_N"] == "[2.653, 13.342]"  # N to 1e-3 in tables
    assert lines["message"] == "-" and lines["violations"] == "none" and lines["closed_loop"] == "-"
    assert "{" not in out and "StreamingStats(" not in out


def test_stream_text_and_json_summaries(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(SIM) == 0
    out = capsys.readouterr().out
    assert "StreamingStats(" not in out and "{" not in out and "'" not in out, out
    planner = [ln for ln in out.splitlines() if ln.startswith("planner ")]
    assert len(planner) == 1 and "cycles" in planner[0] and "re-targets accepted" in planner[0]
    assert any(ln.startswith("statics.payload_kg ") for ln in out.splitlines())
    assert main([*SIM, "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    counters = data["planner"]
    assert set(counters) == {"cycles", "replans", "rejected", "projected"}
    assert counters["cycles"] == data["frames_acknowledged"] and all(isinstance(v, int) for v in counters.values())
