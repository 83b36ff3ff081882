/* Stage loops of the constrained solver (see ocp/csolver/core.py): condensing of the
 * eliminated inequality / equality rows (eqs. S1-S2) and the costate recursion of the KKT
 * certificate.  Column-major matrices (CasADi's layout), stage-major arrays.
 *
 * Riccati stage block (ocp/riccati.c): A (nx*nx), B (nx*nu), f (nx), Q (nx*nx), S (nu*nx),
 * R (nu*nu), qx (nx), qu (nu), l.
 */
#include <stddef.h>

#define IDX(i, j, ld) ((i) + (j) * (ld))

/* cond_k += [Cx Cu]' diag(sig_k) [Cx Cu] (Q, S, R) and [Cx Cu]' w_k (qx, qu).
 * C rows of stage k: Cx at stage + k*Ltot + offC (m x nx), Cu right after (m x nu). */
void cs_condense(int N, int nx, int nu, int m, const double *stage, int Ltot, int offC,
                 const double *sig, const double *w, double *cond, int L) {
  const int oQ = nx * nx + nx * nu + nx, oS = oQ + nx * nx, oR = oS + nu * nx;
  const int oqx = oR + nu * nu, oqu = oqx + nx;
  for (int k = 0; k < N; ++k) {
    const double *Cx = stage + (size_t)k * Ltot + offC, *Cu = Cx + m * nx;
    const double *s = sig + (size_t)k * m, *ww = w + (size_t)k * m;
    double *c = cond + (size_t)k * L;
    for (int r = 0; r < m; ++r) {
      const double sr = s[r], wr = ww[r];
      if (sr == 0.0 && wr == 0.0) continue;
      for (int j = 0; j < nx; ++j) {
        const double a = sr * Cx[IDX(r, j, m)];
        if (a != 0.0) {
          for (int i = 0; i < nx; ++i) c[oQ + IDX(i, j, nx)] += Cx[IDX(r, i, m)] * a;
          for (int i = 0; i < nu; ++i) c[oS + IDX(i, j, nu)] += Cu[IDX(r, i, m)] * a;
        }
        c[oqx + j] += Cx[IDX(r, j, m)] * wr;
      }
      for (int j = 0; j < nu; ++j) {
        const double a = sr * Cu[IDX(r, j, m)];
        if (a != 0.0)
          for (int i = 0; i < nu; ++i) c[oR + IDX(i, j, nu)] += Cu[IDX(r, i, m)] * a;
        c[oqu + j] += Cu[IDX(r, j, m)] * wr;
      }
    }
  }
}

/* Costates pi_k (multiplier of gap k) from the state rows of the Lagrangian gradient:
 * pi_{N-1} = piN, pi_{k-1} = gx_k + A_k' pi_k; and ru_k = gu_k + B_k' pi_k. */
void cs_costates(int N, int nx, int nu, const double *stage, int Ltot, const double *gx,
                 const double *gu, const double *piN, double *pi, double *ru) {
  for (int i = 0; i < nx; ++i) pi[(size_t)(N - 1) * nx + i] = piN[i];
  for (int k = N - 1; k >= 0; --k) {
    const double *A = stage + (size_t)k * Ltot, *B = A + nx * nx;
    const double *p = pi + (size_t)k * nx;
    for (int j = 0; j < nu; ++j) {
      double s = gu[(size_t)k * nu + j];
      const double *b = B + j * nx;
      for (int i = 0; i < nx; ++i) s += b[i] * p[i];
      ru[(size_t)k * nu + j] = s;
    }
    if (k > 0) {
      double *pn = pi + (size_t)(k - 1) * nx;
      for (int j = 0; j < nx; ++j) {
        double s = gx[(size_t)k * nx + j];
        const double *a = A + j * nx;
        for (int i = 0; i < nx; ++i) s += a[i] * p[i];
        pn[j] = s;
      }
    }
  }
}
