/* Backward Riccati recursion and forward pass of the Gauss-Newton LQ subproblem
 * (see ocp/gauss_newton.py for the math).  Dense, column-major (CasADi's layout).
 *
 * stage: N blocks of L = nx*nx + nx*nu + nx + nx*nx + nu*nx + nu*nu + nx + nu + 1 doubles,
 *        in the order A, B, f, Q, S, R, qx, qu, l (each column-major).
 * term:  P_N (nx*nx), p_N (nx), l_N.
 * out:   dX ((N+1) x nx, stage-major), dU (N x nu).
 * work:  N * (nu*nx + nu) + 4*nx*nx + 4*nx*nu + 2*nu*nu + 8*nx doubles.
 * Returns 0, or k+1 if Q_uu of stage k is not positive definite.
 */
#include <math.h>
#include <string.h>

#define IDX(i, j, ld) ((i) + (j) * (ld))

static int cholesky(int n, double *M) { /* in place, lower triangle: M = L L' */
  for (int j = 0; j < n; ++j) {
    double d = M[IDX(j, j, n)];
    for (int k = 0; k < j; ++k) d -= M[IDX(j, k, n)] * M[IDX(j, k, n)];
    if (!(d > 0.0)) return -1;
    d = sqrt(d);
    M[IDX(j, j, n)] = d;
    for (int i = j + 1; i < n; ++i) {
      double s = M[IDX(i, j, n)];
      for (int k = 0; k < j; ++k) s -= M[IDX(i, k, n)] * M[IDX(j, k, n)];
      M[IDX(i, j, n)] = s / d;
    }
  }
  return 0;
}

static void chol_solve(int n, const double *L, double *b) { /* b <- (L L')^-1 b */
  for (int i = 0; i < n; ++i) {
    double s = b[i];
    for (int k = 0; k < i; ++k) s -= L[IDX(i, k, n)] * b[k];
    b[i] = s / L[IDX(i, i, n)];
  }
  for (int i = n - 1; i >= 0; --i) {
    double s = b[i];
    for (int k = i + 1; k < n; ++k) s -= L[IDX(k, i, n)] * b[k];
    b[i] = s / L[IDX(i, i, n)];
  }
}

/* C (m x n) = A' (k x m)' * B (k x n), column-major */
static void gemm_tn(int m, int n, int k, const double *restrict A, const double *restrict B,
                    double *restrict C) {
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < m; ++i) {
      double s = 0.0;
      const double *a = A + i * k, *b = B + j * k;
      for (int l = 0; l < k; ++l) s += a[l] * b[l];
      C[IDX(i, j, m)] = s;
    }
}

/* C (16 x n) = A (16 x k) * B (k x n): four columns of C at a time in registers (the
 * tangent dimension of a free flyer with two joints is 16). */
static void gemm_nn16(int n, int k, const double *restrict A, const double *restrict B,
                      double *restrict C) {
  int j = 0;
  for (; j + 4 <= n; j += 4) {
    double c0[16] = {0}, c1[16] = {0}, c2[16] = {0}, c3[16] = {0};
    const double *b = B + (size_t)j * k;
    for (int l = 0; l < k; ++l) {
      const double *a = A + l * 16;
      const double b0 = b[l], b1 = b[k + l], b2 = b[2 * k + l], b3 = b[3 * k + l];
      for (int i = 0; i < 16; ++i) {
        c0[i] += a[i] * b0;
        c1[i] += a[i] * b1;
        c2[i] += a[i] * b2;
        c3[i] += a[i] * b3;
      }
    }
    double *c = C + (size_t)j * 16;
    for (int i = 0; i < 16; ++i) {
      c[i] = c0[i];
      c[16 + i] = c1[i];
      c[32 + i] = c2[i];
      c[48 + i] = c3[i];
    }
  }
  for (; j < n; ++j) {
    double c0[16] = {0};
    const double *b = B + (size_t)j * k;
    for (int l = 0; l < k; ++l) {
      const double *a = A + l * 16;
      const double b0 = b[l];
      for (int i = 0; i < 16; ++i) c0[i] += a[i] * b0;
    }
    for (int i = 0; i < 16; ++i) C[(size_t)j * 16 + i] = c0[i];
  }
}

/* C (m x n) = A (m x k) * B (k x n) */
static void gemm_nn(int m, int n, int k, const double *restrict A, const double *restrict B,
                    double *restrict C) {
  if (m == 16) {
    gemm_nn16(n, k, A, B, C);
    return;
  }
  for (int j = 0; j < n; ++j) {
    double *c = C + j * m;
    for (int i = 0; i < m; ++i) c[i] = 0.0;
    for (int l = 0; l < k; ++l) {
      const double b = B[IDX(l, j, k)];
      const double *a = A + l * m;
      for (int i = 0; i < m; ++i) c[i] += a[i] * b;
    }
  }
}

