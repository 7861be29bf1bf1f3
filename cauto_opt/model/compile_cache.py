"""Compile CasADi-generated C code once, cache the shared library on disk, load it with ctypes.

Every compiled path of cauto_opt (the batch forward kinematics of :mod:`cauto_opt.model.compiled`,
the IK solver of :mod:`cauto_opt.analysis.ik.codegen`) goes through :func:`compile_functions`:

- **one compiler finder** (:func:`find_compiler`): ``$CC``, then ``cc``, then ``gcc``;
- **one cache directory** (:func:`cache_dir`): ``$CAUTO_OPT_CACHE``, else
  ``$XDG_CACHE_HOME/cauto_opt``, else ``~/.cache/cauto_opt``;
- **content-hash names**: the library is ``<name>_<hash>.so`` where the hash covers the C source,
  the flags and the compiler path, so a changed model, flag or compiler never reuses a stale library
  and an unchanged one is never rebuilt (not even across processes);
- **atomic install**: the compiler writes a uniquely named temporary file in the cache directory,
  which is then renamed over the final name (``os.replace``), so concurrent builders, parallel test
  workers or an interrupted build never leave a partial library under the final name;
- **a manifest per library** (``<name>_<hash>.manifest.json``, see :func:`verify_library`): what was
  built (the full sha256 of the source, the flags, the compiler) and the sha256 and size of the
  library itself. The library is hashed and compared with its manifest *before* it is loaded, so a
  truncated library (which would crash the process with SIGBUS inside ``dlopen``) or a replaced one
  (whose constructor would run on load) is never loaded: it is rebuilt, with a one-line notice on
  stderr. A library without a manifest (from an older cauto_opt) is rebuilt the same way;
- **no silent compile**: a build writes one line on stderr when it starts (``compiling X (once,
  cached in DIR)``, also in CI logs; on a terminal the elapsed time counts after it), and so does a
  process that waits for another one's build (:func:`cauto_opt.progress.notice`);
- **one builder at a time per library**: a build holds an exclusive lock on ``<name>_<hash>.lock``
  (``fcntl.flock``, released by the kernel if the process dies) and looks at the cache again once
  it holds it, so two processes asking for the same library at once build it once and both load it;
- **stale temporary files removed**: temporary names carry the host and the process id of their
  builder (``.<name>_<hash>.<host>.<pid>.<random>.tmp.so``); before building, files of a builder
  that no longer runs on this host, and any temporary older than :data:`STALE_TEMP_AGE_S` (a live
  build is killed by its timeout well before), are deleted. A concurrent build's files are kept;
- **one flag set** (:data:`CFLAGS`) and **one timeout** (:data:`COMPILE_TIMEOUT_S`); the only
  choice a caller has is the optimisation level (``opt_level``, default 3): a lower level compiles
  a very large generated source several times faster, and runs it somewhat slower;
- **only trusted files are loaded** (:func:`check_trusted`): the cache directory and each library
  must belong to the user and not be writable by group or others, else a :class:`CompileError`
  (a library there would run as the user's code);
- **one failure behaviour**: :class:`cauto_opt.errors.CompileError` with the reason (no compiler,
  compiler failed with its output, timeout, library did not load). Callers that have a fallback
  catch it (``Evaluator.AUTO`` falls back to numpy); callers that asked for compiled code explicitly
  (``Evaluator.COMPILED``, ``Method.COMPILED``) let it propagate. A failed build is remembered for
  the rest of the process (per library hash), so a fallback path does not retry the compiler on
  every call; :func:`clear_memo` forgets it.

:func:`compiled_batch` builds on it: a C loop that evaluates a function ``f(x (nx,), p (np,)) ->
(y_0, y_1, ...)`` on m rows of x with one shared p, the batch evaluator of any model whose
coordinate vector has any size.
"""

from __future__ import annotations

