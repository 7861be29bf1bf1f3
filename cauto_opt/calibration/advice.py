"""What a calibration plan determines, and what would determine what it does not.

A plan's expected errors come from the Jacobian of its measurements with respect to the scaled
parameters at the prior design: synthetic holds that are the prior's own predictions (so the
residuals vanish and the variance factor is 1), put through the fit's identifiability test
(:func:`cauto_opt.calibration.method.identifiability`). A parameter it does not determine is named
with the test's reason: *rank* (the measurements do not move with it, or only together with others),
*weak* (its error from the data exceeds the determined fraction of its prior spread) or *consider*
(only the prior of parameters the plan does not determine pins it).

The alternatives are the plans the tool writes and are judged by the same test:

* load cells (``--with-tensions``): the tension rows of the Jacobian added;
* longer quiet windows (``--window-s``): ``F`` times the samples per hold, so the whitened
  Jacobian grows by ``sqrt(F)`` (the weak errors shrink; the consider ones do not);
* a richer plan (``--directions`` doubled, ``--radius-fraction 1``): more and larger poses;

and their combinations. For each undetermined parameter the advice names the alternative that
determines it with the least (no new sensor before load cells, then the shortest plan), with its
expected standard error, and with load cells the shortest such plan too. When none does and the
parameter is the torsional stiffness, an applied load is evaluated the same way: two more holds at
the straight pose under a known yaw torque ``+-tau`` on the top (``tau = k_t`` times
:data:`TORSION_TEST_TWIST_DEG`), read by the IMU yaw. The servos cannot apply it (the tendons run
along the axis), and the log format records no applied load, so this says what experiment would
work, not a plan the tool writes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from cauto_opt.calibration.holds import Hold
from cauto_opt.calibration.method import (
    CONSIDER_FRACTION,
    DETERMINED_FRACTION,
    Identifiability,
    covariance,
    identifiability,
)
from cauto_opt.calibration.parameters import CalibrationParameter
from cauto_opt.calibration.problem import CalibrationProblem, NoiseModel
from cauto_opt.errors import InputError
from cauto_opt.model.bound import BoundModel, bind_model
from cauto_opt.model.design import Design

__all__ = ["UNDETERMINED_HINTS", "Assessment", "PlanJacobian", "advise", "assess", "check_noise", "plan_jacobian"]

#: Quiet windows tried: the plan's window times these factors.
WINDOW_FACTORS = (1, 2, 4, 8, 16, 32, 64)
#: Twist of the prior design under the evaluated torsion test's yaw torque [deg].
TORSION_TEST_TWIST_DEG = 2.0
_KT = "torsional_stiffness_Nm_per_rad"
#: A parameter whose prior-scaled column is below this fraction of the largest singular value does not move the measurements.
_NEGLIGIBLE = 1e-6
#: Coordinate index of the total torsion in every backbone model (the bending coordinates' layout).
_TORSION_COORD = 3


#: Why a parameter is often undetermined, in words: the report's reason (calibrate) and the plan's
#: advice (why_not) add it to the identifiability test's own.
UNDETERMINED_HINTS = {
    "axial_stiffness_N_per_m": "backbone compression shortens every tendon path alike and does not tilt the IMU; "
    "without load cells only its tiny effect on the pretension is seen",
    "torsional_stiffness_Nm_per_rad": "tendons on a symmetric pattern apply almost no torsion, so the logged yaw barely depends on it",
    "carried_mass_kg": "on an upright base the carried mass enters the statics almost only through the gravity softening "
    "m g (h + ...) of the bending stiffness, which k_b sets as well",
    "carried_com_m[3]": "on an upright base its height enters almost only through the gravity softening m g (h + ...), "
    "which k_b and the carried mass set as well",
    "tendon_stiffness_N_per_m": "without load cells its effect on the pose against the command is the same as a small change "
    "of the spool radius",
}


@dataclass(frozen=True)
class PlanJacobian:
    """Sensitivities of one sample of every measurement of a plan to the scaled parameters, at the prior.

    Attributes
    ----------
    parameters : tuple of CalibrationParameter
    imu : ndarray, shape (H, 3, P)
        IMU rotation rows, each divided by the IMU noise of one sample.
    tension : ndarray, shape (H, n, P)
        Tension rows, divided by the load-cell noise of one sample.
    equilibria : ndarray, shape (ny, H)
        The prior's equilibria at the holds (coordinates, then tensions).
    """

    parameters: tuple[CalibrationParameter, ...]
    imu: np.ndarray
    tension: np.ndarray
    equilibria: np.ndarray

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parameters)

    @property
    def prior_sd(self) -> np.ndarray:
        return np.array([p.prior_sd for p in self.parameters])

    def rows(self, samples_per_hold: int, with_tensions: bool) -> np.ndarray:
        """Whitened Jacobian of the holds' means, hold by hold, shape (H * ne, P)."""
        j = np.concatenate([self.imu, self.tension], axis=1) if with_tensions else self.imu
        return math.sqrt(max(int(samples_per_hold), 1)) * j.reshape(-1, j.shape[-1])


