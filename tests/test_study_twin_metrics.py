"""Twin metrics in studies: values against a direct twin replay, local and Dask
executors, option errors naming the field, no MuJoCo for the other metrics."""

import argparse
import math
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco")

from cauto_opt.analysis.trajectory import PlannerSettings, plan_point_to_point, planning_space  # noqa: E402
from cauto_opt.analysis.trajectory.commands import StaticsSettings, exact_commands  # noqa: E402
from cauto_opt.analysis.trajectory.shaping import shaper_for  # noqa: E402
from cauto_opt.cli.main import main  # noqa: E402
from cauto_opt.errors import InputError  # noqa: E402
from cauto_opt.model.servo import pulse_widths_from_servo_angles, servo_angles_from_pulse_widths  # noqa: E402
from cauto_opt.model.statics import Load, forward_statics  # noqa: E402
from cauto_opt.study import metrics as metrics_mod  # noqa: E402
from cauto_opt.study.evaluate import Status, evaluate_design  # noqa: E402
from cauto_opt.study.methods import analyse  # noqa: E402
from cauto_opt.study.metrics import METRICS, Metric, Provider  # noqa: E402
from cauto_opt.study.runner import ProgressMode, RunOptions, run_study  # noqa: E402
from cauto_opt.study.schema import TWIN_SETTLE_RANGE_S, load_study, study_from_dict  # noqa: E402
from cauto_opt.study.storage import DATABASE_NAME, StudyStore  # noqa: E402
from cauto_opt.twin.replay import MIN_STOP_S, ServoCommands, log_header, replay  # noqa: E402
from cauto_opt.twin.statics import twin_statics  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
TWIN_KEYS = [m.value for m, i in METRICS.items() if i.provider is Provider.TWIN]
THETA_DEG, SETTLE_S = 12.0, 0.6


def _study_dict(twin=None, metric="twin_residual_sway_m", constraints=()):
    data = {
        "study": {"name": "tw", "method": "grid"},
        "base": {"preset": "larmbot"},
        "variables": [{"field": "tendon_radius_m", "lower": 0.026, "upper": 0.034, "points": 2}],
        "objectives": [{"metric": metric, "sense": "minimize"}],
        "constraints": list(constraints),
        "evaluation": {"n_theta": 5, "n_phi": 8},
    }
    if twin is not None:
        data["twin"] = twin
    return data


def _direct(design, shaping, settle_s):
    """The excitation planned, quantised and replayed here by the planner and twin API directly,
    and reduced from the replay summary and log (not through cauto_opt.study.twin_metrics)."""
    space = planning_space(design)
    target = math.radians(THETA_DEG) * np.array([1.0, 0.0])
    shaper = shaper_for(space, shaping, target, rate_hz=100.0)
    tr = plan_point_to_point(space, np.zeros(2), target, PlannerSettings(rate_hz=100.0), shaper=shaper).trajectory
    pulses = pulse_widths_from_servo_angles(design, np.asarray(tr.servo_angles_rad), quantise=True)
    angles = np.clip(servo_angles_from_pulse_widths(design, pulses), 0.0, math.radians(design.servo_range_deg))
    cmds = ServoCommands(time_s=np.asarray(tr.time_s) - tr.time_s[0], angles_rad=angles)
    res = replay(design, cmds, settle_s=settle_s)
    s = res.summary
    changed = np.flatnonzero(np.any(angles[1:] != angles[:-1], axis=1))
    stop_s = float(cmds.time_s[changed[-1] + 1])
    [stop] = [st for st in s["stops"] if abs(st["start_s"] - stop_s) < 1e-9]
    hdr = log_header(design.n_tendons)
    ten = res.log[:, [hdr.index(f"tension{i + 1}_N") for i in range(design.n_tendons)]]
    moving = res.log[:, 0] <= stop_s + 1e-9
    return {
        "twin_residual_sway_m": 1e-3 * stop["amplitude_mm"],
        "twin_slack_fraction_moving": float(np.mean(np.any(ten[moving] < design.tension_min_N, axis=1))),
        "twin_peak_tension_N": max(s["tension_peak_N"]),
        "twin_tracking_error_m": 1e-3 * s["tracking_error_mm"]["max"],
    }


