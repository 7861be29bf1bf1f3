"""Exact wrench verdicts (the default): the enumeration LP/QP against HiGHS, and the poses where the
linearised approximation was wrong against an independent computation.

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
import scipy.sparse as sps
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
# Independent statics (constant curvature, rigid tendons) and the poses the approximation got wrong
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
        (13.4, 15.0, 0.0, (5, 5, 5, 0.3, 0.3, 0.1)),  # the approximation said infeasible (-1.41 N)
        (12.023, 81.075, 0.8, (2, 2, 2, 0.2, 0.2, 0.1)),  # the approximation printed 0.0
    ],
)
def test_poses_the_approximation_got_wrong_equal_an_independent_nonlinear_margin(theta, phi, mass, box):
    d = PRESETS["larmbot"].replace(**OLD)
    ref = _independent_margin(d, theta, phi, mass, box)
    ours = wrench_feasibility(d, math.radians(theta), math.radians(phi), LoadCase(payload_kg=mass, wrench_box=box))
    print(f"theta {theta} phi {phi} mass {mass} box {box}: ours {ours.tension_margin_N:.6f} N, independent {ref:.6f} N")
    assert ours.tension_margin_exact and not ours.approximate
    assert ours.tension_margin_N == pytest.approx(ref, abs=2e-3)
    assert ours.feasible == (ref >= 0.0)
    approx = wrench_feasibility(d, math.radians(theta), math.radians(phi), LoadCase(payload_kg=mass, wrench_box=box),
                                FeasibilitySettings(vertex_model=VertexModel.LINEARISED))  # fmt: skip
    assert approx.approximate and abs(approx.tension_margin_N - ref) > 1e-2  # the approximation's defect


# --------------------------------------------------------------------------------------------------
# Thousands of poses near the feasible border: an independent vectorised statics + one HiGHS LP per
# pose over all 64 vertices of the wrench box
# --------------------------------------------------------------------------------------------------
G_STD = 9.80665  # standard gravity [m/s^2] (the physical constant; the design's gravity is along -z)
#: Verdicts are compared where the independent margin is farther than this from 0 [N]: closer, the
#: two methods' tolerances (1e-7 N bound relaxations, 1e-9 N fixed points) decide the sign.
BORDER_BAND_N = 1e-5


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    out = np.zeros(a.shape + (3, 3))
    out[..., 0, 0], out[..., 0, 1], out[..., 1, 0], out[..., 1, 1], out[..., 2, 2] = c, -s, s, c, 1.0
    return out


def _ry(a):
    c, s = np.cos(a), np.sin(a)
    out = np.zeros(a.shape + (3, 3))
    out[..., 0, 0], out[..., 0, 2], out[..., 2, 0], out[..., 2, 2], out[..., 1, 1] = c, s, -s, c, 1.0
    return out


def _rz_ry_rz(a, b, c):
    """``Rz(a) Ry(b) Rz(c)`` (m, 3, 3), the product written out (the same matrix as ``_rz(a) @ _ry(b) @ _rz(c)``)."""
    ca, sa, cb, sb, cc, sc = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(c), np.sin(c)
    out = np.empty(a.shape + (3, 3))
    out[..., 0, 0], out[..., 0, 1], out[..., 0, 2] = ca * cb * cc - sa * sc, -ca * cb * sc - sa * cc, ca * sb
    out[..., 1, 0], out[..., 1, 1], out[..., 1, 2] = sa * cb * cc + ca * sc, -sa * cb * sc + ca * cc, sa * sb
    out[..., 2, 0], out[..., 2, 1], out[..., 2, 2] = -sb * cc, sb * sc, cb
    return out


class _ArcVec:
    """Constant-curvature statics (paper Eq. 1-5) in plain numpy, vectorised over rows: q (m, 4) =
    (u_x, u_y, dl, dphi); pose of {S} (position, rotation R = Rz(phi) Ry(theta) Rz(dphi - phi));
    tendon lengths l_i = ell + dl - r (u_x cos b_i + u_y sin b_i), b_i = alpha_i + dphi; residual
    dU/dq + J_l^T F - J^T w + m g d z_com / dq, the wrench and weight terms by central differences."""

    def __init__(self, d):
        self.ell, self.r = d.backbone_length_m, d.tendon_radius_m
        self.alpha = np.radians(d.tendon_angles_deg)
        self.k = np.array([d.bending_stiffness_Nm_per_rad, d.bending_stiffness_Nm_per_rad, d.axial_stiffness_N_per_m,
                           d.torsional_stiffness_Nm_per_rad])  # fmt: skip
        self.com = np.asarray(d.carried_com_m)

    def pose(self, q):
        th = np.hypot(q[:, 0], q[:, 1])
        ph = np.arctan2(q[:, 1], q[:, 0])
        big_l = self.ell + q[:, 2]
        small = th < 1e-9
        ts = np.where(small, 1.0, th)
        s = big_l * np.where(small, 1.0 - th**2 / 6.0, np.sin(ts) / ts)
        c = big_l * np.where(small, th / 2.0, (1.0 - np.cos(ts)) / ts)
        return np.stack([c * np.cos(ph), c * np.sin(ph), s], -1), _rz_ry_rz(ph, th, q[:, 3] - ph)

    def length_jacobian(self, q):
        """d l / d q, shape (m, n, 4), and the lengths (m, n)."""
        b = self.alpha[None, :] + q[:, 3:4]
        cb, sb = np.cos(b), np.sin(b)
        ux, uy = q[:, :1], q[:, 1:2]
        lengths = self.ell + q[:, 2:3] - self.r * (ux * cb + uy * sb)
        jac = np.stack([-self.r * cb, -self.r * sb, np.ones_like(cb), self.r * (ux * sb - uy * cb)], -1)
        return jac, lengths

    def load_force(self, q, w, mass):
        """Generalised force of the wrench w (m, 6) at {S} (components in {S0}) and of the carried mass's weight, (m, 4)."""
        out = np.zeros((q.shape[0], 4))
        _, r0 = self.pose(q)
        for j in range(4):
            h = 1e-6 if j != 2 else 1e-8
            e = np.zeros(4)
            e[j] = h
            tp, rp = self.pose(q + e)
            tm, rm = self.pose(q - e)
            dt = (tp - tm) / (2 * h)
            drdq = (rp - rm) / (2 * h)

            def dr(i, j, drdq=drdq):  # (dR R^T)[i, j]; skew(omega) = dR R^T
                return np.sum(drdq[:, i, :] * r0[:, j, :], axis=1)

            omega = np.stack([dr(2, 1) - dr(1, 2), dr(0, 2) - dr(2, 0), dr(1, 0) - dr(0, 1)], -1) / 2.0
            dcom_z = dt[:, 2] + drdq[:, 2, :] @ self.com
            out[:, j] = np.sum(w[:, :3] * dt, 1) + np.sum(w[:, 3:] * omega, 1) - mass * G_STD * dcom_z
        return out

    def residual(self, q, f, w, mass):
        jac, _ = self.length_jacobian(q)
        return self.k * q + np.einsum("mni,mn->mi", jac, f) - self.load_force(q, w, mass)


