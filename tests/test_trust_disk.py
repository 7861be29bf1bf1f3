"""Nothing written through a symbolic link; numbers by one strict grammar; design stiffnesses within
sanity bounds. (The compile cache's manifest is tested in test_compile_cache.py.)"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

from cauto_opt.cli.main import main
from cauto_opt.errors import InputError
from cauto_opt.inputs import check_output_path
from cauto_opt.model.design import PRESETS, STANDARD_GRAVITY_M_S2, stiffness_bounds

REPO = Path(__file__).resolve().parents[1]
LARMBOT = PRESETS["larmbot"]


def _cli(argv, capsys):
    try:
        code = main(argv)
    except SystemExit as e:
        code = e.code
    out, err = capsys.readouterr()
    return code, out, err


def _refused(code, err, *needles):
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1 and "Traceback" not in err, err
    for n in needles:
        assert n in lines[0], (n, lines[0])


@pytest.fixture
def work(tmp_path, monkeypatch):
    """A working directory with a folder ``real/`` holding a file ``victim`` (what a link points to)."""
    (tmp_path / "real").mkdir()
    (tmp_path / "real" / "victim").write_text("precious\n")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("PWD", str(tmp_path))
    return tmp_path


_TINY_STUDY = """
[study]
name = "tiny"
method = "grid"
[base]
preset = "larmbot"
[[variables]]
field = "tendon_radius_m"
lower = 0.030
upper = 0.034
points = 2
[[objectives]]
metric = "theta_max_rad"
sense = "maximize"
"""


def test_study_run_refuses_a_symlinked_database(work, capsys):
    """``study run`` opened ``results/NAME/study.sqlite`` through a link and wrote SQLite pages into
    its target; now refused before the store is opened, the target untouched."""
    (work / "tiny.toml").write_text(_TINY_STUDY)
    (work / "results" / "tiny").mkdir(parents=True)
    (work / "results" / "tiny" / "study.sqlite").symlink_to(work / "real" / "victim")
    code, _out, err = _cli(["study", "run", "tiny.toml", "--no-report", "--progress", "never"], capsys)
    _refused(code, err, "--results", "study.sqlite", "symbolic link")
    assert (work / "real" / "victim").read_text() == "precious\n"
    # SQLite's companion file as a link: refused the same way
    (work / "results" / "tiny" / "study.sqlite").unlink()
    (work / "results" / "tiny" / "study.sqlite-wal").symlink_to(work / "real" / "victim")
    code, _out, err = _cli(["study", "run", "tiny.toml", "--no-report", "--progress", "never"], capsys)
    _refused(code, err, "study.sqlite-wal", "symbolic link")
    assert (work / "real" / "victim").read_text() == "precious\n"


def test_calibrate_plan_refuses_an_output_link(work, capsys):
    (work / "LINK.csv").symlink_to(work / "real" / "victim")
    code, _out, err = _cli(["calibrate", "plan", "--out", "LINK.csv"], capsys)
    _refused(code, err, "--out", "LINK.csv", "symbolic link")
    assert (work / "real" / "victim").read_text() == "precious\n"


@pytest.mark.parametrize("argv", [
    ["workspace", "--plot", "plots/w.png", "--n-theta", "3", "--n-phi", "4"],
    ["trajectory", "--path", "experiment", "--csv", "plots/t.csv"],
    ["calibrate", "plan", "--out", "plots/x.csv"],
    ["twin", "export", "--out", "plots/m.xml"],
    ["map", "--out", "plots/maps"],
    ["study", "run", "tiny.toml", "--results", "plots/results", "--no-report", "--progress", "never"],
], ids=lambda a: " ".join(a[:2]))  # fmt: skip
def test_a_symlinked_parent_folder_is_refused(work, capsys, argv):
    """Only the last component used to be checked: ``--plot plots/w.png`` with ``plots -> real``
    wrote into ``real/``. Every command that writes refuses a link anywhere in the path."""
    (work / "tiny.toml").write_text(_TINY_STUDY)
    (work / "plots").symlink_to(work / "real")
    code, _out, err = _cli(argv, capsys)
    _refused(code, err, "plots", "symbolic link")
    assert sorted(p.name for p in (work / "real").iterdir()) == ["victim"]


def test_a_link_inside_an_output_directory_is_refused(work, capsys):
    """``map --out DIR`` writes its own files into DIR by name: a link among them is refused."""
    (work / "maps").mkdir()
    (work / "maps" / "wrench_summary.json").symlink_to(work / "real" / "victim")
    code, _out, err = _cli(["map", "--out", "maps"], capsys)
    _refused(code, err, "--out", "wrench_summary.json", "symbolic link")


def test_the_working_directory_reached_through_a_link_is_exempt(tmp_path, monkeypatch):
    """A symlinked project or home folder one works in is the user's own: a relative path below it,
    and an absolute one through it, pass; a link below the working directory does not."""
    (tmp_path / "physical").mkdir()
    (tmp_path / "linked").symlink_to(tmp_path / "physical")
    monkeypatch.chdir(tmp_path / "linked")
    monkeypatch.setenv("PWD", str(tmp_path / "linked"))
    assert check_output_path("--plot", "out.png") == Path("out.png")
    assert check_output_path("--plot", tmp_path / "linked" / "out.png") == tmp_path / "linked" / "out.png"
    (tmp_path / "physical" / "sub").symlink_to(tmp_path)
    with pytest.raises(InputError, match="symbolic link"):
        check_output_path("--plot", "sub/out.png")
    with pytest.raises(InputError, match="symbolic link"):  # a link outside the working directory
        check_output_path("--plot", tmp_path / "linked" / ".." / "linked" / "out.png")
    # a dangling link as the output itself: refused too (it would create the file it names)
    (tmp_path / "physical" / "dangling.png").symlink_to(tmp_path / "nowhere.png")
    with pytest.raises(InputError, match="the output itself is a symbolic link"):
        check_output_path("--plot", "dangling.png")
    assert not (tmp_path / "nowhere.png").exists()


def test_system_links_in_the_root_are_exempt():
    """Root-owned links directly in ``/`` are the system's layout (merged /usr: /bin -> usr/bin)."""
    links = [p for p in Path("/").iterdir() if p.is_symlink() and p.lstat().st_uid == 0 and p.resolve().is_dir()]
    if not links:
        pytest.skip("no root-owned link in / on this system")
    check_output_path("--out", links[0] / "cauto_opt_never_written.txt")