def check_noise(noise: NoiseModel) -> NoiseModel:
    """``noise`` if its stated noise levels can weight measurements (finite and > 0), else an
    :class:`InputError` naming the level (the fit and the plan's expected errors divide by them)."""
    for field, v, unit in (("imu_noise_deg", noise.imu_deg, "deg RMS"), ("tension_noise_N", noise.tension_N, "N RMS")):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0.0):
            raise InputError(field, v, f"a noise > 0 {unit} (one sample's)")
    return noise


def plan_jacobian(design: Design | BoundModel, hold_commands_rad: np.ndarray, noise: NoiseModel, wrenches: np.ndarray | None = None) -> PlanJacobian:
    """The :class:`PlanJacobian` of held commands (H, n), optionally each under a known wrench (6, H)."""
    from cauto_opt.model.orientation import euler_zyx_from_rotation

    check_noise(noise)
    bm = bind_model(design)
    n = bm.n_tendons
    cmds = np.atleast_2d(np.asarray(hold_commands_rad, float))

    def hold(c: np.ndarray, imu: np.ndarray, ten: np.ndarray) -> Hold:
        return Hold(source="plan", start_s=0.0, end_s=0.0, first_line=0, commands_rad=c, imu_rad=imu, imu_sd_rad=np.zeros(3),
                    tensions_N=ten, tensions_sd_N=None, samples=1)  # fmt: skip

    dummy = [hold(c, np.zeros(3), np.zeros(n)) for c in cmds]
    problem = CalibrationProblem(bm, dummy, noise, True, wrenches)
    y = problem.initial_equilibria()
    fk = bm.functions.fk
    p = bm.params
    nq = bm.nq
    holds = [hold(c, euler_zyx_from_rotation(np.asarray(fk(y[:nq, h], p)[0])), y[nq:, h]) for h, c in enumerate(cmds)]
    problem = CalibrationProblem(bm, holds, noise, True, wrenches)
    jac = problem.evaluate(np.zeros(len(problem.pset)), y)["J"].reshape(len(holds), problem.ne, -1)
    return PlanJacobian(parameters=problem.pset.parameters, imu=jac[:, :3], tension=jac[:, 3:], equilibria=y)


@dataclass(frozen=True)
class Assessment:
    """What one plan determines: the identifiability test and the expected standard errors.

    Attributes
    ----------
    determined : ndarray of bool, shape (P,)
    standard_errors : dict of str to float or None
        Physical units; None where not determined.
    identifiability : Identifiability
    sensitivity : ndarray, shape (P,)
        Norm of each parameter's prior-scaled column over the largest singular value (how much the
        measurements move with it at all).
    scaled_jacobian : ndarray, shape (N, P)
        The whitened Jacobian with each column times the parameter's prior spread.
    """

    determined: np.ndarray
    standard_errors: dict[str, float | None]
    identifiability: Identifiability
    sensitivity: np.ndarray
    scaled_jacobian: np.ndarray


def assess(pj: PlanJacobian, samples_per_hold: int, with_tensions: bool) -> Assessment:
    """Identifiability test and expected errors of a plan (every parameter a candidate, none fixed)."""
    jac = pj.rows(samples_per_hold, with_tensions)
    z = np.zeros(jac.shape[0])
    w = np.ones_like(z)
    sd = pj.prior_sd
    ident = identifiability(jac, z, w, pj.names, sd, np.ones(len(sd), bool))
    cov, _ = covariance(jac, z, w, ident.determined, ~ident.determined, sd)
    se = np.full(len(sd), np.nan)
    se[ident.determined] = np.sqrt(np.maximum(np.diag(cov), 0.0))
    out = {p.name: (p.standard_error(0.0, se[k]) if ident.determined[k] else None) for k, p in enumerate(pj.parameters)}
    sv0 = float(ident.singular_values[0]) if ident.singular_values.size else 0.0
    js = jac * sd[None, :]
    sens = np.linalg.norm(js, axis=0) / sv0 if sv0 > 0 else np.zeros(len(sd))
    return Assessment(determined=ident.determined, standard_errors=out, identifiability=ident, sensitivity=sens, scaled_jacobian=js)