import contextlib
import ctypes
import hashlib
import json
import logging
import os
import re
import shutil
import socket
import stat
import subprocess
import tempfile
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from cauto_opt.errors import CompileError, InputError
from cauto_opt.progress import notice

__all__ = [
    "CACHE_ENV",
    "CFLAGS",
    "DEFAULT_OPT_LEVEL",
    "OPT_LEVELS",
    "cflags",
    "COMPILE_TIMEOUT_S",
    "CompiledBatch",
    "CompiledLibrary",
    "MANIFEST_FORMAT",
    "STALE_TEMP_AGE_S",
    "batch_opt_level",
    "cache_dir",
    "check_trusted",
    "c_source",
    "clear_memo",
    "compile_functions",
    "compile_source",
    "compiled_batch",
    "find_compiler",
    "manifest_path",
    "register_memo",
    "remove_stale_temporaries",
    "thread_count",
    "verify_library",
    "write_c_code",
]

_LOG = logging.getLogger(__name__)

#: Environment variable naming the cache directory of compiled libraries.
CACHE_ENV = "CAUTO_OPT_CACHE"
#: Environment variable naming the C compiler (tried before ``cc`` and ``gcc``).
COMPILER_ENV = "CC"
#: Flags of every build: optimised, position independent, shared; ``-fno-math-errno`` lets the
#: compiler inline sqrt without changing any result (no ``-ffast-math``: results stay IEEE exact).
CFLAGS: tuple[str, ...] = ("-O3", "-fPIC", "-shared", "-fno-math-errno")
#: Optimisation levels a caller may ask for (``-O<level>``; 3 is :data:`CFLAGS`).
OPT_LEVELS: tuple[int, ...] = (0, 1, 2, 3)
DEFAULT_OPT_LEVEL = 3
#: Seconds a single build may take (the IK solver, the largest generated source, takes a few).
COMPILE_TIMEOUT_S = 300
_OUTPUT_TAIL = 2000
#: Age [s] beyond which any temporary file in the cache directory is a leftover: a live build is
#: stopped by :data:`COMPILE_TIMEOUT_S` long before its files get this old.
STALE_TEMP_AGE_S = 2 * COMPILE_TIMEOUT_S + 60
#: Version of the manifest layout (a manifest of another version does not match: rebuilt).
MANIFEST_FORMAT = 1
_TEMP_SUFFIX = ".tmp"
#: Temporary names of this module: ``.<stem>.<host>.<pid>.<random>.tmp.<ext>``.
_TEMP_RE = re.compile(r"^\.(?P<stem>.+)\.(?P<host>[A-Za-z0-9-]+)\.(?P<pid>\d+)\.[A-Za-z0-9_]+\.tmp\.(?:c|so|json)$")
#: Temporary names of older versions (``tempfile.mkstemp``: ``.<stem>.<8 random>.<ext>``): by age only.
_LEGACY_TEMP_RE = re.compile(r"^\.(?P<stem>.+)\.[a-z0-9_]{8}\.(?:c|so)$")


#: Environment variable: threads of the compiled batch loops (default: the usable CPUs).
THREADS_ENV = "CAUTO_OPT_THREADS"
#: Most threads a compiled batch loop splits into.
MAX_THREADS = 8


def thread_count() -> int:
    """Threads for the compiled loops: ``$CAUTO_OPT_THREADS``, else the usable CPUs (at most MAX_THREADS).

    Raises
    ------
    InputError
        ``$CAUTO_OPT_THREADS`` is not a whole number >= 1.
    """
    raw = os.environ.get(THREADS_ENV)
    if raw:
        try:
            n = int(raw)
        except ValueError:
            n = 0
        if n < 1:
            raise InputError(THREADS_ENV, raw, "a whole number of threads >= 1")
        return n
    try:
        cpus = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cpus = os.cpu_count() or 1
    return max(1, min(cpus, MAX_THREADS))


