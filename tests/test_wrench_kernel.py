"""The compiled loops of the exact analysis (analysis/wrench/kernel.py) against the numpy path.

Both run the same algorithm (one in C, one problem at a time; one as whole-array numpy), so on
seeded poses near the feasible border the verdicts, binding limits, closure and convergence are
identical and the margins, tensions and lengths equal to round-off. The independent check of
the exact answers themselves (numpy statics + HiGHS LPs over all vertices) is
``test_wrench_exact.py``'s border test, which runs the default (compiled) path.
"""

from __future__ import annotations

import numpy as np
import pytest

import cauto_opt.analysis.wrench.feasibility as feas
from cauto_opt.analysis.wrench import FeasibilitySettings, LoadCase, StrokeCheck, wrench_feasibility_batch
from cauto_opt.analysis.wrench.kernel import kernel_for, thread_count
from cauto_opt.errors import InputError
from cauto_opt.model.backbone import backbone_model_for
from cauto_opt.model.design import PRESETS

pytestmark = pytest.mark.skipif(kernel_for(backbone_model_for(PRESETS["larmbot"])) is None, reason="no C compiler")

_CASES = {
    "5 kg + box": LoadCase(payload_kg=5.0, wrench_box=(2.0, 2.0, 2.0, 0.2, 0.2, 0.1)),
    "0 kg + big box": LoadCase(payload_kg=0.0, wrench_box=(5.0, 5.0, 5.0, 0.3, 0.3, 0.1)),
    "0.8 kg": LoadCase(payload_kg=0.8),
    "2 kg tilted": LoadCase(payload_kg=2.0, base_roll_pitch_rad=(0.17, -0.09)),
}
_MARGIN_TOL_N = 1e-9
_TENSION_TOL_N = 1e-8


def _both(design, th, ph, load, settings=None):
    old = feas.USE_KERNEL
    try:
        feas.USE_KERNEL = False
        ref = wrench_feasibility_batch(design, th, ph, load, settings)
        feas.USE_KERNEL = True
        ours = wrench_feasibility_batch(design, th, ph, load, settings)
    finally:
        feas.USE_KERNEL = old
    return ref, ours


