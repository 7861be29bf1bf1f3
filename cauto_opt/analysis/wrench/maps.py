"""Tension-feasibility maps over the workspace and the wrench-feasible workspace metrics.

The map is a polar grid in (theta, phi): theta from 0 to the design's bending limit
(``bending_angle_max_deg``), phi over a full turn. There is no other cap: the tendon-length
(stroke) limits enter through the verdict, at the equilibrium compression of every vertex (the one
feasibility definition of :mod:`.feasibility`). The geometric boundary at ``dl = 0``
(:func:`cauto_opt.analysis.workspace.theta_max_per_direction`, the paper's) is kept as a reference
curve only: compression shortens every tendon, so poses beyond it can be feasible (the outer tendon
reaches ``l_max`` later) and poses inside it infeasible (the inner tendon reaches ``l_min`` earlier). Every grid pose is analysed for every load case
(:func:`~cauto_opt.analysis.wrench.feasibility.wrench_feasibility_batch`); a pose is feasible
if it is feasible for all of them, and its margins are the smallest over them.

Metrics
-------
feasible_fraction
    Area fraction of the disc ``theta <= bending limit``, in the plane of the bending vector
    ``(u_x, u_y) = theta (cos phi, sin phi)``, that is wrench feasible: each grid pose stands for its
    polar cell ``[theta - dtheta/2, theta + dtheta/2] x [phi - dphi/2, phi + dphi/2]`` clipped to the
    bending limit, weighted by its area.
theta_feasible_per_direction_rad
    In each direction, the largest theta such that every pose from the straight one out to it is
    feasible, capped at the bending limit (which is analysed too). Between the last feasible
    and the first infeasible grid angle the crossing is located by bisection of the per-pose
    verdict (``BOUNDARY_BISECTIONS`` steps, i.e. to 1/64 of the grid step; the value returned is
    the last angle found feasible). 0 if the straight pose is infeasible.
theta_max_all_directions_rad
    The smallest of those over the directions: the largest bending angle feasible in every direction.
binding_per_direction
    What stops each direction: ``"bending_limit"`` where the feasible run reaches it, else the
    limits that set the tension margin at the first infeasible angle found by the bisection
    (``"tension_max[1]"``, ``"tendon_length_min[3]"``, ... joined by ``+``; the load case with the
    smallest margin there).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cauto_opt.analysis.workspace import theta_max_per_direction
from cauto_opt.analysis.wrench.feasibility import wrench_feasibility_batch
from cauto_opt.analysis.wrench.problem import (
    DEFAULT_PHI_STEP_RAD,
    DEFAULT_THETA_STEP_RAD,
    FeasibilitySettings,
    LoadCase,
    VertexModel,
    check_map_steps,
)
from cauto_opt.errors import InputError
from cauto_opt.model.design import Design
from cauto_opt.progress import SILENT, Progress

__all__ = [
    "DEFAULT_PHI_STEP_RAD",
    "DEFAULT_THETA_STEP_RAD",
    "WrenchMap",
    "WrenchWorkspace",
    "wrench_feasibility_map",
    "wrench_feasible_workspace",
    "write_map_csv",
]

#: Bisection steps that locate the feasible boundary inside its grid step (to 1/2^n of it).
BOUNDARY_BISECTIONS = 6
#: Grid poses analysed per call of the per-pose analysis (one progress step per load case and chunk;
#: also bounds the memory of the exact path's poses x vertices arrays).
MAP_CHUNK_POSES = 1024
#: Default grid steps: theta 0.5 deg, phi 2 deg.
_FULL_TURN = 2.0 * math.pi


@dataclass(frozen=True)
class WrenchMap:
    """Feasibility data on a polar grid (all load cases combined).

    Attributes
    ----------
    theta_rad : ndarray, shape (n_theta,)
        Bending angles of the grid [rad], from 0.
    phi_rad : ndarray, shape (n_phi,)
        Bending directions [rad], in [0, 2 pi).
    geometric_theta_max_rad : ndarray, shape (n_phi,)
        Geometric-workspace boundary per direction at ``dl = 0`` [rad] (reference curve only).
    in_workspace : ndarray of bool, shape (n_theta, n_phi)
        Grid pose within the bending limit (the analysed region).
    feasible, wrench_closure : ndarray of bool, shape (n_theta, n_phi)
    capacity_margin : ndarray, shape (n_theta, n_phi)
        [N m] (smallest over load cases).
    tension_margin_N : ndarray, shape (n_theta, n_phi)
        [N].
    tension_max_N, tension_min_N : ndarray, shape (n_theta, n_phi)
        Largest and smallest tension of the optimal nominal distribution over tendons and load
        cases [N] (NaN where a nominal load cannot be held).
    boundary_capacity_margin : ndarray, shape (n_phi,)
        Capacity margin at the bending limit of each direction [N m].
    load_cases : tuple of LoadCase
    boundary_tension_margin_N : ndarray, shape (n_phi,), optional
        Tension margin at the bending limit of each direction [N] (None in maps stored
        before it existed; the boundary then falls back to the capacity margin).
    binding : ndarray of str, shape (n_theta, n_phi), optional
        Limits that set the tension margin per pose (:meth:`WrenchFeasibilityBatch.binding_labels`,
        joined by ``+``; the load case with the smallest margin).
    approximate : bool
        Computed with ``VertexModel.LINEARISED`` (an approximation; outputs are labelled).
    """

    theta_rad: np.ndarray
    phi_rad: np.ndarray
    geometric_theta_max_rad: np.ndarray
    in_workspace: np.ndarray
    feasible: np.ndarray
    wrench_closure: np.ndarray
    capacity_margin: np.ndarray
    tension_margin_N: np.ndarray
    tension_max_N: np.ndarray
    tension_min_N: np.ndarray
    boundary_capacity_margin: np.ndarray
    load_cases: tuple[LoadCase, ...]
    boundary_tension_margin_N: np.ndarray | None = None
    binding: np.ndarray | None = None
    approximate: bool = False

    @property
    def n_poses(self) -> int:
        """Number of grid poses analysed (per load case)."""
        return int(self.feasible.size)


@dataclass(frozen=True)
class WrenchWorkspace:
    """The wrench-feasible workspace as a set (the map) and as metrics (module docstring).

    Attributes
    ----------
    feasible_fraction : float
        Area fraction of the geometric workspace that is wrench feasible, in [0, 1].
    theta_max_all_directions_rad : float
        Largest bending angle feasible in every direction [rad].
    theta_feasible_per_direction_rad : ndarray, shape (n_phi,)
        Per direction, on ``map.phi_rad`` [rad].
    center_feasible : bool
        Whether the straight pose is feasible.
    map : WrenchMap
    binding_per_direction : tuple of str, shape (n_phi,)
        What stops each direction (module docstring).
    """

    feasible_fraction: float
    theta_max_all_directions_rad: float
    theta_feasible_per_direction_rad: np.ndarray
    center_feasible: bool
    map: WrenchMap
    binding_per_direction: tuple[str, ...] = ()

    @property
    def phi_rad(self) -> np.ndarray:
        """Directions of :attr:`theta_feasible_per_direction_rad` [rad], shape (n_phi,)."""
        return self.map.phi_rad

    def metrics(self) -> dict[str, object]:
        """Scalar metrics with unit-suffixed names for reports and the CLI."""
        m = self.map
        return {
            "feasible_fraction": self.feasible_fraction,
            "theta_max_all_directions_deg": math.degrees(self.theta_max_all_directions_rad),
            "geometric_theta_max_all_directions_deg": math.degrees(float(np.min(m.geometric_theta_max_rad))),
            "center_feasible": self.center_feasible,
            "min_capacity_margin_Nm": float(np.min(np.where(m.in_workspace, m.capacity_margin, np.inf))),
            "max_tension_N": float(np.nanmax(np.where(m.in_workspace, m.tension_max_N, np.nan))) if np.any(np.isfinite(m.tension_max_N[m.in_workspace])) else float("nan"),
            "n_poses": m.n_poses,
            "n_theta": int(m.theta_rad.size),
            "n_phi": int(m.phi_rad.size),
            "load_cases": [lc.name for lc in m.load_cases],
            "approximation": "linearised (VertexModel.LINEARISED)" if m.approximate else None,
            "binding_directions": _count(self.binding_per_direction),
        }


def _count(labels: Sequence[str]) -> dict[str, int]:
    out: dict[str, int] = {}
    for lab in labels:
        out[lab] = out.get(lab, 0) + 1
    return dict(sorted(out.items(), key=lambda kv: -kv[1]))


def _as_load_cases(loads: LoadCase | Sequence[LoadCase] | None) -> tuple[LoadCase, ...]:
    if loads is None:
        return (LoadCase(),)
    if isinstance(loads, LoadCase):
        return (loads,)
    cases = tuple(loads)
    if not cases or not all(isinstance(c, LoadCase) for c in cases):
        raise InputError("loads", loads, "a LoadCase or a non-empty sequence of LoadCase")
    return cases


def _grid(design: Design, theta_step: float, phi_step: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n_phi = max(1, math.ceil(_FULL_TURN / phi_step - 1e-12))
    phi = np.arange(n_phi) * (_FULL_TURN / n_phi)
    geo = np.asarray(theta_max_per_direction(design, phi), dtype=float)
    extent = design.bending_angle_max_rad
    n_theta = max(2, math.ceil(extent / theta_step - 1e-12) + 1)
    theta = np.linspace(0.0, extent, n_theta)
    return theta, phi, geo


def _one_case(design: Design, th: np.ndarray, ph: np.ndarray, case: LoadCase, settings: FeasibilitySettings) -> dict[str, np.ndarray]:
    r = wrench_feasibility_batch(design, th, ph, case, settings)
    with np.errstate(invalid="ignore"):
        tmax = np.max(r.tensions_N, axis=1)
        tmin = np.min(r.tensions_N, axis=1)
    return {
        "binding": r.binding_label_array(),
        "feasible": r.feasible,
        "wrench_closure": r.wrench_closure,
        "capacity_margin": r.capacity_margin,
        "tension_margin_N": r.tension_margin_N,
        "tension_max_N": tmax,
        "tension_min_N": tmin,
    }


def _n_chunks(k: int) -> int:
    return max(1, math.ceil(k / MAP_CHUNK_POSES))


def _combine(design: Design, th: np.ndarray, ph: np.ndarray, cases: tuple[LoadCase, ...], settings: FeasibilitySettings,
             progress: Progress = SILENT, chunked: bool = False) -> dict[str, np.ndarray]:  # fmt: skip
    """Per pose: feasible for every case, the smallest margins over them. With ``chunked`` the poses
    go in chunks of MAP_CHUNK_POSES, each advancing ``progress`` by one."""
    out: dict[str, np.ndarray] = {}
    for c in cases:
        if chunked:
            parts = []
            for start in range(0, th.size, MAP_CHUNK_POSES):
                sl = slice(start, min(th.size, start + MAP_CHUNK_POSES))
                parts.append(_one_case(design, th[sl], ph[sl], c, settings))
                progress.advance(note=f"{c.name}: poses {sl.start + 1}-{sl.stop} of {th.size}")
            cur = {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}
        else:
            cur = _one_case(design, th, ph, c, settings)
        if not out:
            out = cur
            continue
        out["binding"] = np.where(cur["tension_margin_N"] < out["tension_margin_N"], cur["binding"], out["binding"])
        out["feasible"] = out["feasible"] & cur["feasible"]
        out["wrench_closure"] = out["wrench_closure"] & cur["wrench_closure"]
        out["capacity_margin"] = np.minimum(out["capacity_margin"], cur["capacity_margin"])
        out["tension_margin_N"] = np.minimum(out["tension_margin_N"], cur["tension_margin_N"])
        out["tension_max_N"] = np.maximum(out["tension_max_N"], cur["tension_max_N"])
        out["tension_min_N"] = np.minimum(out["tension_min_N"], cur["tension_min_N"])
    return out


def wrench_feasibility_map(
    design: Design,
    loads: LoadCase | Sequence[LoadCase] | None = None,
    theta_step_rad: float = DEFAULT_THETA_STEP_RAD,
    phi_step_rad: float = DEFAULT_PHI_STEP_RAD,
    settings: FeasibilitySettings | None = None,
    progress: Progress = SILENT,
) -> WrenchMap:
    """Feasibility, margins and tensions on a polar grid over the geometric workspace.

    Parameters
    ----------
    design : Design
    loads : LoadCase or sequence of LoadCase, optional
        Load cases (all must be held); default the design's carried mass.
    theta_step_rad, phi_step_rad : float
        Largest grid steps [rad] (bounds: :func:`~cauto_opt.analysis.wrench.problem.check_map_steps`); the grid uses the largest step not above them that divides the
        range evenly.
    settings : FeasibilitySettings, optional
    progress : Progress, optional
        Advanced once per load case and chunk of ``MAP_CHUNK_POSES`` poses (its total is set here
        unless the caller counts more steps, as :func:`wrench_feasible_workspace` does).

    Returns
    -------
    WrenchMap
    """
    cases = _as_load_cases(loads)
    for c in cases:  # every case before any work (the model's one rule for loads)
        c.check_representable(design)
    settings = FeasibilitySettings() if settings is None else settings
    theta_step, phi_step = check_map_steps(design, theta_step_rad, phi_step_rad)
    theta, phi, geo = _grid(design, theta_step, phi_step)
    n_t, n_p = theta.size, phi.size
    tt, pp = np.meshgrid(theta, phi, indexing="ij")
    limit = np.full(n_p, design.bending_angle_max_rad)
    # Grid poses and, appended, one pose on the bending limit of every direction.
    th_all = np.concatenate([tt.ravel(), limit])
    ph_all = np.concatenate([pp.ravel(), phi])
    if progress is not SILENT and not progress.total:
        progress.total = len(cases) * _n_chunks(th_all.size)
    res = _combine(design, th_all, ph_all, cases, settings, progress, chunked=True)
    grid = {k: v[: n_t * n_p].reshape(n_t, n_p) for k, v in res.items()}
    return WrenchMap(
        theta_rad=theta,
        phi_rad=phi,
        geometric_theta_max_rad=geo,
        in_workspace=tt <= limit[None, :] * (1.0 + 1e-12),
        feasible=grid["feasible"],
        wrench_closure=grid["wrench_closure"],
        capacity_margin=grid["capacity_margin"],
        tension_margin_N=grid["tension_margin_N"],
        tension_max_N=grid["tension_max_N"],
        tension_min_N=grid["tension_min_N"],
        boundary_capacity_margin=res["capacity_margin"][n_t * n_p :],
        load_cases=cases,
        boundary_tension_margin_N=res["tension_margin_N"][n_t * n_p :],
        binding=grid["binding"],
        approximate=settings.vertex_model is not VertexModel.EXACT,
    )


def _cell_areas(theta: np.ndarray, phi_step: float, geo: np.ndarray) -> np.ndarray:
    """Area weights (n_theta, n_phi) of the polar cells clipped to the geometric boundary [rad^2]."""
    dth = theta[1] - theta[0]
    inner = np.clip(theta - 0.5 * dth, 0.0, None)[:, None]
    outer = (theta + 0.5 * dth)[:, None]
    inner = np.minimum(inner, geo[None, :])
    outer = np.minimum(outer, geo[None, :])
    return 0.5 * phi_step * (outer**2 - inner**2)


def _brackets(m: WrenchMap) -> tuple[np.ndarray, np.ndarray]:
    """Per direction: the last angle of the feasible run from theta = 0 and the next analysed angle
    (equal where the run reaches the geometric boundary; both 0 if the straight pose is infeasible)."""
    theta = m.theta_rad
    last = np.zeros(m.phi_rad.size)
    nxt = np.zeros(m.phi_rad.size)
    for j in range(m.phi_rad.size):
        geo = float(theta[-1])  # the bending limit (last grid angle)
        inside = theta <= geo * (1.0 + 1e-12)
        th = np.concatenate([theta[inside], [geo]])
        end = m.boundary_capacity_margin[j] if m.boundary_tension_margin_N is None else m.boundary_tension_margin_N[j]
        ok = np.concatenate([m.feasible[inside, j], [end >= 0.0]])
        if ok.all():
            last[j] = nxt[j] = geo
            continue
        i = int(np.argmin(ok))  # first infeasible
        if i == 0:
            continue
        last[j], nxt[j] = th[i - 1], th[i]
    return last, nxt


def _refine(design: Design, cases: tuple[LoadCase, ...], settings: FeasibilitySettings, m: WrenchMap,
            progress: Progress = SILENT) -> tuple[np.ndarray, tuple[str, ...]]:  # fmt: skip
    """Feasible boundary per direction by bisection of the per-pose verdict inside its grid bracket,
    and what stops each direction (the binding limits at the first infeasible angle found)."""
    low, high = _brackets(m)
    stop = np.array(["bending_limit"] * m.phi_rad.size, dtype=object)
    if m.binding is not None:
        theta = m.theta_rad
        for j in np.flatnonzero(high > low):
            i = int(np.argmin(np.abs(theta - high[j])))
            stop[j] = m.binding[i, j] if abs(theta[i] - high[j]) <= 1e-12 * max(1.0, theta[-1]) else stop[j]
    for j in np.flatnonzero((high == low) & (low == 0.0)):
        stop[j] = m.binding[0, j] if m.binding is not None else "straight pose infeasible"
    todo = np.flatnonzero(high > low)
    for step in range(BOUNDARY_BISECTIONS):
        if todo.size == 0:
            break
        mid = 0.5 * (low[todo] + high[todo])
        res = _combine(design, mid, m.phi_rad[todo], cases, settings)
        progress.advance(note=f"boundary bisection {step + 1}/{BOUNDARY_BISECTIONS}")
        ok = res["feasible"]
        low[todo[ok]] = mid[ok]
        high[todo[~ok]] = mid[~ok]
        stop[todo[~ok]] = res["binding"][~ok]
    return low, tuple(str(x) for x in stop)


def wrench_feasible_workspace(
    design: Design,
    loads: LoadCase | Sequence[LoadCase] | None = None,
    theta_step_rad: float = DEFAULT_THETA_STEP_RAD,
    phi_step_rad: float = DEFAULT_PHI_STEP_RAD,
    settings: FeasibilitySettings | None = None,
    progress: Progress = SILENT,
) -> WrenchWorkspace:
    """The wrench-feasible workspace of a design under one or more load cases, with its metrics.

    Parameters
    ----------
    design : Design
    loads : LoadCase or sequence of LoadCase, optional
        Required wrench sets (all must be held); default the design's carried mass only.
    theta_step_rad, phi_step_rad : float
        Largest grid steps [rad] (defaults 0.5 deg and 2 deg).
    settings : FeasibilitySettings, optional
        Tension limits (default: the design's), tension objective, method.
    progress : Progress, optional
        Advanced once per load case and chunk of the grid, then once per boundary bisection step;
        its total is set here.

    Returns
    -------
    WrenchWorkspace
    """
    if progress is not SILENT:
        theta_step, phi_step = check_map_steps(design, theta_step_rad, phi_step_rad)
        theta, phi, _ = _grid(design, theta_step, phi_step)
        progress.total = len(_as_load_cases(loads)) * _n_chunks(theta.size * phi.size + phi.size) + BOUNDARY_BISECTIONS
    m = wrench_feasibility_map(design, loads, theta_step_rad, phi_step_rad, settings, progress)
    limit = np.full(m.phi_rad.size, float(m.theta_rad[-1]))
    weights = _cell_areas(m.theta_rad, float(m.phi_rad[1] - m.phi_rad[0]) if m.phi_rad.size > 1 else _FULL_TURN, limit)
    total = float(np.sum(weights))
    fraction = float(np.sum(weights * m.feasible) / total) if total > 0.0 else 0.0
    per_dir, stops = _refine(design, _as_load_cases(loads), FeasibilitySettings() if settings is None else settings, m, progress)
    progress.close()
    return WrenchWorkspace(
        feasible_fraction=fraction,
        theta_max_all_directions_rad=float(np.min(per_dir)),
        theta_feasible_per_direction_rad=per_dir,
        center_feasible=bool(m.feasible[0].all()),
        map=m,
        binding_per_direction=stops,
    )


def write_map_csv(ws: WrenchWorkspace, directory: str | Path) -> tuple[Path, Path]:
    """Write the map (one row per grid pose) and the boundaries (one row per direction) as CSV.

    Returns
    -------
    (map_csv, boundary_csv) : tuple of Path
        ``wrench_map.csv`` columns: theta_deg, phi_deg, in_geometric_workspace (dl = 0 reference),
        feasible, wrench_closure, capacity_margin_Nm, tension_margin_N, tension_min_N,
        tension_max_N, binding. ``wrench_boundary.csv`` columns: phi_deg, geometric_theta_max_deg,
        feasible_theta_max_deg, binding (what stops the direction). A map computed with the
        approximation names its verdict and margin columns ``*_approximate``.
    """
    out = Path(directory)
    m = ws.map
    sfx = "_approximate" if m.approximate else ""
    geo_in = m.theta_rad[:, None] <= m.geometric_theta_max_rad[None, :] * (1.0 + 1e-12)
    map_path = out / "wrench_map.csv"
    with map_path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["theta_deg", "phi_deg", "in_geometric_workspace", "feasible" + sfx, "wrench_closure",
                    "capacity_margin_Nm" + sfx, "tension_margin_N" + sfx, "tension_min_N", "tension_max_N", "binding"])
        for i, th in enumerate(m.theta_rad):
            for j, ph in enumerate(m.phi_rad):
                w.writerow([f"{math.degrees(th):.6g}", f"{math.degrees(ph):.6g}", int(geo_in[i, j]),
                            int(m.feasible[i, j]), int(m.wrench_closure[i, j]), f"{m.capacity_margin[i, j]:.9g}",
                            f"{m.tension_margin_N[i, j]:.9g}", f"{m.tension_min_N[i, j]:.9g}", f"{m.tension_max_N[i, j]:.9g}",
                            "" if m.binding is None else m.binding[i, j]])
    b_path = out / "wrench_boundary.csv"
    stops = ws.binding_per_direction or ("",) * m.phi_rad.size
    with b_path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["phi_deg", "geometric_theta_max_deg", "feasible_theta_max_deg" + sfx, "binding"])
        for j, ph in enumerate(m.phi_rad):
            w.writerow([f"{math.degrees(ph):.6g}", f"{math.degrees(m.geometric_theta_max_rad[j]):.9g}",
                        f"{math.degrees(ws.theta_feasible_per_direction_rad[j]):.9g}", stops[j]])
    return map_path, b_path
