"""Durable storage of a study's evaluations: one SQLite database per study, ``results/NAME/study.sqlite``.

Each finished task is written and committed in its own transaction the moment it arrives, with the
task key as primary key, so a run killed at any point (even by SIGKILL) leaves a consistent
database holding exactly the tasks that finished; the next run computes only the missing ones.
SQLite's write-ahead log makes each commit atomic and durable (``synchronous = FULL``).
"""

from __future__ import annotations

import json
import sqlite3
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cauto_opt.errors import InputError
from cauto_opt.study.evaluate import DesignResult, Evaluation, Status, Task, TaskKind
from cauto_opt.study.metrics import canonical_metrics

__all__ = ["DATABASE_NAME", "LOCK_NAME", "RunLock", "RunRecord", "StudyStore"]

DATABASE_NAME = "study.sqlite"
_SCHEMA_VERSION = "1"
_BUSY_TIMEOUT_S = 30.0

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS evaluations (
    key TEXT PRIMARY KEY,
    idx INTEGER NOT NULL,
    kind TEXT NOT NULL,
    inputs TEXT NOT NULL,
    design_values TEXT NOT NULL,
    status TEXT NOT NULL,
    metrics TEXT NOT NULL,
    profiles TEXT NOT NULL,
    message TEXT NOT NULL,
    elapsed_s REAL NOT NULL,
    worker TEXT NOT NULL,
    finished_at REAL NOT NULL
);
CREATE TABLE IF NOT EXISTS runs (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    started_at REAL NOT NULL,
    finished_at REAL,
    executor TEXT NOT NULL,
    n_tasks INTEGER NOT NULL,
    n_stored_before INTEGER NOT NULL,
    n_computed INTEGER NOT NULL DEFAULT 0,
    phases_s TEXT
);
CREATE TABLE IF NOT EXISTS artifacts (name TEXT PRIMARY KEY, value TEXT NOT NULL);
"""


@dataclass(frozen=True)
class RunRecord:
    """One invocation of the runner (provenance and timings).

    Attributes
    ----------
    started_at, finished_at : float
        Unix times [s]; ``finished_at`` is None for a run that was killed.
    executor : str
    n_tasks, n_stored_before, n_computed : int
    phases_s : dict or None
        The run's wall time split by phase [s] (:meth:`cauto_opt.progress.Phases.split`); None for
        a run that was killed or stored by an older cauto_opt.
    """

    started_at: float
    finished_at: float | None
    executor: str
    n_tasks: int
    n_stored_before: int
    n_computed: int
    phases_s: dict[str, Any] | None = None


#: Files SQLite keeps next to a database in WAL mode (and the rollback journal).
_COMPANION_SUFFIXES = ("-wal", "-shm", "-journal")


class StudyStore:
    """The SQLite database of one study.

    Parameters
    ----------
    path : Path
        Database file (created with its directory if missing). Neither it, nor a folder above it,
        nor SQLite's companion files (``-wal``, ``-shm``, ``-journal``) may be a symbolic link
        (:func:`cauto_opt.inputs.check_output_path`): SQLite would write through it.
    """

    def __init__(self, path: str | Path) -> None:
        from cauto_opt.inputs import check_output_path

        self.path = Path(path)
        for p in (self.path, *(self.path.with_name(self.path.name + s) for s in _COMPANION_SUFFIXES)):
            check_output_path("--results", p)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._con = sqlite3.connect(str(self.path), timeout=_BUSY_TIMEOUT_S, isolation_level=None)
        self._con.execute("PRAGMA journal_mode = WAL")
        self._con.execute("PRAGMA synchronous = FULL")
        self._con.executescript(_SCHEMA)
        columns = {row[1] for row in self._con.execute("PRAGMA table_info(runs)")}
        if "phases_s" not in columns:  # a store of an older cauto_opt: its runs have no split
            self._con.execute("ALTER TABLE runs ADD COLUMN phases_s TEXT")

    @classmethod
    def open_existing(cls, path: str | Path) -> StudyStore:
        """Open a database that must exist (for ``study report``)."""
        if not Path(path).is_file():
            raise InputError("NAME", str(path), "a study with stored results (run `cauto-opt study run` first)")
        return cls(path)

    def close(self) -> None:
        """Close the connection."""
        self._con.close()

    def __enter__(self) -> StudyStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # meta ---------------------------------------------------------------------------------------
    def get_meta(self, key: str) -> str | None:
        """A stored metadata value, or None."""
        row = self._con.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        return None if row is None else row[0]

    def set_meta(self, key: str, value: str) -> None:
        """Store a metadata value (committed)."""
        self._con.execute("INSERT OR REPLACE INTO meta (key, value) VALUES (?, ?)", (key, value))

    def bind_study(self, source_hash: str, source_text: str, fresh: bool, legacy_hash: str | None = None) -> None:
        """Tie the database to one study definition.

        With ``fresh`` every stored evaluation is deleted. Otherwise a database made by a different
        study definition is refused (resuming it would mix designs of two studies). ``source_hash``
        is the definition's hash (:attr:`~cauto_opt.study.schema.Study.definition_hash`);
        ``legacy_hash`` (the file text's hash, what stores recorded before) is accepted too and
        rebound to it.
        """
        stored = self.get_meta("study_hash")
        if stored is not None and legacy_hash is not None and stored == legacy_hash:
            stored = source_hash
        if fresh:
            with self._transaction():
                self._con.execute("DELETE FROM evaluations")
                self._con.execute("DELETE FROM artifacts")
                self._con.execute("DELETE FROM runs")
        elif stored is not None and stored != source_hash:
            raise InputError(
                "--resume",
                str(self.path),
                "results of the same study definition; it changed since they were stored (comments, title and "
                "description do not count; use --fresh to recompute)",
            )
        self.set_meta("schema_version", _SCHEMA_VERSION)
        self.set_meta("study_hash", source_hash)
        self.set_meta("study_text", source_text)

    def bind_run_study(self, name: str, base_json: str) -> None:
        """Record the study as run where it differs from its file: its name and base design
        (``--design`` and ``--model`` replace them; the stored text keeps them as comments only),
        so a report rebuilt from the store describes what was computed."""
        self.set_meta("study_name", name)
        self.set_meta("base_design", base_json)

    def _transaction(self) -> Any:
        con = self._con

        class _Tx:
            def __enter__(self) -> None:
                con.execute("BEGIN IMMEDIATE")

            def __exit__(self, exc_type: object, *rest: object) -> None:
                con.execute("ROLLBACK" if exc_type else "COMMIT")

        return _Tx()

    # evaluations --------------------------------------------------------------------------------
    def stored_keys(self) -> set[str]:
        """Keys of every stored task."""
        return {r[0] for r in self._con.execute("SELECT key FROM evaluations")}

    def count(self) -> int:
        """Number of stored evaluations."""
        return int(self._con.execute("SELECT COUNT(*) FROM evaluations").fetchone()[0])

    def put(self, ev: Evaluation) -> bool:
        """Store one evaluation and commit; returns False if its key was already stored (kept as is)."""
        r = ev.result
        cur = self._con.execute(
            "INSERT OR IGNORE INTO evaluations (key, idx, kind, inputs, design_values, status, metrics, profiles, "
            "message, elapsed_s, worker, finished_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (
                ev.task.key,
                ev.task.index,
                ev.task.kind.value,
                json.dumps(dict(ev.task.inputs), sort_keys=True),
                json.dumps(dict(ev.values), sort_keys=True),
                r.status.value,
                json.dumps(dict(r.metrics), sort_keys=True),
                json.dumps(dict(r.profiles), sort_keys=True),
                r.message,
                ev.elapsed_s,
                ev.worker,
                time.time(),
            ),
        )
        return cur.rowcount == 1

    def evaluations(self) -> list[Evaluation]:
        """Every stored evaluation, in task order (metrics stored under a former name read under
        the current one, :func:`~cauto_opt.study.metrics.canonical_metrics`)."""
        rows = self._con.execute(
            "SELECT key, idx, kind, inputs, design_values, status, metrics, profiles, message, elapsed_s, worker "
            "FROM evaluations ORDER BY idx"
        ).fetchall()
        out = []
        for key, idx, kind, inputs, values, status, metrics, profiles, message, elapsed, worker in rows:
            task = Task(key=key, index=idx, kind=TaskKind(kind), inputs=json.loads(inputs))
            res = DesignResult(Status(status), canonical_metrics(json.loads(metrics)), json.loads(profiles), message)
            out.append(Evaluation(task=task, values=json.loads(values), result=res, elapsed_s=elapsed, worker=worker))
        return out

    # runs and artifacts -------------------------------------------------------------------------
    def start_run(self, executor: str, n_tasks: int, n_stored_before: int) -> int:
        """Record the start of a run; returns its id."""
        cur = self._con.execute(
            "INSERT INTO runs (started_at, executor, n_tasks, n_stored_before) VALUES (?, ?, ?, ?)",
            (time.time(), executor, n_tasks, n_stored_before),
        )
        return int(cur.lastrowid)

    def finish_run(self, run_id: int, n_computed: int, phases_s: dict[str, Any] | None = None) -> None:
        """Record the end of a run, with its wall time split by phase [s] when given."""
        split = None if phases_s is None else json.dumps(phases_s)
        self._con.execute("UPDATE runs SET finished_at = ?, n_computed = ?, phases_s = COALESCE(?, phases_s) WHERE id = ?",
                          (time.time(), n_computed, split, run_id))  # fmt: skip

    def runs(self) -> list[RunRecord]:
        """Every recorded run, oldest first."""
        rows = self._con.execute(
            "SELECT started_at, finished_at, executor, n_tasks, n_stored_before, n_computed, phases_s FROM runs ORDER BY id"
        ).fetchall()
        return [RunRecord(*r[:6], None if r[6] is None else json.loads(r[6])) for r in rows]

    def put_artifact(self, name: str, value: Any) -> None:
        """Store a JSON-ready value computed once per study (e.g. the baseline's tendon range)."""
        self._con.execute("INSERT OR REPLACE INTO artifacts (name, value) VALUES (?, ?)", (name, json.dumps(value)))

    def artifacts(self) -> dict[str, Any]:
        """Every stored artifact."""
        return {n: json.loads(v) for n, v in self._con.execute("SELECT name, value FROM artifacts")}

    def put_many(self, evs: Iterable[Evaluation]) -> int:
        """Store several evaluations (each committed on its own); returns how many were new."""
        return sum(self.put(ev) for ev in evs)


#: Name of the run lock file in a study directory.
LOCK_NAME = ".run.lock"


class RunLock:
    """An exclusive lock on a study directory, held for a whole ``study run`` (``fcntl.flock``).

    A second run of the same study on the same results directory (resume or ``--fresh``) is refused
    at once with the process that holds the lock, instead of mixing two runs in one database. The
    lock dies with its process (``kill -9`` included), so a stale lock file never blocks a rerun.
    """

    def __init__(self, directory: str | Path) -> None:
        self.path = Path(directory) / LOCK_NAME
        self._fd: int | None = None

    def acquire(self) -> RunLock:
        import fcntl
        import os

        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.path.is_symlink():
            raise InputError("--results", str(self.path), "a study directory whose lock file is not a symbolic link")
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0), 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 64, 0).decode("ascii", "replace").strip() or "another process"
            os.close(fd)
            raise InputError(
                "--results", str(self.path.parent),
                f"a study directory no other run is using (it is locked by {holder}; wait for that run to end, "
                "or use another --results)",
            ) from None  # fmt: skip
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pid {os.getpid()}".encode("ascii"), 0)
        self._fd = fd
        return self

    def release(self) -> None:
        import os

        if self._fd is not None:
            os.close(self._fd)  # closing drops the flock
            self._fd = None

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()