def _passive_newton(arc, q, f, w, mass):
    """The passive rows (dl, dphi) of every row of q at tensions f, Newton with a finite-difference Jacobian (in place)."""
    kc, kt = arc.k[2], arc.k[3]
    for _ in range(5):  # quadratic from dl = 0 (measured: 4e-4 m -> 6e-10 -> the floor); a sixth never helped
        r = arc.residual(q, f, w, mass)[:, 2:]
        # the finite differences leave a floor of ~3e-13 m, 3e-12 rad
        if np.max(np.abs(r[:, 0]) / kc) < 1e-12 and np.max(np.abs(r[:, 1]) / kt) < 1e-11:  # m, rad
            return
        jp = np.zeros((q.shape[0], 2, 2))
        for c, h in ((0, 1e-7), (1, 1e-5)):
            e = np.zeros(4)
            e[2 + c] = h
            jp[:, :, c] = (arc.residual(q + e, f, w, mass)[:, 2:] - arc.residual(q - e, f, w, mass)[:, 2:]) / (2 * h)
        q[:, 2:] -= np.linalg.solve(jp, r[..., None])[..., 0]


def _lp_over_vertices(d, jl, l0, r0, dq, n):
    """One HiGHS LP of a pose over its v vertices: variables per vertex F (n), d(dl, dphi) (2), then t."""
    v = jl.shape[0]
    nv = n + 2
    nx = nv * v + 1
    lo, hi, kc = d.tension_min_N, d.tension_max_N, d.axial_stiffness_N_per_m
    # equalities: per vertex the 4 rows jl^T F + dq d(dl, dphi) = -r0
    blk = np.concatenate([np.swapaxes(jl, 1, 2), dq], axis=2)  # (v, 4, nv)
    er, ec = np.meshgrid(np.arange(4), np.arange(nv), indexing="ij")
    rows = (np.arange(v)[:, None, None] * 4 + er).ravel()
    cols = (np.arange(v)[:, None, None] * nv + ec).ravel()
    a_eq = sps.csc_matrix((blk.ravel(), (rows, cols)), shape=(4 * v, nx))
    # inequalities per vertex j and tendon i (4 rows): F_i + t <= hi; -F_i + t <= -lo;
    # dl_i/d(dl, dphi) . d + t/kc <= l_max - l0; -(...) + t/kc <= l0 - l_min
    j_idx, i_idx = np.meshgrid(np.arange(v), np.arange(n), indexing="ij")
    base = (j_idx * n + i_idx) * 4
    r_list = [base, base + 1, base + 2, base + 2, base + 3, base + 3]
    c_list = [j_idx * nv + i_idx, j_idx * nv + i_idx, j_idx * nv + n, j_idx * nv + n + 1, j_idx * nv + n, j_idx * nv + n + 1]
    jp = jl[:, :, 2:]
    v_list = [np.ones((v, n)), -np.ones((v, n)), jp[..., 0], jp[..., 1], -jp[..., 0], -jp[..., 1]]
    r_list += [base, base + 1, base + 2, base + 3]
    c_list += [np.full((v, n), nx - 1)] * 4
    v_list += [np.ones((v, n)), np.ones((v, n)), np.full((v, n), 1.0 / kc), np.full((v, n), 1.0 / kc)]
    a_ub = sps.csc_matrix((np.concatenate([x.ravel() for x in v_list]), (np.concatenate([x.ravel() for x in r_list]),
                           np.concatenate([x.ravel() for x in c_list]))), shape=(4 * n * v, nx))  # fmt: skip
    b_ub = np.stack([np.full((v, n), hi), np.full((v, n), -lo), d.tendon_length_max_m - l0, l0 - d.tendon_length_min_m], axis=2).ravel()
    c_obj = np.zeros(nx)
    c_obj[-1] = -1.0
    res = linprog(c_obj, A_ub=a_ub, b_ub=b_ub, A_eq=a_eq, b_eq=-r0.reshape(-1), bounds=[(None, None)] * nx, method="highs",
                  options={"presolve": False})  # fmt: skip  (these small LPs solve faster without it; same optimum)
    assert res.status == 0, res.message
    return -res.fun, res.x[:-1].reshape(v, nv)