def find_compiler() -> str | None:
    """Path of the C compiler: ``$CC``, else ``cc``, else ``gcc`` (the first found on PATH), or None."""
    for name in (os.environ.get(COMPILER_ENV), "cc", "gcc"):
        if name:
            path = shutil.which(name)
            if path:
                return path
    return None


def cache_dir() -> Path:
    """The cache directory (not created): ``$CAUTO_OPT_CACHE``, ``$XDG_CACHE_HOME/cauto_opt`` or ``~/.cache/cauto_opt``."""
    explicit = os.environ.get(CACHE_ENV)
    if explicit:
        return Path(explicit)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return Path(xdg if xdg else Path.home() / ".cache") / "cauto_opt"


def write_c_code(functions: Sequence[ca.Function], name: str, directory: str | Path, *, header: bool = False) -> Path:
    """Write the CasADi C code of ``functions`` as ``<directory>/<name>.c`` (and ``<name>.h`` if ``header``).

    ``name`` must be a C identifier: CasADi prefixes its internal symbols with it.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    cg = ca.CodeGenerator(f"{name}.c", {"with_header": header})
    for fn in functions:
        cg.add(fn)
    cg.generate(str(directory) + os.sep)
    return directory / f"{name}.c"


def c_source(functions: Sequence[ca.Function], name: str) -> str:
    """The CasADi C code of ``functions`` as one string (see :func:`write_c_code`)."""
    with tempfile.TemporaryDirectory() as tmp:
        return write_c_code(functions, name, tmp).read_text(encoding="utf-8")


@dataclass(frozen=True, eq=False)
class CompiledLibrary:
    """A compiled, cached and loaded shared library.

    Attributes
    ----------
    name : str
        Base name (the library file is ``<name>_<hash>.so``).
    path : Path
        The library in the cache directory.
    library : ctypes.CDLL
        The loaded library; look symbols up with ``getattr(library, symbol)``.
    """

    name: str
    path: Path
    library: ctypes.CDLL = field(repr=False)

    def symbol(self, symbol: str) -> Any:
        """The ctypes function ``symbol`` of the library."""
        return getattr(self.library, symbol)


#: Libraries loaded (or builds failed) in this process, by library path (which encodes the hash).
_MEMO: dict[Path, CompiledLibrary | CompileError] = {}
#: Cache directories swept of stale temporary files in this process.
_SWEPT: set[Path] = set()
#: Callers' own in-process memos (e.g. the compiled FK per tendon count), emptied by clear_memo.
_CALLER_MEMOS: list[dict[Any, Any]] = []


def register_memo(memo: dict[Any, Any]) -> dict[Any, Any]:
    """Register a caller's in-process memo of compiled objects so that :func:`clear_memo` empties it too."""
    _CALLER_MEMOS.append(memo)
    return memo


def clear_memo() -> None:
    """Forget the libraries loaded and the builds failed in this process (the disk cache stays).

    The compiler and the cache directory are looked up when a library is first requested; call
    this after changing ``$CC`` or ``$CAUTO_OPT_CACHE`` within a process (tests do).
    """
    _MEMO.clear()
    _SWEPT.clear()
    for memo in _CALLER_MEMOS:
        memo.clear()


def cflags(opt_level: int = DEFAULT_OPT_LEVEL) -> tuple[str, ...]:
    """The flags of a build at an optimisation level: :data:`CFLAGS` with ``-O<opt_level>``.

    Raises
    ------
    InputError
        ``opt_level`` not one of :data:`OPT_LEVELS`.
    """
    if isinstance(opt_level, bool) or opt_level not in OPT_LEVELS:
        raise InputError("opt_level", opt_level, f"one of {', '.join(str(k) for k in OPT_LEVELS)}")
    return (f"-O{opt_level}",) + CFLAGS[1:]


def _digest(source: str, compiler: str, flags: Sequence[str] = CFLAGS) -> str:
    h = hashlib.sha256()
    for part in (source, "\0".join(flags), compiler):
        h.update(part.encode())
        h.update(b"\0\0")
    return h.hexdigest()[:20]