# ------------------------------------------------------------------------------ numbers (CLI)
@pytest.mark.parametrize("argv, option", [
    (["workspace", "--n-phi=" + "1" * 400], "--n-phi"),
    (["workspace", "--n-phi=１２"], "--n-phi"),
    (["fk", "--theta=１２", "--phi=0"], "--theta"),
    (["fk", "--theta=٣", "--phi=0"], "--theta"),
    (["fk", "--theta=1_0", "--phi=0"], "--theta"),
    (["fk", "--theta=1e-400", "--phi=0"], "--theta"),
    (["statics", "--tensions", "1,1,1,1e-400"], "--tensions"),
    (["statics", "--tensions", "1,1,1,１"], "--tensions"),
    (["feasible", "--theta", "1_0", "--phi", "0"], "--theta"),
], ids=lambda v: v if isinstance(v, str) else " ".join(v)[:40])  # fmt: skip
def test_cli_numbers_outside_the_grammar_are_refused(argv, option, capsys):
    """Python's int/float take other scripts' digits, ``1_0`` and 400 digits, and turn 1e-400 into 0
    (``workspace --n-phi=<400 digits>`` died with 'Maximum allowed size exceeded', exit 1)."""
    code, _out, err = _cli(argv, capsys)
    _refused(code, err, option)
    assert "unexpected" not in err and "Maximum allowed size" not in err


def test_cli_numbers_in_the_grammar_still_parse(capsys):
    code, out, err = _cli(["fk", "--theta", "+1.5e1", "--phi", ".0", "--dl", "-0", "--json"], capsys)
    assert code == 0, err
    assert json.loads(out)["tendon_lengths_mm"]  # ran


