"""Dense linear algebra in C shared by the generated drivers (the vertebra chain's forward statics and
its compiled inverse statics): one copy of the source, pasted into each driver that compiles it.

``cl_axpy`` (y -= c x over a range, two lanes at a time where the compiler has vector types: the same
operation on each entry as the scalar loop, so the same results), ``cl_lu_solve`` (an n x n
column-major system solved in place, partial pivoting as LAPACK's) and ``cl_vecmat`` (a vector times a
sparse matrix in compressed columns). The including source provides ``<math.h>`` and ``<string.h>``.
The text holds no ``%``, so a ``%``-formatted template can take it as a value.
"""

from __future__ import annotations

__all__ = ["DENSE_LINALG_C"]

DENSE_LINALG_C = r"""
/* y[j0..j1) -= c x[j0..j1): elementwise, two lanes at a time where the compiler has vector types
   (the same operation on each entry as the scalar loop, so the same results) */
#if defined(__GNUC__) || defined(__clang__)
typedef double cl_v2 __attribute__((vector_size(16)));
static inline void cl_axpy(double *y, const double *x, double c, int j0, int j1) {
  cl_v2 cv = {c, c}, a, b, a2, b2;
  int j = j0;
  for (; j + 4 <= j1; j += 4) {
    memcpy(&a, y + j, sizeof a); memcpy(&a2, y + j + 2, sizeof a2);
    memcpy(&b, x + j, sizeof b); memcpy(&b2, x + j + 2, sizeof b2);
    a -= cv * b; a2 -= cv * b2;
    memcpy(y + j, &a, sizeof a); memcpy(y + j + 2, &a2, sizeof a2);
  }
  for (; j < j1; ++j) y[j] -= c * x[j];
}
#else
static void cl_axpy(double *y, const double *x, double c, int j0, int j1) {
  int j;
  for (j = j0; j < j1; ++j) y[j] -= c * x[j];
}
#endif

/* Solve a z = b in place (a n x n column-major, destroyed; partial pivoting): 1 if a pivot is zero. */
static int cl_lu_solve(double *a, double *b, int n) {
  int i, j, k, piv;
  double t, big;
  for (k = 0; k < n; ++k) {
    double *ck = a + (long)k * n;
    double pk, bk;
    piv = k;
    big = fabs(ck[k]);
    for (i = k + 1; i < n; ++i)
      if (fabs(ck[i]) > big) { big = fabs(ck[i]); piv = i; }
    if (ck[piv] == 0.0) return 1;
    if (piv != k) {
      for (j = k; j < n; ++j) { t = a[(long)j * n + k]; a[(long)j * n + k] = a[(long)j * n + piv]; a[(long)j * n + piv] = t; }
      t = b[k]; b[k] = b[piv]; b[piv] = t;
    }
    pk = ck[k];
    bk = b[k];
    for (i = k + 1; i < n; ++i) { ck[i] = ck[i] / pk; b[i] -= ck[i] * bk; }
    for (j = k + 1; j < n; ++j) {
      double c = a[(long)j * n + k];
      if (c != 0.0) cl_axpy(a + (long)j * n, ck, c, k + 1, n);
    }
  }
  for (j = n - 1; j >= 0; --j) {
    b[j] = b[j] / a[(long)j * n + j];
    cl_axpy(b, a + (long)j * n, b[j], 0, j);
  }
  return 0;
}

/* y = x M for a sparse M in compressed columns (ptr, idx, val): y_j = sum_i x_i M_ij. */
static void cl_vecmat(const int *ptr, const int *idx, const double *val, const double *x, double *y, int n) {
  int j, k;
  for (j = 0; j < n; ++j) {
    double s = 0.0;
    for (k = ptr[j]; k < ptr[j + 1]; ++k) s += x[idx[k]] * val[k];
    y[j] = s;
  }
}
"""
