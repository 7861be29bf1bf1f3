"""Report figures and section text as a reader sees them: tick labels read back from the drawn
Text objects, legend colours per limit family, section titles, the payload sweep's wording and the
twin animation's frames."""

import re
from pathlib import Path

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402

REPORT = Path(__file__).resolve().parents[1] / "cauto_opt" / "report"


def _figures_drawn(monkeypatch):
    figs = []
    real_close = plt.close
    monkeypatch.setattr(plt, "close", lambda fig=None: (figs.append(fig), real_close(fig)))
    return figs


def _renderer(fig):
    """Draw a (possibly closed) figure on an Agg canvas; its renderer."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    return canvas.get_renderer()


def _tick_texts(fig):
    _renderer(fig)
    out = []
    for ax in fig.get_axes():
        for axis in (ax.xaxis, ax.yaxis):
            out += [t.get_text() for t in axis.get_majorticklabels() + axis.get_minorticklabels()]
    return [t for t in out if t]


# ------------------------------------------------------------------- log-axis tick labels


def test_mathtext_log_labels_become_unicode():
    """Matplotlib's own log formatter output (its mathtext strings, the reference) as plain text."""
    from cauto_opt.report.text import mathtext_to_unicode

    assert mathtext_to_unicode(r"$\mathdefault{10^{1}}$") == "10¹"
    assert mathtext_to_unicode(r"$\mathdefault{10^{-3}}$") == "10⁻³"
    assert mathtext_to_unicode(r"$\mathdefault{2\times10^{-1}}$") == "2×10⁻¹"
    assert mathtext_to_unicode("a$b") == "a$b"  # not a mathtext label: as typed


def test_shaped_figure_log_ticks_are_plain_text_with_mathtext_off(monkeypatch, tmp_path):
    """With mathtext off (user names shown as typed) the residual-sway axis still reads 10⁻², 10⁰ ...:
    the tick labels read back from the drawn figure hold no '$' and no 'mathdefault', and the decades
    are those of the data (1e-3 .. 10 mm)."""
    from cauto_opt.report.text import plain_matplotlib_text
    from cauto_opt.report.twin_sections import _plot_shaped

    t = np.linspace(0.0, 2.0, 50)
    series = {k: {"sway_time_s": t, "sway_mm": np.logspace(1, -3, 50) * f, "time_s": t, "min_tension_N": np.full(50, 3.0)}
              for k, f in (("none", 1.0), ("auto", 0.1))}  # fmt: skip
    shaper = {"kind": "zvd", "mode_Hz": 2.0, "design_frequency_Hz": 2.0, "damping_ratio": 0.05, "duration_s": 0.5, "mode_period_s": 0.5}
    sh = {"design": "d", "shaper": shaper, "series": series, "rows": {"none": {"stop_s": 0.5, "sway_mm": 10.0}, "auto": {"stop_s": 0.6, "sway_mm": 1.0}},
          "tension_min_N": 0.5}  # fmt: skip
    with matplotlib.rc_context():
        plain_matplotlib_text()
        figs = _figures_drawn(monkeypatch)
        _plot_shaped(sh, tmp_path)
        labels = _tick_texts(figs[0])
    assert labels and not [s for s in labels if "$" in s or "mathdefault" in s], labels
    sway_ticks = [t.get_text() for t in figs[0].axes[0].get_yticklabels() if t.get_text()]
    assert "10⁻²" in sway_ticks and "10⁰" in sway_ticks, sway_ticks


