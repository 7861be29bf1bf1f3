/* Compiled fixed point of the exact wrench analysis (see kernel.py for the idea and the contract).

   The same algorithm as the numpy path of feasibility.py, one problem at a time:
     passive equilibrium  (structure.axial_torsional_equilibrium with a stiffness guess: chord
                           iterations, then Newton's method)
     -> linearised structure (structure.pose_structure, the Schur complement on the passive rows)
     -> optimal tensions    (certificate.box_qp_tensions, the semismooth Newton on the dual)
     -> repeat until the tensions settle (feasibility._fixed_point),
   then the verdict of one required bending force (feasibility._single_wrench_verdict: the
   zonotope certificate, the stroke screen and the facet-point check) and the wrench closure.
   Where the numpy path would leave this common path (a length row binds the nominal tensions, the
   load cannot be held, or the margin needs the enumeration LP) the problem is flagged and the
   caller runs the numpy path for it, so every answer comes from one algorithm.

   Compiled after the CasADi-generated code of three functions of the model (FN_RES: residual,
   FN_RJ: residual and Jacobian, FN_ST: structure), with these macros defined by kernel.py:
     NQ, NT, NP (passive coordinates), B0, P0 (first bending and passive index),
     SZ_ARG, SZ_RES, SZ_IW, SZ_W (CasADi work sizes, the largest of the three functions),
     and the tolerances of the numpy path (same names, one source: the Python constants).
   Any NP: two passive coordinates (the constant-curvature model: dl, dphi) use Cramer's rule as
   structure._solve_small, more (the vertebra chain) an LU solve with partial pivoting as LAPACK's. */

#include <math.h>
#include <string.h>

#if NP < 1
#error "the compiled wrench fixed point needs at least one passive coordinate"
#endif

#define NX (NQ + NT + LOAD_SIZE)
#define NR (4 * NT) /* constraint rows of exact_lp.constraint_names */

/* lim[]: lo, hi, ref, l_min, l_max, kc, check_lengths */
typedef struct {
  double lo, hi, ref, l_min, l_max, kc;
  int check_lengths;
} Limits;

/* flags of a problem */
#define FLAG_FALLBACK 1   /* the fixed point left the common path: run the numpy path */
#define FLAG_NEEDS_LP 2   /* the verdict needs the enumeration LP (numpy _margin) */
#define FLAG_CONVERGED 4  /* fixed point converged */
#define FLAG_CLOSURE 8    /* wrench closure */
#define FLAG_NOT_HELD 16  /* the load cannot be held (tension source none): the margin is an estimate */

static int call_fn(int (*fn)(const casadi_real **, casadi_real **, casadi_int *, casadi_real *, int),
                   const double *x, const double *p, double **outs, int n_out) {
  const casadi_real *arg[SZ_ARG + 1];
  casadi_real *res[SZ_RES + 1];
  casadi_int iw[SZ_IW + 1];
  casadi_real w[SZ_W + 1];
  int j;
  for (j = 0; j < SZ_ARG + 1; ++j) arg[j] = 0;
  for (j = 0; j < SZ_RES + 1; ++j) res[j] = 0;
  arg[0] = x;
  arg[1] = p;
  for (j = 0; j < n_out; ++j) res[j] = outs[j];
  return fn(arg, res, iw, w, 0);
}

/* k^-1 r for an NP x NP k (row-major) and r (NP), as structure._solve_small: Cramer's rule for
   NP == 2, else Gaussian elimination with partial pivoting (LAPACK's dgesv) */
static void solve_small(const double *k, const double *r, double *out) {
#if NP == 2
  double det = k[0] * k[3] - k[1] * k[2];
  out[0] = (k[3] * r[0] - k[1] * r[1]) / det;
  out[1] = (k[0] * r[1] - k[2] * r[0]) / det;
#else
  double a[NP * NP], t;
  int i, j, c, piv;
  memcpy(a, k, sizeof a);
  for (i = 0; i < NP; ++i) out[i] = r[i];
  for (c = 0; c < NP; ++c) {
    double big = fabs(a[c * NP + c]);
    piv = c;
    for (i = c + 1; i < NP; ++i)
      if (fabs(a[i * NP + c]) > big) { big = fabs(a[i * NP + c]); piv = i; }
    if (piv != c) {
      for (j = 0; j < NP; ++j) { t = a[c * NP + j]; a[c * NP + j] = a[piv * NP + j]; a[piv * NP + j] = t; }
      t = out[c]; out[c] = out[piv]; out[piv] = t;
    }
    for (i = c + 1; i < NP; ++i) {
      double l = a[i * NP + c] / a[c * NP + c];
      for (j = c + 1; j < NP; ++j) a[i * NP + j] -= l * a[c * NP + j];
      out[i] -= l * out[c];
    }
  }
  for (i = NP - 1; i >= 0; --i) {
    t = out[i];
    for (j = i + 1; j < NP; ++j) t -= a[i * NP + j] * out[j];
    out[i] = t / a[i * NP + i];
  }
#endif
}

#if NP != 2
/* LU factors with partial pivoting of k (row-major NP x NP) into lu and perm: solve_small's
   elimination done once for many right-hand sides (solve_factored gives the same numbers). */
static void factor_small(const double *k, double *lu, int *perm) {
  double t;
  int i, j, c, piv;
  memcpy(lu, k, sizeof(double) * NP * NP);
  for (c = 0; c < NP; ++c) {
    double big = fabs(lu[c * NP + c]);
    piv = c;
    for (i = c + 1; i < NP; ++i)
      if (fabs(lu[i * NP + c]) > big) { big = fabs(lu[i * NP + c]); piv = i; }
    perm[c] = piv;
    if (piv != c)
      for (j = 0; j < NP; ++j) { t = lu[c * NP + j]; lu[c * NP + j] = lu[piv * NP + j]; lu[piv * NP + j] = t; }
    for (i = c + 1; i < NP; ++i) {
      double l = lu[i * NP + c] / lu[c * NP + c];
      lu[i * NP + c] = l;
      for (j = c + 1; j < NP; ++j) lu[i * NP + j] -= l * lu[c * NP + j];
    }
  }
}

static void solve_factored(const double *lu, const int *perm, const double *r, double *out) {
  double t;
  int i, j, c;
  /* the row interchanges first (factor_small stores L with its rows interchanged too, as LAPACK's
     dgetrf; applying them one column at a time between the eliminations mixes the orders) */
  for (i = 0; i < NP; ++i) out[i] = r[i];
  for (c = 0; c < NP; ++c)
    if (perm[c] != c) { t = out[c]; out[c] = out[perm[c]]; out[perm[c]] = t; }
  for (c = 0; c < NP; ++c)
    for (i = c + 1; i < NP; ++i) out[i] -= lu[i * NP + c] * out[c];
  for (i = NP - 1; i >= 0; --i) {
    t = out[i];
    for (j = i + 1; j < NP; ++j) t -= lu[i * NP + j] * out[j];
    out[i] = t / lu[i * NP + i];
  }
}

/* solve_factored for the m right-hand sides of b (NP x m, row-major) in place: the same operations
   on each column in the same order (the same numbers), the inner loops over the columns. */
static void solve_factored_many(const double *lu, const int *perm, double *b, int m) {
  double t;
  int i, j, c, col;
  for (c = 0; c < NP; ++c)
    if (perm[c] != c)
      for (col = 0; col < m; ++col) { t = b[c * m + col]; b[c * m + col] = b[perm[c] * m + col]; b[perm[c] * m + col] = t; }
  for (c = 0; c < NP; ++c)
    for (i = c + 1; i < NP; ++i) {
      double l = lu[i * NP + c];
      for (col = 0; col < m; ++col) b[i * m + col] -= l * b[c * m + col];
    }
  for (i = NP - 1; i >= 0; --i) {
    for (j = i + 1; j < NP; ++j) {
      double u = lu[i * NP + j];
      for (col = 0; col < m; ++col) b[i * m + col] -= u * b[j * m + col];
    }
    for (col = 0; col < m; ++col) b[i * m + col] /= lu[i * NP + i];
  }
}
#endif

static double clip(double x, double lo, double hi) { return x < lo ? lo : (x > hi ? hi : x); }

/* the larger of two values, NaN if either is NaN (as np.max) */
static double nanmax(double a, double b) { return (a != a || b != b) ? NAN : (a > b ? a : b); }