def _host_tag() -> str:
    """This host's name reduced to ``[A-Za-z0-9-]`` (part of temporary names: pids are per host)."""
    return re.sub(r"[^A-Za-z0-9-]", "-", socket.gethostname() or "host")[:32] or "host"


def _temp_prefix(lib: Path) -> str:
    return f".{lib.stem}.{_host_tag()}.{os.getpid()}."


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError):
        return True  # exists (another user's), or cannot tell: keep its files
    return True


def remove_stale_temporaries(directory: Path, *, now: float | None = None) -> list[Path]:
    """Delete the temporary files that killed or crashed builds left in ``directory``; return them.

    A temporary file of this module names its builder's host and process id: it is stale if that
    host is this one and the process no longer exists, or (any host, and files of older versions
    that name no process) if it is older than :data:`STALE_TEMP_AGE_S`. The files of a build
    running concurrently (in another process or test worker) are never touched.
    """
    now = time.time() if now is None else now
    host = _host_tag()
    removed = []
    try:
        entries = list(os.scandir(directory))
    except OSError:
        return removed
    for entry in entries:
        name = entry.name
        m = _TEMP_RE.match(name)
        if m is None and _LEGACY_TEMP_RE.match(name) is None:
            continue
        try:
            st = entry.stat(follow_symlinks=False)
        except OSError:
            continue
        stale = now - st.st_mtime > STALE_TEMP_AGE_S
        if not stale and m is not None and m["host"] == host:
            stale = not _pid_alive(int(m["pid"]))
        if stale:
            with contextlib.suppress(FileNotFoundError):  # another process removed it first
                os.unlink(entry.path)
                removed.append(Path(entry.path))
    return removed


def manifest_path(lib: Path) -> Path:
    """The manifest of a cached library: ``<name>_<hash>.manifest.json`` next to ``<name>_<hash>.so``."""
    return lib.with_suffix(".manifest.json")


def _sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _expected_record(source: str, compiler: str, flags: Sequence[str]) -> dict[str, Any]:
    return {"format": MANIFEST_FORMAT, "source_sha256": hashlib.sha256(source.encode()).hexdigest(),
            "flags": list(flags), "compiler": compiler}  # fmt: skip


def verify_library(lib: Path, expected: dict[str, Any]) -> str | None:
    """Why the cached ``lib`` must not be loaded, or None if it matches its manifest.

    The manifest must exist, be one JSON object whose build record (format, source hash, flags,
    compiler) equals ``expected``, and record the size and sha256 of the library file as it is now.
    The library is hashed here, before anyone loads it: a truncated or replaced file is found
    without mapping it.
    """
    try:
        st = lib.lstat()
    except FileNotFoundError:
        return "missing"
    except OSError as exc:
        return f"it cannot be read ({exc.strerror or exc})"
    if stat.S_ISLNK(st.st_mode):
        return "it is a symbolic link"
    if not stat.S_ISREG(st.st_mode):
        return "it is not a regular file"
    man = manifest_path(lib)
    try:
        record = json.loads(man.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return "it has no manifest (built by an older version, or the build was interrupted)"
    except (OSError, UnicodeError, ValueError) as exc:
        return f"its manifest is unreadable ({exc.__class__.__name__})"
    if not isinstance(record, dict):
        return "its manifest is not a JSON object"
    for key, value in expected.items():
        if record.get(key) != value:
            return f"its manifest records another {key.replace('_', ' ')}"
    try:
        size = st.st_size
        digest = _sha256_file(lib)
    except OSError as exc:
        return f"it cannot be read ({exc.strerror or exc})"
    if size != record.get("library_bytes"):
        return f"it is {size} bytes, its manifest records {record.get('library_bytes')} (truncated or replaced)"
    if digest != record.get("library_sha256"):
        return "its sha256 differs from the one its manifest records (replaced)"
    return None


@contextlib.contextmanager
def _build_lock(lib: Path) -> Iterator[None]:
    """Hold the exclusive build lock of ``lib`` (``<name>_<hash>.lock``; a no-op without fcntl)."""
    try:
        import fcntl
    except ImportError:  # no POSIX locks: concurrent builders still never see partial files (rename)
        yield
        return
    fd = os.open(lib.with_suffix(".lock"), os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0), 0o600)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:  # another process builds it: say so, then wait for it
            with notice(f"cauto-opt: waiting for another process compiling {lib.name} (once, cached in {lib.parent})"):
                fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # releases the lock


