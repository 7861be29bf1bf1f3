"""Interactive views of the report (plotly): each figure against the stored data it draws, the
report's page (the library once, inline, offline), and the page drawn by headless Chromium."""

import json
import math
import re
import shutil
import subprocess
import textwrap
from html import unescape as html_unescape

import numpy as np
import pytest

from cauto_opt.report import interactive as ia
from cauto_opt.report.build import report_run
from cauto_opt.study.evaluate import Status
from cauto_opt.study.methods import analyse
from cauto_opt.study.runner import ProgressMode, RunOptions, run_study
from cauto_opt.study.schema import load_study, study_as_stored
from cauto_opt.study.storage import DATABASE_NAME, StudyStore

STUDY = """
[study]
name = "inter"
title = "Interactive views test"
method = "pareto"

[base]
preset = "larmbot"

[[variables]]
field = "tendon_radius_m"
lower = 0.02
upper = 0.03
points = 2

[[variables]]
field = "tendon_length_max_m"
lower = 0.136
upper = 0.140
points = 2

[[load_cases]]
name = "upright"

[[load_cases]]
name = "tilted"
base_roll_deg = 10.0

[[objectives]]
metric = "wrench_theta_all_directions_rad"

[[objectives]]
metric = "servo_torque_needed_Nm"
sense = "minimize"

[evaluation]
n_theta = 6
n_phi = 12

[report]
extras = ["tendon_range"]
"""