def _independent_margins(arc, d, u, mass, vertices, max_iter=10, precise=False):
    """Per pose (rows of u (P, 2)): the largest t with every vertex wrench held (full nonlinear
    equilibrium, the passive rows by their own coordinates) with tensions in [F_min + t, F_max - t]
    and lengths in [l_min + t/k_c, l_max - t/k_c]. Sequential HiGHS LPs, each over all vertices of
    a pose at once, linearised at the previous LP's tensions and coordinates, until t settles
    (to 1e-9 N, or to 1 % of |t| when it is far from 0: only its sign is compared). With
    ``precise`` every t settles to 1e-9 N and the LP's tensions are not clipped to [F_min, F_max]
    (a negative margin's tensions lie outside them: the definition's equilibrium is at those)."""
    p, v, n = u.shape[0], vertices.shape[0], arc.alpha.size
    lo = d.tension_min_N
    q = np.zeros((p * v, 4))
    q[:, :2] = np.repeat(u, v, axis=0)
    w = np.tile(vertices, (p, 1))
    # start: the least-norm tensions of the bending rows at dl = dphi = 0 (clipped): a linearisation
    # point near the optimum saves an LP
    jl0, _ = arc.length_jacobian(q)
    rb = arc.residual(q, np.zeros((p * v, n)), w, mass)[:, :2]
    f = np.clip(np.einsum("mni,mi->mn", np.linalg.pinv(np.swapaxes(jl0[:, :, :2], 1, 2)), -rb), lo, d.tension_max_N)
    t = np.full(p, np.nan)
    t_prev = np.full(p, np.inf)
    todo = np.arange(p)
    for _ in range(max_iter):
        rows = (todo[:, None] * v + np.arange(v)).ravel()
        qs, fs, ws = q[rows], f[rows], w[rows]
        _passive_newton(arc, qs, fs, ws, mass)
        jl, l0 = arc.length_jacobian(qs)
        r0 = arc.residual(qs, np.zeros_like(fs), ws, mass)
        dq = np.zeros((rows.size, 4, 2))
        for c, h in ((0, 1e-7), (1, 1e-5)):
            e = np.zeros(4)
            e[2 + c] = h
            dq[:, :, c] = (arc.residual(qs + e, fs, ws, mass) - arc.residual(qs - e, fs, ws, mass)) / (2 * h)
        for a, i in enumerate(todo):
            sl = slice(a * v, (a + 1) * v)
            t[i], step = _lp_over_vertices(d, jl[sl], l0[sl], r0[sl], dq[sl], n)
            fs[sl] = step[:, :n] if precise else np.clip(step[:, :n], lo, d.tension_max_N)
            qs[sl, 2:] += step[:, n:]
        q[rows], f[rows] = qs, fs
        settled = np.abs(t[todo] - t_prev[todo]) <= (1e-9 if precise else np.maximum(1e-9, 1e-2 * np.abs(t[todo])))
        t_prev[todo] = t[todo]
        todo = todo[~settled]
        if todo.size == 0:
            break
    assert todo.size == 0, ("not settled", todo)
    return t