def _write_atomic(path: Path, text: str, mode: int) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=_temp_prefix(path), suffix=f"{_TEMP_SUFFIX}.json")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _build(compiler: str, source: str, lib: Path, flags: Sequence[str] = CFLAGS) -> None:
    """Compile ``source`` into ``lib`` atomically (temporary names in the same directory, then
    rename) and record it in its manifest (written after the library, also by rename)."""
    lib.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
    check_trusted(lib.parent)
    prefix = _temp_prefix(lib)
    fd, tmp_c = tempfile.mkstemp(dir=lib.parent, prefix=prefix, suffix=f"{_TEMP_SUFFIX}.c")
    with os.fdopen(fd, "w", encoding="utf-8") as fh:
        fh.write(source)
    fd, tmp_so = tempfile.mkstemp(dir=lib.parent, prefix=prefix, suffix=f"{_TEMP_SUFFIX}.so")
    os.close(fd)
    cmd = (compiler, *flags, tmp_c, "-o", tmp_so, "-lm")
    try:
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=COMPILE_TIMEOUT_S)
        except subprocess.TimeoutExpired as exc:
            raise CompileError(f"compiling {lib.name} timed out after {COMPILE_TIMEOUT_S} s", cmd) from exc
        except OSError as exc:
            raise CompileError(f"running the C compiler {compiler} failed: {exc}", cmd) from exc
        if proc.returncode != 0:
            output = (proc.stderr or proc.stdout or "").strip()[-_OUTPUT_TAIL:]
            raise CompileError(f"compiling {lib.name} with {compiler} failed (exit status {proc.returncode}): {output or 'no output'}", cmd)
        os.chmod(tmp_so, 0o755)  # mkstemp made them private; a cache entry is an ordinary file
        os.chmod(tmp_c, 0o644)
        record = {**_expected_record(source, compiler, flags), "library_bytes": os.path.getsize(tmp_so),
                  "library_sha256": _sha256_file(Path(tmp_so))}  # fmt: skip
        os.replace(tmp_so, lib)  # atomic: nobody ever sees a partial library under the final name
        os.replace(tmp_c, lib.with_suffix(".c"))  # kept next to the library for inspection
        _write_atomic(manifest_path(lib), json.dumps(record, indent=1) + "\n", 0o644)
    finally:
        for tmp in (tmp_so, tmp_c):
            if os.path.exists(tmp):
                os.unlink(tmp)


def _notice(lib: Path, reason: str) -> contextlib.AbstractContextManager[None]:
    """What a build says on stderr while it runs (:func:`cauto_opt.progress.notice`: one line, on a
    terminal the elapsed time after it): a first build that it happens once, a rebuild of a
    mismatching cache entry why (that one even with ``CAUTO_OPT_PROGRESS=0``)."""
    if reason == "missing":
        return notice(f"cauto-opt: compiling {lib.name} (once, cached in {lib.parent})")
    return notice(f"cauto-opt: compile cache: {lib.name}: {reason}; rebuilding it", always=True)