int gn_riccati(int N, int nx, int nu, const double *stage, const double *term, double mu,
               double *dX, double *dU, double *work) {
  const int L = 2 * nx * nx + 2 * nx * nu + nu * nu + 2 * nx + nu + 1;
  double *Ks = work;                       /* N * nu * nx */
  double *ks = Ks + N * nu * nx;           /* N * nu */
  double *P = ks + N * nu, *PA = P + nx * nx, *Qxx = PA + nx * nx, *tmp = Qxx + nx * nx;
  double *PB = tmp + nx * nx, *Qux = PB + nx * nu, *KQ = Qux + nx * nu, *spare = KQ + nx * nu;
  double *Quu = spare + nx * nu, *col = Quu + nu * nu;
  double *p = col + nu * nu, *h = p + nx, *Qx = h + nx, *Qu = Qx + nx, *rhs = Qu + nx;
  memcpy(P, term, sizeof(double) * nx * nx);
  memcpy(p, term + nx * nx, sizeof(double) * nx);
  double *At = tmp, *QxuT = spare, *KT = KQ;   /* A'; Qux' = S' + A'PB; K' (nx x nu) */
  for (int k = N - 1; k >= 0; --k) {
    const double *A = stage + (size_t)k * L, *B = A + nx * nx, *f = B + nx * nu;
    const double *Q = f + nx, *S = Q + nx * nx, *R = S + nu * nx, *qx = R + nu * nu;
    const double *qu = qx + nx;
    /* the products run their innermost loop down a contiguous column of length nx
     * (vectorised by gcc): A' is formed once per stage, Qux and K are kept transposed
     * (with gemm_nn16: 0.19-0.23 -> 0.11 ms per recursion at N = 50, nx = 16, nu = 6,
     * measured side by side) */
    for (int j = 0; j < nx; ++j)
      for (int i = 0; i < nx; ++i) At[IDX(j, i, nx)] = A[IDX(i, j, nx)];
    gemm_nn(nx, nx, nx, P, A, PA);
    gemm_nn(nx, nu, nx, P, B, PB);
    gemm_nn(nx, nx, nx, At, PA, Qxx);          /* A'PA */
    gemm_nn(nx, nu, nx, At, PB, QxuT);         /* A'PB */
    gemm_tn(nu, nu, nx, B, PB, Quu);
    for (int i = 0; i < nx * nx; ++i) Qxx[i] += Q[i];
    for (int j = 0; j < nu; ++j)
      for (int i = 0; i < nx; ++i) {
        QxuT[IDX(i, j, nx)] += S[IDX(j, i, nu)];
        Qux[IDX(j, i, nu)] = QxuT[IDX(i, j, nx)];
      }
    for (int i = 0; i < nu * nu; ++i) Quu[i] += R[i];
    for (int i = 0; i < nu; ++i) Quu[IDX(i, i, nu)] += mu;
    for (int i = 0; i < nx; ++i) h[i] = p[i];
    for (int j = 0; j < nx; ++j) {
      const double fj = f[j];
      const double *Pc = P + j * nx;
      for (int i = 0; i < nx; ++i) h[i] += Pc[i] * fj;
    }
    for (int i = 0; i < nx; ++i) Qx[i] = qx[i];
    for (int j = 0; j < nx; ++j) {
      const double hj = h[j];
      const double *a = At + j * nx;
      for (int i = 0; i < nx; ++i) Qx[i] += a[i] * hj;
    }
    gemm_tn(nu, 1, nx, B, h, Qu);
    for (int i = 0; i < nu; ++i) Qu[i] += qu[i];
    if (cholesky(nu, Quu)) return k + 1;
    double *K = Ks + (size_t)k * nu * nx, *kk = ks + (size_t)k * nu;
    /* K' = -Qux' Quu^-1 = -QxuT (L L')^-1, column by column of K' (contiguous, length nx):
     * Z L' = -QxuT forward, then K' L = Z backward (Z and K' share KT) */
    for (int j = 0; j < nu; ++j) {
      double *z = KT + j * nx;
      const double *c = QxuT + j * nx;
      for (int r = 0; r < nx; ++r) z[r] = -c[r];
      for (int i = 0; i < j; ++i) {
        const double l = Quu[IDX(j, i, nu)];
        const double *zi = KT + i * nx;
        for (int r = 0; r < nx; ++r) z[r] -= zi[r] * l;
      }
      const double d = 1.0 / Quu[IDX(j, j, nu)];
      for (int r = 0; r < nx; ++r) z[r] *= d;
    }
    for (int j = nu - 1; j >= 0; --j) {
      double *z = KT + j * nx;
      for (int i = j + 1; i < nu; ++i) {
        const double l = Quu[IDX(i, j, nu)];
        const double *zi = KT + i * nx;
        for (int r = 0; r < nx; ++r) z[r] -= zi[r] * l;
      }
      const double d = 1.0 / Quu[IDX(j, j, nu)];
      for (int r = 0; r < nx; ++r) z[r] *= d;
    }
    for (int j = 0; j < nu; ++j)               /* K (nu x nx), the layout of the output */
      for (int r = 0; r < nx; ++r) K[IDX(j, r, nu)] = KT[IDX(r, j, nx)];
    for (int i = 0; i < nu; ++i) rhs[i] = Qu[i];
    chol_solve(nu, Quu, rhs);
    for (int i = 0; i < nu; ++i) kk[i] = -rhs[i];
    gemm_nn(nx, nx, nu, QxuT, K, PA);          /* P = Qxx + Qux' K (PA is free again) */
    for (int i = 0; i < nx * nx; ++i) P[i] = Qxx[i] + PA[i];
    for (int j = 0; j < nx; ++j)             /* symmetrise */
      for (int i = j + 1; i < nx; ++i) {
        double s = 0.5 * (P[IDX(i, j, nx)] + P[IDX(j, i, nx)]);
        P[IDX(i, j, nx)] = P[IDX(j, i, nx)] = s;
      }
    for (int i = 0; i < nx; ++i) p[i] = Qx[i];
    for (int j = 0; j < nu; ++j) {
      const double kj = kk[j];
      const double *c = QxuT + j * nx;
      for (int i = 0; i < nx; ++i) p[i] += c[i] * kj;
    }
  }
  memset(dX, 0, sizeof(double) * nx);
  for (int k = 0; k < N; ++k) {
    const double *A = stage + (size_t)k * L, *B = A + nx * nx, *f = B + nx * nu;
    const double *K = Ks + (size_t)k * nu * nx, *kk = ks + (size_t)k * nu;
    const double *dx = dX + (size_t)k * nx;
    double *du = dU + (size_t)k * nu, *dxn = dX + (size_t)(k + 1) * nx;
    for (int i = 0; i < nu; ++i) {
      double s = kk[i];
      for (int j = 0; j < nx; ++j) s += K[IDX(i, j, nu)] * dx[j];
      du[i] = s;
    }
    for (int i = 0; i < nx; ++i) {
      double s = f[i];
      for (int j = 0; j < nx; ++j) s += A[IDX(i, j, nx)] * dx[j];
      for (int j = 0; j < nu; ++j) s += B[IDX(i, j, nx)] * du[j];
      dxn[i] = s;
    }
  }
  (void)spare;
  return 0;
}