def why_not(name: str, a: Assessment) -> str:
    """The identifiability test's reason a plan does not determine ``name``, in words."""
    info = next((x for x in a.identifiability.dropped if x["name"] == name), {})
    k = list(a.standard_errors).index(name)
    partners = ", ".join(info.get("confounded_with", []))
    reason = info.get("reason")
    if reason == "rank" and a.sensitivity[k] < _NEGLIGIBLE:
        txt = f"the plan's measurements barely move with it (sensitivity {a.sensitivity[k]:.2g} of the largest singular value)"
    elif reason == "rank":
        # how much of its effect is not that of a combination of the parameters still free when the test
        # dropped it (the determined ones and those dropped after it), and of which
        names = list(a.standard_errors)
        order = [x["name"] for x in a.identifiability.dropped]
        later = set(order[order.index(name) + 1 :])
        rest = [j for j, n in enumerate(names) if a.determined[j] or n in later]
        js = a.scaled_jacobian
        jk, others = js[:, k], js[:, rest]
        coef = np.linalg.lstsq(others, jk, rcond=None)[0]
        indep = float(np.linalg.norm(jk - others @ coef) / np.linalg.norm(jk))
        share = np.abs(coef) * np.linalg.norm(others, axis=0)
        top = ", ".join(names[rest[j]] for j in np.argsort(-share)[:3])
        txt = (f"its effect on the plan's measurements is that of a combination of the other parameters (mostly {top}; the "
               f"independent part is {indep:.2g} of it)")  # fmt: skip
    elif reason == "consider":
        txt = (f"only the prior of {partners or 'parameters it does not determine'} pins it: with their prior spread its error "
               f"would be {info['relative_error']:.3g} of its own (determined at <= {CONSIDER_FRACTION:g})")  # fmt: skip
    else:
        txt = f"its standard error from the plan would be {info.get('relative_error', math.nan):.3g} of its prior spread (determined at <= {DETERMINED_FRACTION:g})"
        if partners:
            txt += f"; confounded with {partners}"
    if name in UNDETERMINED_HINTS:
        txt += f" ({UNDETERMINED_HINTS[name]})"
    return txt


def _fmt(x: float) -> str:
    return f"{x:.4g}"