def test_written_out_rotation_equals_the_product_of_the_elementary_ones():
    rng = np.random.default_rng(2)
    a, b, c = rng.uniform(-np.pi, np.pi, (3, 50))
    assert np.max(np.abs(_rz_ry_rz(a, b, c) - _rz(a) @ _ry(b) @ _rz(c))) < 1e-15


def _border_poses(d, load, n_dir, seed, spread_deg=0.25):
    """Seeded poses within +-spread of the feasible border (by bisection of our verdict per direction;
    only a way to find the border: the verdicts compared are the independent LP's)."""
    rng = np.random.default_rng(seed)
    phi = rng.uniform(0.0, 2 * np.pi, n_dir)
    low, high = np.zeros(n_dir), np.full(n_dir, math.radians(16.0))
    from cauto_opt.analysis.wrench import wrench_feasibility_batch

    # bracket by the (cheap) linearised verdict, then narrow it with the exact one
    for i in range(12):
        if i == 8:
            low, high = np.clip(low - math.radians(1.0), 0.0, None), high + math.radians(1.0)
        mid = 0.5 * (low + high)
        settings = FeasibilitySettings(vertex_model=VertexModel.LINEARISED) if i < 8 else None
        ok = wrench_feasibility_batch(d, mid, phi, load, settings).tension_margin_N >= 0.0
        low, high = np.where(ok, mid, low), np.where(ok, high, mid)
    theta = np.clip(0.5 * (low + high) + np.radians(rng.uniform(-spread_deg, spread_deg, n_dir)), 0.0, math.radians(16.0))
    return theta, phi


BORDER_CASES = [
    (0.0, (5.0, 5.0, 5.0, 0.3, 0.3, 0.1)),  # the example set where the approximation was wrong
    (0.8, (2.0, 2.0, 2.0, 0.2, 0.2, 0.1)),  # the README's box
    (3.0, (2.0, 2.0, 2.0, 0.2, 0.2, 0.1)),
]


