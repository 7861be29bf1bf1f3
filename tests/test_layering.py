"""Architecture: lower layers never import higher ones (static scan of every import)."""

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "cauto_opt"
LAYERS = {"errors": 0, "inputs": 0, "progress": 0, "model": 0, "analysis": 1, "drive": 2, "twin": 2, "calibration": 3, "cosim": 3, "experiment": 3, "study": 3, "report": 3, "cli": 4, "bench": 4, "__main__": 5, "__init__": 5}


def layer_of(module: str) -> int | None:
    parts = module.split(".")
    if parts[0] != "cauto_opt":
        return None
    if len(parts) == 1:
        return LAYERS["__init__"]
    return LAYERS.get(parts[1])


def imports(path: Path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module


FILES = sorted(p for p in PKG.rglob("*.py"))


@pytest.mark.parametrize("path", FILES, ids=[str(p.relative_to(PKG)) for p in FILES])
def test_no_upward_imports(path):
    rel = path.relative_to(PKG)
    own = LAYERS.get(rel.parts[0].removesuffix(".py")) if len(rel.parts) > 1 or rel.stem != "__init__" else LAYERS["__init__"]
    assert own is not None, f"{rel}: not assigned to a layer"
    bad = [m for m in imports(path) if (lay := layer_of(m)) is not None and lay > own]
    assert not bad, f"{rel} (layer {own}) imports higher layers: {bad}"


#: Packages of one layer that must not import each other: (importer, imported). The bench measures
#: the library, not the command line (a bench entry that ran the CLI would time argument parsing
#: and printing too, and tie the two packages in a cycle).
SIBLINGS_APART = [("bench", "cli")]


@pytest.mark.parametrize("importer,imported", SIBLINGS_APART)
def test_siblings_do_not_import_each_other(importer, imported):
    bad = [
        f"{p.relative_to(PKG)} imports {m}"
        for p in sorted((PKG / importer).rglob("*.py"))
        for m in imports(p)
        if m == f"cauto_opt.{imported}" or m.startswith(f"cauto_opt.{imported}.")
    ]
    assert not bad, bad
