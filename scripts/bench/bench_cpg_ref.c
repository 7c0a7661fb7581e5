/* Single-thread C references of the CPG Heun loop (same maths and data layout as
 * nao_cpg_env/cpg/kernel.py, without driven neurons), for scripts/bench_cpg.py and the tests:
 *   cpg_heun_sub        one row after the other (as integrate_rows);
 *   cpg_heun_lanes_sub  population-major, state [neuron][row], innermost loops over rows
 *                       (as integrate_lanes; meant for -O3 -march=native -ffp-contract=off).
 * Each output step dt is S Heun steps of dt / S (every row the same S); cpg_heun and
 * cpg_heun_lanes are the S = 1 forms.
 * Same IEEE operations per row as the Python kernels: build without fast-math and without
 * FMA contraction (-ffp-contract=off) for bit-identical results.
 * Build: cc -O2 -ffp-contract=off -shared -fPIC -o libcpgref.so bench_cpg_ref.c */
#include <math.h>
#include <stdlib.h>

void cpg_heun_sub(long P, long N, long M, long T, double dt, long S, double bound,
                  const double *x0, const double *v0, const double *inv_tau1, const double *inv_tau2,
                  const double *beta, const double *r, const double *w, long nnz,
                  const long *indptr, const long *indices, const double *c1, const double *c2,
                  double *out, unsigned char *diverged)
{
    const double h = dt / (double)S;
    double *x = malloc(N * sizeof(double)), *v = malloc(N * sizeof(double));
    double *y = malloc(N * sizeof(double)), *k1x = malloc(N * sizeof(double)), *k1v = malloc(N * sizeof(double));
    double *xp = malloc(N * sizeof(double)), *vp = malloc(N * sizeof(double));
    for (long p = 0; p < P; ++p) {
        const double *it1 = inv_tau1 + p * N, *it2 = inv_tau2 + p * N, *be = beta + p * N, *rr = r + p * N;
        const double *ww = w + p * nnz;
        for (long i = 0; i < N; ++i) { x[i] = x0[p * N + i]; v[i] = v0[p * N + i]; }
        diverged[p] = 0;
        for (long t = 0; t < T; ++t) {
            int ok = 1;
            for (long u = 0; u < S && ok; ++u) {
                for (long i = 0; i < N; ++i) y[i] = x[i] > 0.0 ? x[i] : 0.0;
                for (long i = 0; i < N; ++i) {
                    double s = 0.0;
                    for (long k = indptr[i]; k < indptr[i + 1]; ++k) s += ww[k] * y[indices[k]];
                    k1x[i] = (-x[i] - be[i] * v[i] - s + rr[i]) * it1[i];
                    k1v[i] = (-v[i] + y[i]) * it2[i];
                    xp[i] = x[i] + h * k1x[i];
                    vp[i] = v[i] + h * k1v[i];
                }
                for (long i = 0; i < N; ++i) y[i] = xp[i] > 0.0 ? xp[i] : 0.0;
                for (long i = 0; i < N; ++i) {
                    double s = 0.0;
                    for (long k = indptr[i]; k < indptr[i + 1]; ++k) s += ww[k] * y[indices[k]];
                    double k2x = (-xp[i] - be[i] * vp[i] - s + rr[i]) * it1[i];
                    double k2v = (-vp[i] + y[i]) * it2[i];
                    x[i] += 0.5 * h * (k1x[i] + k2x);
                    v[i] += 0.5 * h * (k1v[i] + k2v);
                    if (!(fabs(x[i]) <= bound && fabs(v[i]) <= bound)) ok = 0;
                }
            }
            if (!ok) { diverged[p] = 1; break; }
            for (long m = 0; m < M; ++m) {
                double ye = x[2 * m] > 0.0 ? x[2 * m] : 0.0, yf = x[2 * m + 1] > 0.0 ? x[2 * m + 1] : 0.0;
                out[(p * T + t) * M + m] = c1[p * M + m] * ye - c2[p * M + m] * yf;
            }
        }
    }
    free(x); free(v); free(y); free(k1x); free(k1v); free(xp); free(vp);
}

/* Population-major: a[i * P + p]. Diverged rows keep being integrated (from a zeroed state
 * with zeroed parameters, so they stay at 0) but are no longer written. */
