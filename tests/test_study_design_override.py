"""`cauto-opt study ... --design`: the base design is replaced, results go to their own directory."""

import json
import subprocess
import sys


def cli(*args):
    return subprocess.run([sys.executable, "-m", "cauto_opt", *args], capture_output=True, text=True, timeout=120)


def test_design_override_names_its_own_results(tmp_path):
    design = json.loads(cli("design", "--json").stdout)
    design.update(name="mine", tendon_radius_m=0.030)
    p = tmp_path / "mine.json"
    p.write_text(json.dumps(design))
    plain = json.loads(cli("study", "check", "studies/radius_sweep.toml", "--json").stdout)
    mine = json.loads(cli("study", "check", "studies/radius_sweep.toml", "--design", str(p), "--json").stdout)
    assert plain["study"] == "radius_sweep"
    assert mine["study"].startswith("radius_sweep__mine-") and mine["tasks"] == plain["tasks"]
    # a different design of the same name gets a different directory
    design["tendon_radius_m"] = 0.031
    p.write_text(json.dumps(design))
    other = json.loads(cli("study", "check", "studies/radius_sweep.toml", "--design", str(p), "--json").stdout)
    assert other["study"] != mine["study"]


def test_bad_design_override_exit_2():
    out = cli("study", "check", "studies/radius_sweep.toml", "--design", "nope")
    assert out.returncode == 2 and "--design" in out.stderr and "Traceback" not in out.stderr