def _ensure_built(compiler: str, source: str, lib: Path, flags: Sequence[str]) -> None:
    """Make ``lib`` a library that matches its manifest: check, else build under the build lock."""
    expected = _expected_record(source, compiler, flags)
    if lib.parent.is_dir():
        check_trusted(lib.parent)
        if lib.parent not in _SWEPT:  # once per process and directory: what killed builds left
            _SWEPT.add(lib.parent)
            remove_stale_temporaries(lib.parent)
        if verify_library(lib, expected) is None:
            return
    lib.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
    check_trusted(lib.parent)
    with _build_lock(lib):
        reason = verify_library(lib, expected)  # again: another process may have built it meanwhile
        if reason is None:
            return
        remove_stale_temporaries(lib.parent)
        _LOG.info("compiling %s with %s (%s)", lib, compiler, reason)
        with _notice(lib, reason):
            _build(compiler, source, lib, flags)
        reason = verify_library(lib, expected)
        if reason is not None:  # someone changed it between our rename and our check
            raise CompileError(f"the freshly built {lib} does not match its manifest: {reason}")


def check_trusted(path: Path) -> None:
    """Refuse a cache file or directory that someone else could have written (code would run from it).

    Trusted: owned by the current user (or root running as root) and not writable by group or others.
    On platforms without ownership (no ``os.getuid``) every path is trusted.

    Raises
    ------
    CompileError
        Naming the path, its owner and mode, and what to do.
    """
    getuid = getattr(os, "getuid", None)
    if getuid is None:
        return
    st = path.lstat()
    if path.is_symlink():
        raise CompileError(f"refusing the compile cache entry {path}: it is a symbolic link (remove it)")
    if st.st_uid != getuid() or st.st_mode & 0o022:
        raise CompileError(
            f"refusing the compile cache entry {path}: owner uid {st.st_uid}, mode {st.st_mode & 0o777:o}; "
            f"only files of uid {getuid()} not writable by group or others are loaded "
            f"(remove it, or point ${CACHE_ENV} at a private directory)"
        )


def compile_source(source: str, name: str, *, opt_level: int = DEFAULT_OPT_LEVEL) -> CompiledLibrary:
    """Compile a complete C translation unit once (cached on disk by content hash) and load it.

    Parameters
    ----------
    source : str
        The C code (CasADi-generated code plus any driver code).
    name : str
        Base name of the library file.
    opt_level : int
        Optimisation level (one of :data:`OPT_LEVELS`; part of the cache key).

    Raises
    ------
    CompileError
        No C compiler, the build failed or timed out, or the library does not load. A failure is
        remembered for this process (see :func:`clear_memo`).
    """
    flags = cflags(opt_level)
    compiler = find_compiler()
    if compiler is None:
        raise CompileError(f"no C compiler found (set ${COMPILER_ENV}, or install cc or gcc)")
    lib = cache_dir() / f"{name}_{_digest(source, compiler, flags)}.so"
    known = _MEMO.get(lib)
    if isinstance(known, CompileError):
        raise CompileError(known.reason, known.command)  # a fresh exception: no traceback pile-up
    if known is not None:
        return known
    try:
        _ensure_built(compiler, source, lib, flags)
        check_trusted(lib.parent)
        check_trusted(lib)
        check_trusted(manifest_path(lib))
        try:
            handle = ctypes.CDLL(str(lib))
        except OSError as exc:
            raise CompileError(f"loading {lib} failed: {exc}") from exc
    except CompileError as exc:
        _MEMO[lib] = exc
        raise
    except OSError as exc:  # cache directory not writable, disk full, ...
        err = CompileError(f"building {lib} failed: {exc}")
        _MEMO[lib] = err
        raise err from exc
    result = CompiledLibrary(name, lib, handle)
    _MEMO[lib] = result
    return result