def _direct_model_error(design, poses_deg):
    """Largest {S} distance of the design's model from the twin under the planner's IK tensions
    (at the planner's pretension level: the command map may have raised the default)."""
    u = np.array([math.radians(t) * np.array([math.cos(math.radians(p)), math.sin(math.radians(p))]) for t, p in poses_deg])
    pretension = planning_space(design).commands.pretension_N
    ik = exact_commands(design, StaticsSettings(pretension_N=pretension), u)
    assert np.all(ik.ok)
    load = Load.from_design(design)
    worst = 0.0
    for f in ik.tensions_N:
        tw = twin_statics(design, tensions=f)
        model = forward_statics(design, f, load)
        worst = max(worst, float(np.linalg.norm(np.asarray(model.transform)[:3, 3] - tw.position)))
    return worst


@pytest.mark.parametrize("shaping", ["none", pytest.param("auto", marks=pytest.mark.slow)])
def test_twin_metrics_equal_a_direct_replay(shaping):
    """(a) Every twin metric of a study's design equals the figure of the twin replay of the same
    move computed directly; the model error equals a direct twin-vs-model statics comparison."""
    poses = [[6.0, 0.0], [12.0, 45.0]]
    twin = {"theta_deg": THETA_DEG, "settle_s": SETTLE_S, "model_error_poses_deg": poses}
    if shaping != "auto":  # "auto" is the default, as `cauto-opt trajectory --shaping`
        twin["shaping"] = shaping
    study = study_from_dict(_study_dict(twin, constraints=[{"metric": "twin_model_error_m", "max": 0.01}]))
    radius = 0.030
    r = evaluate_design(study, {"tendon_radius_m": radius})
    assert r.status is Status.OK, r.message
    assert set(TWIN_KEYS) <= set(r.metrics)
    design = study.base.replace(tendon_radius_m=radius)
    expected = _direct(design, shaping, SETTLE_S)
    for k, v in expected.items():
        assert r.metrics[k] == pytest.approx(v, rel=1e-12, abs=1e-15), (shaping, radius, k)
    assert r.metrics["twin_model_error_m"] == pytest.approx(_direct_model_error(design, poses), rel=1e-9)
    # the figures are those of a real move: the tendons pull, and the top is displaced by it
    assert 0.0 < r.metrics["twin_residual_sway_m"] < 0.05 and r.metrics["twin_peak_tension_N"] > design.tension_min_N


def test_default_shaping_is_the_cli_default():
    from cauto_opt.cli.cmd_trajectory import add_shaping_arguments

    p = argparse.ArgumentParser()
    add_shaping_arguments(p)
    assert study_from_dict(_study_dict()).twin.shaping == p.get_default("shaping")


def test_twin_metrics_only_when_named_and_the_rest_without_mujoco():
    """A study naming no twin metric evaluates without importing MuJoCo or the twin metrics module."""
    code = textwrap.dedent(
        """
        import sys
        from cauto_opt.study.evaluate import evaluate_design
        from cauto_opt.study.schema import study_from_dict
        data = {"study": {"name": "g"}, "base": {"preset": "larmbot"},
                "variables": [{"field": "tendon_radius_m", "lower": 0.02, "upper": 0.04, "points": 2}],
                "objectives": [{"metric": "theta_all_directions_rad"}], "evaluation": {"n_theta": 5, "n_phi": 8}}
        r = evaluate_design(study_from_dict(data), {"tendon_radius_m": 0.03})
        print(r.status.value, sorted(k for k in r.metrics if k.startswith("twin")),
              "mujoco" in sys.modules, "cauto_opt.study.twin_metrics" in sys.modules)
        """
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=REPO).stdout
    assert out.split() == ["ok", "[]", "False", "False"], out


def test_design_the_excitation_does_not_fit_fails_naming_the_field():
    """At r = 50 mm the workspace ends before 12 deg toward tendon 1: that design fails, the study goes on."""
    study = study_from_dict(_study_dict({"shaping": "none"}))
    r = evaluate_design(study, {"tendon_radius_m": 0.050})
    assert r.status is Status.FAILED
    assert "twin.theta_deg" in r.message and "for this design" in r.message, r.message


@pytest.mark.parametrize(
    ("key", "value", "field"),
    [
        ("shaping", "zvdd", "twin.shaping"),
        ("speed_fraction", 1.5, "twin.speed_fraction"),
        ("settle_s", 0.05, "twin.settle_s"),
        ("theta_deg", 20.0, "twin.theta_deg"),  # beyond bending_angle_max_deg = 15
        ("theta_deg", "12", "twin.theta_deg"),
        ("rate_hz", 5000.0, "twin.rate_hz"),
        ("payload_kg", -0.1, "twin.payload_kg"),
        ("model_error_poses_deg", [[6.0]], "twin.model_error_poses_deg[0]"),
        ("model_error_poses_deg", [], "twin.model_error_poses_deg"),
        ("thetadeg", 12.0, "twin.thetadeg"),
    ],
)
def test_invalid_twin_option_is_an_input_error_naming_the_field(key, value, field):
    """(c)"""
    with pytest.raises(InputError) as e:
        study_from_dict(_study_dict({key: value}))
    assert e.value.field == field and str(e.value).startswith(f"{field} = "), str(e.value)