def _check_border(n_per_case, seed):
    from cauto_opt.analysis.wrench import wrench_feasibility_batch

    d = PRESETS["larmbot"].replace(**OLD)
    arc = _ArcVec(d)
    compared = skipped = 0
    for c, (mass, box) in enumerate(BORDER_CASES):
        load = LoadCase(payload_kg=mass, wrench_box=box)
        theta, phi = _border_poses(d, load, n_per_case, seed + c)
        ours = wrench_feasibility_batch(d, theta, phi, load)
        vertices = load.centre_wrench + load.deviations
        refs = _independent_margins(arc, d, theta[:, None] * np.c_[np.cos(phi), np.sin(phi)], mass, vertices)
        for i in range(theta.size):
            ref = refs[i]
            if abs(ref) <= BORDER_BAND_N:
                skipped += 1
                continue
            compared += 1
            info = (f"seed {seed + c} pose {i}: theta {math.degrees(theta[i]):.6f} deg, phi {math.degrees(phi[i]):.6f} deg, "
                    f"payload {mass} kg, box {box}: ours {ours.tension_margin_N[i]:.9f} N, independent {ref:.9f} N")  # fmt: skip
            assert bool(ours.tension_margin_N[i] >= 0.0) == (ref >= 0.0), info
            assert not ours.approximate, info
            # a feasible pose's margin is exact; an infeasible one's is flagged an estimate (its
            # equilibrium at clipped tensions, as the reference's: only signs are compared)
            assert ours.tension_margin_exact[i] or not ours.feasible[i], info
    assert compared >= 0.95 * n_per_case * len(BORDER_CASES), (compared, skipped)  # the band holds almost none
    return compared


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_exact_verdicts_equal_an_independent_lp_near_the_border():
    """Zero disagreements on 510 seeded poses within 0.25 deg of the border (3 load cases)."""
    assert _check_border(170, seed=140) >= 480


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_exact_verdicts_equal_an_independent_lp_near_the_border_thousands():
    """Zero disagreements on 1,500 more seeded poses near the border (another seed): with the default
    run's 510, 2,010 poses (the slow marker lets a quick ``-m "not slow"`` run skip this part)."""
    assert _check_border(500, seed=1400) >= 1425


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_margin_values_equal_the_independent_definition_near_the_border():
    """Not only the sign: within 1 deg of the border the margin equals the independent nonlinear
    computation of the README's definition (precise: settled to 1e-9 N, tensions unclipped) to
    1e-5 N, feasible or not. An infeasible pose's margin is flagged an estimate (its equilibrium at
    clipped tensions, the definition's at tensions just outside the limits); measured here, it is
    within 1e-5 N of the definition (README: 4.1e-6 N over 115 such poses)."""
    from cauto_opt.analysis.wrench import wrench_feasibility_batch

    d = PRESETS["larmbot"].replace(**OLD)
    arc = _ArcVec(d)
    n_infeasible = 0
    for c, (mass, box) in enumerate(BORDER_CASES):
        load = LoadCase(payload_kg=mass, wrench_box=box)
        theta, phi = _border_poses(d, load, 24, 700 + c, spread_deg=1.0)
        ours = wrench_feasibility_batch(d, theta, phi, load)
        ref = _independent_margins(arc, d, theta[:, None] * np.c_[np.cos(phi), np.sin(phi)], mass,
                                   load.centre_wrench + load.deviations, max_iter=30, precise=True)  # fmt: skip
        err = np.abs(ours.tension_margin_N - ref)
        worst = int(np.argmax(err))
        info = (f"seed {700 + c}: theta {math.degrees(theta[worst]):.6f} deg, phi {math.degrees(phi[worst]):.6f} deg, payload {mass} kg, "
                f"box {box}: ours {ours.tension_margin_N[worst]:.9f} N, independent {ref[worst]:.9f} N")  # fmt: skip
        assert err[worst] <= 1e-5, info
        assert np.all(ours.tension_margin_exact == ours.feasible) or np.all(ours.tension_margin_exact[ours.feasible]), info
        n_infeasible += int(np.sum(~ours.feasible))
    assert n_infeasible >= 20  # the estimates were checked too
