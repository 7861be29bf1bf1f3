"""Error maps: tip position and orientation error of each project model against the twin.

Grid: bending angle theta (``theta_step``, ``2 theta_step``, ... up to ``bending_angle_max_deg``),
direction phi (0, ``phi_step``, ... below 360 deg) and payload (carried mass above {S}). At every
grid point the project's inverse statics (:func:`cauto_opt.analysis.ik.ik_solver`, the design's
backbone model, minimum sum of squared tensions, the same load) gives the tendon tensions that hold
the pose; a point the tendons cannot hold (a tendon length, tension or servo limit binds) is kept in
the map with ``held = 0`` and the binding constraint, and no errors. The twin is then solved with
those tensions as fixed tendon loads (servos off, :func:`cauto_opt.twin.statics.twin_statics`), and
each project model gets the same tensions and load through
:func:`cauto_opt.model.statics.forward_statics`. The errors are the distance between the origins
of {S} and the angle of the relative rotation of {S}, model against twin. This compares the backbone
mechanics under the same tendon loads, not the servo models.

CSV columns (:func:`error_map_columns`)
---------------------------------------
=======================================  ==============================================================
column                                   meaning
=======================================  ==============================================================
``payload_kg``                           carried mass above {S} [kg]
``theta_deg``, ``phi_deg``               target bending angle and direction of the inverse statics [deg]
``held``                                 1 if the inverse statics holds the pose within every limit
``binding``                              constraint(s) that prevent it (``;``-separated), else empty
``tension1_N`` .. ``tensionN_N``         tensions of the inverse statics [N]
``twin_x_mm``, ``twin_y_mm``,            origin of {S} of the twin's equilibrium in {S0} [mm]
``twin_z_mm``
``twin_theta_deg``, ``twin_phi_deg``     bending angle and direction the twin reaches [deg]
``twin_stable``, ``twin_converged``      the twin's equilibrium is a strict energy minimum; Newton converged
``<model>_tip_error_mm``                 distance of the model's {S} origin from the twin's [mm]
``<model>_orientation_error_deg``        angle of the rotation between the model's {S} and the twin's [deg]
``<model>_converged``                    the model's forward statics converged
=======================================  ==============================================================

``<model>`` is ``constant_curvature`` and ``vertebrae`` (the vertebra chain with the twin's
``vertebra_count``). Values of a point that is not held are empty.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cauto_opt.errors import InputError
from cauto_opt.model.bound import BoundModel, bind_model, configuration_parts, design_of
from cauto_opt.model.design import Design
from cauto_opt.model.statics import check_payload_kg, forward_statics
from cauto_opt.twin.compare import MODEL_NAMES, project_load
from cauto_opt.twin.engine import Twin, rotation_angle_between
from cauto_opt.twin.mjcf import twin_spec
from cauto_opt.twin.statics import twin_statics

__all__ = [
    "DEFAULT_PHI_STEP_DEG",
    "DEFAULT_THETA_STEP_DEG",
    "MAX_GRID_POINTS",
    "ErrorMap",
    "error_map",
    "error_map_grid",
    "error_map_columns",
    "error_map_figures",
    "plot_error_map",
    "write_error_map_csv",
]

DEFAULT_THETA_STEP_DEG = 2.5
DEFAULT_PHI_STEP_DEG = 30.0
#: Largest number of grid points (payloads x angles x directions) of one map (about 10 ms each).
MAX_GRID_POINTS = 20000


def error_map_columns(n_tendons: int, models: tuple[str, ...] = MODEL_NAMES) -> list[str]:
    """Columns of the error-map CSV (see the module docstring)."""
    cols = ["payload_kg", "theta_deg", "phi_deg", "held", "binding", *[f"tension{i + 1}_N" for i in range(n_tendons)]]
    cols += ["twin_x_mm", "twin_y_mm", "twin_z_mm", "twin_theta_deg", "twin_phi_deg", "twin_stable", "twin_converged"]
    for m in models:
        cols += [f"{m}_tip_error_mm", f"{m}_orientation_error_deg", f"{m}_converged"]
    return cols


@dataclass(frozen=True)
class ErrorMap:
    """Errors of the project models against the twin on a (payload, theta, phi) grid.

    Attributes
    ----------
    payloads_kg : ndarray, shape (P,)
    theta_deg : ndarray, shape (T,)
    phi_deg : ndarray, shape (F,)
    held : ndarray of bool, shape (P, T, F)
    binding : ndarray of str, shape (P, T, F)
    tensions_N : ndarray, shape (P, T, F, n)
    twin_position_mm : ndarray, shape (P, T, F, 3)
    twin_configuration_deg : ndarray, shape (P, T, F, 2)
        theta, phi the twin reaches.
    twin_stable, twin_converged : ndarray of bool, shape (P, T, F)
    tip_error_mm, orientation_error_deg : dict of model -> ndarray, shape (P, T, F)
        NaN where not held.
    model_converged : dict of model -> ndarray of bool, shape (P, T, F)
    vertebra_count : int
    gravity : bool
        Whether gravity acts (payload and disk weights).
    """

    payloads_kg: np.ndarray
    theta_deg: np.ndarray
    phi_deg: np.ndarray
    held: np.ndarray
    binding: np.ndarray
    tensions_N: np.ndarray
    twin_position_mm: np.ndarray
    twin_configuration_deg: np.ndarray
    twin_stable: np.ndarray
    twin_converged: np.ndarray
    tip_error_mm: dict[str, np.ndarray]
    orientation_error_deg: dict[str, np.ndarray]
    model_converged: dict[str, np.ndarray]
    vertebra_count: int
    gravity: bool

    @property
    def models(self) -> tuple[str, ...]:
        return tuple(self.tip_error_mm)

    def summary(self) -> dict[str, Any]:
        """JSON-ready figures: per payload and model the largest and RMS errors over the held points."""
        out: dict[str, Any] = {
            "vertebrae": self.vertebra_count,
            "gravity": self.gravity,
            "theta_deg": self.theta_deg.tolist(),
            "phi_deg": self.phi_deg.tolist(),
            "points": int(self.held.size),
            "held_points": int(np.sum(self.held)),
            "twin_all_converged": bool(np.all(self.twin_converged[self.held])),
            "twin_all_stable": bool(np.all(self.twin_stable[self.held])),
            "payloads": [],
        }
        for p, mass in enumerate(self.payloads_kg):
            h = self.held[p]
            entry: dict[str, Any] = {"payload_kg": float(mass), "held_points": int(np.sum(h)), "models": {}}
            for m in self.models:
                tip, ori = self.tip_error_mm[m][p][h], self.orientation_error_deg[m][p][h]
                if tip.size == 0:
                    entry["models"][m] = None
                    continue
                k = np.unravel_index(int(np.argmax(np.where(h, self.tip_error_mm[m][p], -np.inf))), h.shape)
                entry["models"][m] = {
                    "tip_error_max_mm": float(np.max(tip)),
                    "tip_error_rms_mm": float(np.sqrt(np.mean(tip**2))),
                    "tip_error_max_at_deg": {"theta": float(self.theta_deg[k[0]]), "phi": float(self.phi_deg[k[1]])},
                    "orientation_error_max_deg": float(np.max(ori)),
                    "orientation_error_rms_deg": float(np.sqrt(np.mean(ori**2))),
                    "all_converged": bool(np.all(self.model_converged[m][p][h])),
                }
            out["payloads"].append(entry)
        return out


def _grid(design: Design, theta_step_deg: float, phi_step_deg: float) -> tuple[np.ndarray, np.ndarray]:
    theta_max = float(design.bending_angle_max_deg)
    if not (math.isfinite(theta_step_deg) and 0.0 < theta_step_deg <= theta_max):
        raise InputError("--theta-step", theta_step_deg, f"a step in (0, bending_angle_max_deg = {theta_max:g}] deg")
    if not (math.isfinite(phi_step_deg) and 0.0 < phi_step_deg <= 360.0):
        raise InputError("--phi-step", phi_step_deg, "a step in (0, 360] deg")
    n_t = int(math.floor(theta_max / theta_step_deg + 1e-9))
    n_f = int(math.ceil(360.0 / phi_step_deg - 1e-9))
    return theta_step_deg * np.arange(1, n_t + 1), phi_step_deg * np.arange(n_f)


def error_map_grid(design: Design | BoundModel, payloads_kg: Any = None, theta_step_deg: float = DEFAULT_THETA_STEP_DEG,
                   phi_step_deg: float = DEFAULT_PHI_STEP_DEG, models: tuple[str, ...] = MODEL_NAMES,
                   ) -> tuple[np.ndarray, np.ndarray, list[float]]:  # fmt: skip
    """Check :func:`error_map`'s inputs and return its grid: the bending angles [deg] (shape (T,)), the
    directions [deg] (shape (F,)) and the carried masses [kg] (default as :func:`error_map`'s).

    Cheap, computes nothing: a caller checks its inputs with it before preparing its outputs.

    Raises
    ------
    InputError
        A step outside its range, a negative or non-finite mass, an unknown model, or a grid larger
        than :data:`MAX_GRID_POINTS`.
    """
    design = design_of(design)
    theta, phi = _grid(design, float(theta_step_deg), float(phi_step_deg))
    if payloads_kg is None:
        payloads = sorted({0.0, float(design.carried_mass_kg)})
    else:
        payloads = [float(m) for m in np.atleast_1d(np.asarray(payloads_kg, float))]
    if not payloads:
        raise InputError("payloads_kg", payloads, "one or more carried masses")
    payloads = [check_payload_kg(m, "payloads_kg") for m in payloads]
    for m in models:
        if m not in MODEL_NAMES:
            raise InputError("models", m, f"backbone models among {', '.join(MODEL_NAMES)}")
    n_points = len(payloads) * theta.size * phi.size
    if n_points > MAX_GRID_POINTS:
        raise InputError("--theta-step", theta_step_deg, f"steps giving at most {MAX_GRID_POINTS} grid points (these give {n_points})")
    return theta, phi, payloads


def error_map(
    design: Design | BoundModel,
    payloads_kg: Any = None,
    theta_step_deg: float = DEFAULT_THETA_STEP_DEG,
    phi_step_deg: float = DEFAULT_PHI_STEP_DEG,
    gravity_m_s2: Any = None,
    models: tuple[str, ...] = MODEL_NAMES,
) -> ErrorMap:
    """Tip position and orientation error of each model against the twin (see the module docstring).

    Parameters
    ----------
    design : Design
        Its ``backbone_model`` is the inverse statics that picks the poses; ``vertebra_count`` is the
        twin's and the ``vertebrae`` model's N.
    payloads_kg : sequence of float, optional
        Carried masses [kg]; default ``(0, carried_mass_kg)`` (just the design's when that is 0).
    theta_step_deg, phi_step_deg : float
        Grid steps [deg].
    gravity_m_s2 : array_like, shape (3,), optional
        Default upright standard gravity; ``(0, 0, 0)``: tendon loads alone.
    models : tuple of str
        Project backbone models compared.
    """
    from cauto_opt.analysis.ik import BendingTarget, ik_solver

    design = design_of(design)
    theta, phi, payloads = error_map_grid(design, payloads_kg, theta_step_deg, phi_step_deg, models)

    n = design.n_tendons
    shape = (len(payloads), theta.size, phi.size)
    held = np.zeros(shape, bool)
    binding = np.full(shape, "", dtype=object)
    tensions = np.full((*shape, n), np.nan)
    twin_pos = np.full((*shape, 3), np.nan)
    twin_conf = np.full((*shape, 2), np.nan)
    twin_stable = np.zeros(shape, bool)
    twin_conv = np.zeros(shape, bool)
    tip = {m: np.full(shape, np.nan) for m in models}
    ori = {m: np.full(shape, np.nan) for m in models}
    conv = {m: np.zeros(shape, bool) for m in models}

    solver = ik_solver(design)
    compared = {m: bind_model(design.replace(backbone_model=m)) for m in models}  # each model bound once
    targets = [BendingTarget(math.radians(t), math.radians(f)) for t in theta for f in phi]
    for p, mass in enumerate(payloads):
        load = project_load(design, mass, gravity_m_s2, None)
        ik = solver.solve_batch(targets, load)
        ok = np.asarray(ik.ok, bool).reshape(theta.size, phi.size)
        held[p] = ok
        failed = dict(zip(ik.failed, ik.results, strict=True))
        for i, r in failed.items():
            if not r.ok:
                binding[p].flat[i] = ";".join(r.binding)
        if not np.any(ok):
            continue
        f_ok = np.asarray(ik.tensions_N).reshape(theta.size, phi.size, n)[ok]
        tensions[p][ok] = f_ok
        twin = Twin(design, twin_spec(design, payload_kg=mass, gravity_m_s2=gravity_m_s2))
        sts = [twin_statics(design, tensions=f, twin=twin) for f in f_ok]
        twin_pos[p][ok] = [1e3 * st.position for st in sts]
        twin_conf[p][ok] = [np.degrees(configuration_parts(st.configuration)[:2]) for st in sts]
        twin_stable[p][ok] = [st.stable for st in sts]
        twin_conv[p][ok] = [st.converged for st in sts]
        for m in models:
            res = forward_statics(compared[m], f_ok, load)
            tr = np.asarray(res.transform).reshape(-1, 4, 4)
            tip[m][p][ok] = [1e3 * float(np.linalg.norm(tr[j, :3, 3] - st.position)) for j, st in enumerate(sts)]
            ori[m][p][ok] = [math.degrees(rotation_angle_between(tr[j], st.transform)) for j, st in enumerate(sts)]
            conv[m][p][ok] = np.asarray(res.converged, bool).reshape(-1)
    twin_conf[..., 1] = np.mod(twin_conf[..., 1], 360.0)
    return ErrorMap(
        payloads_kg=np.array(payloads),
        theta_deg=theta,
        phi_deg=phi,
        held=held,
        binding=binding,
        tensions_N=tensions,
        twin_position_mm=twin_pos,
        twin_configuration_deg=twin_conf,
        twin_stable=twin_stable,
        twin_converged=twin_conv,
        tip_error_mm=tip,
        orientation_error_deg=ori,
        model_converged=conv,
        vertebra_count=design.vertebra_count,
        gravity=gravity_m_s2 is None or bool(np.any(np.asarray(gravity_m_s2, float) != 0.0)),
    )


def _num(x: float) -> str:
    return "" if not math.isfinite(x) else f"{x:.9g}"


def write_error_map_csv(path: str | Path, emap: ErrorMap) -> Path:
    """Write the map, one row per (payload, theta, phi) (columns: :func:`error_map_columns`)."""
    p = Path(path)
    n = emap.tensions_N.shape[-1]
    with p.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(error_map_columns(n, emap.models))
        for idx in np.ndindex(emap.held.shape):
            pi, ti, fi = idx
            h = bool(emap.held[idx])
            row = [f"{emap.payloads_kg[pi]:.9g}", f"{emap.theta_deg[ti]:.9g}", f"{emap.phi_deg[fi]:.9g}", int(h), emap.binding[idx]]
            row += [_num(x) for x in emap.tensions_N[idx]]
            row += [_num(x) for x in emap.twin_position_mm[idx]] + [_num(x) for x in emap.twin_configuration_deg[idx]]
            row += [int(emap.twin_stable[idx]), int(emap.twin_converged[idx])] if h else ["", ""]
            for m in emap.models:
                row += [_num(emap.tip_error_mm[m][idx]), _num(emap.orientation_error_deg[m][idx])]
                row += [int(emap.model_converged[m][idx]) if h else ""]
            w.writerow(row)
    return p


def plot_error_map(emap: ErrorMap, out_dir: str | Path, formats: tuple[str, ...] = ("png", "svg")) -> list[Path]:
    """Polar maps (radius theta, angle phi; one row per model, one column per payload) of the tip and
    orientation errors: ``tip_error.<fmt>`` and ``orientation_error.<fmt>`` (the figures of
    :func:`error_map_figures`). Points the tendons cannot hold are grey crosses. Returns the paths."""
    out = Path(out_dir)
    paths: list[Path] = []
    for stem, fig in error_map_figures(emap).items():
        for fmt in formats:
            paths.append(out / f"{stem}.{fmt}")
            fig.savefig(paths[-1], dpi=110)
    return paths


def error_map_figures(emap: ErrorMap) -> dict[str, Any]:
    """The error maps of :func:`plot_error_map`, nothing written: ``{"tip_error": Figure,
    "orientation_error": Figure}`` (not managed by pyplot: display them, or ``fig.savefig``)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from cauto_opt.analysis.wrench.plots import tidy_polar_axis

    tt, ff = np.meshgrid(emap.theta_deg, emap.phi_deg, indexing="ij")
    figures: dict[str, Any] = {}
    for stem, values, unit in (("tip_error", emap.tip_error_mm, "mm"), ("orientation_error", emap.orientation_error_deg, "deg")):
        rows, cols = len(emap.models), emap.payloads_kg.size
        fig = Figure(figsize=(3.8 * cols + 1.2, 4.3 * rows))
        FigureCanvasAgg(fig)
        axes = fig.subplots(rows, cols, subplot_kw={"projection": "polar"}, squeeze=False)
        fig.subplots_adjust(hspace=0.45, wspace=0.35, top=0.88, bottom=0.08, left=0.05)
        for r, m in enumerate(emap.models):
            vals = values[m]
            finite = vals[np.isfinite(vals)]
            vmax = float(np.max(finite)) if finite.size and np.max(finite) > 0 else 1.0
            sc = None
            for c in range(cols):
                ax = axes[r, c]
                h = emap.held[c]
                sc = ax.scatter(np.radians(ff[h]), tt[h], c=vals[c][h], cmap="viridis", vmin=0.0, vmax=vmax, s=36)
                if np.any(~h):
                    ax.scatter(np.radians(ff[~h]), tt[~h], marker="x", color="0.55", s=28, label="not held")
                    ax.legend(loc="lower left", fontsize=7, bbox_to_anchor=(-0.15, -0.15))
                ax.set_ylim(0.0, float(emap.theta_deg[-1]) * 1.08)
                ax.set_title(f"{m} (N = {emap.vertebra_count}), payload {emap.payloads_kg[c]:g} kg", fontsize=9, pad=16)
                tidy_polar_axis(ax)  # radial labels between the spokes of grid points, clear of the border
            if sc is not None:
                fig.colorbar(sc, ax=list(axes[r]), shrink=0.8, label=f"{stem.replace('_', ' ')} [{unit}]")
        fig.suptitle(f"Project models vs the MuJoCo twin: {stem.replace('_', ' ')} (radius: bending θ [deg], angle: direction φ)", fontsize=10)
        figures[stem] = fig
    return figures
