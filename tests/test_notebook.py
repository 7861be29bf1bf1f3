"""examples/larmbot_tour.ipynb runs from top to bottom in a fresh kernel and shows its figures.

Self-contained: the kernel is this interpreter, declared in a kernelspec written to a temporary
JUPYTER_PATH (nothing needs to be installed with ``ipykernel install`` first).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")

NOTEBOOK = Path(__file__).resolve().parents[1] / "examples" / "larmbot_tour.ipynb"
KERNEL = "cauto-opt-notebook-test"

pytestmark = pytest.mark.slow


def _kernelspec(root: Path) -> None:
    spec = root / "kernels" / KERNEL
    spec.mkdir(parents=True)
    argv = [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"]
    (spec / "kernel.json").write_text(json.dumps({"argv": argv, "display_name": "cauto-opt (test)", "language": "python"}))


def test_tour_notebook_executes_and_shows_its_figures(tmp_path, monkeypatch):
    jupyter = tmp_path / "jupyter"
    _kernelspec(jupyter)
    monkeypatch.setenv("JUPYTER_PATH", str(jupyter))
    monkeypatch.setenv("TMPDIR", str(tmp_path))  # the notebook's study goes to a temporary directory
    monkeypatch.setenv("MPLBACKEND", "Agg")  # as on CI; the notebook turns the inline backend on itself
    nb = nbformat.read(NOTEBOOK, as_version=4)
    assert all(not c.get("outputs") for c in nb.cells if c.cell_type == "code"), "commit the notebook without outputs"
    client = nbclient.NotebookClient(nb, kernel_name=KERNEL, timeout=300, resources={"metadata": {"path": str(tmp_path)}})
    client.execute()  # raises CellExecutionError naming the cell on any exception
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    images = [o for o in outputs if "image/png" in o.get("data", {})]
    # workspace, feasibility map, trajectory, twin sway and tensions, study sweep
    assert len(images) >= 6, f"{len(images)} inline figures"
    tables = [o for o in outputs if "text/html" in o.get("data", {}) and "<table" in o["data"]["text/html"]]
    assert len(tables) >= 4, f"{len(tables)} DataFrames shown"  # border, map poses, samples, study table
    text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    assert "status: OK" in text and "feasible fraction" in text and "results stored in" in text