def test_save_figure_makes_any_log_axis_plain(tmp_path):
    """A log axis drawn by any report figure (and a log colour bar) is saved with plain labels."""
    from matplotlib.colors import LogNorm

    from cauto_opt.report.figures import save_figure
    from cauto_opt.report.text import UnicodeLogFormatter, plain_matplotlib_text

    with matplotlib.rc_context():
        plain_matplotlib_text()
        fig, ax = plt.subplots()
        mesh = ax.pcolormesh(np.logspace(0, 3, 16).reshape(4, 4), norm=LogNorm())
        cb = fig.colorbar(mesh)
        ax.set_xscale("log")
        ax.set_title("design a$\\frac{$b")  # a user name: shown as typed
        save_figure(fig, tmp_path, "x")
        labels = _tick_texts(fig)
        assert isinstance(cb.ax.yaxis.get_major_formatter(), UnicodeLogFormatter)
        assert ax.get_title() == "design a$\\frac{$b"
    assert not [s for s in labels if "$" in s or "mathdefault" in s], labels
    assert "10²" in labels


# ------------------------------------------------------------------- section text


_ISSUE = re.compile(r"issue\s*-?\s*\d+", re.IGNORECASE)


def test_report_text_names_no_issue_numbers():
    """No report module writes an internal issue number into the report (its source, every string)."""
    for path in REPORT.glob("*.py"):
        if path.name in ("measure.py", "readme.py"):  # the README's generator, not the report
            continue
        hits = _ISSUE.findall(path.read_text(encoding="utf-8"))
        assert not hits, (path.name, hits)


def test_section_titles_without_issue_numbers():
    from cauto_opt.report.twin_sections import _calibration_html, _shaped_html

    shaped = _shaped_html({"default_command": "cauto-opt trajectory", "design": "d", "default_error": "x"}, [], lambda c, p: "")
    cal = _calibration_html({"calibrated": False}, [], lambda c, p: "")
    assert "<h2>Shaped trajectories in the twin</h2>" in shaped
    assert "<h2>Calibrated design against the assumed one</h2>" in cal
    assert not _ISSUE.search(shaped + cal)


# ------------------------------------------------------------------- binding-limit legend


_RAW = ["bending_limit"] * 20 + ["tension_min[1]+tension_min[4]+tendon_length_min[3]"] * 6 \
    + ["tension_min[3]+tension_min[4]+tendon_length_min[1]"] * 5 + ["tension_min[1]+tension_min[4]+tendon_length_min[2]"] * 4 \
    + ["tension_max[1]"] * 3 + ["tension_max[2]"] * 2 + ["tendon_length_max[3]"] * 2 + ["tension_min[2]"]


def _hue(rgb):
    import colorsys

    from matplotlib.colors import to_rgb

    return colorsys.rgb_to_hls(*to_rgb(rgb))[0]


def test_binding_styles_one_hue_per_family_and_distinct_members():
    """The limits of one family (limit kind, or a tie of kinds) share one hue; families differ in
    hue; within a family no two members share both marker and colour (the tendons tell apart)."""
    from cauto_opt.analysis.wrench.plots import binding_family, binding_label, binding_styles

    labels = [binding_label(r) for r in _RAW]
    styles = binding_styles(labels)
    fams: dict[str, list[str]] = {}
    for lab in styles:
        fams.setdefault(binding_family(lab), []).append(lab)
    assert set(fams) == {"bending limit", "tension min + tendon length min", "tension max", "tendon length max", "tension min"}
    assert len(fams["tension min + tendon length min"]) == 3 and len(fams["tension max"]) == 2
    hues = {}
    for fam, labs in fams.items():
        if fam == "bending limit":
            continue  # grey: no hue
        hs = [_hue(styles[lab][0]) for lab in labs]
        assert max(hs) - min(hs) < 0.02, (fam, hs)
        hues[fam] = hs[0]
        assert len({styles[lab] for lab in labs}) == len(labs), fam
        assert len({styles[lab][1] for lab in labs}) == len(labs), fam  # a marker per member
    hv = sorted(hues.values())
    assert min(b - a for a, b in zip(hv, hv[1:], strict=False)) > 0.03, hues


