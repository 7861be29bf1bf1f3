"""Property-based tests (hypothesis) of every input boundary.

* the CLI's argument parsing and pre-checks (``cauto_opt.cli.main.main``): random command lines
  built from each subcommand's own options and hostile values; exit 0, 1 or 2, never a traceback,
  never an "unexpected" error, a refusal is one line;
* real runs of cheap commands (``fk`` values, ``design --design FILE`` with random file text);
* the design loader (:func:`design_from_dict`): a Design or :class:`InputError`, nothing else;
* the study loader (:func:`study_from_dict`, :func:`load_study`): a Study or :class:`InputError`;
* the serial parser (:func:`parse_reply`): a Reply or :class:`ProtocolError`; it accepts only
  canonical, checksummed text; valid replies round trip; any one damaged byte of a valid reply is
  refused; every host line the encoders make is accepted by the board emulator, whose replies the
  parser accepts.

About 3,600 generated cases in the default run (the ``max_examples`` below).
``CAUTO_OPT_FUZZ_SCALE=10`` multiplies every budget for a deeper run.
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import os
import tomllib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cauto_opt.cli import main as cli_main
from cauto_opt.drive.emulator import CHANNELS as BOARD_CHANNELS
from cauto_opt.drive.emulator import PULSE_ABS_MAX_US as BOARD_MAX_US
from cauto_opt.drive.emulator import PULSE_ABS_MIN_US as BOARD_MIN_US
from cauto_opt.drive.emulator import BoardLogic
from cauto_opt.drive.protocol import (
    MAX_LINE_BYTES,
    SEQ_MODULUS,
    ErrorCode,
    ProtocolError,
    Reply,
    checksum,
    encode_handshake,
    encode_limits,
    encode_pulses,
    encode_stop,
    frame,
    parse_reply,
)
from cauto_opt.errors import InputError
from cauto_opt.model.design import PRESETS, Design, design_from_dict, design_to_dict
from cauto_opt.study.schema import Study, load_study, study_from_dict

REPO = Path(__file__).resolve().parents[1]
SCALE = max(1, int(os.environ.get("CAUTO_OPT_FUZZ_SCALE", "1") or 1))


def budget(n: int):
    """Hypothesis settings: ``n`` examples (times the scale), no per-example deadline."""
    return settings(max_examples=n * SCALE, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                    HealthCheck.too_slow, HealthCheck.data_too_large])  # fmt: skip


# ------------------------------------------------------------------------------------- values
NUMBERS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-(10**30), 10**30).map(str),
    st.sampled_from(["0", "-0", "1e308", "-1e308", "1e-300", "nan", "inf", "-inf", "1_0", "0x10", "1e999", "5"]),
    st.sampled_from(["１２", "٣", "1e-400", "-1e-400", "5e-324", "1" * 400, "1." + "0" * 80, "+.5e-3", "5.", "1e-310"]),
)
HOSTILE = st.sampled_from(["", " ", "--", "-", "=", ",", ",,", "a" * 300, "\x00", "é", "$\\frac{$", "/dev/null",
                           "/sys/x.svg", "..", "../../x", "-5,0", "1,2,3,4,5,6", "1," * 50, "[", "{}", "garbage",
                           "tcp://x:1", "ucx://x", "sim", "experiment", "auto"])  # fmt: skip
LISTS = st.lists(NUMBERS, min_size=0, max_size=7).map(",".join)
VALUES = st.one_of(NUMBERS, HOSTILE, LISTS, st.text(max_size=20))


def _leaf_parsers() -> dict[tuple[str, ...], argparse.ArgumentParser]:
    out: dict[tuple[str, ...], argparse.ArgumentParser] = {}

    def walk(p: argparse.ArgumentParser, prefix: tuple[str, ...]) -> None:
        subs = [a for a in p._actions if isinstance(a, argparse._SubParsersAction)]
        if not subs and prefix:
            out[prefix] = p
        for a in subs:
            for name, sp in a.choices.items():
                walk(sp, (*prefix, name))

    walk(cli_main.build_parser(), ())
    return out


_REAL_BUILD_PARSER = cli_main.build_parser
LEAVES = _leaf_parsers()
OPTIONS = {k: sorted(s for a in p._actions for s in a.option_strings if s not in ("-h", "--help")) for k, p in LEAVES.items()}


def _stub_parser():
    """The real parser with every command's function replaced by a no-op: parsing and the pre-checks
    run (``precheck_args``: output paths, sizes, empty values), nothing is computed or opened."""
    parser = _REAL_BUILD_PARSER()

    def walk(p: argparse.ArgumentParser) -> None:
        subs = [a for a in p._actions if isinstance(a, argparse._SubParsersAction)]
        for a in subs:
            for sp in a.choices.values():
                walk(sp)
        if not subs:
            p.set_defaults(func=lambda args: 0)

    walk(parser)
    return parser


def run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    try:
        code = cli_main.main(argv)
    except SystemExit as e:  # argparse: usage errors (2), --help / --version (0)
        code = e.code if isinstance(e.code, int) else (0 if e.code is None else 2)
    _out, err = capsys.readouterr()
    return code, err


def assert_clean(argv: list[str], code: int, err: str) -> None:
    ctx = f"argv={argv!r}\nstderr={err[-2000:]}"
    assert code in (0, 1, 2), ctx
    assert "Traceback" not in err, ctx
    assert "unexpected" not in err, ctx  # main's catch-all for a bug
    if code == 2:
        assert len([ln for ln in err.splitlines() if ln.strip()]) == 1, ctx


@st.composite
def command_lines(draw) -> list[str]:
    leaf = draw(st.sampled_from(sorted(LEAVES)))
    argv = list(leaf)
    for _ in range(draw(st.integers(0, 6))):
        kind = draw(st.integers(0, 9))
        if kind <= 5 and OPTIONS[leaf]:
            opt = draw(st.sampled_from(OPTIONS[leaf]))
            if draw(st.booleans()):
                argv.append(f"{opt}={draw(VALUES)}")
            else:
                argv += [opt, draw(VALUES)]
        elif kind <= 7:
            argv.append(draw(VALUES))
        else:
            argv.append(draw(st.sampled_from(["--debug", "--version", "-h", "--json", "--nosuch"])))
    if draw(st.integers(0, 9)) == 0:
        argv.insert(0, "--debug")
    return argv


@budget(700)
@given(argv=command_lines())
def test_cli_parsing_never_a_traceback(argv, capsys, monkeypatch, tmp_path_factory) -> None:
    monkeypatch.chdir(tmp_path_factory.getbasetemp())
    monkeypatch.setattr(cli_main, "build_parser", _stub_parser)
    code, err = run(argv, capsys)
    assert_clean([a for a in argv if a != "--debug"] if code == 0 else argv, code, err)


@budget(300)
@given(theta=VALUES, phi=VALUES, extra=st.sampled_from([[], ["--dl"], ["--dphi"], ["--json"]]), val=VALUES)
def test_cli_fk_runs_never_a_traceback(theta, phi, extra, val, capsys) -> None:
    argv = ["fk", f"--theta={theta}", f"--phi={phi}"] + ([f"{extra[0]}={val}"] if extra[:1] in (["--dl"], ["--dphi"]) else extra)
    code, err = run(argv, capsys)
    assert_clean(argv, code, err)


# ------------------------------------------------------------------------------- design loader
PRESET = design_to_dict(PRESETS["larmbot"])
KEYS = sorted(k for k in PRESET if k != "sources")
JSONISH = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(-(10**20), 10**20), st.floats(allow_nan=True, allow_infinity=True),
              st.text(max_size=12)),
    lambda inner: st.one_of(st.lists(inner, max_size=6), st.dictionaries(st.text(max_size=6), inner, max_size=4)),
    max_leaves=12,
)  # fmt: skip


def _perturb(value, draw):
    """A value near a valid one: scaled, negated, wrong type, wrong length, or random."""
    choice = draw(st.integers(0, 6))
    if choice == 0:
        return draw(JSONISH)
    if isinstance(value, list):
        if choice == 1:
            return value[: draw(st.integers(0, len(value)))]
        return [(_perturb(v, draw) if draw(st.booleans()) else v) for v in value]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return draw(st.one_of(st.text(max_size=8), st.integers(), st.floats()))
    factor = draw(st.sampled_from([0.0, -1.0, 0.5, 2.0, 10.0, 1e6, 1e-6, math.inf, math.nan]))
    return value * factor if choice < 5 else draw(st.floats(allow_nan=True, allow_infinity=True))


@st.composite
def design_dicts(draw) -> dict:
    full = draw(st.booleans())
    data = copy.deepcopy({k: PRESET[k] for k in KEYS}) if full else {"preset": "larmbot"}
    for key in draw(st.lists(st.sampled_from(KEYS + ["preset", "nosuch_key", "sources"]), max_size=4)):
        data[key] = _perturb(PRESET.get(key, "larmbot"), draw)
    if draw(st.integers(0, 4)) == 0:
        data.pop(draw(st.sampled_from(sorted(data))), None)
    return data


@budget(500)
@given(data=design_dicts())
def test_design_loader_returns_a_design_or_input_error(data) -> None:
    try:
        d = design_from_dict(data, source="fuzz.json")
    except InputError as e:
        assert str(e) and "\n" not in str(e), repr(e)
        return
    assert isinstance(d, Design)
    # what loads round trips through the file format
    assert design_from_dict(json.loads(json.dumps(design_to_dict(d)))) == d


@budget(150)
@given(text=st.one_of(st.text(max_size=200), st.builds(json.dumps, design_dicts()),
                      st.binary(max_size=64).map(lambda b: b.decode("latin-1"))))  # fmt: skip
def test_cli_design_file_never_a_traceback(text, capsys, tmp_path_factory) -> None:
    p = tmp_path_factory.mktemp("d") / "fuzz.json"
    p.write_text(text, encoding="utf-8", errors="surrogatepass")
    argv = ["design", "--design", str(p), "--json"]
    code, err = run(argv, capsys)
    assert_clean(argv + [f"text={text[:200]!r}"], code, err)


# -------------------------------------------------------------------------------- study loader
STUDY_DICTS = [tomllib.loads(p.read_text()) for p in sorted((REPO / "studies").glob("*.toml"))]


@st.composite
def study_dicts(draw) -> dict:
    data = copy.deepcopy(draw(st.sampled_from(STUDY_DICTS)))
    for _ in range(draw(st.integers(1, 4))):
        table = draw(st.sampled_from(sorted(data)))
        sub = data[table]
        target = draw(st.sampled_from(sub)) if isinstance(sub, list) and sub else sub
        if isinstance(target, dict) and target and draw(st.integers(0, 5)):
            key = draw(st.sampled_from(sorted(target) + ["nosuch"]))
            target[key] = _perturb(target.get(key, 1.0), draw)
        else:
            data[table] = _perturb(sub if not isinstance(sub, dict) else 1.0, draw)
    return data


@budget(500)
@given(data=study_dicts())
def test_study_loader_returns_a_study_or_input_error(data) -> None:
    try:
        s = study_from_dict(data, source_text="", src="fuzz.toml")
    except InputError as e:
        assert str(e), repr(e)
        return
    assert isinstance(s, Study)


@budget(150)
@given(cut=st.integers(0, 4000), flip=st.integers(0, 4000), byte=st.integers(0, 255), pick=st.integers(0, 3))
def test_study_file_bytes_never_crash(cut, flip, byte, pick, tmp_path_factory) -> None:
    """Truncated and byte-flipped study files: a Study or InputError from load_study."""
    src = sorted((REPO / "studies").glob("*.toml"))[pick % len(STUDY_DICTS)].read_bytes()
    raw = bytearray(src[: cut % (len(src) + 1)] if cut % 3 == 0 else src)
    if raw:
        raw[flip % len(raw)] = byte
    p = tmp_path_factory.mktemp("s") / "fuzz.toml"
    p.write_bytes(bytes(raw))
    try:
        assert isinstance(load_study(p), Study)
    except InputError:
        pass


# ------------------------------------------------------------------------------- serial parser
def _sealed(text: str) -> bytes:
    """``text*HH\n`` with the XOR computed here (the fuzzer reaches the grammar past the checksum)."""
    x = 0
    for b in text.encode("latin-1"):
        x ^= b
    return text.encode("latin-1") + b"*%02X\n" % x


@budget(400)
@given(raw=st.one_of(st.binary(max_size=2 * MAX_LINE_BYTES),
                     st.text(alphabet="AE -0123456789*_ \r\nxX", max_size=40).map(str.encode),
                     st.text(alphabet="AE -0123456789*_ \r\nxXRANGESTATE\x01\xe9", max_size=40).map(_sealed)))  # fmt: skip
def test_reply_parser_returns_a_reply_or_protocol_error(raw) -> None:
    try:
        r = parse_reply(raw)
    except ProtocolError as e:
        assert str(e).startswith("reply b"), e  # names the line
        return
    assert isinstance(r, Reply) and r.kind in ("A", "E")
    # the parser accepts only the canonical, checksummed text of what it returns
    canon = " ".join([r.kind, str(r.seq), *r.payload])
    assert raw.rstrip(b"\r\n") == f"{canon}*{checksum(canon)}".encode() == r.line.encode(), raw
    assert raw in (frame(canon), frame(canon)[:-1] + b"\r\n")
    assert 0 <= r.seq < SEQ_MODULUS or (r.kind == "E" and r.seq == -1)
    assert r.kind == "A" or r.error_code is not None


WORD = st.text(alphabet=st.characters(min_codepoint=33, max_codepoint=126, exclude_characters="*"), min_size=1, max_size=8)
REPLY = st.one_of(
    st.tuples(st.just("A"), st.integers(0, SEQ_MODULUS - 1), st.lists(WORD, max_size=4)),
    st.tuples(st.just("E"), st.integers(-1, SEQ_MODULUS - 1),
              st.tuples(st.sampled_from([c.value for c in ErrorCode]), st.lists(WORD, min_size=1, max_size=4))
              .map(lambda t: [t[0], *t[1]])),
)  # fmt: skip


@budget(300)
@given(reply=REPLY, cr=st.booleans())
def test_valid_replies_round_trip(reply, cr) -> None:
    kind, seq, payload = reply
    raw = frame(" ".join([kind, str(seq), *payload]))
    raw = raw[:-1] + b"\r\n" if cr else raw
    r = parse_reply(raw)
    assert (r.kind, r.seq, r.payload) == (kind, seq, tuple(payload))


@budget(300)
@given(reply=REPLY, data=st.data())
def test_any_damaged_byte_of_a_reply_is_refused(reply, data) -> None:
    """One byte of a valid reply replaced by any other byte: always refused (the XOR checksum sees
    every single-byte change of the body; a changed checksum digit no longer matches; a changed
    line end is no line end)."""
    kind, seq, payload = reply
    raw = bytearray(frame(" ".join([kind, str(seq), *payload])))
    i = data.draw(st.integers(0, len(raw) - 1), label="position")
    b = data.draw(st.integers(0, 255).filter(lambda v: v != raw[i]), label="byte")
    raw[i] = b
    with pytest.raises(ProtocolError):
        parse_reply(bytes(raw))


@budget(300)
@given(seq=st.integers(0, SEQ_MODULUS - 1), pulses=st.lists(st.integers(0, 9999), min_size=1, max_size=15),
       channel=st.integers(1, 15), lo=st.integers(0, 9999), hi=st.integers(0, 9999))  # fmt: skip
def test_encoded_host_lines_are_framed_and_checksummed(seq, pulses, channel, lo, hi) -> None:
    for line in (encode_handshake(seq, len(pulses), 50), encode_limits(seq, channel, lo, hi),
                 encode_pulses(seq, pulses), encode_stop(seq)):  # fmt: skip
        assert line.endswith(b"\n") and len(line) <= MAX_LINE_BYTES
        body, star, check = line[:-1].decode("ascii").rpartition("*")
        assert star == "*" and check == checksum(body)
    # the board accepts the session the encoders produce (handshake, limits, one pulse line)
    n = min(len(pulses), BOARD_CHANNELS)
    board = BoardLogic()
    inside = [BOARD_MIN_US + p % (BOARD_MAX_US - BOARD_MIN_US + 1) for p in pulses[:n]]
    ok_lines = [encode_handshake(0, n, 50)] + [encode_limits(c, c, BOARD_MIN_US, BOARD_MAX_US) for c in range(1, n + 1)]
    ok_lines.append(encode_pulses(n + 1, inside))
    for line in ok_lines:
        reply, _accepted = board.line(line.rstrip(b"\n"))
        assert reply.startswith("A "), (line, reply)
        r = parse_reply(reply.encode() + b"\n")  # the host accepts the board's reply, checksum included
        assert r.kind == "A" and r.seq == int(line.split(b" ")[1].split(b"*")[0])


# ------------------------------------------------------------------------------ number grammar
_FLOAT_ALPHABET = "0123456789+-.eE_ x\u0663\uff11\u00b2"  # plus Arabic-Indic 3, fullwidth 1, superscript 2


def _grammar_oracle(text: str, integer: bool) -> bool:
    """Independent statement of the number grammar: Python's own float/int syntax restricted to the
    ASCII characters of a plain number, at most 64 characters, and (floats) a value the parsed
    double represents: finite, and 0 only if the decimal literal is exactly 0 (:mod:`decimal`),
    else at least the smallest normal double."""
    import sys
    from decimal import Decimal

    t = text.strip(" \t")
    if not t or len(t) > 64 or any(c not in ("0123456789+-" if integer else "0123456789+-.eE") for c in t):
        return False
    try:
        v = int(t) if integer else float(t)
    except ValueError:
        return False
    if integer:
        return True
    if math.isinf(v):
        return False
    return Decimal(t) == 0 or abs(v) >= sys.float_info.min


@budget(600)
@given(text=st.one_of(st.text(alphabet=_FLOAT_ALPHABET, max_size=12), st.floats().map(repr),
                      st.integers(-(10**80), 10**80).map(str),
                      st.builds(lambda m, e: f"{m}e{e}", st.integers(-999, 999), st.integers(-420, 420))),
       integer=st.booleans())  # fmt: skip
def test_number_grammar_matches_an_independent_oracle(text, integer) -> None:
    from cauto_opt.inputs import number_problem, parse_number

    expected = _grammar_oracle(text, integer)
    problem = number_problem(text, integer=integer)
    assert (problem is None) == expected, (text, integer, problem)
    if expected:
        v = parse_number("x", text, integer=integer)
        assert v == (int(text) if integer else float(text))
    else:
        with pytest.raises(InputError, match="^x = "):
            parse_number("x", text, integer=integer)


def _numeric_options() -> list[tuple[tuple[str, ...], str, bool]]:
    """(command, option, integer) of every option whose argparse type is a number."""
    out = []
    for leaf, p in LEAVES.items():
        for a in p._actions:
            if not a.option_strings or a.nargs == 0:
                continue
            integer = a.type is int
            if a.type is int or a.type is float or getattr(a.type, "__qualname__", "").startswith("finite_float"):
                out.append((leaf, a.option_strings[-1], integer))
    return out


NUMERIC_OPTIONS = _numeric_options()
BAD_NUMBERS = st.one_of(
    st.sampled_from(["１２", "٣", "1_0", "1e-400", "-1e-400", "1e400", "5e-324", "1" * 400, "nan", "inf", "0x10", "1,5", "²"]),
    st.builds(lambda d: d * 80, st.sampled_from("123456789")),
)


@budget(200)
@given(case=st.sampled_from(NUMERIC_OPTIONS), bad=BAD_NUMBERS)
def test_every_numeric_option_refuses_what_is_not_a_number(case, bad, capsys, monkeypatch, tmp_path_factory) -> None:
    """Every numeric option of every command (found from the parsers) refuses a value outside the
    grammar -- other scripts' digits, underscores, a literal that underflows to 0 or overflows, a
    number of hundreds of digits -- with exit 2 and one line naming the option."""
    leaf, option, _integer = case
    monkeypatch.chdir(tmp_path_factory.getbasetemp())
    monkeypatch.setattr(cli_main, "build_parser", _stub_parser)
    argv = [*leaf, f"{option}={bad}"]
    code, err = run(argv, capsys)
    assert_clean(argv, code, err)
    assert code == 2 and option in err, (argv, err)
    assert "Maximum allowed size" not in err


def test_numeric_options_were_found() -> None:
    """The discovery above sees the numeric options that once let bad numbers through (a test of the test)."""
    found = {(leaf[0], opt) for leaf, opt, _ in NUMERIC_OPTIONS}
    assert {("workspace", "--n-phi"), ("fk", "--theta"), ("study", "--scheduler-timeout"), ("calibrate", "--directions")} <= found
    assert len(NUMERIC_OPTIONS) > 40


@budget(200)
@given(key=st.sampled_from(["bending_stiffness_Nm_per_rad", "axial_stiffness_N_per_m", "carried_com_m", "tension_max_N"]),
       literal=st.sampled_from(["1e-400", "-1e-400", "1e400", "4e-320", "0." + "0" * 400 + "1"]),
       toml=st.booleans())  # fmt: skip
def test_design_file_numbers_that_do_not_fit_a_double_are_named(key, literal, toml, tmp_path_factory) -> None:
    """A float literal in a design file that underflows, overflows or loses its digits is refused
    naming its key (JSON and TOML), instead of entering the design as 0 or infinity."""
    from cauto_opt.model.design import design_from_file

    value = f"[0.0, {literal}, 0.08]" if key == "carried_com_m" else literal
    d = tmp_path_factory.mktemp("n")
    p = d / ("x.toml" if toml else "x.json")
    p.write_text(f'preset = "larmbot"\n{key} = {value}\n' if toml else f'{{"preset": "larmbot", "{key}": {value}}}')
    with pytest.raises(InputError) as info:
        design_from_file(p)
    print(p.read_text()[:120], "->", info.value)
    assert info.value.field.startswith(key)
    assert any(w in info.value.allowed for w in ("underflows", "overflows", "loses its digits", "characters")), info.value
