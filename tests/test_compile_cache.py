"""The one compile-and-cache helper: cache hits, a broken compiler, the generic batch driver."""

import os

import casadi as ca
import numpy as np
import pytest

import cauto_opt.model.kinematics as km
from cauto_opt.errors import CautoOptError, CompileError, InputError
from cauto_opt.model import compile_cache as cc
from cauto_opt.model.compiled import compiled_fk, fk_function

needs_compiler = pytest.mark.skipif(cc.find_compiler() is None, reason="no C compiler on this machine")


@pytest.fixture
def fresh_cache(tmp_path, monkeypatch):
    """An empty cache directory and empty in-process memos (restored afterwards)."""
    monkeypatch.setenv(cc.CACHE_ENV, str(tmp_path / "cache"))
    cc.clear_memo()
    yield tmp_path / "cache"
    cc.clear_memo()


def _toy_function(nx: int, n_p: int, name: str = "toy") -> ca.Function:
    """A nonlinear map of any input size: x (nx,), p (n_p,) -> (y0 (16,), y1 (nx // 2,)); a stand-in
    for a backbone model's fk with a 4N coordinate vector."""
    x, p = ca.SX.sym("x", nx), ca.SX.sym("p", n_p)
    y0 = ca.vertcat(*[ca.sin(x[i % nx] * p[i % n_p]) + ca.cos(x[(3 * i + 1) % nx]) * p[(i + 1) % n_p] for i in range(16)])
    y1 = ca.vertcat(*[ca.sqrt(1 + x[2 * i] ** 2) * ca.atan2(x[2 * i + 1], p[0] + 2) for i in range(nx // 2)])
    return ca.Function(name, [x, p], [y0, y1])


def test_cache_dir_and_compiler_lookup(monkeypatch, tmp_path):
    monkeypatch.setenv(cc.CACHE_ENV, str(tmp_path / "a"))
    assert cc.cache_dir() == tmp_path / "a"
    monkeypatch.delenv(cc.CACHE_ENV)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cc.cache_dir() == tmp_path / "xdg" / "cauto_opt"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert cc.cache_dir() == tmp_path / "home" / ".cache" / "cauto_opt"
    monkeypatch.setenv("CC", "false")
    assert cc.find_compiler() is not None and os.path.basename(cc.find_compiler()) == "false"


@needs_compiler
def test_second_build_is_a_cache_hit(fresh_cache, monkeypatch):
    """Same source, flags and compiler: the second call (new process memo) loads the cached .so."""
    fn = _toy_function(6, 3, "toy_hit")
    first = cc.compiled_batch(fn)
    assert first.library.path.parent == fresh_cache and first.library.path.name.startswith("toy_hit_")
    assert first.library.path.with_suffix(".c").is_file()  # source kept next to the library
    mtime = first.library.path.stat().st_mtime_ns
    assert not [p for p in fresh_cache.iterdir() if p.name.startswith(".")]  # no temporary left behind
    cc.clear_memo()  # as in a new process: only the disk cache remains

    def no_compile(*args, **kwargs):
        raise AssertionError("the compiler ran on a cache hit")

    monkeypatch.setattr(cc.subprocess, "run", no_compile)
    second = cc.compiled_batch(fn)
    assert second.library.path == first.library.path
    assert second.library.path.stat().st_mtime_ns == mtime
    # a different source is a different file (content hash), and would need the compiler
    with pytest.raises(AssertionError, match="compiler ran"):
        cc.compiled_batch(_toy_function(8, 3, "toy_hit"))


@needs_compiler
def test_broken_compiler(fresh_cache, monkeypatch, design, rng):
    """$CC=false: CompileError with the reason; AUTO falls back to numpy, COMPILED raises, IK COMPILED raises."""
    monkeypatch.setenv("CC", "false")
    with pytest.raises(CompileError, match="failed") as info:
        cc.compiled_batch(_toy_function(4, 2, "toy_broken"))
    assert info.value.command is not None and os.path.basename(info.value.command[0]) == "false"
    assert not list(fresh_cache.glob("*.so")) and not [p for p in fresh_cache.iterdir() if p.name.startswith(".")]
    calls = []
    real_run = cc.subprocess.run
    monkeypatch.setattr(cc.subprocess, "run", lambda *a, **k: calls.append(a) or real_run(*a, **k))
    with pytest.raises(CompileError):  # the failure is remembered: no second compiler run
        cc.compiled_batch(_toy_function(4, 2, "toy_broken"))
    assert calls == []

    assert compiled_fk(design.n_tendons) is None
    with pytest.raises(CompileError, match="exit status"):
        compiled_fk(design.n_tendons, required=True)
    q = np.stack([rng.uniform(0, 0.4, 50), rng.uniform(0, 6.3, 50), rng.uniform(-1e-3, 1e-3, 50), rng.uniform(-0.2, 0.2, 50)], -1)
    t_auto, l_auto = km.forward_kinematics_from_configuration(design, q, evaluator=km.Evaluator.AUTO)
    t_np, l_np = km.forward_kinematics_from_configuration(design, q, evaluator=km.Evaluator.NUMPY)
    np.testing.assert_array_equal(t_auto, t_np)
    np.testing.assert_array_equal(l_auto, l_np)
    with pytest.raises(RuntimeError):
        km.forward_kinematics_from_configuration(design, q, evaluator=km.Evaluator.COMPILED)

    from cauto_opt.analysis.ik import Method, ik_solver

    ik_solver.cache_clear()  # a solver built by an earlier test would be returned without compiling
    with pytest.raises(CautoOptError, match="Method.COMPILED.*Method.SQP"):
        ik_solver(design, method=Method.COMPILED)
    ik_solver.cache_clear()  # and none built with the broken compiler stays for later tests


def test_no_compiler(fresh_cache, monkeypatch, design):
    monkeypatch.setattr(cc, "find_compiler", lambda: None)
    with pytest.raises(CompileError, match="no C compiler"):
        cc.compiled_batch(_toy_function(4, 2, "toy_none"))
    assert compiled_fk(design.n_tendons) is None


@needs_compiler
@pytest.mark.parametrize("nx", [4, 12, 32])
def test_generic_batch_driver_matches_casadi(fresh_cache, nx):
    """Any coordinate size (4N entries for N = 1, 3, 8): the C loop equals the CasADi Function row by row."""
    seed = 9008 + nx
    print(f"seed = {seed}")
    rng = np.random.default_rng(seed)
    fn = _toy_function(nx, 5, f"toy_{nx}")
    batch = cc.compiled_batch(fn)
    assert (batch.x_size, batch.p_size, batch.out_sizes) == (nx, 5, (16, nx // 2))
    m = 257
    x = rng.normal(size=(m, nx))
    p = rng.normal(size=5)
    y0, y1 = np.full((m, 4, 4), np.nan), np.full((m, nx // 2), np.nan)
    batch(x, p, y0, y1)
    ref0, ref1 = fn.map(m)(x.T, np.tile(p[:, None], (1, m)))
    np.testing.assert_allclose(y0.reshape(m, 16), np.asarray(ref0).T, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(y1, np.asarray(ref1).T, rtol=1e-14, atol=1e-14)
    with pytest.raises(ValueError, match="shape"):
        batch(np.asfortranarray(x), p, y0, y1)
    with pytest.raises(ValueError, match="output 1"):
        batch(x, p, y0, y1[:-1])


@needs_compiler
def test_fk_function_through_the_generic_driver(fresh_cache, design, rng):
    """compiled_batch(fk_function(n)) is the compiled_fk(n) evaluator; both match the numpy model."""
    n = design.n_tendons
    q = np.stack([rng.uniform(0, 0.4, 300), rng.uniform(0, 6.3, 300), rng.uniform(-1e-3, 1e-3, 300), rng.uniform(-0.2, 0.2, 300)], -1)
    t, ell = np.empty((300, 4, 4)), np.empty((300, n))
    cc.compiled_batch(fk_function(n))(q, design.geometry_vector(), t, ell)
    t_np, l_np = km.forward_kinematics_from_configuration(design, q, evaluator=km.Evaluator.NUMPY)
    np.testing.assert_allclose(t, t_np, atol=1e-15)
    np.testing.assert_allclose(ell, l_np, atol=1e-15)
    fast = compiled_fk(n)
    assert fast is not None and fast.library.path == cc.compiled_batch(fk_function(n)).library.path
    assert compiled_fk(n) is fast  # memoised


def test_compiled_batch_rejects_other_signatures():
    x = ca.SX.sym("x", 3)
    with pytest.raises(ValueError, match="inputs"):
        cc.compiled_batch(ca.Function("one_in", [x], [x]))
    m = ca.SX.sym("m", 2, 2)
    with pytest.raises(ValueError, match="dense vector"):
        cc.compiled_batch(ca.Function("matrix_in", [m, x], [x]))


@needs_compiler
def test_untrusted_cache_entries_are_not_loaded(fresh_cache):
    """A library (or cache directory) writable by group/others could hold anyone's code: refused, not loaded."""
    fn = _toy_function(4, 2, "toy_trust")
    lib = cc.compiled_batch(fn).library.path
    cc.clear_memo()
    os.chmod(lib, 0o777)
    with pytest.raises(CompileError, match="refusing the compile cache entry"):
        cc.compiled_batch(fn)
    os.chmod(lib, 0o755)
    cc.clear_memo()
    os.chmod(fresh_cache, 0o777)
    with pytest.raises(CompileError, match="not writable by group or others"):
        cc.compiled_batch(fn)
    os.chmod(fresh_cache, 0o700)
    cc.clear_memo()
    assert cc.compiled_batch(fn).library.path == lib  # trusted again: loaded from the cache


@needs_compiler
def test_opt_level_is_part_of_the_cache_key(fresh_cache):
    """-O1 builds its own library (the flags are in the content hash) with the same results as the
    default -O3 (no -ffast-math: IEEE arithmetic at every level); the default is CFLAGS."""
    fn = _toy_function(6, 3, "toy_opt")
    default, o3, o1 = cc.compiled_batch(fn), cc.compiled_batch(fn, opt_level=3), cc.compiled_batch(fn, opt_level=1)
    assert cc.cflags() == cc.CFLAGS and cc.cflags(1)[0] == "-O1"
    assert o3.library.path == default.library.path != o1.library.path
    rng = np.random.default_rng(9101)
    x, p = rng.normal(size=(64, 6)), rng.normal(size=3)
    outs = [(np.empty((64, 16)), np.empty((64, 3))) for _ in range(2)]
    default(x, p, *outs[0])
    o1(x, p, *outs[1])
    for a, b in zip(*outs, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-14, atol=1e-15)
    for bad in (4, -1, True, "3"):
        with pytest.raises(InputError, match="opt_level"):
            cc.compiled_batch(fn, opt_level=bad)


# --------------------------------------------------------------------------------------------------
# Trusting the disk: manifest verified before loading, stale temporaries, concurrent builders.
# Each load of a damaged library runs in a child process: loading it in the test process would crash
# the whole run (a truncated library dies with SIGBUS inside dlopen).
# --------------------------------------------------------------------------------------------------
_ANSWER_SOURCE = "int cauto_answer(void) { return 42; }\n"
_CHILD = """
import sys
from cauto_opt.model import compile_cache as cc
lib = cc.compile_source(sys.argv[1], "toy_disk")
print(lib.symbol("cauto_answer")(), lib.path)
"""


def _child(cache, source=_ANSWER_SOURCE, cc_path=None, **popen):
    import subprocess
    import sys

    env = dict(os.environ, **{cc.CACHE_ENV: str(cache)})
    if cc_path is not None:
        env["CC"] = str(cc_path)
    return subprocess.Popen([sys.executable, "-c", _CHILD, source], env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, **popen)  # fmt: skip


def _run_child(cache, **kw):
    proc = _child(cache, **kw)
    out, err = proc.communicate(timeout=120)
    return proc.returncode, out, err


def _temporaries(cache):
    return sorted(p.name for p in cache.iterdir() if p.name.startswith("."))


@needs_compiler
def test_manifest_records_the_library(fresh_cache):
    """The manifest next to the library holds the sha256 and size of the file (recomputed here with
    hashlib on the file itself) and the build record."""
    import hashlib
    import json

    lib = cc.compile_source(_ANSWER_SOURCE, "toy_manifest")
    record = json.loads(cc.manifest_path(lib.path).read_text())
    data = lib.path.read_bytes()
    assert record["library_sha256"] == hashlib.sha256(data).hexdigest() and record["library_bytes"] == len(data)
    assert record["source_sha256"] == hashlib.sha256(_ANSWER_SOURCE.encode()).hexdigest()
    assert record["flags"] == list(cc.CFLAGS) and record["compiler"] == cc.find_compiler()
    assert cc.verify_library(lib.path, {k: record[k] for k in ("format", "source_sha256", "flags", "compiler")}) is None


@needs_compiler
def test_truncated_library_is_rebuilt_not_loaded(tmp_path):
    """A cached library cut short (a full disk, a killed copy) is found by its hash and rebuilt with a
    one-line notice; loading it would end the process with SIGBUS (exit -7, no message)."""
    cache = tmp_path / "cache"
    code, out, err = _run_child(cache)
    assert code == 0 and out.split()[0] == "42", err
    lib = next(cache.glob("toy_disk_*.so"))
    size = lib.stat().st_size
    with open(lib, "r+b") as fh:
        fh.truncate(size // 3)
    code, out, err = _run_child(cache)
    print(f"truncated to {size // 3} of {size} bytes: exit {code}, stderr {err!r}")
    assert code == 0 and out.split()[0] == "42", err
    notices = [line for line in err.splitlines() if "rebuilding" in line]
    assert len(notices) == 1 and lib.name in notices[0] and "truncated" in notices[0]
    assert lib.stat().st_size == size
    code, out, err = _run_child(cache)  # rebuilt once: a cache hit again, silently
    assert code == 0 and out.split()[0] == "42" and "rebuilding" not in err


@needs_compiler
def test_replaced_library_is_not_loaded(tmp_path):
    """A library replaced under its cached name (its constructor would run on load) is refused by
    its hash before dlopen and rebuilt; the constructor never runs."""
    import subprocess

    cache = tmp_path / "cache"
    assert _run_child(cache)[0] == 0
    lib = next(cache.glob("toy_disk_*.so"))
    marker = tmp_path / "constructor_ran"
    evil_c = tmp_path / "evil.c"
    evil_c.write_text('#include <stdio.h>\n__attribute__((constructor)) static void run(void) '
                      f'{{ FILE* f = fopen("{marker}", "w"); if (f) fclose(f); }}\n'
                      "int cauto_answer(void) { return 7; }\n")  # fmt: skip
    evil_so = tmp_path / "evil.so"
    subprocess.run([cc.find_compiler(), "-shared", "-fPIC", str(evil_c), "-o", str(evil_so)], check=True)
    os.chmod(evil_so, 0o755)
    os.replace(evil_so, lib)
    code, out, err = _run_child(cache)
    assert not marker.exists(), "the replaced library was loaded (its constructor ran)"
    assert code == 0 and out.split()[0] == "42", err
    assert "replaced" in err and "rebuilding" in err and len(err.strip().splitlines()) == 1


@needs_compiler
def test_leftovers_of_a_killed_compile_are_removed(tmp_path):
    """A build killed mid-compile leaves its temporary source and library; the next compile in that
    cache removes them (their process is gone), but keeps a running build's files and young files
    of older versions."""
    import signal
    import time

    cache = tmp_path / "cache"
    slow_cc = tmp_path / "slow_cc"
    started = tmp_path / "started"
    slow_cc.write_text(f"#!/bin/sh\ntouch {started}\nexec sleep 60\n")
    slow_cc.chmod(0o755)
    proc = _child(cache, cc_path=slow_cc, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while not started.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert started.exists(), "the slow compiler never ran"
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
    left = _temporaries(cache)
    print("left by the killed build:", left)
    assert any(n.endswith(".c") for n in left) and any(n.endswith(".so") for n in left)
    live = cache / f".toy_live_0123.{cc._host_tag()}.{os.getpid()}.abcd1234.tmp.so"  # a build running now
    live.write_bytes(b"")
    old_legacy, young_legacy = cache / ".toy_old_0123.abcd1234.so", cache / ".toy_new_0123.abcd1234.so"
    old_legacy.write_bytes(b"")
    young_legacy.write_bytes(b"")
    ancient = time.time() - cc.STALE_TEMP_AGE_S - 10
    os.utime(old_legacy, (ancient, ancient))
    cc.clear_memo()
    code, out, err = _run_child(cache)  # the real compiler: any build in this cache sweeps it
    assert code == 0, err
    assert _temporaries(cache) == sorted([live.name, young_legacy.name])


@needs_compiler
def test_two_processes_compile_the_same_library_at_once(tmp_path):
    """Two processes asking for the same library at the same moment both load it; the compiler runs
    once (the second builder waits on the build lock, then finds the library built)."""
    cache = tmp_path / "cache"
    log = tmp_path / "compiler_runs"
    slow_cc = tmp_path / "slow_cc"
    slow_cc.write_text(f"#!/bin/sh\necho run >> {log}\nsleep 1\nexec {cc.find_compiler()} \"$@\"\n")
    slow_cc.chmod(0o755)
    procs = [_child(cache, cc_path=slow_cc) for _ in range(2)]
    results = [(p.wait(timeout=120), *p.communicate()) for p in procs]
    print(results)
    for code, out, err in results:
        assert code == 0 and out.split()[0] == "42" and "rebuilding" not in err, err
    assert log.read_text().count("run") == 1
    assert _temporaries(cache) == []