def test_binding_figure_legend_groups_by_family(monkeypatch, tmp_path):
    """The drawn legend: one heading per family of several members, then its members, each in the
    family's hue (read back from the legend handles)."""
    from matplotlib.colors import to_rgb

    from cauto_opt.analysis.wrench.plots import binding_family, binding_label, binding_legend_handles, binding_styles

    labels = [binding_label(r) for r in _RAW]
    styles = binding_styles(labels)
    handles = binding_legend_handles(styles, labels)
    texts = [h.get_label() for h in handles]
    head = [t for t in texts if t.startswith("tension min + tendon length min, binding together")]
    assert len(head) == 1
    i = texts.index(head[0])
    members = texts[i + 1 : i + 4]
    assert all(binding_family(t.removeprefix("stops at: ")) == "tension min + tendon length min" for t in members), members
    colours = [to_rgb(h.get_markerfacecolor()) for h in handles[i + 1 : i + 4]]
    assert max(abs(_hue(c) - _hue(colours[0])) for c in colours) < 0.02
    assert "stops at: tension max, tendon 1" in texts and "tension max (shade and marker: which tendons)" in texts


# ------------------------------------------------------------------- polar maps


@pytest.fixture(scope="module")
def two_ws():
    import math

    from cauto_opt.analysis.wrench.maps import wrench_feasible_workspace
    from cauto_opt.analysis.wrench.problem import LoadCase
    from cauto_opt.model.design import PRESETS

    def ws(kg):
        return wrench_feasible_workspace(PRESETS["larmbot"], [LoadCase(payload_kg=kg, name=f"{kg:g} kg")], math.radians(3.0), math.radians(30.0))

    return ws(0.8), ws(1.6)


def test_polar_map_radial_labels_clear_of_border_and_colour_bar_clear_of_0deg(two_ws, monkeypatch, tmp_path):
    """Radial tick labels sit between the 45° and 90° spokes, none in the outer fifth of the radius
    (where the borders run); the colour bar leaves at least 0.1 inch beside the "0°" label (bounding
    boxes; matplotlib's default colour-bar padding leaves about 0.01 inch)."""
    from cauto_opt.analysis.wrench.plots import plot_wrench_maps

    figs = _figures_drawn(monkeypatch)
    plot_wrench_maps(two_ws[0], tmp_path, title="t: ")
    margin = figs[1]
    renderer = _renderer(margin)
    ax, cbar = margin.axes[0], margin.axes[1]
    rmax = ax.get_rmax()
    rt = [float(t) for t in ax.get_yticks()]
    assert rt and max(rt) <= 0.82 * rmax + 1e-9, (rt, rmax)
    assert 45.0 < ax.get_rlabel_position() < 90.0
    zero = next(t for t in ax.get_xticklabels() if t.get_text() == "0°")
    gap = cbar.get_window_extent(renderer).x0 - zero.get_window_extent(renderer).x1
    assert gap >= 0.1 * margin.dpi, gap


def test_maps_of_two_designs_are_one_figure_with_shared_scale_and_difference(two_ws, monkeypatch, tmp_path):
    """Small multiples: a row per quantity, a column per design and one for the difference; the two
    designs of a row share one colour scale (same limits), the difference is the cell-wise
    subtraction of the stored maps (the reference) on a scale centred on 0."""
    from cauto_opt.analysis.wrench.plots import MapQuantity, _values, plot_wrench_map_comparison

    figs = _figures_drawn(monkeypatch)
    qs = [MapQuantity.CAPACITY_MARGIN, MapQuantity.TENSION_MAX]
    paths = plot_wrench_map_comparison([("a\n(0.8 kg)", two_ws[0]), ("b\n(1.6 kg)", two_ws[1])], qs, tmp_path / "m.png")
    assert [p.name for p in paths] == ["m.png", "m.svg"]
    fig = figs[0]
    polar = [a for a in fig.axes if a.name == "polar"]
    assert len(polar) == 6
    for r in range(2):
        meshes = [polar[3 * r + c].collections[0] for c in range(3)]
        assert meshes[0].norm.vmin == meshes[1].norm.vmin and meshes[0].norm.vmax == meshes[1].norm.vmax
        d = np.asarray(meshes[2].get_array()).reshape(_values(two_ws[0], qs[r]).shape)
        want = _values(two_ws[1], qs[r]) - _values(two_ws[0], qs[r])
        np.testing.assert_allclose(d[np.isfinite(want)], want[np.isfinite(want)])
        assert meshes[2].norm.vmin == -meshes[2].norm.vmax
        assert polar[3 * r + 2].get_title().startswith("difference: b − a")
    assert len([a for a in fig.axes if a.name != "polar"]) == 4  # a shared bar per row + a bar per difference


