"""Progress of long commands on standard error, the way lab tools show it.

A :class:`Progress` counts steps of a known total and shows ``label: 12/40 (30 %), 3.1 s, ~7 s
left``. On a terminal the line is redrawn in place; elsewhere (CI logs, pipes) a line is written at
most every ``interval_s`` and once at the end, so logs stay short. Standard output is never touched:
``--json`` output stays machine-readable. It is off when the environment variable ``CI`` is set;
``CAUTO_OPT_PROGRESS=0`` turns it off, ``=1`` forces it on (also on a non-terminal and in CI).

Lower layers take an optional ``progress`` argument (anything with :meth:`Progress.advance`) and
never print themselves; the CLI decides whether to show it. :data:`SILENT` is the do-nothing one.

A command made of several slow steps measures them with :class:`Phases`: one clock from the start
of the command, split into named phases (nested ones too: ``extras`` -> ``twin``), each shown while
it runs as a :class:`Progress` (its count and ETA where the phase counts steps; on a terminal the
line is redrawn with a spinner and the elapsed time a few times a second even when nothing is
counted; elsewhere one line per phase when it ends). The same record gives the command's whole wall
time and its split (:meth:`Phases.split`), so what is printed and what is stored agree. Lower layers
take an optional ``phases`` argument and open their own phases on it; :data:`NO_PHASES` times
nothing and shows nothing.

:func:`notice` is for a rare slow step a user must be told about wherever stderr goes (a first
compile): one line at its start, always (``CAUTO_OPT_PROGRESS=0`` silences it), and on a terminal
the elapsed time counting after it.
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading
import time
from collections.abc import Iterator
from typing import Any, TextIO

__all__ = ["NO_PHASES", "SILENT", "Phases", "Progress", "notice", "progress_enabled", "split_total_s"]

#: Seconds between two redraws of a running phase on a terminal.
TICK_S = 0.2
_SPINNER = "|/-\\"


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
        self._lock = threading.Lock()
        self._ticks = 0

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
        if not self.total and not self.done:  # nothing counted (yet): what it does and for how long
            text = f"{self.label}: {elapsed:.1f} s"
        return f"{text} [{note}]" if note else text

    def tick(self) -> None:
        """Redraw the line with a turning spinner (on a terminal; called by a running phase's clock)."""
        if not self.enabled or self._closed or not self._tty:
            return
        with self._lock:
            if self._closed:
                return
            self._ticks += 1
            self.stream.write("\r\x1b[2K" + self.line() + " " + _SPINNER[self._ticks % len(_SPINNER)])
            self.stream.flush()

    def advance(self, n: int = 1, note: str = "") -> None:
        """Count ``n`` more steps done; ``note`` names the step just finished."""
        self.done = min(self.done + int(n), self.total) if self.total else self.done + int(n)
        if not self.enabled or self._closed:
            return
        now = time.perf_counter()
        with self._lock:
            if self._tty:
                self.stream.write("\r\x1b[2K" + self.line(note))
                self.stream.flush()
            elif now - self._last >= self.interval_s:
                self._last = now
                self.stream.write(self.line(note) + "\n")
                self.stream.flush()

    def close(self) -> None:
        """Write the final line (once)."""
        with self._lock:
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


class _Ticker:
    """Redraws one progress line every :data:`TICK_S` from a daemon thread until stopped."""

    def __init__(self, progress: Progress) -> None:
        self._progress = progress
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="cauto-opt-progress", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        self._progress.tick()
        while not self._stop.wait(TICK_S):
            self._progress.tick()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()


def _is_tty(stream: TextIO) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


#: Split of a command's wall time: phase name -> seconds, or -> the split of its nested phases.
Split = dict[str, Any]


class _Node:
    """A phase's time: closed intervals summed, the start of the running one, its nested phases."""

    __slots__ = ("children", "seconds", "started")

    def __init__(self) -> None:
        self.seconds = 0.0
        self.started: float | None = None
        self.children: dict[str, _Node] = {}

    def total(self, now: float) -> float:
        return self.seconds + (0.0 if self.started is None else now - self.started)

    def split(self, now: float) -> float | Split:
        if not self.children:
            return self.total(now)
        out: Split = {name: child.split(now) for name, child in self.children.items()}
        other = self.total(now) - sum(child.total(now) for child in self.children.values())
        if other > 0.0:
            out["other"] = out.get("other", 0.0) + other
        return out


class Phases:
    """One wall-time clock of a command, split into named phases that are shown while they run.

    The clock starts when the object is made. :meth:`phase` opens a phase: its time is recorded
    under its name (inside the enclosing phase's record when nested), and when ``show`` it is
    displayed as a :class:`Progress` labelled with its description (after the enclosing phases'
    descriptions). The time of an enclosing phase not spent in its nested ones is recorded under
    ``"other"``, as is the time of the whole command outside every phase, so the leaves of
    :meth:`split` add up to :meth:`elapsed_s`.

    Parameters
    ----------
    enabled : bool, optional
        Show the phases (default :func:`progress_enabled`); they are timed either way.
    stream : TextIO, optional
        Where they are shown (default ``sys.stderr``).
    interval_s : float
        Least time between two lines of a counting phase on a non-terminal [s].
    """

    def __init__(self, *, enabled: bool | None = None, stream: TextIO | None = None, interval_s: float = 10.0) -> None:
        self.stream = sys.stderr if stream is None else stream
        self.enabled = progress_enabled(self.stream) if enabled is None else enabled
        self.interval_s = interval_s
        self._root = _Node()
        self._root.started = time.perf_counter()
        self._stack: list[tuple[_Node, str]] = [(self._root, "")]

    def elapsed_s(self) -> float:
        """Wall time since the clock started [s]."""
        return self._root.total(time.perf_counter())

    @contextlib.contextmanager
    def phase(self, name: str, label: str = "", total: int = 0, show: bool = True) -> Iterator[Progress]:
        """Time (and show) a phase; yields its :class:`Progress` (``advance`` it where it counts steps).

        ``name`` is the key of its time in :meth:`split` (a phase of the same name again adds to it);
        ``label`` says what it does (default ``name``); ``total`` is its number of steps (0: not counted).
        """
        parent = self._stack[-1][0]
        node = parent.children.setdefault(name, _Node())
        node.started = time.perf_counter()
        self._stack.append((node, label or name))
        shown = self.enabled and show
        progress = SILENT
        ticker = None
        if shown:
            full_label = ": ".join(lbl for _, lbl in self._stack[1:])
            progress = Progress(full_label, total, enabled=True, stream=self.stream, interval_s=self.interval_s)
            ticker = _Ticker(progress) if progress._tty else None
        try:
            yield progress
        finally:
            if ticker is not None:
                ticker.stop()
            progress.close()
            self._stack.pop()
            node.seconds += time.perf_counter() - node.started
            node.started = None

    def split(self) -> Split:
        """The phases' times so far [s]: name -> seconds or the split of its nested phases (running
        phases counted up to now), the rest of the wall time under ``"other"``."""
        out = self._root.split(time.perf_counter())
        return out if isinstance(out, dict) else {"other": out}


def split_total_s(split: Split) -> float:
    """Sum of the leaves of a :meth:`Phases.split` (its whole wall time) [s]."""
    return sum(split_total_s(v) if isinstance(v, dict) else float(v) for v in split.values())


class _NoPhases(Phases):
    """Times nothing and shows nothing; shared, so it keeps no state."""

    def __init__(self) -> None:
        super().__init__(enabled=False)

    @contextlib.contextmanager
    def phase(self, name: str, label: str = "", total: int = 0, show: bool = True) -> Iterator[Progress]:
        yield SILENT

    def split(self) -> Split:
        return {}


#: Phases that time nothing and show nothing (the default of every lower-layer ``phases`` argument).
NO_PHASES: Phases = _NoPhases()


@contextlib.contextmanager
def notice(text: str, stream: TextIO | None = None, always: bool = False) -> Iterator[None]:
    """Tell the user about a rare slow step (a first compile) while it runs.

    ``text`` is written as one line at the start wherever ``stream`` (default stderr) goes, CI logs
    included (they are where a silent wait of minutes is hardest to read), unless
    ``CAUTO_OPT_PROGRESS=0`` (and not ``always``). On a terminal with progress shown the line keeps
    counting the elapsed time, and ends with it.
    """
    stream = sys.stderr if stream is None else stream
    if not always and os.environ.get("CAUTO_OPT_PROGRESS", "").strip() in {"0", "false", "no", "off"}:
        yield
        return
    if not (_is_tty(stream) and progress_enabled(stream)):
        stream.write(text + "\n")
        stream.flush()
        yield
        return
    progress = Progress(text, 0, enabled=True, stream=stream)
    ticker = _Ticker(progress)
    try:
        yield
    finally:
        ticker.stop()
        progress.close()