def compile_functions(
    functions: Sequence[ca.Function], extra_code: str = "", name: str | None = None, *, opt_level: int = DEFAULT_OPT_LEVEL
) -> CompiledLibrary:
    """Generate the C code of CasADi ``functions``, append ``extra_code`` (a C driver), compile, cache, load.

    Each function ``f`` is the symbol ``f.name()`` in the library with CasADi's calling convention
    ``int f(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem)``
    plus ``f_work``, ``f_incref``, ``f_checkout`` etc.; ``extra_code`` is compiled in the same
    translation unit and may call them directly.

    Parameters
    ----------
    functions : sequence of casadi.Function
    extra_code : str
        C code appended to the generated code.
    name : str, optional
        Base name of the library and prefix of CasADi's internal symbols (a C identifier); defaults
        to the name of the first function.
    opt_level : int
        Optimisation level (see :func:`compile_source`).

    Raises
    ------
    CompileError
        See :func:`compile_source`.
    """
    if not functions:
        raise ValueError("compile_functions needs at least one casadi.Function")
    cflags(opt_level)  # refuse a bad level before generating any code
    name = name or functions[0].name()
    return compile_source(c_source(functions, name) + extra_code, name, opt_level=opt_level)


_BATCH_DRIVER = r"""
/* Batch loop: row i of x (stride %(nx)d) with the shared p; output j of row i at out[j] + i * sz_out[j]. */
CASADI_SYMBOL_EXPORT int %(name)s_batch(const casadi_real* x, const casadi_real* p, casadi_real** out, long m) {
  static const long sz_out[%(n_out)d] = {%(sz_out)s};
  const casadi_real* arg[%(n_arg)d];
  casadi_real* res[%(n_res)d];
  casadi_int iw[%(n_iw)d + 1];
  casadi_real w[%(n_w)d + 1];
  long i;
  int j;
  for (j = 0; j < %(n_arg)d; ++j) arg[j] = 0;
  for (j = 0; j < %(n_res)d; ++j) res[j] = 0;
  for (i = 0; i < m; ++i) {
    arg[0] = x + %(nx)d * i;
    arg[1] = p;
    for (j = 0; j < %(n_out)d; ++j) res[j] = out[j] + sz_out[j] * i;
    if (%(name)s(arg, res, iw, w, 0)) return 1;
  }
  return 0;
}
"""


def _dense_vector_size(sp: ca.Sparsity, what: str) -> int:
    if not sp.is_dense() or not (sp.size2() == 1 or sp.size1() == 1):
        raise ValueError(f"{what} must be a dense vector, got sparsity {sp.size1()}x{sp.size2()} with {sp.nnz()} nonzeros")
    return int(sp.numel())


@dataclass(frozen=True, eq=False)
class CompiledBatch:
    """Compiled batch evaluation of ``f(x (nx,), p (np,)) -> (y_0 (s_0,), y_1 (s_1,), ...)``.

    Call it as ``batch(x, p, y_0, y_1, ...)`` with ``x`` of shape (m, nx), ``p`` of size np and
    preallocated outputs ``y_j`` holding ``m * s_j`` doubles each (any shape, e.g. (m, 4, 4) for a
    row-major 4x4 transform of 16 entries); all float64 and C-contiguous. The loop runs in C, so
    one call costs one ctypes transition however large m is.

    Attributes
    ----------
    library : CompiledLibrary
    name : str
        The CasADi function's name (the symbol ``<name>_batch`` is the loop).
    x_size, p_size : int
        Sizes of the batched and the shared input.
    out_sizes : tuple of int
        Entries of each output per row.
    """

    library: CompiledLibrary
    name: str
    x_size: int
    p_size: int
    out_sizes: tuple[int, ...]
    _fn: Any = field(repr=False)

    def __call__(self, x: np.ndarray, p: np.ndarray, *outputs: np.ndarray) -> None:
        """Evaluate every row of ``x`` with the shared ``p`` into ``outputs`` (see the class docstring)."""
        if x.ndim != 2 or x.shape[1] != self.x_size or x.dtype != np.float64 or not x.flags.c_contiguous:
            raise ValueError(f"x must be a C-contiguous float64 array of shape (m, {self.x_size}), got {x.dtype} {x.shape}")
        p = np.ascontiguousarray(p, dtype=np.float64)
        if p.size != self.p_size:
            raise ValueError(f"p must have {self.p_size} entries, got {p.size}")
        if len(outputs) != len(self.out_sizes):
            raise ValueError(f"expected {len(self.out_sizes)} output arrays, got {len(outputs)}")
        m = x.shape[0]
        ptrs = (ctypes.c_void_p * len(outputs))()
        for j, (y, size) in enumerate(zip(outputs, self.out_sizes, strict=True)):
            if y.size != m * size or y.dtype != np.float64 or not y.flags.c_contiguous:
                raise ValueError(f"output {j} must be a C-contiguous float64 array of {m} x {size} entries, got {y.dtype} {y.shape}")
            ptrs[j] = y.ctypes.data
        if self._fn(x.ctypes.data, p.ctypes.data, ptrs, m):
            raise RuntimeError(f"compiled batch evaluation of {self.name} failed")