# ------------------------------------------------------------------- a sweep over the carried mass

SWEEP = """
[study]
name = "payload_sweep"
title = "Payload sweep"
method = "grid"

[base]
preset = "larmbot"

[[variables]]
field = "carried_mass_kg"
lower = 0.0
upper = 2.0
points = 3

[[load_cases]]
name = "upright $x$"

[[objectives]]
metric = "wrench_feasible_fraction"
sense = "maximize"

[[objectives]]
metric = "tension_limit_needed_N"
sense = "minimize"

[evaluation]
n_theta = 6
n_phi = 12
"""


@pytest.fixture(scope="module")
def sweep_report(tmp_path_factory):
    from cauto_opt.report.build import report_run
    from cauto_opt.study.runner import ProgressMode, RunOptions, run_study
    from cauto_opt.study.schema import load_study

    tmp = tmp_path_factory.mktemp("sweep")
    f = tmp / "s.toml"
    f.write_text(SWEEP)
    return report_run(run_study(load_study(f), RunOptions(results_dir=tmp / "results", workers=1, progress=ProgressMode.NEVER))).directory


def test_is_load_sweep_only_when_every_variable_is_a_load():
    from cauto_opt.report.figures import is_load_sweep
    from cauto_opt.study.schema import study_from_dict

    def study(*fields):
        return study_from_dict({"study": {"name": "s", "method": "grid"}, "base": {"preset": "larmbot"},
                                "variables": [{"field": f, "lower": 0.1, "upper": 0.2, "points": 2} for f in fields],
                                "objectives": [{"metric": "theta_all_directions_rad"}]})  # fmt: skip

    assert is_load_sweep(study("carried_mass_kg"))
    assert not is_load_sweep(study("carried_mass_kg", "tendon_radius_m"))
    assert not is_load_sweep(study("tendon_radius_m"))


def test_payload_sweep_report_calls_no_point_the_best_design(sweep_report):
    """A sweep over the carried mass: the report shows the metrics at every sweep point, in order of
    the mass, says the sweep is over a load, and never names a best design (the stored metrics are
    the reference for the table)."""
    import json

    html = (sweep_report / "report.html").read_text()
    assert "best design" not in html.lower()
    assert "Best design against the baseline" not in html and "How the best design is chosen" not in html
    assert "The sweep: metrics against the swept load" in html and "not a design choice" in html
    table = html.split("The sweep: metrics against the swept load", 1)[1].split("</table>", 1)[0]
    masses = re.findall(r'<tr><td class="l">([0-9.]+)</td>', table)
    assert masses == ["0", "1", "2"], masses
    summary = json.loads((sweep_report / "summary.json").read_text())
    assert "figures/sweep.png" in summary["figures"] and "figures/pareto.png" not in summary["figures"]
    for role in ("baseline", "first-ranked sweep point"):
        assert f"<h3>{role} (carried mass" in html, role
    assert not _ISSUE.search(html)