def test_settle_minimum_is_the_replays_stop_length():
    assert TWIN_SETTLE_RANGE_S[0] == MIN_STOP_S  # a shorter settle would leave the replay no stop to measure


def test_cli_check_names_the_twin_field(tmp_path, capsys):
    f = tmp_path / "bad.toml"
    f.write_text((REPO / "studies" / "twin_sway.toml").read_text().replace('shaping = "none"', 'shaping = "fast"'))
    assert main(["study", "check", str(f)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "twin.shaping = 'fast'" in err[0], err


def test_twin_metric_refused_when_mujoco_is_missing(monkeypatch):
    monkeypatch.setitem(metrics_mod.PROVIDER_REQUIRES, Provider.TWIN, ("no_such_module_for_the_twin",))
    with pytest.raises(InputError) as e:
        study_from_dict(_study_dict())
    assert e.value.field == "objectives[0].metric" and "no_such_module_for_the_twin is not installed" in str(e.value)
    assert Metric.TWIN_RESIDUAL_SWAY.value not in e.value.allowed.split(": ", 1)[1]


STUDY = """
[study]
name = "{name}"
method = "grid"

[base]
preset = "larmbot"

[[variables]]
field = "tendon_radius_m"
lower = 0.026
upper = 0.034
points = 2

[[objectives]]
metric = "twin_residual_sway_m"
sense = "minimize"

[[constraints]]
metric = "twin_slack_fraction_moving"
max = 0.6

[twin]
shaping = "none"
settle_s = 0.5

[evaluation]
n_theta = 5
n_phi = 8
"""


def _stored(directory):
    with StudyStore(directory / DATABASE_NAME) as s:
        return {e.task.key: e for e in s.evaluations()}


@pytest.mark.slow
def test_study_with_twin_metrics_runs_local_and_on_dask(tmp_path):
    """(b) The same twin study through the local executor and a Dask cluster: same stored metrics,
    and the best design is the feasible one with the least twin sway."""
    distributed = pytest.importorskip("distributed")
    f = tmp_path / "tw.toml"
    f.write_text(STUDY.format(name="twdask"))
    study = load_study(f)
    local = run_study(study, RunOptions(results_dir=tmp_path / "local", workers=1, progress=ProgressMode.NEVER, report=False))
    a = _stored(local.directory)
    assert len(a) == 3 and all(e.result.status is Status.OK for e in a.values()), [e.result.message for e in a.values()]
    assert all(set(TWIN_KEYS) - {"twin_model_error_m"} <= set(e.result.metrics) for e in a.values())
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, protocol="tcp://", host="127.0.0.1",
                                  dashboard_address=None) as cluster:  # fmt: skip
        dask = run_study(study, RunOptions(results_dir=tmp_path / "dask", scheduler=cluster.scheduler_address,
                                           progress=ProgressMode.NEVER, report=False))  # fmt: skip
    assert dask.executor.startswith("dask ")
    b = _stored(dask.directory)
    assert set(a) == set(b)
    for k in a:
        assert a[k].values == b[k].values
        for m, v in a[k].result.metrics.items():
            assert b[k].result.metrics[m] == pytest.approx(v, rel=1e-12, abs=1e-15), (k, m)
    with StudyStore(local.directory / DATABASE_NAME) as s:
        res = analyse(study, s.evaluations())
    ok = [e for e in a.values() if e.result.metrics["twin_slack_fraction_moving"] <= 0.6]
    assert res.best is not None and ok
    best = min(ok, key=lambda e: e.result.metrics["twin_residual_sway_m"])
    assert res.best.values == best.values


def test_example_study_file_parses_and_is_small():
    study = load_study(REPO / "studies" / "twin_sway.toml")
    assert math.prod(v.points for v in study.variables) <= 10
    assert any(METRICS[o.metric].provider is Provider.TWIN for o in study.objectives)
    assert any(c.metric is Metric.TWIN_SLACK_FRACTION_MOVING for c in study.constraints)