def advise(design: Design, settings: Any, plan: Any, samples_per_hold: int, imu_rate_hz: float, noise: NoiseModel,
           with_tensions: bool, base: PlanJacobian | None = None) -> dict[str, Any]:  # fmt: skip
    """Per parameter: determined by the plan, or why not and which plan the tool writes would (module docstring).

    Parameters
    ----------
    settings : PlanSettings
        The plan's settings (the richer plan doubles its directions at the full bending radius).
    plan : ExcitationPlan
        The plan built from them.
    samples_per_hold, imu_rate_hz : int, float
        Quiet samples per hold and the IMU rate that gave them.
    base : PlanJacobian, optional
        The plan's Jacobian, if already computed.

    Returns
    -------
    dict
        ``parameters`` (name -> ``determined``, ``standard_error``, ``why_not``, ``determined_by``
        (alternatives, cheapest first: ``options``, ``sensors``, ``window_s``, ``holds``,
        ``duration_s``, ``standard_error``), ``message``), ``alternatives`` (every plan evaluated and
        what it determines), ``torsion_test`` (the applied-load evaluation, when made).
    """
    from dataclasses import replace

    from cauto_opt.calibration.plan import excitation_plan

    if not (isinstance(imu_rate_hz, (int, float)) and math.isfinite(imu_rate_hz) and imu_rate_hz > 0.0):
        raise InputError("imu_rate_hz", imu_rate_hz, "an IMU sample rate > 0 Hz")
    pj0 = base or plan_jacobian(design, plan.hold_commands_rad, noise)
    a0 = assess(pj0, samples_per_hold, with_tensions)
    names = pj0.names
    window0 = samples_per_hold / imu_rate_hz
    plans = [({}, plan, pj0)]
    richer = replace(settings, directions=min(64, 2 * settings.directions), radius_fraction=1.0)
    if richer != settings:
        rp = excitation_plan(design, richer)
        plans.append(({"--directions": str(richer.directions), "--radius-fraction": "1"}, rp, plan_jacobian(design, rp.hold_commands_rad, noise)))
    alternatives = []
    for sensors in [with_tensions] if with_tensions else [False, True]:
        for opts, pl, pj in plans:
            holds = int(pl.hold_commands_rad.shape[0])
            for f in WINDOW_FACTORS:
                if not opts and f == 1 and sensors == with_tensions:
                    continue  # the plan itself
                win = float(_fmt(f * window0))
                samples = max(1, int(round(win * imu_rate_hz)))
                a = assess(pj, samples, sensors)
                o = dict(opts)
                if f > 1:
                    o["--window-s"] = _fmt(win)
                    if settings.hold_s is not None:
                        o["--hold-s"] = _fmt(pl.settle_s + win)
                options = (["--with-tensions"] if sensors and not with_tensions else []) + [x for kv in o.items() for x in kv]
                alternatives.append({"options": options, "sensors": "IMU + load cells" if sensors else "IMU only", "window_s": win,
                                     "holds": holds, "duration_s": float(pl.time_s[-1]) + holds * max(0.0, win - window0),
                                     "new_sensor": bool(sensors and not with_tensions), "assessment": a})  # fmt: skip
    alternatives.sort(key=lambda x: (x["new_sensor"], x["duration_s"]))
    out: dict[str, Any] = {"parameters": {}, "alternatives": [
        {k: v for k, v in x.items() if k != "assessment"} | {"determines": [n for n, d in zip(names, x["assessment"].determined, strict=True) if d]}
        for x in alternatives]}  # fmt: skip
    tried = (f"load cells, quiet windows up to {_fmt(WINDOW_FACTORS[-1] * window0)} s" if not with_tensions else
             f"quiet windows up to {_fmt(WINDOW_FACTORS[-1] * window0)} s")  # fmt: skip
    if len(plans) > 1:
        tried += f", {richer.directions} directions at the full bending radius"
    for k, name in enumerate(names):
        entry: dict[str, Any] = {"determined": bool(a0.determined[k]), "standard_error": a0.standard_errors[name]}
        if a0.determined[k]:
            entry["message"] = f"± {a0.standard_errors[name]:.3g}"
            out["parameters"][name] = entry
            continue
        entry["why_not"] = why_not(name, a0)
        by = []
        for x in alternatives:
            if x["assessment"].determined[k] and not any(b["new_sensor"] == x["new_sensor"] for b in by):
                by.append({kk: v for kk, v in x.items() if kk != "assessment"} | {"standard_error": x["assessment"].standard_errors[name]})
        entry["determined_by"] = by
        msg = f"not determined: {entry['why_not']}"
        if by:
            parts = [f"{' '.join(b['options'])} would ({b['sensors']}, ± {b['standard_error']:.3g}, plan {b['duration_s']:.0f} s)" for b in by]
            msg += "; " + "; or ".join(parts)
        else:
            sensors = "with these sensors" if with_tensions else "with the IMU alone or with load cells"
            msg += f"; no plan this tool writes determines it {sensors} (tried {tried})"
            if name == _KT:
                test = torsion_test(design, plan, pj0, samples_per_hold, noise, with_tensions)
                out["torsion_test"] = test
                verdict = f"would (± {test['standard_error']:.3g})" if test["determined"] else "would not either"
                msg += (f"; holds at the straight pose under a known yaw torque of ±{test['torque_Nm']:.3g} N m on the top (a couple; twist "
                        f"±{test['twist_deg']:.2g} deg at the prior), read by the IMU yaw, {verdict}: the servos cannot apply it "
                        "(the tendons run along the axis) and the log format records no applied load, so `calibrate` cannot fit such "
                        "holds yet")  # fmt: skip
        entry["message"] = msg
        out["parameters"][name] = entry
    return out


def torsion_test(design: Design, plan: Any, base: PlanJacobian, samples_per_hold: int, noise: NoiseModel, with_tensions: bool) -> dict[str, Any]:
    """The plan plus two holds at its straight pose under a known yaw torque ``+-tau`` (module docstring)."""
    tau = design.torsional_stiffness_Nm_per_rad * math.radians(TORSION_TEST_TWIST_DEG)
    straight = plan.hold_commands_rad[0]
    w = np.zeros((6, 2))
    w[5] = (tau, -tau)
    pj = plan_jacobian(design, np.array([straight, straight]), noise, w)
    both = PlanJacobian(parameters=base.parameters, imu=np.concatenate([base.imu, pj.imu]), tension=np.concatenate([base.tension, pj.tension]),
                        equilibria=np.hstack([base.equilibria, pj.equilibria]))  # fmt: skip
    a = assess(both, samples_per_hold, with_tensions)
    k = base.names.index(_KT)
    return {"torque_Nm": tau, "twist_deg": float(abs(math.degrees(pj.equilibria[_TORSION_COORD, 0] - pj.equilibria[_TORSION_COORD, 1])) / 2), "holds_added": 2,
            "samples_per_hold": samples_per_hold, "determined": bool(a.determined[k]), "standard_error": a.standard_errors[_KT]}  # fmt: skip