def test_payload_sweep_figure_is_metrics_against_the_mass(sweep_report, monkeypatch, tmp_path):
    """The sweep figure: one panel per objective, x = the swept masses in order, y = the stored
    metric (display units), no "best" in any legend; tick labels without '$'."""
    from cauto_opt.report.figures import plot_sweep
    from cauto_opt.study.methods import analyse
    from cauto_opt.study.metrics import METRICS, Metric
    from cauto_opt.study.schema import study_as_stored
    from cauto_opt.study.storage import StudyStore

    with StudyStore.open_existing(sweep_report / "study.sqlite") as store:
        study = study_as_stored(store.get_meta("study_text") or "", store.get_meta("study_name"), store.get_meta("base_design"), src="t")
        res = analyse(study, store.evaluations())
    figs = _figures_drawn(monkeypatch)
    plot_sweep(study, res, tmp_path)
    fig = figs[0]
    assert len(fig.axes) == 2
    pts = sorted((e.values["carried_mass_kg"], e) for e in res.evaluations if e.task.kind.value != "baseline")
    for ax, m in zip(fig.axes, (Metric.WRENCH_FEASIBLE_FRACTION, Metric.TENSION_LIMIT_NEEDED), strict=True):
        x, y = ax.lines[0].get_data()
        assert list(x) == [p for p, _ in pts]
        np.testing.assert_allclose(y, [METRICS[m].display(e.result.metrics[m.value]) for _, e in pts])
        legend = ax.get_legend()
        assert legend is None or not [t for t in legend.get_texts() if "best" in t.get_text()]
    assert not [s for s in _tick_texts(fig) if "$" in s]


# ------------------------------------------------------------------- twin animation


def _short_commands():
    from cauto_opt.analysis.trajectory import PlannerSettings, planning_space
    from cauto_opt.analysis.trajectory.planning import PassThrough, WaypointPath, plan_waypoints
    from cauto_opt.model.design import PRESETS
    from cauto_opt.twin.shaping import commands_of

    design = PRESETS["larmbot"]
    path = WaypointPath(np.radians([[0.0, 0.0], [12.0, 0.0], [0.0, 0.0]]))
    settings = PlannerSettings(rate_hz=100.0, pass_through=PassThrough.STOP, speed_fraction=1.0, check_tensions=False)
    tr = plan_waypoints(planning_space(design), path, settings).trajectory
    return design, commands_of(design, tr.time_s, tr.servo_angles_rad, source="test")


def test_render_scene_rod_joins_the_carried_mass_to_the_top_disk():
    """The drawn scene (twin MJCF plus visual elements): same coordinates as the twin, a floor below
    the base, and a rod from the carried mass's centre to the top disk's frame origin (MuJoCo's own
    forward kinematics, bent pose, is the reference)."""
    mujoco = pytest.importorskip("mujoco")
    from cauto_opt.model.design import PRESETS
    from cauto_opt.study.twin_render import scene_xml
    from cauto_opt.twin.engine import Twin
    from cauto_opt.twin.mjcf import compile_model

    design = PRESETS["larmbot"]
    twin = Twin(design)
    vm = compile_model(scene_xml(twin.xml, design))
    assert vm.nq == twin.model.nq and vm.nbody == twin.model.nbody
    vd = mujoco.MjData(vm)
    vd.qpos[:] = np.linspace(-0.03, 0.03, vm.nq)
    mujoco.mj_forward(vm, vd)
    rod = mujoco.mj_name2id(vm, mujoco.mjtObj.mjOBJ_GEOM, "render_rod")
    carried = mujoco.mj_name2id(vm, mujoco.mjtObj.mjOBJ_BODY, "carried")
    top = mujoco.mj_name2id(vm, mujoco.mjtObj.mjOBJ_BODY, f"disk{design.vertebra_count}")
    half = float(vm.geom_size[rod][1])
    axis = vd.geom_xmat[rod].reshape(3, 3)[:, 2]
    ends = [vd.geom_xpos[rod] + s * half * axis for s in (1.0, -1.0)]
    dist = sorted(min(np.linalg.norm(e - vd.xpos[b]) for e in ends) for b in (carried, top))
    assert dist[1] < 1e-9, dist
    assert np.linalg.norm(vd.xpos[carried] - vd.xpos[top]) == pytest.approx(np.linalg.norm(design.carried_com_m), rel=1e-9)
    floor = mujoco.mj_name2id(vm, mujoco.mjtObj.mjOBJ_GEOM, "render_floor")
    assert vm.geom_type[floor] == mujoco.mjtGeom.mjGEOM_PLANE and vd.geom_xpos[floor][2] < 0.0
    assert vm.geom_contype[floor] == 0 and vm.geom_conaffinity[floor] == 0


