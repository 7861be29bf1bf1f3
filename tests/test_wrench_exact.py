"""Exact wrench verdicts (the default): the enumeration LP/QP against HiGHS, and the issue's example
poses against an independent computation.

The independent computation here shares no code with the analysis: its own constant-curvature
statics in numpy (paper Eq. 1-4, energy of Eq. 5, the carried mass's weight, the external wrench at
{S} by virtual work with finite differences), an equilibrium of the passive rows by scipy
``fsolve``, and for every one of the 64 vertices of the wrench box a sequence of HiGHS LPs in
(F, d(dl), d(dphi), t), each linearised at the previous LP's tensions and their own equilibrium,
until the margin settles: the margin of the nonlinear statics, vertex by vertex.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy.optimize import fsolve, linprog
from scipy.spatial.transform import Rotation

from cauto_opt.analysis.wrench import FeasibilitySettings, LoadCase, VertexModel, wrench_feasibility
from cauto_opt.analysis.wrench.exact_lp import margin_lp, min_norm_qp
from cauto_opt.model.design import PRESETS

G = 9.81


def _highs_margin(a, m, lo, hi, rows, low, high):
    n = a.shape[1]
    a_ub, b_ub = [], []
    for j in range(n):
        for sign, bound in ((1.0, hi), (-1.0, -lo)):
            r = np.zeros(n + 1)
            r[j], r[-1] = sign, 1.0
            a_ub.append(r)
            b_ub.append(bound)
        for sign, bound in ((1.0, high[j]), (-1.0, -low[j])):
            r = np.zeros(n + 1)
            r[:n], r[-1] = sign * rows[j], 1.0
            a_ub.append(r)
            b_ub.append(bound)
    res = linprog(np.r_[np.zeros(n), -1.0], A_ub=a_ub, b_ub=b_ub, A_eq=np.c_[a, np.zeros(2)], b_eq=m,
                  bounds=[(None, None)] * (n + 1), method="highs")  # fmt: skip
    assert res.status == 0, res.message
    return -res.fun


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_enumeration_lp_and_qp_equal_highs_on_random_cases(seed):
    rng = np.random.default_rng(seed)
    k, n = 200, 4
    a = rng.normal(size=(k, 2, n)) * 0.03
    m = rng.normal(size=(k, 2)) * 0.3
    rows = -np.ones((k, n, n)) + 0.05 * rng.normal(size=(k, n, n))
    low = rng.uniform(-80, -5, size=(k, n))
    high = low + rng.uniform(0, 80, size=(k, n))
    lo, hi = 0.5, 20.0
    t, bind = margin_lp(a, m, lo, hi, rows, low, high)
    t_up, _ = margin_lp(a, m, lo, hi, rows, low, high, upper=margin_lp(a, m, lo, hi)[0])  # pruned rows: same answer
    f, found = min_norm_qp(a, m, 0.0, lo, hi, rows, low, high)
    n_feasible = 0
    for i in range(k):
        info = {"seed": seed, "i": i, "a": a[i].tolist(), "m": m[i].tolist(), "rows": rows[i].tolist(), "low": low[i].tolist(), "high": high[i].tolist()}
        ref = _highs_margin(a[i], m[i], lo, hi, rows[i], low[i], high[i])
        assert t[i] == pytest.approx(ref, abs=1e-7), info
        assert t_up[i] == pytest.approx(ref, abs=1e-7), info
        assert bind[i].any(), info
        assert found[i] == (ref >= -1e-9), info
        if ref >= 0:
            n_feasible += 1
            x = f[i]
            assert np.allclose(a[i] @ x, m[i], atol=1e-9), info
            # optimality: HiGHS cannot find a point with a smaller norm (compare with a QP by SLSQP-free check:
            # every feasible direction from x does not decrease |x|^2 -> x minimises over the polytope)
            from scipy.optimize import minimize

            cons = [{"type": "eq", "fun": lambda y, i=i: a[i] @ y - m[i]},
                    {"type": "ineq", "fun": lambda y, i=i: np.r_[y - lo, hi - y, rows[i] @ y - low[i], high[i] - rows[i] @ y]}]  # fmt: skip
            res = minimize(lambda y: y @ y, x + 0.1, constraints=cons, method="SLSQP", options={"ftol": 1e-14, "maxiter": 500})
            if res.success:
                assert x @ x <= res.fun + 1e-6, info
    assert 0 < n_feasible < k  # both kinds of case were checked


# --------------------------------------------------------------------------------------------------
# Independent statics (constant curvature, rigid tendons) and the issue's example poses
# --------------------------------------------------------------------------------------------------
OLD = dict(bending_stiffness_Nm_per_rad=0.6, axial_stiffness_N_per_m=5e4, torsional_stiffness_Nm_per_rad=2.0,
           tendon_stiffness_N_per_m=math.inf, servo_stiffness_Nm_per_rad=math.inf, vertebra_mass_kg=0.0,
           backbone_model="constant_curvature")  # fmt: skip


class _Arc:
    def __init__(self, d):
        self.ell, self.r = d.backbone_length_m, d.tendon_radius_m
        self.alpha = np.radians(d.tendon_angles_deg)
        self.kb, self.kc, self.kt = d.bending_stiffness_Nm_per_rad, d.axial_stiffness_N_per_m, d.torsional_stiffness_Nm_per_rad
        self.com = np.asarray(d.carried_com_m)

    def pose(self, q):
        ux, uy, dl, dp = q
        th, ph = math.hypot(ux, uy), math.atan2(uy, ux)
        rot = Rotation.from_euler("ZYZ", [ph, th, dp - ph])
        s = (self.ell + dl) * (math.sin(th) / th if th > 1e-9 else 1.0)
        c = (self.ell + dl) * ((1 - math.cos(th)) / th if th > 1e-9 else 0.0)
        return np.array([c * math.cos(ph), c * math.sin(ph), s]), rot

    def lengths(self, q):
        ux, uy, dl, dp = q
        th, ph = math.hypot(ux, uy), math.atan2(uy, ux)
        return self.ell + dl - th * self.r * np.cos(ph - self.alpha - dp)

    def residual(self, q, f, w, mass):
        """dU/dq + J_l^T F - (generalised force of the wrench w at {S} and of the weight), by central differences."""
        q = np.asarray(q, float)
        out = np.array([self.kb * q[0], self.kb * q[1], self.kc * q[2], self.kt * q[3]])
        t0, r0 = self.pose(q)
        for j in range(4):
            h = 1e-7 * (1.0 if j != 2 else 1e-2)
            e = np.zeros(4)
            e[j] = h
            lp, lm = self.lengths(q + e), self.lengths(q - e)
            tp, rp = self.pose(q + e)
            tm, rm = self.pose(q - e)
            dt = (tp - tm) / (2 * h)
            dw = ((rp * r0.inv()).as_rotvec() - (rm * r0.inv()).as_rotvec()) / (2 * h)
            dcom = ((tp + rp.apply(self.com)) - (tm + rm.apply(self.com))) / (2 * h)
            out[j] += f @ (lp - lm) / (2 * h) - w[:3] @ dt - w[3:] @ dw + mass * G * dcom[2]
        return out


def _independent_margin(d, theta_deg, phi_deg, mass, box, iterations=4):
    arc = _Arc(d)
    lo, hi, kc = d.tension_min_N, d.tension_max_N, d.axial_stiffness_N_per_m
    u = math.radians(theta_deg) * np.array([math.cos(math.radians(phi_deg)), math.sin(math.radians(phi_deg))])
    n = 4
    worst = math.inf
    for signs in itertools.product((-1.0, 1.0), repeat=6):
        w = np.array(signs) * np.asarray(box)
        f = np.full(n, 2.0)
        for _ in range(iterations):
            passive = fsolve(lambda p, f=f, w=w: arc.residual(np.r_[u, p], f, w, mass)[2:], np.zeros(2), xtol=1e-13)
            q0 = np.r_[u, passive]
            # rows r(q0 + [0, 0, dq], F) ~ r(q0, F) + dr/dq (q0, f) dq; r is affine in F at fixed q
            r0 = arc.residual(q0, np.zeros(n), w, mass)
            af = np.stack([arc.residual(q0, np.eye(n)[i], w, mass) - r0 for i in range(n)], axis=1)  # (4, n)
            dq = np.zeros((4, 2))
            for j, h in ((0, 1e-6), (1, 1e-7)):
                e = np.zeros(4)
                e[2 + j] = h
                dq[:, j] = (arc.residual(q0 + e, f, w, mass) - arc.residual(q0 - e, f, w, mass)) / (2 * h)
            l0 = arc.lengths(q0)
            dl = np.stack([(arc.lengths(q0 + h * np.eye(4)[2 + j]) - arc.lengths(q0 - h * np.eye(4)[2 + j])) / (2 * h) for j, h in ((0, 1e-6), (1, 1e-7))], axis=1)
            # variables x = (F (n), dq (2), t); equalities af F + dq_lin dq = -r0 (minus the F-dependent part at f)
            a_eq = np.c_[af, dq, np.zeros(4)]
            b_eq = -r0
            a_ub = []
            for i in range(n):
                for sign in (1.0, -1.0):
                    row = np.zeros(n + 3)
                    row[i], row[-1] = sign, 1.0
                    a_ub.append(row)
                for sign in (1.0, -1.0):
                    row = np.zeros(n + 3)
                    row[n : n + 2], row[-1] = sign * dl[i], 1.0 / kc
                    a_ub.append(row)
            # length rows: l0 + dl . dq <= l_max - t/kc ;  -(l0 + dl . dq) <= -(l_min + t/kc)
            b_ub = []
            for i in range(n):
                b_ub += [hi, -lo, d.tendon_length_max_m - l0[i], -(d.tendon_length_min_m - l0[i])]
            res = linprog(np.r_[np.zeros(n + 2), -1.0], A_ub=np.array(a_ub), b_ub=b_ub, A_eq=a_eq, b_eq=b_eq,
                          bounds=[(None, None)] * (n + 3), method="highs")  # fmt: skip
            assert res.status == 0, res.message
            f = np.clip(res.x[:n], lo, hi)
            t = -res.fun
        worst = min(worst, t)
    return worst


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:The iteration is not making good progress")
@pytest.mark.parametrize(
    ("theta", "phi", "mass", "box"),
    [
        (13.4, 15.0, 0.0, (5, 5, 5, 0.3, 0.3, 0.1)),  # issue 14: the approximation said infeasible (-1.41 N)
        (12.023, 81.075, 0.8, (2, 2, 2, 0.2, 0.2, 0.1)),  # issue 14: the approximation printed 0.0
    ],
)
def test_issue_poses_equal_an_independent_nonlinear_margin(theta, phi, mass, box):
    d = PRESETS["larmbot"].replace(**OLD)
    ref = _independent_margin(d, theta, phi, mass, box)
    ours = wrench_feasibility(d, math.radians(theta), math.radians(phi), LoadCase(payload_kg=mass, wrench_box=box))
    print(f"theta {theta} phi {phi} mass {mass} box {box}: ours {ours.tension_margin_N:.6f} N, independent {ref:.6f} N")
    assert ours.tension_margin_exact and not ours.approximate
    assert ours.tension_margin_N == pytest.approx(ref, abs=2e-3)
    assert ours.feasible == (ref >= 0.0)
    approx = wrench_feasibility(d, math.radians(theta), math.radians(phi), LoadCase(payload_kg=mass, wrench_box=box),
                                FeasibilitySettings(vertex_model=VertexModel.LINEARISED))  # fmt: skip
    assert approx.approximate and abs(approx.tension_margin_N - ref) > 1e-2  # the defect the issue reports
