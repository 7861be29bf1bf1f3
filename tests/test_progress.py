"""Progress lines: counts, percentages, throttling on non-terminals, silence when disabled."""

import io

from cauto_opt.progress import SILENT, Progress, progress_enabled


class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_non_terminal_writes_first_and_final_line_only_within_interval():
    out = io.StringIO()
    with Progress("map", 4, enabled=True, stream=out, interval_s=3600) as p:
        for _ in range(4):
            p.advance()
    lines = out.getvalue().splitlines()
    assert lines[0].startswith("map: 1/4 (25 %)")
    assert lines[-1].startswith("map: 4/4 (100 %)")
    assert len(lines) == 2


def test_terminal_redraws_in_place_and_notes_step():
    out = _Tty()
    p = Progress("bench", 2, enabled=True, stream=out)
    p.advance(note="ik")
    assert out.getvalue().startswith("\r\x1b[2Kbench: 1/2 (50 %)") and "[ik]" in out.getvalue()
    p.close()
    p.close()
    assert out.getvalue().count("\n") == 1


def test_disabled_writes_nothing_and_env_switch(monkeypatch):
    out = io.StringIO()
    with Progress("x", 3, enabled=False, stream=out) as p:
        p.advance(3)
    assert out.getvalue() == "" and p.done == 3
    SILENT.advance()
    SILENT.close()
    monkeypatch.setenv("CAUTO_OPT_PROGRESS", "0")
    assert not progress_enabled(_Tty())
    monkeypatch.setenv("CAUTO_OPT_PROGRESS", "1")
    assert progress_enabled(io.StringIO())
    monkeypatch.delenv("CAUTO_OPT_PROGRESS")
    monkeypatch.delenv("CI", raising=False)
    assert progress_enabled(_Tty()) and not progress_enabled(io.StringIO())
    monkeypatch.setenv("CI", "true")
    assert not progress_enabled(_Tty())
    monkeypatch.setenv("CAUTO_OPT_PROGRESS", "1")
    assert progress_enabled(_Tty())
    assert SILENT.done == 0 and not SILENT._closed  # shared: it keeps no state


def test_bench_counts_selected_benchmarks_and_refuses_empty_selection(monkeypatch):
    import pytest

    import cauto_opt.bench as bench
    from cauto_opt.errors import InputError

    calls = []

    def fake(quick):
        calls.append(quick)
        return bench.BenchResult(1.0, 2.0, True, 1, "fake")

    monkeypatch.setattr(bench, "discover", lambda: {"a_one": fake, "a_two": fake, "b": fake})
    out = io.StringIO()
    p = Progress("bench", 0, enabled=True, stream=out, interval_s=0)
    res = bench.run_benchmarks(quick=True, select="a_", progress=p)
    assert list(res) == ["a_one", "a_two"] and calls == [True, True] and res["a_one"]["speedup"] == 2.0
    assert "bench: 2/2 (100 %)" in out.getvalue() and "[a_two]" in out.getvalue()
    with pytest.raises(InputError, match="a_one, a_two, b"):
        bench.run_benchmarks(select="zzz")