def test_animation_frames_are_large_light_and_time_stamped():
    """Frames of 640 x 480 on a light background, a GIF under 3 MB, and each frame's time stamp
    equals the stamp drawn for its simulated time (k / FPS) on a blank frame and differs from the
    neighbouring frame's (pixels of the stamp box)."""
    pytest.importorskip("mujoco")
    from PIL import Image

    from cauto_opt.study.twin_render import FPS, HEIGHT, WIDTH, _stamp, render_replay_gif, stamp_box

    design, cmds = _short_commands()
    out = render_replay_gif(design, cmds)
    if not out["rendered"]:
        pytest.skip(out["note"])
    import base64
    import io

    data = base64.b64decode(out["gif_base64"])
    assert len(data) < 3_000_000
    gif = Image.open(io.BytesIO(data))
    assert gif.size == (WIDTH, HEIGHT) == (640, 480) and out["size_px"] == [640, 480]
    assert gif.n_frames == out["frames"] >= 10
    stop = float(cmds.time_s[-1])
    x0, y0, x1, y1 = stamp_box(WIDTH, HEIGHT)
    box = (x0 + 1, y0 + 1, x1, y1)  # inside the outline
    for k in (0, 7, gif.n_frames - 1):
        gif.seek(k)
        frame = np.asarray(gif.convert("RGB"), float)
        assert frame[:40].mean() > 200  # light sky, not black
        region = frame[box[1] : box[3], box[0] : box[2]]

        def stamp(t):
            blank = Image.new("RGB", (WIDTH, HEIGHT), (128, 128, 128))
            return np.asarray(_stamp(blank, t, stop), float)[box[1] : box[3], box[0] : box[2]]

        def off(t, region=region):  # pixels unlike the stamp of time t (beyond the palette's rounding)
            return int(np.sum(np.abs(region - stamp(t)).max(axis=2) > 80))

        same, other = off(k / FPS), off((k + 3) / FPS)
        assert same <= 3 and other >= 20, (k, same, other)


def test_long_lists_of_records_are_shortened_in_a_table_cell():
    """Every waypoint of a plan in one cell made the trajectory table pages long: the first three
    and the count (the command's --json has them all); short lists stay whole."""
    from cauto_opt.report.extra_figures import _short

    rows = [{"index": i, "theta_deg": float(i)} for i in range(153)]
    text = _short(rows)
    assert text.count("index:") == 3 and "153 in all" in text
    assert _short([1.0, 2.0]) == "[1, 2]"
    assert _short(rows[:2]).count("index:") == 2


def test_payload_sweep_is_no_best_design_on_the_command_line(sweep_report, capsys):
    """summary.json marks the sweep; ``study report`` and ``study list`` then name its first-ranked
    point, never a best design."""
    import json

    from cauto_opt.cli.main import main

    assert json.loads((sweep_report / "summary.json").read_text())["load_sweep"] is True
    results = sweep_report.parent
    assert main(["study", "report", sweep_report.name, "--results", str(results), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert "best" not in out and "first_ranked_sweep_point" in out
    assert main(["study", "list", "--results", str(results)]) == 0
    text = capsys.readouterr().out
    assert "load sweep, first-ranked point:" in text and " best:" not in text