def _poses(design, seed: int, k: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    lim = design.bending_angle_max_rad
    th = lim * np.sqrt(rng.uniform(0.0, 1.0, k))
    th[: k // 2] = rng.uniform(0.6 * lim, lim, k // 2)  # half of them in the outer band (stroke, border)
    return th, rng.uniform(0.0, 2.0 * np.pi, k)


def _assert_same(ref, ours, what: str) -> None:
    assert np.array_equal(ref.feasible, ours.feasible), what
    assert np.array_equal(ref.wrench_closure, ours.wrench_closure), what
    assert np.array_equal(ref.fixed_point_converged, ours.fixed_point_converged), what
    assert np.array_equal(ref.stroke_limited, ours.stroke_limited), what
    assert np.array_equal(ref.tension_margin_exact, ours.tension_margin_exact), what
    for name, tol in (("tension_margin_N", _MARGIN_TOL_N), ("capacity_margin", _MARGIN_TOL_N), ("tensions_N", _TENSION_TOL_N)):
        x, y = getattr(ref, name), getattr(ours, name)
        assert np.array_equal(np.isnan(x), np.isnan(y)), f"{what}: {name} NaN pattern"
        fin = np.isfinite(x)
        assert np.array_equal(x[~fin & ~np.isnan(x)], y[~fin & ~np.isnan(y)]), f"{what}: {name} infinities"
        err = np.max(np.abs(x[fin] - y[fin]), initial=0.0)
        assert err <= tol, f"{what}: {name} differs by {err:.3g}"
    # binding limits and the worst vertex: ties (symmetric poses) are broken the same way by both
    # (the first tied vertex, the union of the tied facets' and bases' limits)
    diff = np.flatnonzero(np.any(ref.binding != ours.binding, axis=1))
    assert diff.size == 0, f"{what}: binding differs at theta {ref.theta_rad[diff[0]]!r}, phi {ref.phi_rad[diff[0]]!r}"
    assert np.array_equal(np.nan_to_num(ref.worst_wrench, nan=-1e300), np.nan_to_num(ours.worst_wrench, nan=-1e300)), what


@pytest.mark.parametrize("case", sorted(_CASES))
def test_kernel_equals_numpy_path(case: str) -> None:
    design = PRESETS["larmbot"]
    th, ph = _poses(design, seed=7, k=240)
    ref, ours = _both(design, th, ph, _CASES[case])
    print(f"case {case!r}: seed 7, 240 poses; {int(np.sum(ref.feasible))} feasible, {int(np.sum(ref.stroke_limited))} stroke-limited")
    assert 0 < np.sum(ref.feasible) < th.size  # both verdicts occur
    _assert_same(ref, ours, case)


def test_kernel_equals_numpy_path_other_designs() -> None:
    """Designs where the stroke binds often (short tendon range), soft axial stiffness and no stroke check."""
    base = PRESETS["larmbot"]
    designs = {
        "short stroke": base.replace(tendon_length_max_m=0.139),
        "soft axial": base.replace(axial_stiffness_N_per_m=1.5e4),
        "wide radius": base.replace(tendon_radius_m=0.04),
    }
    load = _CASES["5 kg + box"]
    for name, design in designs.items():
        th, ph = _poses(design, seed=3, k=120)
        ref, ours = _both(design, th, ph, load)
        print(f"design {name!r}: seed 3, 120 poses, {int(np.sum(ref.feasible))} feasible")
        _assert_same(ref, ours, name)
    th, ph = _poses(base, seed=5, k=120)
    ref, ours = _both(base, th, ph, load, FeasibilitySettings(stroke=StrokeCheck.IGNORE))
    _assert_same(ref, ours, "stroke ignored")


@pytest.mark.parametrize("n", [3, 5])
def test_kernel_other_tendon_counts(n: int) -> None:
    """Without the four-tendon enumeration in C the flagged problems take the numpy path: same answers."""
    base = PRESETS["larmbot"]
    design = base.replace(tendon_angles_deg=tuple(360.0 / n * i for i in range(n)), servo_zero_offsets_deg=(90.0,) * n,
                          servo_directions=(1,) * n)  # fmt: skip
    th, ph = _poses(design, seed=13, k=80)
    ref, ours = _both(design, th, ph, LoadCase(payload_kg=1.0, wrench_box=(1.0, 1.0, 1.0, 0.1, 0.1, 0.05)))
    print(f"{n} tendons: seed 13, 80 poses, {int(np.sum(ref.feasible))} feasible")
    _assert_same(ref, ours, f"{n} tendons")


def test_thread_count_env(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CAUTO_OPT_THREADS", "3")
    assert thread_count() == 3
    monkeypatch.setenv("CAUTO_OPT_THREADS", "0")
    with pytest.raises(InputError, match="CAUTO_OPT_THREADS"):
        thread_count()


def test_threads_give_the_same_answers(monkeypatch: pytest.MonkeyPatch) -> None:
    design = PRESETS["larmbot"]
    th, ph = _poses(design, seed=11, k=64)
    load = _CASES["5 kg + box"]
    monkeypatch.setenv("CAUTO_OPT_THREADS", "1")
    one = wrench_feasibility_batch(design, th, ph, load)
    monkeypatch.setenv("CAUTO_OPT_THREADS", "4")
    four = wrench_feasibility_batch(design, th, ph, load)
    assert np.array_equal(one.tension_margin_N, four.tension_margin_N)
    assert np.array_equal(one.binding, four.binding)


@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5])
def test_c_enumeration_lp_and_qp_equal_numpy_on_random_cases(seed: int) -> None:
    """The C enumeration LP and QP (four tendons) against exact_lp.py, itself checked against scipy
    HiGHS in test_wrench_exact.py: 2,000 seeded random problems per seed, with length rows that bind
    (the case the preset's maps rarely reach for the QP), with and without the pruning bound."""
    from cauto_opt.analysis.wrench.exact_lp import margin_lp, min_norm_qp

    kern = kernel_for(backbone_model_for(PRESETS["larmbot"]))
    rng = np.random.default_rng(seed)
    k, n = 2000, 4
    a = rng.normal(size=(k, 2, n)) * 0.03
    m = rng.normal(size=(k, 2)) * 0.3
    rows = -np.ones((k, n, n)) + 0.05 * rng.normal(size=(k, n, n))
    low = rng.uniform(-80, -5, size=(k, n))
    high = low + rng.uniform(0, 80, size=(k, n))
    lo, hi, ref = 0.5, 20.0, 2.0
    lim = np.array([lo, hi, ref, 0.0, 0.0, 1.0, 1.0])
    no_bound = np.full(k, np.nan)
    t_np, bind_np = margin_lp(a, m, lo, hi, rows, low, high)
    t_c, bind_c = kern.margin_lp(a, m, rows, low, high, no_bound, lim)
    upper = margin_lp(a, m, lo, hi)[0]
    t_np_up, _ = margin_lp(a, m, lo, hi, rows, low, high, upper=upper)
    t_c_up, _ = kern.margin_lp(a, m, rows, low, high, upper, lim)
    f_np, found_np = min_norm_qp(a, m, ref, lo, hi, rows, low, high)
    f_c, found_c = kern.min_norm_qp(a, m, ref, lo, hi, rows, low, high)
    fin = np.isfinite(t_np)
    bad = np.flatnonzero(~np.isclose(t_c, t_np, rtol=0.0, atol=1e-9) & fin)
    assert bad.size == 0, f"seed {seed}, problem {bad[0]}: a={a[bad[0]].tolist()} m={m[bad[0]].tolist()} C {t_c[bad[0]]} numpy {t_np[bad[0]]}"
    assert np.array_equal(np.isfinite(t_c), fin)
    assert np.allclose(t_c_up[fin], t_np_up[fin], rtol=0.0, atol=1e-9)
    unique = fin & (np.sum(bind_np, axis=1) == 3)  # a non-degenerate optimal basis: the same rows bind
    assert np.array_equal(bind_c[unique], bind_np[unique]), f"seed {seed}"
    assert np.array_equal(found_c, found_np), f"seed {seed}: {np.flatnonzero(found_c != found_np)[:5]}"
    assert np.allclose(f_c[found_np], f_np[found_np], rtol=0.0, atol=1e-8)
    binds = rows[found_np] @ f_np[found_np][..., None]
    at_length_limit = np.any(np.isclose(binds[..., 0], low[found_np], atol=1e-7) | np.isclose(binds[..., 0], high[found_np], atol=1e-7), axis=1)
    print(f"seed {seed}: {int(fin.sum())} margins, {int(found_np.sum())} QP solutions, {int(at_length_limit.sum())} at a length limit")
    assert at_length_limit.sum() > 20  # the length rows really bind in many of them


def test_binding_label_array_equals_the_per_pose_labels() -> None:
    design = PRESETS["larmbot"]
    th, ph = _poses(design, seed=17, k=300)
    th[:10] = design.bending_angle_max_rad * 1.05  # beyond the bending limit: "bending_limit" first
    r = wrench_feasibility_batch(design, th, ph, _CASES["5 kg + box"])
    labels = r.binding_label_array()
    assert list(labels) == ["+".join(r.binding_labels(i)) for i in range(th.size)]
    assert len(set(labels)) > 3


@pytest.mark.parametrize("case", ["5 kg + box", "0.8 kg"])
def test_kernel_equals_numpy_path_at_symmetric_poses(case: str) -> None:
    """Directions every 22.5 deg (mirror-symmetric for the four tendons at 90 deg): tied facets,
    LP bases and vertices; both paths report the same binding limits (all tied ones) and worst
    vertex (review input: theta 0.187, phi 0 differed before ties were broken by TIE_RTOL)."""
    design = PRESETS["larmbot"]
    tt, pp = np.meshgrid(np.linspace(0.0, design.bending_angle_max_rad, 9)[1:], np.arange(16) * np.pi / 8, indexing="ij")
    ref, ours = _both(design, tt.ravel(), pp.ravel(), _CASES[case])
    _assert_same(ref, ours, case)
    # at phi = 45 deg the two mirror-image limits bind together (e.g. tendon_length_min[1] and [2])
    labels = ours.binding_label_array().reshape(tt.shape)
    print(case, sorted(set(labels[:, 2])))


def test_margin_is_flagged_an_estimate_where_the_load_cannot_be_held() -> None:
    """tension_margin_exact: False exactly where some vertex's load cannot be held (infeasible, the
    margin taken at clipped tensions), True elsewhere; both paths agree."""
    design = PRESETS["larmbot"]
    th = np.radians([5.0, 10.0, 15.0, 15.0, 14.0])
    ph = np.radians([0.0, 30.0, 0.0, 45.0, 0.0])
    for load in (LoadCase(payload_kg=12.0), LoadCase(payload_kg=5.0, wrench_box=(2.0, 2.0, 2.0, 0.2, 0.2, 0.1))):
        ref, ours = _both(design, th, ph, load)
        _assert_same(ref, ours, "held?")
        assert np.all(ours.feasible[ours.tension_margin_exact] | (ours.tension_margin_N[ours.tension_margin_exact] < 0))
        assert not np.any(ours.feasible & ~ours.tension_margin_exact)  # a feasible pose's margin is always exact
        assert np.any(~ours.tension_margin_exact), load  # the 15 deg poses cannot hold 12 kg / 5 kg + box
    held = wrench_feasibility_batch(design, th[:2], ph[:2], LoadCase(payload_kg=0.8))
    assert np.all(held.tension_margin_exact)


def test_without_a_working_compiler_the_numpy_path_answers(monkeypatch: pytest.MonkeyPatch, tmp_path) -> None:
    """A compiler that fails: no compiled loop (the build failure is logged, not raised), and the
    analysis gives the numpy path's answers."""
    from cauto_opt.analysis.wrench import kernel
    from cauto_opt.model import compile_cache

    design = PRESETS["larmbot"]
    th, ph = _poses(design, seed=19, k=40)
    load = _CASES["5 kg + box"]
    ref = wrench_feasibility_batch(design, th, ph, load)
    monkeypatch.setenv("CC", "false")
    monkeypatch.setenv(compile_cache.CACHE_ENV, str(tmp_path / "cache"))
    compile_cache.clear_memo()
    kernel.kernel_for.cache_clear()
    try:
        assert kernel.kernel_for(backbone_model_for(design)) is None
        # the numpy path's per-pose statics are compiled too where a compiler works; none here
        got = wrench_feasibility_batch(design, th, ph, load)
    finally:
        monkeypatch.undo()
        compile_cache.clear_memo()
        kernel.kernel_for.cache_clear()
    _assert_same(ref, got, "no compiler")
