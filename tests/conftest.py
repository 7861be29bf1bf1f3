"""Shared fixtures; matplotlib is forced headless."""

import math

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from cauto_opt.model.design import PRESETS  # noqa: E402


@pytest.fixture
def design():
    """The paper's prototype preset with weightless vertebra disks, rigid tendons and rigid servos.

    The closed forms these tests check (paper Eq. 5-7, hand margins) neglect the disks' weight and
    the tendons' stretch; both have their own tests (``preset`` fixture, ``test_backbone_models.py``).
    """
    return PRESETS["larmbot"].replace(vertebra_mass_kg=0.0, tendon_stiffness_N_per_m=math.inf, servo_stiffness_Nm_per_rad=math.inf)


@pytest.fixture
def preset():
    """The paper's prototype preset as shipped (vertebra disks with weight)."""
    return PRESETS["larmbot"]


@pytest.fixture
def rng():
    """Seeded generator: failures are reproducible."""
    return np.random.default_rng(20261212)


# ------------------------------------------------------------------------------ run order (xdist)
#: Seconds on an empty compile cache (CI, two workers) of the longest tests, by node id (without
#: the parameters: each case), and of the costly module fixtures, by module path. They only order
#: the run (``--dist loadgroup``, pyproject.toml: the work is handed out one unit at a time in this
#: order): the modules that take longest first, then the other modules with a module fixture, then
#: the rest, so that the last tests of a run are short ones and neither worker idles while the
#: other finishes a long test. A stale figure costs time, never a result. A first compile is paid
#: by whichever test needs its library first.
EXPECTED_S: dict[str, float] = {
    "tests/test_wrench_exact.py::test_exact_verdicts_equal_an_independent_lp_near_the_border_thousands": 140,
    "tests/test_wrench_exact.py::test_exact_verdicts_equal_an_independent_lp_near_the_border": 50,
    "tests/test_wrench_exact.py::test_issue_poses_equal_an_independent_nonlinear_margin": 35,
    "tests/test_wrench.py::test_vertebra_verdicts_hold_at_an_independent_equilibrium": 30,
    "tests/test_wrench.py::test_models_agree_under_tendon_dominated_loads": 30,
    "tests/test_public_api_models.py::test_public_function_answers_for_the_design_model[wrench_feasibility-vertebrae]": 30,
    "tests/test_twin_errors.py::test_vertebrae_within_0p01_mm_at_every_grid_point_at_n16": 30,
    "tests/test_report_sections.py": 65,  # the twin_report fixture
    "tests/test_report.py": 40,  # the built fixture
    "tests/test_docs_site.py": 45,  # the site fixture (Sphinx)
    "tests/test_trajectory.py::test_tension_feasibility_check": 48,
    "tests/test_trajectory.py::test_three_tendon_design_limits_hold_with_the_conservative_bound": 30,
    "tests/test_cosserat.py::test_cli_trajectory_plans_and_checks_with_the_rod": 50,
    "tests/test_cosserat.py::test_chain_converges_to_the_fine_rod_as_one_over_n_squared": 50,
    "tests/test_backbone_models.py::test_chain_converges_to_the_arc_as_one_over_n_squared_under_tendon_loads": 50,
    "tests/test_ik_cli.py::test_other_targets_and_objectives": 45,
    "tests/test_ik_cli.py::test_json_document_matches_the_library": 45,
    "tests/test_fuzz.py::test_cli_parsing_never_a_traceback": 40,
    "tests/test_shaping_twin.py::test_experiment_shaped_in_twin_no_slack_and_robust": 35,
    "tests/test_study_run.py::test_sigkill_then_resume_computes_only_the_missing": 30,
    "tests/test_firmware_hil.py::test_stream_experiment_every_pulse_as_commanded": 30,
    "tests/test_firmware_hil.py::test_reset_mid_stream_is_recovered": 30,
    "tests/test_trajectory_io.py::test_cli_trajectory_experiment": 28,
}


def _expected_s(item: pytest.Item) -> float:
    return EXPECTED_S.get(item.nodeid, EXPECTED_S.get(item.nodeid.split("[", 1)[0], 0.0))


def _uses_a_module_fixture(item: pytest.Item, path: str) -> bool:
    """Whether the test uses a module (or wider) scoped fixture defined in its own module."""
    info = getattr(item, "_fixtureinfo", None)
    for defs in getattr(info, "name2fixturedefs", {}).values():
        if defs and defs[-1].scope in ("module", "package", "session") and defs[-1].baseid == path:
            return True
    return False


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Modules longest first, each module's tests in their order. The tests of a module that use
    one of its module fixtures are one xdist group: they run on one worker, one after the other,
    so the fixture is built once in the run (not once per worker, nor again after another module)."""
    module_s: dict[str, float] = {}
    grouped: set[str] = set()
    for item in items:
        path = item.nodeid.split("::", 1)[0]
        module_s[path] = module_s.get(path, EXPECTED_S.get(path, 0.0)) + _expected_s(item)
        if _uses_a_module_fixture(item, path):
            item.add_marker(pytest.mark.xdist_group(path))
            grouped.add(path)

    def key(item: pytest.Item) -> tuple[float, bool]:
        path = item.nodeid.split("::", 1)[0]
        return -module_s[path], path not in grouped

    # sorted() is stable: modules of equal rank (the unlisted ones) keep the collection order
    items[:] = sorted(items, key=key)


def pytest_configure(config: pytest.Config) -> None:
    # --dist loadgroup hands the work out in the order above (by default it puts the groups with the
    # most tests first, whatever they cost)
    if hasattr(config.option, "loadscopereorder"):
        config.option.loadscopereorder = False