@pytest.fixture(scope="module")
def study_dir(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("interactive")
    f = tmp / "inter.toml"
    f.write_text(textwrap.dedent(STUDY))
    return report_run(run_study(load_study(f), RunOptions(results_dir=tmp / "results", workers=1, progress=ProgressMode.NEVER))).directory


@pytest.fixture(scope="module")
def stored(study_dir):
    with StudyStore.open_existing(study_dir / DATABASE_NAME) as st:
        study = study_as_stored(st.get_meta("study_text"), st.get_meta("study_name"), st.get_meta("base_design"), src=str(study_dir))
        res = analyse(study, st.evaluations())
        return study, res, st.artifacts()


def _chain(n_frames=12, n_disks=5):
    """A synthetic stored chain: the disks on a line that leans over time."""
    t = np.linspace(0.0, 1.1, n_frames)
    z = np.linspace(0.0, 120.0, n_disks)
    disks = np.stack([np.stack([np.sin(ti) * z / 10, 0 * z, z], -1) for ti in t])
    return {"design": "synthetic", "chain": {"time_s": t.tolist(), "disks_mm": disks.tolist()}}


# --------------------------------------------------------------------------- figures against the stored data


def test_wrench_map_hover_shows_each_cells_margins_and_the_binding_limit_of_its_direction(stored):
    from cauto_opt.analysis.wrench.labels import binding_label

    study, res, arts = stored
    art = arts["wrench_map_baseline"]
    ev = next(e for e in res.evaluations if e.task.key == art["key"])
    fig = ia.figure_json(ia.wrench_map_figure(study, art, ev, "baseline"))
    m = art["workspace"]["map"]
    theta, phi = np.asarray(m["theta_rad"]), np.asarray(m["phi_rad"])
    cap = np.asarray(m["capacity_margin"], float).reshape(theta.size, phi.size)
    ten = np.asarray(m["tension_margin_N"], float).reshape(theta.size, phi.size)
    cells = [t for t in fig["data"] if t["type"] == "barpolar"]
    custom = [c for t in cells for c in t["customdata"]]
    assert len(custom) == theta.size * phi.size  # one cell per grid pose
    for t in cells:
        for word in ("capacity margin", "tension margin", "binding limit of this direction"):
            assert word in t["hovertemplate"]
    # the stored profile of the evaluation names what stops each direction (closed curve: last = first)
    binding = [binding_label(b) for b in ev.result.profiles["wrench_binding"]]
    bphi = np.asarray(ev.result.profiles["wrench_phi_rad"])
    for c in custom:
        i = int(np.argmin(np.abs(np.degrees(theta) - c[0])))
        j = int(np.argmin(np.abs(np.degrees(phi) - c[1])))
        assert c[3] == f"{cap[i, j]:.4g}" and c[4] == f"{ten[i, j]:.4g}"
        k = int(np.argmin(np.abs(np.degrees(bphi) - c[1])))
        assert c[7] == binding[k]
    # a direction's border is where its binding limit stops it (the profile's wrench-feasible angle)
    border = next(t for t in fig["data"] if t["type"] == "scatterpolar")
    assert np.allclose(border["r"][:-1], np.degrees(np.asarray(ev.result.profiles["wrench_theta_rad"])[:-1]))
    assert "tilted" in fig["layout"]["title"]["text"] and "upright" in fig["layout"]["title"]["text"]


def test_wrench_map_with_per_pose_labels_shows_the_poses_own_binding(stored):
    study, res, arts = stored
    art = json.loads(json.dumps(arts["wrench_map_best"]))
    shape = np.shape(art["workspace"]["map"]["capacity_margin"])
    art["workspace"]["map"]["binding"] = np.full(shape, "tension_max[2]").tolist()
    fig = ia.figure_json(ia.wrench_map_figure(study, art, None, "best"))
    cells = [t for t in fig["data"] if t["type"] == "barpolar"]
    assert all("binding at this pose" in t["hovertemplate"] for t in cells)
    assert {c[9] for t in cells for c in t["customdata"]} == {"tension max, tendon 2"}


def test_one_design_in_both_roles_has_one_map(stored):
    study, res, arts = stored
    same = {**arts, "wrench_map_best": arts["wrench_map_baseline"]}
    views = [v for v in ia.interactive_views(study, res, same) if v.key.startswith("wrench_")]
    assert [v.key for v in views] == ["wrench_baseline"] and "baseline = best" in views[0].note
    assert [v.key for v in ia.interactive_views(study, res, arts) if v.key.startswith("wrench_")] == ["wrench_baseline", "wrench_best"]


def test_workspace_surface_is_the_stored_surface_and_the_best_design_follows_its_stored_border(stored):
    from cauto_opt.analysis.workspace import geometric_workspace

    study, res, arts = stored
    fig = ia.workspace_figure(study, res, arts)
    surfaces = [t for t in fig.data if t.type == "surface"]
    s = arts["tendon_range"]["surface"]
    assert np.allclose(np.asarray(surfaces[0].z), 1e3 * np.asarray(s["positions"])[..., 2])
    assert res.best.task.key != res.baseline.task.key and len(surfaces) == 2
    # the best design's surface from its stored border: the grid geometric_workspace builds (independent)
    best = study.base.replace(**dict(res.best.values))
    ws = geometric_workspace(best, n_theta=21, n_phi=13)
    assert np.allclose(ia.border_surface_mm(best, ws.phi, ws.theta_max, 21), 1e3 * ws.positions, atol=1e-9)
    assert np.allclose(np.asarray(res.best.result.profiles["theta_max_rad"]), ws.theta_max)
    assert np.allclose(np.asarray(surfaces[1].x), 1e3 * ws.positions[..., 0], atol=1e-9)


def test_pareto_hover_names_every_design_variable_with_its_unit_the_objectives_and_status(stored):
    study, res, _ = stored
    fig = ia.figure_json(ia.pareto_figure(study, res))
    points = {t["name"]: t for t in fig["data"]}
    ok = [e for e in res.evaluations if e.result.status is Status.OK]
    assert sum(len(t["x"]) for t in points.values()) == len(ok)
    assert len(points["Pareto front"]["x"]) == len(res.pareto)
    texts = [x for t in points.values() for x in t["text"]]
    for e in ok:
        values = [f"tendon radius: {e.values['tendon_radius_m']:.4g} m", f"tendon length max: {e.values['tendon_length_max_m']:.4g} m"]
        assert sum(all(v in x for v in values) for x in texts) == 1, values
    for x in texts:
        assert "largest wrench-feasible bending angle in every direction" in x and " deg (maximize)" in x
        assert "N m (minimize)" in x and "status: ok, " in x
    assert any("on the Pareto front" in x for x in points["Pareto front"]["text"])
    # the x value is the first objective in display units (deg)
    e = res.pareto[0]
    assert math.isclose(points["Pareto front"]["x"][0], math.degrees(e.result.metrics["wrench_theta_all_directions_rad"]))


def test_chain_animation_has_a_frame_per_stored_instant_a_slider_and_play():
    twin = _chain(12, 5)
    fig = ia.chain_figure(twin)
    assert len(fig.frames) == 12
    assert np.allclose(fig.frames[3].data[0].z, np.asarray(twin["chain"]["disks_mm"])[3, :, 2])
    assert np.allclose(fig.frames[11].data[0].x, np.asarray(twin["chain"]["disks_mm"])[11, :, 0])
    steps = fig.layout.sliders[0].steps
    assert [s.args[0][0] for s in steps] == [f.name for f in fig.frames]
    labels = [b.label for b in fig.layout.updatemenus[0].buttons]
    assert labels == ["Play", "Pause"]
    # a twin stored before the chain existed has no view
    assert ia.chain_figure({"design": "old", "samples": {}}) is None and ia.chain_figure(None) is None


def test_chain_frames_are_the_replays_disks():
    """The stored chain replays the twin as ``replay`` does: its top disk is the logged {S} at the
    same instant (the log's row at time t is the state at t), the first frame the twin's equilibrium
    under the first command."""
    pytest.importorskip("mujoco")
    from cauto_opt.analysis.workspace import uniform_forward_kinematics
    from cauto_opt.model.design import PRESETS
    from cauto_opt.model.servo import servo_angles_from_tendon_lengths
    from cauto_opt.study.twin_extra import chain_frames
    from cauto_opt.twin.replay import replay
    from cauto_opt.twin.shaping import commands_of
    from cauto_opt.twin.statics import twin_statics

    d = PRESETS["larmbot"]
    q = np.array([[0, 0, -0.002, 0], [math.radians(6), 0.5, -0.002, 0], [math.radians(6), 2.0, -0.002, 0], [0, 0, -0.002, 0]])
    ang = servo_angles_from_tendon_lengths(d, uniform_forward_kinematics(d, q)[1].reshape(4, -1))
    cmds = commands_of(d, np.array([0.0, 0.15, 0.3, 0.45]), ang)
    log = replay(d, cmds, settle_s=0.1)
    ch = chain_frames(d, cmds, settle_s=0.1, max_frames=40)
    t, disks = np.asarray(ch["time_s"]), np.asarray(ch["disks_mm"])
    assert t.size == 40 and disks.shape == (40, d.vertebra_count + 1, 3) and math.isclose(t[-1], 0.55)
    tip = np.column_stack([log.column(c) for c in ("tip_x_mm", "tip_y_mm", "tip_z_mm")])
    k = np.round(t / 1e-3).astype(int)
    assert np.allclose(disks[:, -1], tip[k], atol=1e-9)
    assert np.ptp(disks[:, -1, 0]) > 5.0  # it moved
    assert np.allclose(disks[0, -1], 1e3 * twin_statics(d, servo_angles_rad=cmds.angles_rad[0]).position, atol=1e-6)
    assert np.allclose(disks[:, 0], 0.0)  # the base stays put
# --------------------------------------------------------------------------- the page


def _plotly_head():
    from plotly.offline import get_plotlyjs

    return get_plotlyjs()[:400]


def test_report_includes_plotly_once_inline_and_every_view(study_dir):
    html = (study_dir / "report.html").read_text(encoding="utf-8")
    assert html.count(_plotly_head()) == 1
    assert not re.findall(r"<script[^>]+src=", html)  # no external script
    page = re.sub(r"<script\b[^>]*>.*?</script>", "", html, flags=re.S)  # the page without the inline scripts
    assert not re.findall(r'(?:src|href)="(?:https?:)?//', page)  # nothing fetched from the network
    for key in ("workspace", "wrench_baseline", "wrench_best", "pareto"):
        div = ia.DIV_PREFIX + key
        assert f'id="{div}"' in html, key
        call = re.search(r'Plotly\.newPlot\(\s*"' + re.escape(div) + r'",\s*(\[.{200,}?\])', html, re.S)
        assert call, key
    assert ia.DIV_PREFIX + "twin_chain" not in html  # no twin stored
    # the interactive view sits just above its static figure
    assert html.index(ia.DIV_PREFIX + "pareto") < html.index('src="data:image/png;base64,', html.index(ia.DIV_PREFIX + "pareto"))
    assert html.index(ia.DIV_PREFIX + "workspace") < html.index("Workspace of the baseline endpoint")


_HOVER_JS = """<script>
window.addEventListener('load', function () {
  var out = [];
  [['wrench_baseline', 'polar'], ['pareto', 'xy']].forEach(function (v) {
    var gd = document.getElementById('DIV_PREFIX' + v[0]);
    Plotly.Fx.hover(gd, [{curveNumber: 0, pointNumber: 0}], v[1]);
    out.push(v[0] + ' => ' + Array.from(gd.querySelectorAll('.hoverlayer .hovertext')).map(function (n) { return n.textContent; }).join(' '));
  });
  var pre = document.createElement('pre'); pre.id = 'hover-result'; pre.textContent = out.join('\\n'); document.body.appendChild(pre);
});
</script>""".replace("DIV_PREFIX", ia.DIV_PREFIX)


def _chromium():
    return shutil.which("chromium") or shutil.which("chromium-browser")


def _run_chromium(args, page, tmp_path):
    exe = _chromium()
    cmd = [exe, "--headless=new", "--disable-gpu", "--no-sandbox", "--enable-logging=stderr", "--v=0",
           f"--user-data-dir={tmp_path / 'profile'}", "--virtual-time-budget=10000", *args, page.as_uri()]  # fmt: skip
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
    errors = [ln for ln in p.stderr.splitlines() if "Uncaught" in ln or "ERROR:CONSOLE" in ln]
    return p, errors


@pytest.mark.skipif(_chromium() is None, reason="headless Chromium not installed (Debian package: chromium)")
def test_chromium_draws_every_view_without_a_javascript_error(study_dir, stored, tmp_path):
    from PIL import Image

    p, errors = _run_chromium(["--dump-dom"], study_dir / "report.html", tmp_path)
    assert p.returncode == 0, p.stderr[-2000:]
    assert not errors, errors
    dom = p.stdout
    for key in ("workspace", "wrench_baseline", "wrench_best", "pareto"):
        start = dom.index(f'id="{ia.DIV_PREFIX}{key}"')
        end = dom.find("</details>", start)
        assert 'class="main-svg"' in dom[start:end], f"plotly did not draw {key}"
    # a page of the views alone (the chain too): the screenshot shows what plotly drew, nothing else
    study, res, arts = stored
    views = ia.interactive_views(study, res, {**arts, "twin": _chain()})
    page = tmp_path / "views.html"
    page.write_text("<!DOCTYPE html><html><head><meta charset='utf-8'>" + ia.plotly_script() + "</head><body style='margin:0'>"
                    + "".join(ia.view_html(v) for v in views) + "</body></html>", encoding="utf-8")  # fmt: skip
    # plotly's own hover labels (Plotly.Fx.hover) of the first cell of a map and the first design
    hover = page.with_name("hover.html")
    hover.write_text(page.read_text(encoding="utf-8").replace("</body>", _HOVER_JS + "</body>"), encoding="utf-8")
    p, errors = _run_chromium(["--dump-dom"], hover, tmp_path)
    assert not errors, errors
    result = html_unescape(re.search(r'<pre id="hover-result">(.*?)</pre>', p.stdout, re.S).group(1))
    labels = dict(ln.split(" => ", 1) for ln in result.splitlines())
    for word in ("capacity margin", "tension margin", "binding limit of this direction: "):
        assert word in labels["wrench_baseline"], labels
    for word in ("tendon radius: ", " m", "tendon length max: ", "(maximize)", "(minimize)", "status: ok"):
        assert word in labels["pareto"], labels
    shot = tmp_path / "shot.png"  # kept in pytest's temporary directory to look at
    p, errors = _run_chromium([f"--screenshot={shot}", "--window-size=1200,3600"], page, tmp_path)
    assert not errors, errors
    img = np.asarray(Image.open(shot).convert("L"), float)
    # the views one under the other (a summary line, then the figure's height): each has drawing in it
    top = 0
    for v in views:
        h = int(v.figure.layout.height)
        band = img[top + 80 : top + h - 40]
        assert band.std() > 10.0 and (band < 200).mean() > 0.002, f"{v.key} blank ({top} px down)"
        top += h + 22