#define PI_ 3.14159265358979323846

/* np.nan_to_num: NaN -> 0, +-inf -> +-DBL_MAX */
static double nan_to_num(double x) {
  if (isnan(x)) return 0.0;
  if (isinf(x)) return x > 0 ? 1.7976931348623157e308 : -1.7976931348623157e308;
  return x;
}

/* ---------------------------------------------------------------------------------------- */
/* Passive equilibrium at fixed bending and tensions (axial_torsional_equilibrium).            */

static void newton_passive(double *x, const double *p, const double *scale) {
  double r[NQ], jac[NQ * NQ], kq[NP * NP], rp[NP], d[NP];
  double *outs[2];
  int it, i, j;
  outs[0] = r;
  outs[1] = jac;
  for (it = 0; it < NEWTON_MAX_ITER + 1; ++it) {
    double res = 0.0;
    call_fn(FN_RJ, x, p, outs, 2);
    for (i = 0; i < NP; ++i) {
      res = nanmax(res, fabs(r[P0 + i]) / scale[i]);
    }
    if (!(res > NEWTON_TOL)) return;
    /* jac is column-major: J(r, c) = jac[c * NQ + r] */
    for (i = 0; i < NP; ++i) {
      for (j = 0; j < NP; ++j) kq[i * NP + j] = jac[(P0 + j) * NQ + P0 + i];
      rp[i] = r[P0 + i];
    }
    solve_small(kq, rp, d);
    for (i = 0; i < NP; ++i) x[P0 + i] -= d[i];
  }
}

/* The chord iterations with the stiffness guess; with more than two passive coordinates the guess
   comes factored (lu, perm: factor_small of it, the same numbers as solve_small with the guess). */
