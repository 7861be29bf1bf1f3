"""An elongation whose straight pose already breaks a tendon-length limit has an empty workspace.

At elongation dl every tendon of the straight backbone is ``ell + dl`` long (larmbot: 129 mm + dl,
limits [120, 138] mm), and bending lengthens at least one tendon and shortens another, so outside
dl in [-9, 9] mm no pose is admissible. The answer says so (``empty``, a reason, no tendon range
presented as reachable) and exits 0: a valid question with an empty answer.
"""

from __future__ import annotations

import json

import pytest

from cauto_opt.analysis.workspace import geometric_workspace
from cauto_opt.cli.main import main


@pytest.mark.parametrize("model", ["constant_curvature", "vertebrae"])
@pytest.mark.parametrize(("dl_mm", "word", "limit_mm"), [(10.0, "above", 138.0), (-10.0, "below", 120.0)])
def test_empty_workspace_in_the_library(preset, model, dl_mm, word, limit_mm):
    d = preset.replace(backbone_model=model)
    ws = geometric_workspace(d, n_theta=5, n_phi=9, dl=dl_mm / 1e3)
    assert ws.empty
    straight_mm = 1e3 * d.backbone_length_m + dl_mm  # ell + dl (the straight tendons)
    assert f"{straight_mm:g} mm" in ws.empty_reason and word in ws.empty_reason and f"{limit_mm:g} mm" in ws.empty_reason
    assert "[-9, 9] mm" in ws.empty_reason  # dl with the straight tendons within [120, 138] mm
    m = ws.metrics()
    assert m["empty"] is True and m["empty_reason"] == ws.empty_reason
    for key in ("tendon_length_range_mm", "theta_max_deg", "reach_radius_mm", "height_range_mm", "surface_area_mm2"):
        assert m[key] is None, key


@pytest.mark.parametrize("dl_mm", [0.0, 9.0, -9.0])
def test_non_empty_up_to_the_limit(preset, dl_mm):
    """At dl = +-9 mm the straight tendons sit on a limit: the straight pose alone is reachable."""
    ws = geometric_workspace(preset, n_theta=5, n_phi=9, dl=dl_mm / 1e3)
    assert not ws.empty and ws.empty_reason == ""
    m = ws.metrics()
    assert m["empty"] is False and m["tendon_length_range_mm"] is not None


def test_cli_says_the_workspace_is_empty(capsys):
    assert main(["workspace", "--dl", "10", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["empty"] is True and doc["tendon_length_range_mm"] is None and doc["theta_max_deg"] is None
    assert main(["workspace", "--dl", "10"]) == 0
    out = capsys.readouterr().out
    first = out.splitlines()[0]
    assert first.startswith("empty") and "139 mm" in first and "138 mm" in first
    assert "[139, 139]" not in out
