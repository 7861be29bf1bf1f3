"""Reader of golden_transcript.txt (format described at its top)."""

from __future__ import annotations

import re
from pathlib import Path

PATH = Path(__file__).resolve().parent / "golden_transcript.txt"


def _unescape(text: str) -> bytes:
    text = text.replace("\\r", "\r")
    return re.sub(r"\\x([0-9a-f]{2})", lambda m: chr(int(m.group(1), 16)), text).encode("latin-1")


def read_transcript(path: Path = PATH) -> list[tuple[bytes, str]]:
    """[(host line with its newline, expected start of the reply)]."""
    steps: list[tuple[bytes, str]] = []
    host: bytes | None = None
    for raw in path.read_text().splitlines():
        if raw.startswith("> "):
            assert host is None, f"two host lines in a row: {raw!r}"
            host = _unescape(raw[2:]) + b"\n"
        elif raw.startswith("< "):
            assert host is not None, f"reply without host line: {raw!r}"
            steps.append((host, raw[2:]))
            host = None
        elif raw.strip() and not raw.startswith("#"):
            raise AssertionError(f"bad transcript line {raw!r}")
    assert host is None
    return steps
