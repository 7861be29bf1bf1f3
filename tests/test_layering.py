"""Architecture: lower layers never import higher ones (static scan of every import)."""

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "cauto_opt"
LAYERS = {"errors": 0, "inputs": 0, "progress": 0, "model": 0, "analysis": 1, "drive": 2, "twin": 2, "control": 2, "calibration": 3, "cosim": 3, "experiment": 3, "study": 3, "report": 3, "cli": 4, "bench": 4, "__main__": 5, "__init__": 5}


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
#: and printing too, and tie the two packages in a cycle). The study computes and stores; the report
#: reads what it stored (its store, evaluations and artifact types), and the CLI builds the report
#: after the run: the study never imports the report.
SIBLINGS_APART = [("bench", "cli"), ("study", "report")]


@pytest.mark.parametrize("importer,imported", SIBLINGS_APART)
def test_siblings_do_not_import_each_other(importer, imported):
    bad = [
        f"{p.relative_to(PKG)} imports {m}"
        for p in sorted((PKG / importer).rglob("*.py"))
        for m in imports(p)
        if m == f"cauto_opt.{imported}" or m.startswith(f"cauto_opt.{imported}.")
    ]
    assert not bad, bad


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PKG.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _runtime_imports(path: Path):
    """(module, names) of every import the code runs (at module level or in a function), without
    those under ``if TYPE_CHECKING:`` (never run)."""
    tree = ast.parse(path.read_text())
    typing_only = {
        id(x)
        for n in ast.walk(tree)
        if isinstance(n, ast.If) and getattr(n.test, "id", getattr(n.test, "attr", None)) == "TYPE_CHECKING"
        for b in n.body
        for x in ast.walk(b)
    }
    for node in ast.walk(tree):
        if id(node) in typing_only:
            continue
        if isinstance(node, ast.Import):
            yield from ((a.name, ()) for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module, tuple(a.name for a in node.names)


def import_graph() -> dict[str, dict[str, set[str]]]:
    """cauto_opt's files as modules: importer -> {imported module: the names taken from it}
    (``from package import module`` is an arrow to that module)."""
    modules = {_module_name(p): p for p in FILES}
    graph: dict[str, dict[str, set[str]]] = {m: {} for m in modules}
    for m, path in modules.items():
        for target, names in _runtime_imports(path):
            for name in names or ("",):
                to = f"{target}.{name}" if f"{target}.{name}" in modules else target
                if to in modules and to != m:
                    graph[m].setdefault(to, set()).add(name)
    return graph


def import_circles(graph: dict[str, dict[str, set[str]]]) -> list[set[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out: list[set[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while (w := stack.pop()) != v:
                comp.add(w)
            comp.add(v)
            if len(comp) > 1:
                out.append(comp)

    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_import_circles_are_found():
    """The scan itself: a made-up loop a -> b -> c -> a and a tail d -> a give one circle {a, b, c}
    (Tarjan's components, checked by hand)."""
    graph = {"a": {"b": set()}, "b": {"c": set()}, "c": {"a": set()}, "d": {"a": set()}}
    assert import_circles(graph) == [{"a", "b", "c"}]


#: Import circles still allowed, each exactly as it is (being broken elsewhere). Any other circle
#: of cauto_opt's modules fails, function-level imports included: the twin's engine and MJCF, the
#: study's evaluation, methods and uncertainty, its Optuna method and runner, the calibration's
#: advice and fit, and the IK solver and its structured path (which now gets the arc's solver passed
#: in) were such circles and are gone.
ALLOWED_CIRCLES: list[set[str]] = []


def test_no_import_circles():
    circles = import_circles(import_graph())
    new = [sorted(c) for c in circles if c not in ALLOWED_CIRCLES]
    assert not new, f"modules that import each other (move the shared piece down or pass it in): {new}"


#: Files that once imported each other for a shared tolerance; the tolerances now live in
#: cauto_opt.model.tolerances, and these pairs must stay out of any import circle.
APART_BY_TOLERANCES = [
    ("cauto_opt.analysis.wrench.feasibility", "cauto_opt.analysis.wrench.kernel"),
    ("cauto_opt.analysis.ik.codegen", "cauto_opt.analysis.ik.solver"),
]


@pytest.mark.parametrize("a,b", APART_BY_TOLERANCES)
def test_tolerances_hold_no_files_in_a_circle(a, b):
    circles = import_circles(import_graph())
    assert not [c for c in circles if {a, b} <= c], f"{a} and {b} import each other again"


def test_no_import_circle_is_held_by_a_tolerance():
    """No arrow of an import circle takes a tolerance or an iteration limit (a *_TOL*, *_ITER or
    *_RELAX* name): those live in cauto_opt.model.tolerances, which imports nothing."""
    import re

    graph = import_graph()
    numeric = re.compile(r"(^|_)(TOL|ITER|RELAX)(_|$)")
    bad = [f"{m} -> {to}: {sorted(n for n in names if numeric.search(n))}"
           for c in import_circles(graph) for m in c for to, names in graph[m].items()
           if to in c and any(numeric.search(n) for n in names)]  # fmt: skip
    assert not bad, bad
    assert not graph["cauto_opt.model.tolerances"]


#: Calls that rebuild a design's model outside cauto_opt/model/: the bound model
#: (cauto_opt.model.bound.bind_model) is the door instead.
MODEL_DOOR_CALLS = ("backbone_model_for", "parameter_vector")
#: Files outside cauto_opt/model/ that still call them, each with the calls it still makes (being
#: reworked elsewhere). The list only shrinks: an entry whose file no longer makes the call fails.
MODEL_DOOR_ALLOWED: dict[str, set[str]] = {}


def model_door_calls(source: str) -> set[str]:
    """Which of :data:`MODEL_DOOR_CALLS` the source calls: ``backbone_model_for(...)`` under any
    name path, ``<anything>.parameter_vector(...)`` as a method (the IK's own module-level
    ``parameter_vector`` function, called by its bare name, is not the model's)."""
    found = set()
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, ast.Call):
            continue
        f = node.func
        if isinstance(f, ast.Name) and f.id == "backbone_model_for":
            found.add("backbone_model_for")
        elif isinstance(f, ast.Attribute) and f.attr in MODEL_DOOR_CALLS:
            found.add(f.attr)
    return found


def test_model_door_scan_finds_calls():
    """The scan itself, on made-up sources (hand-checked): a bare and a dotted call of each are
    found; a bare ``parameter_vector(...)``, a mention and an import are not."""
    assert model_door_calls("m = backbone_model_for(d)\np = m.parameter_vector(d)") == {"backbone_model_for", "parameter_vector"}
    assert model_door_calls("from x import backbone_model_for\nb = backbone.backbone_model_for(d)") == {"backbone_model_for"}
    assert model_door_calls("p = parameter_vector(d, load, t)\nf = backbone_model_for\n# m.parameter_vector(d)") == set()


def test_only_the_bound_model_reaches_the_model():
    """No module outside cauto_opt/model/ looks a design's model up or rebuilds its parameter
    vector, except the allowed files; and each allowed file still makes the calls it is allowed."""
    found = {}
    for path in sorted(PKG.rglob("*.py")):
        rel = path.relative_to(PKG).as_posix()
        if rel.startswith("model/"):
            continue
        calls = model_door_calls(path.read_text())
        if calls:
            found[rel] = calls
    unexpected = {f: sorted(c - MODEL_DOOR_ALLOWED.get(f, set())) for f, c in found.items() if c - MODEL_DOOR_ALLOWED.get(f, set())}
    assert not unexpected, f"use cauto_opt.model.bound.bind_model(design) (.model, .params, .functions) instead: {unexpected}"
    stale = {f: sorted(c - found.get(f, set())) for f, c in MODEL_DOOR_ALLOWED.items() if c - found.get(f, set())}
    assert not stale, f"no longer called there: remove from MODEL_DOOR_ALLOWED: {stale}"


#: Modules that read a bending vector's angle and direction: they use the model's conversion
#: (cauto_opt.model.bound.bending_angle_and_direction, built on cauto_opt.model.configuration)
#: instead of computing atan2/hypot of the coordinates themselves.
BENDING_VECTOR_READERS = (
    "analysis/trajectory/planning.py",
    "analysis/trajectory/reach.py",
    "analysis/trajectory/results.py",
)


def angle_calls(source: str) -> list[int]:
    """Lines of the calls of atan2/arctan2 in ``source`` (code only: a docstring's mention is none)."""
    return sorted(n.lineno for n in ast.walk(ast.parse(source)) if isinstance(n, ast.Call)
                  and getattr(n.func, "attr", getattr(n.func, "id", None)) in ("atan2", "arctan2"))  # fmt: skip


def test_angle_scan_finds_calls():
    """The scan itself: a call found (as an attribute and as a name), a docstring's mention not."""
    assert angle_calls('"""phi = atan2(y, x)"""\nimport math\nphi = math.atan2(1, 2)\nq = arctan2(1, 2)\n') == [3, 4]


@pytest.mark.parametrize("rel", BENDING_VECTOR_READERS)
def test_bending_angle_and_direction_come_from_the_model(rel):
    assert not angle_calls((PKG / rel).read_text()), f"{rel}: use cauto_opt.model.bound.bending_angle_and_direction"


def test_trajectory_angles_match_the_model_conversion():
    """SampledTrajectory.theta_rad/phi_rad at positions with known polar form (3, 4) -> (5, atan(4/3)),
    (0, -2) -> (2, 3 pi / 2), (0, 0) -> (0, 0): the closed form."""
    import math

    import numpy as np

    from cauto_opt.analysis.trajectory.results import SampledTrajectory

    pos = np.array([[3.0, 4.0], [0.0, -2.0], [0.0, 0.0]])
    z = np.zeros_like(pos)
    traj = SampledTrajectory(space=None, time_s=np.arange(3.0), position=pos, velocity=z, acceleration=z, rate_hz=1.0)
    np.testing.assert_allclose(traj.theta_rad, [5.0, 2.0, 0.0])
    np.testing.assert_allclose(traj.phi_rad, [math.atan2(4.0, 3.0), 1.5 * math.pi, 0.0])
