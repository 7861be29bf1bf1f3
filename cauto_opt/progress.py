"""Progress of long commands on standard error, the way lab tools show it.

A :class:`Progress` counts steps of a known total and shows ``label: 12/40 (30 %), 3.1 s, ~7 s
left``. On a terminal the line is redrawn in place; elsewhere (CI logs, pipes) a line is written at
most every ``interval_s`` and once at the end, so logs stay short. Standard output is never touched:
``--json`` output stays machine-readable. It is off when the environment variable ``CI`` is set;
``CAUTO_OPT_PROGRESS=0`` turns it off, ``=1`` forces it on (also on a non-terminal and in CI).

Lower layers take an optional ``progress`` argument (anything with :meth:`Progress.advance`) and
never print themselves; the CLI decides whether to show it. :data:`SILENT` is the do-nothing one.
"""

from __future__ import annotations

import os
import sys
import time
from typing import TextIO

__all__ = ["SILENT", "Progress", "progress_enabled"]


def progress_enabled(stream: TextIO | None = None) -> bool:
    """Whether progress is shown on ``stream`` (default stderr): a terminal outside CI, or ``CAUTO_OPT_PROGRESS=1``."""
    env = os.environ.get("CAUTO_OPT_PROGRESS", "").strip()
    if env in {"0", "false", "no", "off"}:
        return False
    if env in {"1", "true", "yes", "on"}:
        return True
    if os.environ.get("CI"):
        return False
    stream = sys.stderr if stream is None else stream
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


class Progress:
    """Counter of ``total`` steps shown on ``stream``.

    Parameters
    ----------
    label : str
        What is being done (``"map: upright"``).
    total : int
        Number of steps (>= 0); 0 shows only the elapsed time.
    enabled : bool, optional
        Show anything at all (default: :func:`progress_enabled`).
    stream : TextIO, optional
        Where to write (default ``sys.stderr``).
    interval_s : float
        On a non-terminal, the least time between two lines [s].
    """

    def __init__(self, label: str, total: int, *, enabled: bool | None = None, stream: TextIO | None = None,
                 interval_s: float = 10.0) -> None:
        self.label = label
        self.total = max(int(total), 0)
        self.done = 0
        self.stream = sys.stderr if stream is None else stream
        self.enabled = progress_enabled(self.stream) if enabled is None else enabled
        try:
            self._tty = bool(self.stream.isatty())
        except (AttributeError, ValueError):
            self._tty = False
        self.interval_s = interval_s
        self._t0 = time.perf_counter()
        self._last = -float("inf")
        self._closed = False

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def line(self, note: str = "") -> str:
        """The text shown for the current count."""
        elapsed = time.perf_counter() - self._t0
        parts = [f"{self.label}: {self.done}"]
        if self.total:
            parts[0] += f"/{self.total} ({100.0 * self.done / self.total:.0f} %)"
        parts.append(f"{elapsed:.1f} s")
        if self.total and 0 < self.done < self.total:
            parts.append(f"~{elapsed * (self.total - self.done) / self.done:.0f} s left")
        text = ", ".join(parts)
        return f"{text} [{note}]" if note else text

    def advance(self, n: int = 1, note: str = "") -> None:
        """Count ``n`` more steps done; ``note`` names the step just finished."""
        self.done = min(self.done + int(n), self.total) if self.total else self.done + int(n)
        if not self.enabled or self._closed:
            return
        now = time.perf_counter()
        if self._tty:
            self.stream.write("\r\x1b[2K" + self.line(note))
            self.stream.flush()
        elif now - self._last >= self.interval_s:
            self._last = now
            self.stream.write(self.line(note) + "\n")
            self.stream.flush()

    def close(self) -> None:
        """Write the final line (once)."""
        if self._closed:
            return
        self._closed = True
        if self.enabled:
            self.stream.write(("\r\x1b[2K" if self._tty else "") + self.line() + "\n")
            self.stream.flush()


class _Silent(Progress):
    """Shows and counts nothing; shared, so it keeps no state."""

    def __init__(self) -> None:
        super().__init__("", 0, enabled=False)

    def advance(self, n: int = 1, note: str = "") -> None:
        return None

    def close(self) -> None:
        return None


#: A progress that shows nothing (the default of every lower-layer ``progress`` argument).
SILENT: Progress = _Silent()