#: Functions of more instructions than this compile at :data:`LARGE_FUNCTION_OPT_LEVEL` unless a
#: level is asked for: the C compiler's -O2/-O3 passes grow much faster than linearly on a very long
#: straight-line function (minutes for the vertebra chain's expanded statics), -O1 takes seconds
#: and runs it almost as fast. Every constant-curvature batch function is far below it.
LARGE_FUNCTION_INSTRUCTIONS = 20_000
LARGE_FUNCTION_OPT_LEVEL = 1


def batch_opt_level(function: ca.Function) -> int:
    """The optimisation level :func:`compiled_batch` uses for ``function`` by default: -O3, or
    :data:`LARGE_FUNCTION_OPT_LEVEL` above :data:`LARGE_FUNCTION_INSTRUCTIONS` instructions."""
    try:
        n = function.n_instructions()
    except RuntimeError:  # an MX function: its size is its calls', which compile separately
        return DEFAULT_OPT_LEVEL
    return LARGE_FUNCTION_OPT_LEVEL if n > LARGE_FUNCTION_INSTRUCTIONS else DEFAULT_OPT_LEVEL


def compiled_batch(function: ca.Function, *, opt_level: int | None = None) -> CompiledBatch:
    """Compile the C batch loop of ``function(x (nx,), p (np,)) -> (y_0, ...)`` (see :class:`CompiledBatch`).

    The function must have exactly two dense vector inputs, at least one dense vector output and
    need no memory object (an SX function, or an MX function without solver calls). Any sizes
    work, so each backbone model passes its own ``fk(q, params) -> (T (16,) row-major, l (n,))``.
    Build it once and keep it: code generation costs milliseconds (the compiled library itself is
    cached on disk and in memory). ``opt_level`` as :func:`compile_source`; default
    :func:`batch_opt_level` (-O3, -O1 for a very large function).

    Raises
    ------
    CompileError
        The library cannot be built (see :func:`compile_source`).
    ValueError
        ``function`` does not have that form.
    """
    name = function.name()
    if function.n_in() != 2 or function.n_out() < 1:
        raise ValueError(f"{name} must map (x, p) to one or more outputs, got {function.n_in()} inputs and {function.n_out()} outputs")
    nx = _dense_vector_size(function.sparsity_in(0), f"input 0 of {name}")
    n_p = _dense_vector_size(function.sparsity_in(1), f"input 1 of {name}")
    out_sizes = tuple(_dense_vector_size(function.sparsity_out(j), f"output {j} of {name}") for j in range(function.n_out()))
    driver = _BATCH_DRIVER % {
        "name": name,
        "nx": nx,
        "n_out": len(out_sizes),
        "sz_out": ", ".join(str(s) for s in out_sizes),
        "n_arg": function.sz_arg(),
        "n_res": function.sz_res(),
        "n_iw": function.sz_iw(),
        "n_w": function.sz_w(),
    }
    library = compile_functions([function], driver, name, opt_level=batch_opt_level(function) if opt_level is None else opt_level)
    fn = library.symbol(f"{name}_batch")
    fn.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.POINTER(ctypes.c_void_p), ctypes.c_long]
    fn.restype = ctypes.c_int
    return CompiledBatch(library, name, nx, n_p, out_sizes, fn)