# ----------------------------------------------------------------------- design stiffness bounds
@pytest.mark.parametrize("value", ["5e-324", "1e-9"])
def test_statics_with_a_vanishing_bending_stiffness_is_refused(tmp_path, capsys, value):
    """``statics`` with k_b = 5e-324 died of 'LinAlgError: Eigenvalues did not converge' (exit 1),
    with 1e-9 it exited 1 without a message; now the design is refused naming the key."""
    p = tmp_path / "weak.json"
    p.write_text(f'{{"preset": "larmbot", "bending_stiffness_Nm_per_rad": {value}}}')
    code, _out, err = _cli(["statics", "--design", str(p), "--tensions", "4,0.5,0.5,0.5"], capsys)
    _refused(code, err, "bending_stiffness_Nm_per_rad")


def test_stiffness_bounds_of_the_preset():
    """The bounds recomputed by hand from the preset's values (the rule of stiffness_bounds):
    bending/torsion reference max(50 N x 0.034 m, 0.8 kg g (0.129/3 + 0.080) m) = 1.7 N m/rad;
    axial (4 x 50 N + 0.8 kg g) / 0.129 m; tendon 50 N / 0.120 m; servo 50 N x 0.010 m."""
    g = STANDARD_GRAVITY_M_S2
    moment = max(50.0 * 0.034, 0.8 * g * (0.129 / 3 + 0.080))
    refs = {"bending_stiffness_Nm_per_rad": moment, "torsional_stiffness_Nm_per_rad": moment,
            "axial_stiffness_N_per_m": (4 * 50.0 + 0.8 * g) / 0.129, "tendon_stiffness_N_per_m": 50.0 / 0.120,
            "servo_stiffness_Nm_per_rad": 50.0 * 0.010}  # fmt: skip
    bounds = stiffness_bounds(LARMBOT)
    assert moment == pytest.approx(1.7)
    for key, ref in refs.items():
        lo, hi, _ = bounds[key]
        assert lo == pytest.approx(1e-3 * ref) and hi == pytest.approx(1e9 * ref), key
        LARMBOT.replace(**{key: 1.01 * lo})
        LARMBOT.replace(**{key: 0.99 * hi})
        for bad in (0.99 * lo, 1.01 * hi):
            with pytest.raises(InputError, match=key):
                LARMBOT.replace(**{key: bad})
    for key in ("tendon_stiffness_N_per_m", "servo_stiffness_Nm_per_rad"):
        assert math.isinf(getattr(LARMBOT.replace(**{key: math.inf}), key))  # rigid stays allowed
        with pytest.raises(InputError, match="inf for rigid"):
            LARMBOT.replace(**{key: 1e300})


def test_gravity_reference_is_where_the_straight_torso_stops_standing():
    """The gravity term of the bending reference, m g (L/3 + c_z), is the stiffness below which the
    straight single arc falls over under its carried mass (slack tendons, massless disks): checked
    with the statics solver's own stability verdict on either side. A 5 kg payload makes it the
    larger term, so it sets the lower bound."""
    from cauto_opt.model.statics import Load, forward_statics

    heavy = LARMBOT.replace(carried_mass_kg=5.0, vertebra_mass_kg=0.0, tendon_stiffness_N_per_m=math.inf,
                            servo_stiffness_Nm_per_rad=math.inf)  # fmt: skip
    critical = 5.0 * STANDARD_GRAVITY_M_S2 * (0.129 / 3 + 0.080)
    for factor, stands in ((0.97, False), (1.03, True)):
        d = heavy.replace(bending_stiffness_Nm_per_rad=factor * critical)
        res = forward_statics(d, np.zeros(4), Load.from_design(d))
        print(f"k_b = {factor} x {critical:.4f} N m/rad: stable {res.stable}, relative stiffness {res.relative_stiffness:.3g}")
        assert bool(res.stable) is stands
    assert stiffness_bounds(heavy)["bending_stiffness_Nm_per_rad"][0] == pytest.approx(1e-3 * critical)


def test_every_shipped_design_and_study_range_is_within_the_bounds():
    """The preset and every study's base design and stiffness ranges pass (the bounds refuse
    nonsense, not designs anyone uses)."""
    from cauto_opt.study.schema import load_study

    for path in sorted((REPO / "studies").glob("*.toml")):
        study = load_study(path)
        for v in study.variables:
            if "stiffness" in v.field:
                lo, hi, _ = stiffness_bounds(study.base)[v.field]
                assert lo <= v.lower and v.upper <= hi, (path.name, v.field)
    assert os.path.isdir(REPO / "studies")
