"""A joystick CSV's times size the resampled stick array; they are bounded.

``1e12,0,0`` once asked for a 728 TiB array; it must be refused with exit 2 naming the file's line.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cauto_opt.analysis.trajectory.files import MAX_JOYSTICK_DURATION_S, read_joystick_file
from cauto_opt.cli.main import main
from cauto_opt.errors import InputError


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "stick.csv"
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("time_s,x,y\n0,0,0\n1e12,0,0\n", "line 3 time_s = 1000000000000.0"),
        # comment and blank lines count: the message names the line in the file, not the data row
        ("time_s,x,y\n# recorded\n\n0,0,0\n1e12,0,0\n", "line 5 time_s"),
        ("time_s,x,y\n1e12,0,0\n", "line 2 time_s"),
        (f"time_s,x,y\n0,0,0\n{MAX_JOYSTICK_DURATION_S + 1e-3!r},0,0\n", "line 3 time_s"),
        ("time_s,x,y\n-1,0,0\n", "line 2 time_s = -1.0"),
        ("time_s,x,y\n0,0,0\n# c\n0.5,0,0\n0.2,0,0\n", "line 5 time_s = 0.2"),
        ("time_s,x,y\n# c\n0,0,0\n0.1,2,0\n", "row 4"),
    ],
)
def test_joystick_file_refused_naming_the_line(tmp_path: Path, text: str, needle: str) -> None:
    with pytest.raises(InputError) as e:
        read_joystick_file(_write(tmp_path, text), 1000.0)
    assert needle in str(e.value), str(e.value)


def test_joystick_file_at_the_bound_is_read(tmp_path: Path) -> None:
    p = _write(tmp_path, f"time_s,x,y\n0,0,0\n1,0.5,0\n{MAX_JOYSTICK_DURATION_S!r},0,0\n")
    sticks = read_joystick_file(p, 10.0)
    assert sticks.shape == (int(MAX_JOYSTICK_DURATION_S * 10) + 1, 2)
    assert np.all(sticks[10:20, 0] == 0.5) and sticks[-1, 0] == 0.0


def test_stream_cli_refuses_huge_time_with_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = _write(tmp_path, "time_s,x,y\n0,0,0\n1e12,0,0\n")
    code = main(["stream", "--port", "sim", "--joystick", str(p)])
    _out, err = capsys.readouterr()
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2, err
    assert len(lines) == 1 and "Traceback" not in err
    assert "line 3 time_s" in lines[0] and str(p) in lines[0]