#if NP == 2
static void passive_equilibrium(double *x, const double *guess, const double *p, const double *scale) {
#else
static void passive_equilibrium(double *x, const double *lu, const int *perm, const double *p, const double *scale) {
#endif
  double r[NQ], rp[NP], d[NP];
  double *outs[1];
  int it, i;
  outs[0] = r;
  for (it = 0; it < CHORD_MAX_ITER; ++it) {
    double res = 0.0;
    call_fn(FN_RES, x, p, outs, 1);
    for (i = 0; i < NP; ++i) {
      res = nanmax(res, fabs(r[P0 + i]) / scale[i]);
    }
    if (!(res > NEWTON_TOL)) return;
    for (i = 0; i < NP; ++i) rp[i] = r[P0 + i];
#if NP == 2
    solve_small(guess, rp, d);
#else
    solve_factored(lu, perm, rp, d);
#endif
    for (i = 0; i < NP; ++i) x[P0 + i] -= d[i];
  }
  newton_passive(x, p, scale);
}

/* ---------------------------------------------------------------------------------------- */
/* Linearised structure at (q, F_0) (pose_structure).                                           */

typedef struct {
  double a[2 * NT];        /* reduced structure matrix, row-major (2, NT) */
  double m0[2];            /* required nominal */
  double b[2 * 6];         /* load map (2, 6) */
  double afull[NQ * NT];   /* A_full row-major (NQ, NT) */
  double l0[NT];           /* tendon lengths */
  double sf[NT * NT];      /* length sensitivity (NT, NT) */
  double sw[NT * 6];       /* length load map (NT, 6) */
  double kq[NP * NP];      /* passive stiffness (NP, NP) */
  double dqdf[NP * NT];    /* (NP, NT) */
  double dqdw[NP * 6];     /* (NP, 6) */
#if NP != 2
  double lu[NP * NP];      /* LU factors of kq (factor_small), reused by the next pass's chord iterations */
  int perm[NP];
#endif
} Structure;

static void structure_at(const double *x, const double *p, Structure *s) {
  double afull_cm[NQ * NT], jpose[6 * NQ], elastic[NQ], load_force[NQ], hess[NQ * NQ], lengths[NT];
  double *outs[6];
  double c[2 * NP], jtq[NP * 6], aq[NP * NT], cdqdf[2 * NT], col[NP], sol[NP];
  const double *f0 = x + NQ;
  int i, j, d, w, q;
  outs[0] = afull_cm;
  outs[1] = jpose;
  outs[2] = elastic;
  outs[3] = load_force;
  outs[4] = hess;
  outs[5] = lengths;
  call_fn(FN_ST, x, p, outs, 6);
  /* A_full (NQ, NT): column-major vec -> afull(j, i) = afull_cm[i * NQ + j] */
  for (j = 0; j < NQ; ++j)
    for (i = 0; i < NT; ++i) s->afull[j * NT + i] = afull_cm[i * NQ + j];
  /* J_pose (6, NQ) column-major: J_pose(w, j) = jpose[j * 6 + w]; jt(j, w) the same entry */
  for (d = 0; d < 2; ++d)
    for (q = 0; q < NP; ++q) c[d * NP + q] = hess[(P0 + q) * NQ + B0 + d];
  for (i = 0; i < NP; ++i)
    for (j = 0; j < NP; ++j) s->kq[i * NP + j] = hess[(P0 + j) * NQ + P0 + i];
  for (q = 0; q < NP; ++q) {
    for (i = 0; i < NT; ++i) aq[q * NT + i] = s->afull[(P0 + q) * NT + i];
    for (w = 0; w < 6; ++w) jtq[q * 6 + w] = jpose[(P0 + q) * 6 + w];
  }
#if NP == 2
  for (i = 0; i < NT; ++i) {
    for (q = 0; q < NP; ++q) col[q] = aq[q * NT + i];
    solve_small(s->kq, col, sol);
    for (q = 0; q < NP; ++q) s->dqdf[q * NT + i] = sol[q];
  }
  for (w = 0; w < 6; ++w) {
    for (q = 0; q < NP; ++q) col[q] = jtq[q * 6 + w];
    solve_small(s->kq, col, sol);
    for (q = 0; q < NP; ++q) s->dqdw[q * 6 + w] = sol[q];
  }
#else
  { /* K_q^-1 [A_q, (J_pose^T)_q]: one factorisation, all NT + 6 right-hand sides at once */
    double rhs[NP * (NT + 6)];
    factor_small(s->kq, s->lu, s->perm);
    for (q = 0; q < NP; ++q) {
      for (i = 0; i < NT; ++i) rhs[q * (NT + 6) + i] = aq[q * NT + i];
      for (w = 0; w < 6; ++w) rhs[q * (NT + 6) + NT + w] = jtq[q * 6 + w];
    }
    solve_factored_many(s->lu, s->perm, rhs, NT + 6);
    for (q = 0; q < NP; ++q) {
      for (i = 0; i < NT; ++i) s->dqdf[q * NT + i] = rhs[q * (NT + 6) + i];
      for (w = 0; w < 6; ++w) s->dqdw[q * 6 + w] = rhs[q * (NT + 6) + NT + w];
    }
    (void)col; (void)sol;
  }
#endif
  for (d = 0; d < 2; ++d) {
    double acc = 0.0;
    for (i = 0; i < NT; ++i) {
      double v = 0.0;
      for (q = 0; q < NP; ++q) v += c[d * NP + q] * s->dqdf[q * NT + i];
      cdqdf[d * NT + i] = v;
      s->a[d * NT + i] = s->afull[(B0 + d) * NT + i] - v;
    }
    for (i = 0; i < NT; ++i) acc += cdqdf[d * NT + i] * f0[i];
    s->m0[d] = (elastic[B0 + d] - load_force[B0 + d]) - acc;
    for (w = 0; w < 6; ++w) {
      double v = 0.0;
      for (q = 0; q < NP; ++q) v += c[d * NP + q] * s->dqdw[q * 6 + w];
      s->b[d * 6 + w] = -jpose[(B0 + d) * 6 + w] + v;
    }
  }
  /* j_lq = -a_q^T (NT, NP): S_F = j_lq dq/dF, S_w = j_lq dq/dw */
  for (i = 0; i < NT; ++i) {
    for (j = 0; j < NT; ++j) {
      double v = 0.0;
      for (q = 0; q < NP; ++q) v += -aq[q * NT + i] * s->dqdf[q * NT + j];
      s->sf[i * NT + j] = v;
    }
    for (w = 0; w < 6; ++w) {
      double v = 0.0;
      for (q = 0; q < NP; ++q) v += -aq[q * NT + i] * s->dqdw[q * 6 + w];
      s->sw[i * 6 + w] = v;
    }
    s->l0[i] = lengths[i];
  }
}

/* Tendon-length rows on F in newtons of compression (feasibility._length_rows). */
static void length_rows(const Structure *s, const double *f0, const Limits *lim, double *rows, double *low, double *high) {
  int i, j;
  if (!lim->check_lengths) {
    for (i = 0; i < NT * NT; ++i) rows[i] = 0.0;
    for (i = 0; i < NT; ++i) {
      low[i] = -INFINITY;
      high[i] = INFINITY;
    }
    return;
  }
  for (i = 0; i < NT; ++i) {
    double base = 0.0;
    for (j = 0; j < NT; ++j) base += s->sf[i * NT + j] * f0[j];
    base = s->l0[i] - base;
    low[i] = lim->kc * (lim->l_min - base);
    high[i] = lim->kc * (lim->l_max - base);
    for (j = 0; j < NT; ++j) rows[i * NT + j] = lim->kc * s->sf[i * NT + j];
  }
}

/* ---------------------------------------------------------------------------------------- */
/* Tension QP: min |F - ref|^2 s.t. A F = m, lo <= F <= hi (certificate.box_qp_tensions).       */

static void gram_free(const double *a, const double *weight, double *g) {
  int i;
  g[0] = g[1] = g[2] = g[3] = 0.0;
  for (i = 0; i < NT; ++i) {
    double w = weight ? weight[i] : 1.0;
    double a0 = a[i] * w, a1 = a[NT + i] * w;
    g[0] += a0 * a0;
    g[3] += a1 * a1;
    g[1] += a0 * a1;
  }
  g[2] = g[1];
}

static void solve2(const double *g, const double *r, double *x) {
  double det = g[0] * g[3] - g[1] * g[2];
  x[0] = (g[3] * r[0] - g[1] * r[1]) / det;
  x[1] = (g[0] * r[1] - g[2] * r[0]) / det;
}

static double min_eig2(const double *g) {
  double half = 0.5 * (g[0] - g[3]);
  return 0.5 * (g[0] + g[3]) - sqrt(half * half + g[1] * g[1]);
}

static double dual_value(const double *a, const double *m, const double *mu, const Limits *lim, double *f) {
  double val = 0.0, af0 = 0.0, af1 = 0.0;
  int i;
  for (i = 0; i < NT; ++i) {
    f[i] = clip(lim->ref + (a[i] * mu[0] + a[NT + i] * mu[1]), lim->lo, lim->hi);
    val += (f[i] - lim->ref) * (f[i] - lim->ref);
    af0 += a[i] * f[i];
    af1 += a[NT + i] * f[i];
  }
  return 0.5 * val - (mu[0] * (af0 - m[0]) + mu[1] * (af1 - m[1]));
}

static double resid_max(const double *a, const double *m, const double *f, double *resid) {
  double r0 = m[0], r1 = m[1];
  int i;
  for (i = 0; i < NT; ++i) {
    r0 -= a[i] * f[i];
    r1 -= a[NT + i] * f[i];
  }
  if (resid) {
    resid[0] = r0;
    resid[1] = r1;
  }
  return nanmax(fabs(r0), fabs(r1));
}

/* returns converged; f (NT) and mu (2) in/out (mu NaN: default start) */
static int box_qp(const double *a, const double *m, const Limits *lim, double *mu, double *f) {
  double gram[4], trace, scale, reg, tol, val, g[4], rhs[2], resid[2], step[2], trial[2], tf[NT], free_[NT];
  int it, i, converged = 0;
  gram_free(a, 0, gram);
  trace = gram[0] + gram[3];
  scale = sqrt(trace);
  if (!(scale >= GENERATOR_EPS)) scale = (scale != scale) ? scale : GENERATOR_EPS;
  reg = (GENERATOR_EPS * scale) * (GENERATOR_EPS * scale);
  if (!(isfinite(mu[0]) && isfinite(mu[1]))) {
    double sa0 = 0.0, sa1 = 0.0;
    for (i = 0; i < NT; ++i) {
      sa0 += a[i];
      sa1 += a[NT + i];
    }
    g[0] = gram[0] + reg;
    g[1] = gram[1];
    g[2] = gram[2];
    g[3] = gram[3] + reg;
    rhs[0] = m[0] - lim->ref * sa0;
    rhs[1] = m[1] - lim->ref * sa1;
    solve2(g, rhs, mu);
  }
  tol = SSN_REL_TOL * scale * (fabs(lim->hi) > 1.0 ? fabs(lim->hi) : 1.0);
  val = dual_value(a, m, mu, lim, f);
  for (it = 0; it < SSN_MAX_ITER; ++it) {
    double r_old, r_new, slope, tv, weak;
    r_old = resid_max(a, m, f, resid);
    converged = r_old <= tol;
    if (converged) break;
    for (i = 0; i < NT; ++i) {
      double z = lim->ref + (a[i] * mu[0] + a[NT + i] * mu[1]);
      free_[i] = (z > lim->lo && z < lim->hi) ? 1.0 : 0.0;
    }
    gram_free(a, free_, g);
    weak = (min_eig2(g) < SSN_WEAK_RTOL * trace) ? SSN_REGULARISATION : 0.0;
    g[0] += weak * gram[0] + reg;
    g[1] += weak * gram[1];
    g[2] += weak * gram[2];
    g[3] += weak * gram[3] + reg;
    solve2(g, resid, step);
    slope = resid[0] * step[0] + resid[1] * step[1];
    trial[0] = mu[0] + step[0];
    trial[1] = mu[1] + step[1];
    tv = dual_value(a, m, trial, lim, tf);
    r_new = resid_max(a, m, tf, 0);
    if ((tv >= val + SSN_ARMIJO * slope) || (r_new <= SSN_RESIDUAL_DECREASE * r_old)) {
      mu[0] = trial[0];
      mu[1] = trial[1];
      val = tv;
      memcpy(f, tf, sizeof tf);
    } else {
      int h;
      double s = 1.0;
      for (h = 1; h < SSN_MAX_HALVINGS; ++h) {
        s *= 0.5;
        trial[0] = mu[0] + s * step[0];
        trial[1] = mu[1] + s * step[1];
        tv = dual_value(a, m, trial, lim, tf);
        if (tv >= val + SSN_ARMIJO * s * slope) {
          mu[0] = trial[0];
          mu[1] = trial[1];
          val = tv;
          memcpy(f, tf, sizeof tf);
          break;
        }
      }
    }
  }
  return converged;
}

/* ---------------------------------------------------------------------------------------- */
/* Zonotope certificate of one required bending force (certificate.zonotope_certificate).       */

static double singular_min2(const double *a) {
  double g[4], det = 0.0, half, lam0, lam1;
  int i, j;
  gram_free(a, 0, g);
  for (i = 0; i < NT; ++i)
    for (j = i + 1; j < NT; ++j) {
      double x = a[i] * a[NT + j] - a[NT + i] * a[j];
      det += x * x;
    }
  half = 0.5 * (g[0] - g[3]);
  lam0 = 0.5 * (g[0] + g[3]) + sqrt(half * half + g[1] * g[1]);
  lam1 = lam0 > 0.0 ? det / lam0 : 0.0;
  if (lam1 > lam0) lam1 = lam0;
  return sqrt(lam1);
}

static double singular_max2(const double *a) {
  double g[4], half;
  gram_free(a, 0, g);
  half = 0.5 * (g[0] - g[3]);
  return sqrt(0.5 * (g[0] + g[3]) + sqrt(half * half + g[1] * g[1]));
}

/* Smallest of m values (NaN if any is NaN, as np.min) and the first index tied with the smallest
   of the others (certificate.first_tied: within TIE_RTOL * max(1, |smallest|); all +inf: 0). */
static double min_first_tied(const double *v, int m, int *first) {
  double low = INFINITY, tol;
  int i, any_nan = 0;
  for (i = 0; i < m; ++i) {
    if (v[i] != v[i]) any_nan = 1;
    else if (v[i] < low) low = v[i];
  }
  tol = TIE_RTOL * (isfinite(low) ? (fabs(low) > 1.0 ? fabs(low) : 1.0) : 1.0);
  *first = 0;
  for (i = 0; i < m; ++i)
    if (v[i] <= low + tol && (isfinite(v[i]) || v[i] == low)) {
      *first = i;
      break;
    }
  return any_nan ? NAN : low;
}

static int tied_with(double v, double low_finite_or_inf) {
  double low = low_finite_or_inf, tol = TIE_RTOL * (isfinite(low) ? (fabs(low) > 1.0 ? fabs(low) : 1.0) : 1.0);
  return v <= low + tol && (isfinite(v) || v == low);
}

/* rho, t, facet codes of the tension facet and of the limiting facet (the first tied facets), and
   the tension rows (2 NT: F_max rows then F_min rows) of every facet tied for t; returns the
   smaller singular value of A (rank screen of the callers) */
static double zonotope(const double *a, const double *m0, const Limits *lim, double *rho_out, double *t_out, int *tfacet,
                       int *lfacet, int *tbinding) {
  double half = 0.5 * (lim->hi - lim->lo), mid = 0.5 * (lim->hi + lim->lo);
  double norms[NT], safe[NT], rot[2 * NT], centre[2] = {0.0, 0.0};
  double rho_j[2 * NT], t_j[2 * NT], proj[2 * NT][NT], s1, s0, rho, t, t_low = INFINITY;
  int ok[NT], i, j, jr, jt, full_rank;
  for (i = 0; i < NT; ++i) {
    norms[i] = sqrt(a[i] * a[i] + a[NT + i] * a[NT + i]);
    ok[i] = norms[i] > GENERATOR_EPS;
    safe[i] = ok[i] ? norms[i] : 1.0;
    rot[i] = -a[NT + i] / safe[i];
    rot[NT + i] = a[i] / safe[i];
    centre[0] += a[i];
    centre[1] += a[NT + i];
  }
  centre[0] *= mid;
  centre[1] *= mid;
  for (j = 0; j < 2 * NT; ++j) {
    int base = j % NT;
    double sign = j < NT ? 1.0 : -1.0, n0 = sign * rot[base], n1 = sign * rot[NT + base], g = 0.0, slack;
    for (i = 0; i < NT; ++i) {
      proj[j][i] = n0 * a[i] + n1 * a[NT + i];
      g += fabs(proj[j][i]);
    }
    slack = (n0 * centre[0] + n1 * centre[1]) + half * g - (n0 * m0[0] + n1 * m0[1]) - 0.0;
    rho_j[j] = ok[base] ? slack : INFINITY;
    t_j[j] = ok[base] ? slack / ((g > 0.0) ? g : 1.0) : INFINITY;
  }
  rho = min_first_tied(rho_j, 2 * NT, &jr);
  t = min_first_tied(t_j, 2 * NT, &jt);
  for (j = 0; j < 2 * NT; ++j)
    if (t_j[j] == t_j[j] && t_j[j] < t_low) t_low = t_j[j];
  s0 = singular_max2(a);
  s1 = singular_min2(a);
  full_rank = s1 > RANK_RTOL * (s0 > GENERATOR_EPS ? s0 : GENERATOR_EPS);
  *rho_out = full_rank ? rho : -INFINITY;
  *t_out = full_rank ? t : -INFINITY;
  for (i = 0; i < 2 * NT; ++i) tbinding[i] = 0;
  for (i = 0; i < NT; ++i) {
    double tl = PARALLEL_RTOL * safe[i];
    lfacet[i] = full_rank ? (proj[jr][i] > tl ? 1 : (proj[jr][i] < -tl ? -1 : 0)) : 0;
    tfacet[i] = full_rank ? (proj[jt][i] > tl ? 1 : (proj[jt][i] < -tl ? -1 : 0)) : 0;
    if (!full_rank) continue;
    for (j = 0; j < 2 * NT; ++j)
      if (tied_with(t_j[j], t_low)) {
        if (proj[j][i] > tl) tbinding[i] = 1;
        if (proj[j][i] < -tl) tbinding[NT + i] = 1;
      }
  }
  return s1;
}

/* ---------------------------------------------------------------------------------------- */
/* The exact enumeration LP and QP of exact_lp.py, four tendons (d = NT - 2 = 2).               */

#if NT == 4
#define HAVE_ENUMERATION 1

typedef struct {
  double g[NR][2]; /* rows in null-space coordinates */
  double h[NR];    /* their right-hand sides (+inf: row absent) */
  double fp[NT];   /* particular solution A^+ m */
  double null[NT][2];
  int rank2;
} Reduced;

/* Orthonormal null-space basis of A (Gram-Schmidt with pivoting), A^+ m, and the rows
   (exact_lp._reduce; any orthonormal basis gives the same LP and QP). */
static void reduce(const double *a, const double *m, double lo, double hi, const double *rows, const double *low,
                   const double *high, Reduced *r) {
  double u1[NT], u2[NT], n0 = 0.0, c12 = 0.0, n2 = 0.0, alpha, beta, s0, s1, basis[2][NT];
  int i, j, used_ = -1, b;
  for (i = 0; i < NT; ++i) n0 += a[i] * a[i];
  n0 = sqrt(n0);
  for (i = 0; i < NT; ++i) u1[i] = n0 > 0.0 ? a[i] / n0 : 0.0;
  for (i = 0; i < NT; ++i) c12 += u1[i] * a[NT + i];
  for (i = 0; i < NT; ++i) u2[i] = a[NT + i] - c12 * u1[i];
  for (i = 0; i < NT; ++i) n2 += u2[i] * u2[i];
  n2 = sqrt(n2);
  for (i = 0; i < NT; ++i) u2[i] = n2 > 0.0 ? u2[i] / n2 : 0.0;
  alpha = n0 > 0.0 ? m[0] / n0 : 0.0;
  beta = n2 > 0.0 ? (m[1] - c12 * alpha) / n2 : 0.0;
  for (i = 0; i < NT; ++i) r->fp[i] = alpha * u1[i] + beta * u2[i];
  for (b = 0; b < 2; ++b) { /* two unit vectors with the largest residual off the row space (and off basis 0) */
    double best = -1.0, cand[NT];
    int pick = 0;
    for (j = 0; j < NT; ++j) {
      double v[NT], p1 = u1[j], p2 = u2[j], p3 = b ? basis[0][j] : 0.0, nv = 0.0;
      if (j == used_) continue;
      for (i = 0; i < NT; ++i) {
        v[i] = (i == j ? 1.0 : 0.0) - p1 * u1[i] - p2 * u2[i] - (b ? p3 * basis[0][i] : 0.0);
        nv += v[i] * v[i];
      }
      if (nv > best) {
        best = nv;
        pick = j;
        memcpy(cand, v, sizeof v);
      }
    }
    /* re-orthogonalise once (classical Gram-Schmidt twice is enough for four dimensions) */
    {
      double d1 = 0.0, d2 = 0.0, d3 = 0.0, nv = 0.0;
      for (i = 0; i < NT; ++i) {
        d1 += cand[i] * u1[i];
        d2 += cand[i] * u2[i];
        d3 += b ? cand[i] * basis[0][i] : 0.0;
      }
      for (i = 0; i < NT; ++i) {
        cand[i] -= d1 * u1[i] + d2 * u2[i] + (b ? d3 * basis[0][i] : 0.0);
        nv += cand[i] * cand[i];
      }
      nv = sqrt(nv);
      for (i = 0; i < NT; ++i) basis[b][i] = cand[i] / nv;
    }
    used_ = pick;
  }
  for (i = 0; i < NT; ++i) {
    r->null[i][0] = basis[0][i];
    r->null[i][1] = basis[1][i];
  }
  /* rows: F_i <= hi, -F_i <= -lo, R_i F <= high_i, -R_i F <= -low_i */
  for (i = 0; i < NT; ++i) {
    double rf = 0.0;
    r->g[i][0] = r->null[i][0];
    r->g[i][1] = r->null[i][1];
    r->h[i] = hi - r->fp[i];
    r->g[NT + i][0] = -r->null[i][0];
    r->g[NT + i][1] = -r->null[i][1];
    r->h[NT + i] = -lo + r->fp[i];
    r->g[2 * NT + i][0] = r->g[2 * NT + i][1] = 0.0;
    for (j = 0; j < NT; ++j) {
      r->g[2 * NT + i][0] += rows[i * NT + j] * r->null[j][0];
      r->g[2 * NT + i][1] += rows[i * NT + j] * r->null[j][1];
      rf += rows[i * NT + j] * r->fp[j];
    }
    r->h[2 * NT + i] = high[i] - rf;
    r->g[3 * NT + i][0] = -r->g[2 * NT + i][0];
    r->g[3 * NT + i][1] = -r->g[2 * NT + i][1];
    r->h[3 * NT + i] = -low[i] + rf;
  }
  s0 = singular_max2(a);
  s1 = singular_min2(a);
  r->rank2 = s1 > 1e-12 * (s0 > 1e-300 ? s0 : 1e-300);
}

/* exact_lp.margin_lp for one problem: max t (NaN: no basis found, -inf: rank deficient);
   binding rows (NR) where the optimal basis has positive weight. upper: the tension-only margin
   (NAN: none) that drops length rows which cannot bind. */
static double margin_lp(const double *a, const double *m, const Limits *lim, const double *rows, const double *low,
                        const double *high, double upper, int *binding) {
  Reduced r;
  struct {
    double val, w[3];
    int row[3];
  } cand[NR * (NR - 1) * (NR - 2) / 6];
  int live[NR], nl = 0, nc = 0, c, i, j, k, q;
  double scale = 0.0, x[NR][NR], best_val = INFINITY;
  reduce(a, m, lim->lo, lim->hi, rows, low, high, &r);
  if (lim->check_lengths && !isnan(upper)) {
    for (i = 0; i < NT; ++i) {
      double rmin = 0.0, rmax = 0.0;
      for (j = 0; j < NT; ++j) {
        double x0 = rows[i * NT + j] * lim->lo, x1 = rows[i * NT + j] * lim->hi;
        rmin += x0 < x1 ? x0 : x1;
        rmax += x0 > x1 ? x0 : x1;
      }
      if (upper >= 0.0 && high[i] - rmax >= upper) r.h[2 * NT + i] = INFINITY;
      if (upper >= 0.0 && rmin - low[i] >= upper) r.h[3 * NT + i] = INFINITY;
    }
  }
  for (i = 0; i < NR; ++i)
    if (isfinite(r.h[i])) live[nl++] = i;
  for (i = 0; i < nl; ++i)
    for (q = 0; q < 2; ++q)
      if (fabs(r.g[live[i]][q]) > scale || scale != scale) scale = fabs(r.g[live[i]][q]);
  scale = scale * scale;
  for (i = 0; i < nl; ++i)
    for (j = 0; j < nl; ++j) x[i][j] = r.g[live[i]][0] * r.g[live[j]][1] - r.g[live[i]][1] * r.g[live[j]][0];
  for (i = 0; i < nl; ++i)
    for (j = i + 1; j < nl; ++j)
      for (k = j + 1; k < nl; ++k) {
        double y0 = x[j][k], y1 = x[k][i], y2 = x[i][j], det = y0 + y1 + y2, val;
        if (!(fabs(det) > DET_RTOL * scale)) continue;
        y0 /= det;
        y1 /= det;
        y2 /= det;
        if (!(y0 >= -WEIGHT_TOL && y1 >= -WEIGHT_TOL && y2 >= -WEIGHT_TOL)) continue;
        val = (y0 > 0.0 ? y0 : 0.0) * r.h[live[i]] + (y1 > 0.0 ? y1 : 0.0) * r.h[live[j]] + (y2 > 0.0 ? y2 : 0.0) * r.h[live[k]];
        if (!(val < INFINITY)) continue; /* not a basis value (exact_lp: +inf) */
        cand[nc].val = val;
        cand[nc].row[0] = live[i];
        cand[nc].row[1] = live[j];
        cand[nc].row[2] = live[k];
        cand[nc].w[0] = y0;
        cand[nc].w[1] = y1;
        cand[nc].w[2] = y2;
        if (val < best_val || best_val != best_val) best_val = val;
        ++nc;
      }
  for (i = 0; i < NR; ++i) binding[i] = 0;
  if (!(isfinite(best_val) && r.rank2)) return r.rank2 ? NAN : -INFINITY;
  /* every basis tied with the optimum binds (a degenerate optimum: exact_lp's union) */
  for (c = 0; c < nc; ++c)
    if (tied_with(cand[c].val, best_val))
      for (q = 0; q < 3; ++q)
        if (cand[c].w[q] > WEIGHT_TOL) binding[cand[c].row[q]] = 1;
  return best_val;
}

/* exact_lp.min_norm_qp for one problem with the given (relaxed) limits: returns found. */
static int min_norm_qp(const double *a, const double *m, double ref, double lo, double hi, const double *rows,
                       const double *low, const double *high, double *f) {
  Reduced r;
  double z0[2], best_dist = INFINITY, best_z[2] = {0.0, 0.0}, tol = QP_FEAS_TOL * (fabs(hi) > 1.0 ? fabs(hi) : 1.0);
  int i, size;
  reduce(a, m, lo, hi, rows, low, high, &r);
  z0[0] = z0[1] = 0.0;
  for (i = 0; i < NT; ++i) {
    z0[0] += r.null[i][0] * (ref - r.fp[i]);
    z0[1] += r.null[i][1] * (ref - r.fp[i]);
  }
  for (size = 0; size <= 2; ++size) {
    int n_sub = size == 0 ? 1 : (size == 1 ? NR : NR * (NR - 1) / 2), s, ia = 0, ib = 1;
    double cand_best = INFINITY, cand_z[2] = {0.0, 0.0};
    for (s = 0; s < n_sub; ++s) {
      double zc[2], viol = -INFINITY, dist;
      int okc = 1, row;
      if (size == 0) {
        zc[0] = z0[0];
        zc[1] = z0[1];
      } else if (size == 1) {
        const double *g = r.g[s];
        double gram = g[0] * g[0] + g[1] * g[1], res, lam;
        okc = isfinite(r.h[s]) && gram > 1e-12 * (gram > 1e-300 ? gram : 1e-300);
        if (!okc) gram = 1.0;
        res = g[0] * z0[0] + g[1] * z0[1] - (isfinite(r.h[s]) ? r.h[s] : 0.0);
        lam = res / gram;
        zc[0] = z0[0] - g[0] * lam;
        zc[1] = z0[1] - g[1] * lam;
      } else {
        const double *ga = r.g[ia], *gb = r.g[ib];
        double g00 = ga[0] * ga[0] + ga[1] * ga[1], g11 = gb[0] * gb[0] + gb[1] * gb[1], g01 = ga[0] * gb[0] + ga[1] * gb[1];
        double det = g00 * g11 - g01 * g01, tr = g00 + g11, ra, rb, la, lb;
        okc = isfinite(r.h[ia]) && isfinite(r.h[ib]) && det > 1e-12 * (tr > 1e-300 ? tr : 1e-300) * (tr > 1e-300 ? tr : 1e-300);
        if (!okc) {
          g00 = g11 = 1.0;
          g01 = 0.0;
          det = 1.0;
        }
        ra = ga[0] * z0[0] + ga[1] * z0[1] - (isfinite(r.h[ia]) ? r.h[ia] : 0.0);
        rb = gb[0] * z0[0] + gb[1] * z0[1] - (isfinite(r.h[ib]) ? r.h[ib] : 0.0);
        la = (g11 * ra - g01 * rb) / det;
        lb = (g00 * rb - g01 * ra) / det;
        zc[0] = z0[0] - (ga[0] * la + gb[0] * lb);
        zc[1] = z0[1] - (ga[1] * la + gb[1] * lb);
        if (++ib == NR) { /* next pair in itertools.combinations order */
          ++ia;
          ib = ia + 1;
        }
      }
      for (row = 0; row < NR; ++row) {
        double v = r.g[row][0] * zc[0] + r.g[row][1] * zc[1] - (isfinite(r.h[row]) ? r.h[row] : INFINITY);
        viol = nanmax(viol, v);
      }
      if (!(okc && viol <= tol)) continue;
      dist = (zc[0] - z0[0]) * (zc[0] - z0[0]) + (zc[1] - z0[1]) * (zc[1] - z0[1]);
      if (dist < cand_best) {
        cand_best = dist;
        cand_z[0] = zc[0];
        cand_z[1] = zc[1];
      }
    }
    if (cand_best < best_dist) {
      best_dist = cand_best;
      best_z[0] = cand_z[0];
      best_z[1] = cand_z[1];
    }
  }
  if (!(isfinite(best_dist) && r.rank2)) return 0;
  for (i = 0; i < NT; ++i) f[i] = r.fp[i] + r.null[i][0] * best_z[0] + r.null[i][1] * best_z[1];
  return 1;
}
#else
#define HAVE_ENUMERATION 0
#endif

/* ---------------------------------------------------------------------------------------- */
/* Verdict of one required bending force (_single_wrench_verdict, closed-form method).           */

/* returns FLAG_NEEDS_LP (the numpy margin decides) or 0; rho, t, facet codes, binding rows (NR) */
static int verdict(const double *a, const double *m0, const double *rows, const double *low, const double *high,
                   const Limits *lim, double *rho_out, double *t_out, int *tfacet, int *lfacet, int *binding) {
  double t, s1;
  int i, j, tbind[2 * NT];
  s1 = zonotope(a, m0, lim, rho_out, t_out, tfacet, lfacet, tbind);
  t = *t_out;
  for (i = 0; i < NR; ++i) binding[i] = i < 2 * NT ? tbind[i] : 0;
  if (!lim->check_lengths || !(s1 > 0.0)) return 0;
  {
    /* stroke screen (_needs_length_lp): lengths over the tension box shrunk by a negative margin */
    double t_fin = isfinite(t) ? (t < 0.0 ? t : 0.0) : 0.0, lo_b = lim->lo + t_fin, hi_b = lim->hi - t_fin;
    double worst = INFINITY;
    int nan_seen = 0;
    for (i = 0; i < NT; ++i) {
      double lw = 0.0, hw = 0.0, e;
      for (j = 0; j < NT; ++j) {
        double x0 = rows[i * NT + j] * lo_b, x1 = rows[i * NT + j] * hi_b;
        lw += x0 < x1 ? x0 : x1;
        hw += x0 > x1 ? x0 : x1;
      }
      e = lw - low[i];
      if (e != e) nan_seen = 1;
      if (e < worst) worst = e;
      e = high[i] - hw;
      if (e != e) nan_seen = 1;
      if (e < worst) worst = e;
    }
    if (!nan_seen && worst >= t) return 0;
  }
  {
    /* facet point (_facet_point_keeps_lengths): one free tendon on the tension facet */
    double f[NT], rest0, rest1, norm2, fi, r0, r1, resid, sc, tt = t;
    int n_free = 0, fr = 0, keeps = 1;
    for (i = 0; i < NT; ++i)
      if (tfacet[i] == 0) {
        if (n_free == 0) fr = i;
        ++n_free;
      }
    if (n_free != 1) keeps = 0;
    if (keeps) {
      for (i = 0; i < NT; ++i) f[i] = tfacet[i] > 0 ? lim->hi - tt : lim->lo + tt;
      f[fr] = 0.0;
      rest0 = m0[0];
      rest1 = m0[1];
      for (i = 0; i < NT; ++i) {
        rest0 -= a[i] * f[i];
        rest1 -= a[NT + i] * f[i];
      }
      norm2 = a[fr] * a[fr] + a[NT + fr] * a[NT + fr];
      fi = (a[fr] * rest0 + a[NT + fr] * rest1) / norm2;
      f[fr] = fi;
      r0 = m0[0];
      r1 = m0[1];
      for (i = 0; i < NT; ++i) {
        r0 -= a[i] * f[i];
        r1 -= a[NT + i] * f[i];
      }
      resid = nanmax(fabs(r0), fabs(r1));
      sc = sqrt(norm2) * (fabs(lim->hi) > 1.0 ? fabs(lim->hi) : 1.0);
      if (!(isfinite(fi) && fi >= lim->lo + tt && fi <= lim->hi - tt && resid <= 1e-12 * sc)) keeps = 0;
      for (i = 0; keeps && i < NT; ++i) {
        double l = 0.0;
        for (j = 0; j < NT; ++j) l += rows[i * NT + j] * f[j];
        if (!(l - low[i] >= tt && high[i] - l >= tt)) keeps = 0;
      }
    }
    if (keeps) return 0;
  }
#if HAVE_ENUMERATION
  {
    double tl = margin_lp(a, m0, lim, rows, low, high, t, binding);
    if (isnan(tl)) return FLAG_NEEDS_LP; /* no basis (round-off): the numpy path asks Clarabel */
    *t_out = tl;
    return 0;
  }
#else
  return FLAG_NEEDS_LP;
#endif
}

/* ---------------------------------------------------------------------------------------- */
/* Nominal tensions (feasibility._nominal_tensions) and one fixed point (_fixed_point).         */

enum { SRC_CLOSED_FORM = 0, SRC_EXACT_QP = 1, SRC_NONE = 2, SRC_FALLBACK = 3 };

/* f (NT) in: unused; out: the tensions (within the limits after clipping by the caller) */
static int nominal_tensions(const Structure *s, const double *rows, const double *low, const double *high, const Limits *lim,
                            double *mu, double *f) {
  double tol = lim->kc * LENGTH_TOL_M > QP_BOUND_RELAX_N ? lim->kc * LENGTH_TOL_M : QP_BOUND_RELAX_N;
  int conv, ok = 1, i, j;
  conv = box_qp(s->a, s->m0, lim, mu, f);
  for (i = 0; i < NT; ++i) {
    double sf = 0.0;
    for (j = 0; j < NT; ++j) sf += rows[i * NT + j] * f[j];
    if (!(sf >= low[i] - tol && sf <= high[i] + tol)) ok = 0;
  }
  if (conv && ok) return SRC_CLOSED_FORM;
#if HAVE_ENUMERATION
  {
    double rho, t_zon, s1, t0, fq[NT], lowr[NT], highr[NT], relax = QP_BOUND_RELAX_N;
    int tf[NT], lf[NT], bind[NR], tb[2 * NT];
    s1 = zonotope(s->a, s->m0, lim, &rho, &t_zon, tf, lf, tb);
    if (!(s1 > 0.0 && t_zon >= -0.5 * relax)) return SRC_NONE;
    t0 = margin_lp(s->a, s->m0, lim, rows, low, high, t_zon, bind);
    if (isnan(t0)) return SRC_FALLBACK; /* the numpy path asks Clarabel */
    if (!(t0 >= -0.5 * relax)) return SRC_NONE;
    for (i = 0; i < NT; ++i) {
      lowr[i] = low[i] - relax;
      highr[i] = high[i] + relax;
    }
    if (!min_norm_qp(s->a, s->m0, lim->ref, lim->lo - relax, lim->hi + relax, rows, lowr, highr, fq)) return SRC_FALLBACK;
    memcpy(f, fq, sizeof fq);
    return SRC_EXACT_QP;
  }
#else
  return SRC_FALLBACK;
#endif
}

typedef struct {
  Structure s;
  double q[NQ];
  double flin[NT];     /* tensions of the last linearisation */
  double used[NT];     /* optimal tensions of that linearisation, within the limits */
  double reported[NT]; /* used, NaN where the load cannot be held */
  double mu[2];
  double rows[NT * NT], low[NT], high[NT];
  int source;
  int converged;
  int fallback;
} FixedPoint;

/* The next pass's start (feasibility._predict_passive): the passive coordinates moved by their
   first-order response to the change of the tensions, dq = dq/dF (F_new - F_0), where it is finite. */
static void predict_passive(const Structure *s, const double *f_new, double *x) {
  double dq[NP];
  int i, j;
  for (j = 0; j < NP; ++j) {
    double v = 0.0;
    for (i = 0; i < NT; ++i) v += s->dqdf[j * NT + i] * (f_new[i] - x[NQ + i]);
    if (!isfinite(v)) return;
    dq[j] = v;
  }
  for (j = 0; j < NP; ++j) x[P0 + j] += dq[j];
}

static int exact_source(int src) { return src == SRC_CLOSED_FORM || src == SRC_EXACT_QP; }

static void fixed_point(const double *bend, const double *q_passive, const double *lv, const double *f_start,
                        const double *mu_start, const double *guess_start, const double *p, const Limits *lim,
                        const double *scale, FixedPoint *out) {
  double x[NX], fnew[NT];
#if NP == 2
  double guess[NP * NP];
#else
  double guess_lu[NP * NP];
  int guess_perm[NP];
#endif
  int it, i, prev = SRC_NONE;
  memset(x, 0, sizeof x);
  x[B0] = bend[0];
  x[B0 + 1] = bend[1];
  for (i = 0; i < NP; ++i) x[P0 + i] = q_passive[i];
  for (i = 0; i < NT; ++i) x[NQ + i] = clip(f_start[i], lim->lo, lim->hi);
  for (i = 0; i < LOAD_SIZE; ++i) x[NQ + NT + i] = lv[i];
#if NP == 2
  memcpy(guess, guess_start, sizeof guess);
#else
  factor_small(guess_start, guess_lu, guess_perm); /* once: every chord step of the first pass solves with it */
#endif
  out->mu[0] = mu_start[0];
  out->mu[1] = mu_start[1];
  out->converged = 0;
  out->fallback = 0;
  for (it = 0; it < FIXED_POINT_MAX_ITER; ++it) {
    double change = 0.0, tol;
    int src, done;
#if NP == 2
    passive_equilibrium(x, guess, p, scale);
    structure_at(x, p, &out->s);
    memcpy(guess, out->s.kq, sizeof guess);
#else
    passive_equilibrium(x, it == 0 ? guess_lu : out->s.lu, it == 0 ? guess_perm : out->s.perm, p, scale);
    structure_at(x, p, &out->s); /* its factors of kq are the next pass's guess */
#endif
    memcpy(out->flin, x + NQ, sizeof out->flin);
    memcpy(out->q, x, sizeof out->q);
    length_rows(&out->s, out->flin, lim, out->rows, out->low, out->high);
    src = nominal_tensions(&out->s, out->rows, out->low, out->high, lim, out->mu, fnew);
    if (src == SRC_FALLBACK) {
      out->fallback = 1;
      return;
    }
    for (i = 0; i < NT; ++i) {
      double u = clip(fnew[i], lim->lo, lim->hi);
      change = nanmax(change, fabs(u - x[NQ + i]));
      out->used[i] = u;
      out->reported[i] = src == SRC_NONE ? NAN : u;
    }
    predict_passive(&out->s, out->used, x);
    for (i = 0; i < NT; ++i) x[NQ + i] = out->used[i];
    out->source = src;
    tol = src == SRC_EXACT_QP ? EXACT_QP_FIXED_POINT_TOL_N : FIXED_POINT_TOL_N;
    if (exact_source(src) && exact_source(prev) && src != prev) tol = SOURCE_SWITCH_FIXED_POINT_TOL_N;
    done = change <= tol;
    prev = src;
    if (done) out->converged = 1;
    if (done || (src == SRC_NONE && it + 1 >= NOT_HOLDABLE_ITER)) break;
  }
}

/* Wrench closure (structure.wrench_closure): generators positively span the plane and the passive
   stiffness has a positive-definite symmetric part. */
static int closure(const double *a, const double *kq) {
  double ang[NT], sym01, half, mineig, gap = 0.0;
  int i, j, m = 0;
  for (i = 0; i < NT; ++i) {
    double nrm = sqrt(a[i] * a[i] + a[NT + i] * a[NT + i]);
    if (nrm > GENERATOR_EPS) ang[m++] = atan2(a[NT + i], a[i]);
  }
  if (m < 3) return 0;
  for (i = 1; i < m; ++i) { /* insertion sort */
    double v = ang[i];
    for (j = i - 1; j >= 0 && ang[j] > v; --j) ang[j + 1] = ang[j];
    ang[j + 1] = v;
  }
  for (i = 0; i < m; ++i) {
    double next = i + 1 < m ? ang[i + 1] : ang[0] + 2.0 * PI_, g = next - ang[i];
    if (g > gap) gap = g;
  }
  if (!(gap < PI_ - SPAN_GAP_TOL_RAD)) return 0;
#if NP == 2
  sym01 = 0.5 * (kq[1] + kq[2]);
  half = 0.5 * (kq[0] - kq[3]);
  mineig = 0.5 * (kq[0] + kq[3]) - sqrt(half * half + sym01 * sym01);
  return mineig > 0.0;
#else
  { /* positive definite symmetric part: a Cholesky factorisation with positive pivots */
    double l[NP * NP];
    int r, c2, k2;
    (void)sym01; (void)half; (void)mineig;
    for (r = 0; r < NP; ++r)
      for (c2 = 0; c2 <= r; ++c2) {
        double v = 0.5 * (kq[r * NP + c2] + kq[c2 * NP + r]);
        for (k2 = 0; k2 < c2; ++k2) v -= l[r * NP + k2] * l[c2 * NP + k2];
        if (r == c2) {
          if (!(v > 0.0)) return 0;
          l[r * NP + r] = sqrt(v);
        } else {
          l[r * NP + c2] = v / l[c2 * NP + c2];
        }
      }
    return 1;
  }
#endif
}

static Limits limits_of(const double *lim) {
  Limits l;
  l.lo = lim[0];
  l.hi = lim[1];
  l.ref = lim[2];
  l.l_min = lim[3];
  l.l_max = lim[4];
  l.kc = lim[5];
  l.check_lengths = lim[6] != 0.0;
  return l;
}

/* ---------------------------------------------------------------------------------------- */
/* Exported batch entries. Rows i0 <= i < i1 (callers split the rows over threads).             */

/* Output order of wfp_nominal (double arrays, row-major per problem). */
enum { N_Q, N_A, N_M0, N_B, N_AFULL, N_FLIN, N_L0, N_SF, N_SW, N_KQ, N_DQDF, N_DQDW, N_USED, N_MU, N_ROWS, N_LOW,
       N_HIGH, N_REPORTED, N_OUT };

CASADI_SYMBOL_EXPORT int wfp_nominal(long i0, long i1, const double *bend, const double *q0, const double *lv,
                                     long lv_stride, const double *f_start, const double *mu_start,
                                     const double *guess, const double *p, const double *lim_in,
                                     const double *scale, double **out, int *flags, int *source) {
  Limits lim = limits_of(lim_in);
  long r;
  for (r = i0; r < i1; ++r) {
    FixedPoint fp;
    fixed_point(bend + 2 * r, q0 + NP * r, lv + lv_stride * r, f_start + NT * r, mu_start + 2 * r, guess, p, &lim,
                scale, &fp);
    flags[r] = fp.fallback ? FLAG_FALLBACK : (fp.converged ? FLAG_CONVERGED : 0);
    if (fp.fallback) continue;
    memcpy(out[N_Q] + NQ * r, fp.q, sizeof fp.q);
    memcpy(out[N_A] + 2 * NT * r, fp.s.a, sizeof fp.s.a);
    memcpy(out[N_M0] + 2 * r, fp.s.m0, sizeof fp.s.m0);
    memcpy(out[N_B] + 12 * r, fp.s.b, sizeof fp.s.b);
    memcpy(out[N_AFULL] + NQ * NT * r, fp.s.afull, sizeof fp.s.afull);
    memcpy(out[N_FLIN] + NT * r, fp.flin, sizeof fp.flin);
    memcpy(out[N_L0] + NT * r, fp.s.l0, sizeof fp.s.l0);
    memcpy(out[N_SF] + NT * NT * r, fp.s.sf, sizeof fp.s.sf);
    memcpy(out[N_SW] + NT * 6 * r, fp.s.sw, sizeof fp.s.sw);
    memcpy(out[N_KQ] + NP * NP * r, fp.s.kq, sizeof fp.s.kq);
    memcpy(out[N_DQDF] + NP * NT * r, fp.s.dqdf, sizeof fp.s.dqdf);
    memcpy(out[N_DQDW] + NP * 6 * r, fp.s.dqdw, sizeof fp.s.dqdw);
    memcpy(out[N_USED] + NT * r, fp.used, sizeof fp.used);
    memcpy(out[N_MU] + 2 * r, fp.mu, sizeof fp.mu);
    memcpy(out[N_ROWS] + NT * NT * r, fp.rows, sizeof fp.rows);
    memcpy(out[N_LOW] + NT * r, fp.low, sizeof fp.low);
    memcpy(out[N_HIGH] + NT * r, fp.high, sizeof fp.high);
    memcpy(out[N_REPORTED] + NT * r, fp.reported, sizeof fp.reported);
    source[r] = fp.source;
    if (closure(fp.s.a, fp.s.kq)) flags[r] |= FLAG_CLOSURE;
  }
  return 0;
}

/* Verdicts of single required bending forces: rho, t (k), facet codes (k, NT), flags |= NEEDS_LP. */
CASADI_SYMBOL_EXPORT int wfp_verdict(long i0, long i1, const double *a, const double *m0, const double *rows,
                                     const double *low, const double *high, const double *lim_in, double *rho,
                                     double *t, int *tfacet, int *lfacet, int *flags, int *binding) {
  Limits lim = limits_of(lim_in);
  long r;
  for (r = i0; r < i1; ++r)
    flags[r] = verdict(a + 2 * NT * r, m0 + 2 * r, rows + NT * NT * r, low + NT * r, high + NT * r, &lim, rho + r,
                       t + r, tfacet + NT * r, lfacet + NT * r, binding + NR * r);
  return 0;
}

/* Output order of wfp_vertex. */
enum { V_A, V_M0, V_ROWS, V_LOW, V_HIGH, V_RHO, V_T, V_FPRED, V_QPRED, V_MUPRED, V_OUT };

/* Every vertex of the required set at its own equilibrium: rows r = pose * nv + vertex.
   Nominal arrays per pose (from wfp_nominal or the numpy path): A (2 NT), m0 (2), B (12), q (NQ),
   F_0 (NT), used (NT), mu (2), K_q (NP NP), dq/dF (NP NT), dq/dw (NP 6). dev_w (nv, 6) vertex
   deviations of the wrench, lv (nv, LOAD_SIZE) the vertices' load vectors. */
CASADI_SYMBOL_EXPORT int wfp_vertex(long i0, long i1, long nv, const double *dev_w, const double *lv,
                                    const double *a_nom, const double *m_nom, const double *b_nom,
                                    const double *q_nom, const double *f_nom, const double *used_nom,
                                    const double *mu_nom, const double *kq_nom, const double *dqdf_nom,
                                    const double *dqdw_nom, const double *p, const double *lim_in,
                                    const double *scale, double **out, int *flags, int *tfacet, int *lfacet,
                                    int *binding) {
  Limits lim = limits_of(lim_in);
  long r;
  for (r = i0; r < i1; ++r) {
    long k = r / nv, v = r % nv;
    const double *a = a_nom + 2 * NT * k, *b = b_nom + 12 * k, *w = dev_w + 6 * v, *mu0 = mu_nom + 2 * k;
    double dev[2], jac[4], dmu[2], mu[2], m[2], f[NT], qp[NP], z, free_[NT];
    FixedPoint fp;
    int i, j, okq, fl;
    /* predictor (_vertex_predictor) */
    for (j = 0; j < 2; ++j) {
      dev[j] = 0.0;
      for (i = 0; i < 6; ++i) dev[j] += b[j * 6 + i] * w[i];
    }
    for (i = 0; i < NT; ++i) {
      double mu0a = nan_to_num(mu0[0]), mu0b = nan_to_num(mu0[1]);
      z = lim.ref + (a[i] * mu0a + a[NT + i] * mu0b);
      free_[i] = (z > lim.lo && z < lim.hi) ? 1.0 : 0.0;
    }
    gram_free(a, free_, jac);
    solve2(jac, dev, dmu);
    mu[0] = mu0[0] + dmu[0];
    mu[1] = mu0[1] + dmu[1];
    if (!(isfinite(mu[0]) && isfinite(mu[1]))) mu[0] = mu[1] = NAN;
    m[0] = m_nom[2 * k] + dev[0];
    m[1] = m_nom[2 * k + 1] + dev[1];
    okq = box_qp(a, m, &lim, mu, f);
    if (!okq) {
      for (i = 0; i < NT; ++i) f[i] = used_nom[NT * k + i];
      mu[0] = mu[1] = NAN;
    }
    for (j = 0; j < NP; ++j) {
      double dq = 0.0;
      for (i = 0; i < NT; ++i) dq += dqdf_nom[(NP * k + j) * NT + i] * (f[i] - f_nom[NT * k + i]);
      for (i = 0; i < 6; ++i) dq += dqdw_nom[(NP * k + j) * 6 + i] * w[i];
      qp[j] = q_nom[NQ * k + P0 + j] + dq;
    }
    memcpy(out[V_FPRED] + NT * r, f, sizeof f);
    memcpy(out[V_QPRED] + NP * r, qp, sizeof qp);
    memcpy(out[V_MUPRED] + 2 * r, mu, sizeof mu);
    /* the vertex's own equilibrium */
    fixed_point(q_nom + NQ * k + B0, qp, lv + LOAD_SIZE * v, f, mu, kq_nom + NP * NP * k, p, &lim, scale, &fp);
    if (fp.fallback) {
      flags[r] = FLAG_FALLBACK;
      continue;
    }
    memcpy(out[V_A] + 2 * NT * r, fp.s.a, sizeof fp.s.a);
    memcpy(out[V_M0] + 2 * r, fp.s.m0, sizeof fp.s.m0);
    memcpy(out[V_ROWS] + NT * NT * r, fp.rows, sizeof fp.rows);
    memcpy(out[V_LOW] + NT * r, fp.low, sizeof fp.low);
    memcpy(out[V_HIGH] + NT * r, fp.high, sizeof fp.high);
    fl = verdict(fp.s.a, fp.s.m0, fp.rows, fp.low, fp.high, &lim, out[V_RHO] + r, out[V_T] + r, tfacet + NT * r,
                 lfacet + NT * r, binding + NR * r);
    if (fp.converged) fl |= FLAG_CONVERGED;
    if (closure(fp.s.a, fp.s.kq)) fl |= FLAG_CLOSURE;
    if (fp.source == SRC_NONE) fl |= FLAG_NOT_HELD;
    flags[r] = fl;
  }
  return 0;
}

#if HAVE_ENUMERATION
/* The enumeration LP and QP on their own (tests compare them with exact_lp.py on random problems).
   lim_in as wfp_verdict; upper (k) NaN: none. */
CASADI_SYMBOL_EXPORT int wfp_margin_lp(long k, const double *a, const double *m, const double *rows, const double *low,
                                       const double *high, const double *upper, const double *lim_in, double *t,
                                       int *binding) {
  Limits lim = limits_of(lim_in);
  long r;
  for (r = 0; r < k; ++r)
    t[r] = margin_lp(a + 2 * NT * r, m + 2 * r, &lim, rows + NT * NT * r, low + NT * r, high + NT * r, upper[r],
                     binding + NR * r);
  return 0;
}

CASADI_SYMBOL_EXPORT int wfp_min_norm_qp(long k, const double *a, const double *m, double ref, double lo, double hi,
                                         const double *rows, const double *low, const double *high, double *f,
                                         int *found) {
  long r;
  for (r = 0; r < k; ++r) found[r] = min_norm_qp(a + 2 * NT * r, m + 2 * r, ref, lo, hi, rows + NT * NT * r, low + NT * r,
                                                 high + NT * r, f + NT * r);
  return 0;
}
#endif

/* The passive solves on their own: k problems k^-1 r (kq (k, NP, NP) row-major, r (k, NP)) by
   solve_small into x_direct and, with more than two passive coordinates, by factor_small +
   solve_factored (odd rows: solve_factored_many) into x_factored (tests compare both with LAPACK on matrices that need pivoting). */
CASADI_SYMBOL_EXPORT int wfp_passive_solve(long k, const double *kq, const double *r, double *x_direct, double *x_factored) {
  long i;
  for (i = 0; i < k; ++i) {
    solve_small(kq + NP * NP * i, r + NP * i, x_direct + NP * i);
#if NP == 2
    solve_small(kq + NP * NP * i, r + NP * i, x_factored + NP * i);
#else
    {
      double lu[NP * NP];
      int perm[NP];
      factor_small(kq + NP * NP * i, lu, perm);
      if (i % 2 == 0) {
        solve_factored(lu, perm, r + NP * i, x_factored + NP * i);
      } else { /* the many-right-hand-sides form, one column */
        memcpy(x_factored + NP * i, r + NP * i, sizeof(double) * NP);
        solve_factored_many(lu, perm, x_factored + NP * i, 1);
      }
    }
#endif
  }
  return 0;
}