void cpg_heun_lanes_sub(long P, long N, long M, long T, double dt, long S, double bound,
                        const double *x0, const double *v0, const double *inv_tau1, const double *inv_tau2,
                        const double *beta, const double *r, const double *w, long nnz,
                        const long *indptr, const long *indices, const double *c1, const double *c2,
                        double *out, unsigned char *diverged)
{
    size_t nl = (size_t)N * P;
    double *restrict x = malloc(nl * sizeof(double)), *restrict v = malloc(nl * sizeof(double));
    double *restrict y = malloc(nl * sizeof(double)), *restrict y2 = malloc(nl * sizeof(double));
    double *restrict k1x = malloc(nl * sizeof(double)), *restrict k1v = malloc(nl * sizeof(double));
    double *restrict it1 = malloc(nl * sizeof(double)), *restrict it2 = malloc(nl * sizeof(double));
    double *restrict be = malloc(nl * sizeof(double)), *restrict rr = malloc(nl * sizeof(double));
    double *restrict ww = malloc((size_t)nnz * P * sizeof(double)), *restrict s = malloc(P * sizeof(double));
    unsigned char *restrict bad = calloc(P, 1);
    for (long i = 0; i < N; ++i)
        for (long p = 0; p < P; ++p) {
            x[i * P + p] = x0[p * N + i]; v[i * P + p] = v0[p * N + i];
            it1[i * P + p] = inv_tau1[p * N + i]; it2[i * P + p] = inv_tau2[p * N + i];
            be[i * P + p] = beta[p * N + i]; rr[i * P + p] = r[p * N + i];
            y[i * P + p] = x[i * P + p] > 0.0 ? x[i * P + p] : 0.0;
        }
    for (long k = 0; k < nnz; ++k)
        for (long p = 0; p < P; ++p) ww[k * P + p] = w[p * nnz + k];
    for (long p = 0; p < P; ++p) diverged[p] = 0;
    const double h = dt / (double)S, half_h = 0.5 * h;
    for (long t = 0; t < T; ++t) {
      for (long u = 0; u < S; ++u) {
        for (long i = 0; i < N; ++i) {
            double *xi = x + i * P, *vi = v + i * P, *yi = y + i * P;
            for (long p = 0; p < P; ++p) s[p] = 0.0;
            for (long k = indptr[i]; k < indptr[i + 1]; ++k) {
                const double *wk = ww + k * P, *yj = y + indices[k] * P;
                for (long p = 0; p < P; ++p) s[p] += wk[p] * yj[p];
            }
            for (long p = 0; p < P; ++p) {
                double a = (-xi[p] - be[i * P + p] * vi[p] - s[p] + rr[i * P + p]) * it1[i * P + p];
                double c = (-vi[p] + yi[p]) * it2[i * P + p];
                k1x[i * P + p] = a;
                k1v[i * P + p] = c;
                double xq = xi[p] + h * a;
                y2[i * P + p] = xq > 0.0 ? xq : 0.0;
            }
        }
        for (long i = 0; i < N; ++i) {
            double *xi = x + i * P, *vi = v + i * P;
            for (long p = 0; p < P; ++p) s[p] = 0.0;
            for (long k = indptr[i]; k < indptr[i + 1]; ++k) {
                const double *wk = ww + k * P, *yj = y2 + indices[k] * P;
                for (long p = 0; p < P; ++p) s[p] += wk[p] * yj[p];
            }
            for (long p = 0; p < P; ++p) {
                double a = k1x[i * P + p], c = k1v[i * P + p];
                double xq = xi[p] + h * a, vq = vi[p] + h * c;
                double bx = (-xq - be[i * P + p] * vq - s[p] + rr[i * P + p]) * it1[i * P + p];
                double bv = (-vq + y2[i * P + p]) * it2[i * P + p];
                double xn = xi[p] + half_h * (a + bx), vn = vi[p] + half_h * (c + bv);
                xi[p] = xn;
                vi[p] = vn;
                y[i * P + p] = xn > 0.0 ? xn : 0.0;
                bad[p] |= !((fabs(xn) <= bound) & (fabs(vn) <= bound));  /* no branch: vectorises */
            }
        }
        for (long p = 0; p < P; ++p)
            if (bad[p] && !diverged[p]) {
                diverged[p] = 1;
                for (long i = 0; i < N; ++i) {
                    x[i * P + p] = v[i * P + p] = y[i * P + p] = 0.0;
                    it1[i * P + p] = it2[i * P + p] = be[i * P + p] = rr[i * P + p] = 0.0;
                }
                for (long k = 0; k < nnz; ++k) ww[k * P + p] = 0.0;
            }
      }
        for (long p = 0; p < P; ++p) {
            if (bad[p] && !diverged[p]) {
                diverged[p] = 1;
                for (long i = 0; i < N; ++i) {
                    x[i * P + p] = v[i * P + p] = y[i * P + p] = 0.0;
                    it1[i * P + p] = it2[i * P + p] = be[i * P + p] = rr[i * P + p] = 0.0;
                }
                for (long k = 0; k < nnz; ++k) ww[k * P + p] = 0.0;
            }
            if (diverged[p]) continue;
            for (long m = 0; m < M; ++m)
                out[(p * T + t) * M + m] = c1[p * M + m] * y[2 * m * P + p] - c2[p * M + m] * y[(2 * m + 1) * P + p];
        }
    }
    free(x); free(v); free(y); free(y2); free(k1x); free(k1v); free(it1); free(it2); free(be); free(rr);
    free(ww); free(s); free(bad);
}

void cpg_heun(long P, long N, long M, long T, double dt, double bound,
              const double *x0, const double *v0, const double *inv_tau1, const double *inv_tau2,
              const double *beta, const double *r, const double *w, long nnz,
              const long *indptr, const long *indices, const double *c1, const double *c2,
              double *out, unsigned char *diverged)
{
    cpg_heun_sub(P, N, M, T, dt, 1, bound, x0, v0, inv_tau1, inv_tau2, beta, r, w, nnz, indptr, indices, c1, c2,
                 out, diverged);
}

void cpg_heun_lanes(long P, long N, long M, long T, double dt, double bound,
                    const double *x0, const double *v0, const double *inv_tau1, const double *inv_tau2,
                    const double *beta, const double *r, const double *w, long nnz,
                    const long *indptr, const long *indices, const double *c1, const double *c2,
                    double *out, unsigned char *diverged)
{
    cpg_heun_lanes_sub(P, N, M, T, dt, 1, bound, x0, v0, inv_tau1, inv_tau2, beta, r, w, nnz, indptr, indices,
                       c1, c2, out, diverged);
}
