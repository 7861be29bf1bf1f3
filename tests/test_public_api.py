"""The public API: every name in __all__ resolves, and the top-level import stays light."""

import subprocess
import sys

import cauto_opt


def test_every_export_resolves():
    for name in cauto_opt.__all__:
        assert getattr(cauto_opt, name) is not None, name


def test_import_does_not_load_solvers():
    code = "import sys, cauto_opt; print('cvxpy' in sys.modules, 'ruckig' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]