/* Stationarity residual of the multiple-shooting problem at the linearisation point (the
 * KKT certificate of ocp/gauss_newton.py): the costate pi_k of gap k (x_k -> x_{k+1}) is
 * chosen so that every state row of the Lagrangian gradient vanishes,
 *     pi_{N-1} = p_N,   pi_{k-1} = qx_k + A_k' pi_k,
 * and the control rows are then  ru_k = qu_k + B_k' pi_k  (N x nu, stage-major).
 * pi: N * nx doubles (out).  Same stage / term layout as gn_riccati. */
void gn_stationarity(int N, int nx, int nu, const double *stage, const double *term,
                     double *ru, double *pi) {
  const int L = 2 * nx * nx + 2 * nx * nu + nu * nu + 2 * nx + nu + 1;
  const int oqx = 2 * nx * nx + nx * nu + nx + nu * nx + nu * nu;
  memcpy(pi + (size_t)(N - 1) * nx, term + nx * nx, sizeof(double) * nx);
  for (int k = N - 1; k >= 0; --k) {
    const double *A = stage + (size_t)k * L, *B = A + nx * nx;
    const double *qx = stage + (size_t)k * L + oqx, *qu = qx + nx;
    const double *p = pi + (size_t)k * nx;
    for (int j = 0; j < nu; ++j) {
      double s = qu[j];
      for (int i = 0; i < nx; ++i) s += B[IDX(i, j, nx)] * p[i];
      ru[(size_t)k * nu + j] = s;
    }
    if (k > 0) {
      double *pn = pi + (size_t)(k - 1) * nx;
      for (int j = 0; j < nx; ++j) {
        double s = qx[j];
        for (int i = 0; i < nx; ++i) s += A[IDX(i, j, nx)] * p[i];
        pn[j] = s;
      }
    }
  }
}
