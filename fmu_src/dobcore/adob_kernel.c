/*
 * adob_kernel.c -- the controller's per-sample path: DOB + predictor + PD of two axes, in plain C (see adob_kernel.h).
 *
 * It is the same algorithm as the pure-Python dobcore.controller.Controller (observer.py, predictors.py,
 * embedding.py, control_law.py), written so that the scalar arithmetic happens in the same order (compile with
 * -ffp-contract=off: no fused multiply-add), and checked against it by tests/kernel/test_compiled_kernel.py. What cannot be
 * replicated bit for bit is numpy's order of summation in matrix products and its order of the selected
 * neighbours; those differ at rounding level. The output_delay option (0 or 1) selects the compensation of a
 * one-sample output delay (kernel_step, delayed_torque; dobcore.controller's docstring): the observer's delayed
 * pairing, the one-step state prediction and the two-step disturbance prediction (the attractor's two-step fit,
 * Pred.two).
 *
 * adob_sample returns 0, or a negative code for the sample that failed, undone either way:
 *   -(i + 1)           input i (0..N_IN-1) is not finite;
 *   -(N_IN + j + 1)    output j (0..7: tau1 .. ref2, ADOB_OUTPUT_NAMES) came out non-finite from finite inputs
 *                      (an overflow in the arithmetic).
 */
#include "adob_kernel.h"

#include <limits.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

/* ---------------------------------------------------------------------------------------------------------- */
/* predictor of one axis                                                                                        */
/* ---------------------------------------------------------------------------------------------------------- */

typedef struct {
    double r0[KMAX_F];
    double S[KMAX_F][KMAX_F];
    double m[KMAX_F];
    double radius2;
} Fit;

static void pred_free(Pred *P) {
    free(P->rows); free(P->sq); free(P->hist); free(P->tracked); free(P->tracked_undo); free(P->D); free(P->heap);
    free(P->heapd); free(P->Aw); free(P->yw);
    memset(P, 0, sizeof *P);
}

static void pred_reset(Pred *P) {
    memset(&P->s, 0, sizeof P->s);
    if (P->kind != K_ATTRACTOR) return;
    memset(P->rows, 0, sizeof(double) * 2 * P->cap * P->W);
    memset(P->sq, 0, sizeof(double) * 2 * P->cap);
    memset(P->hist, 0, sizeof(double) * 2 * P->H);
    memset(P->tracked, 0, sizeof(long) * P->N);
}

static int pred_alloc(Pred *P) {
    if (P->kind != K_ATTRACTOR) return 0;
    P->W = P->q + 1;
    P->rows = calloc((size_t)(2 * P->cap * P->W), sizeof(double));
    P->sq = calloc((size_t)(2 * P->cap), sizeof(double));
    P->hist = calloc((size_t)(2 * P->H), sizeof(double));
    P->tracked = calloc((size_t)P->N, sizeof(long));
    P->tracked_undo = calloc((size_t)P->N, sizeof(long));
    P->D = calloc((size_t)(P->N * (P->W + P->two)), sizeof(double));
    P->heap = calloc((size_t)P->N, sizeof(long));
    P->heapd = calloc((size_t)P->N, sizeof(double));
    P->Aw = calloc((size_t)((P->N + P->q) * P->q), sizeof(double));
    P->yw = calloc((size_t)(P->N + P->q), sizeof(double));
    if (!P->rows || !P->sq || !P->hist || !P->tracked || !P->tracked_undo || !P->D || !P->heap || !P->heapd ||
        !P->Aw || !P->yw)
        return -1;
    return 0;
}

/* squared norm of the first q columns of a library row, summed in column order (the library's sq; the state
 * reader recomputes it the same way to check an image) */
static double row_sq(const double *row, int q) {
    double sq = 0.0;
    for (int c = 0; c < q; ++c) sq += row[c] * row[c];
    return sq;
}

/* the library append of AttractorLibrary.append (the spec keeps a plain ring; this storage is doubled so that a
 * row window is contiguous): returns 1 when the storage was compacted */
static int lib_append(Pred *P, const double *row) {
    int compacted = 0;
    const int W = P->W;
    const long cap = P->cap;
    if (P->s.end == 2 * cap) {
        memmove(P->rows, P->rows + cap * W, sizeof(double) * cap * W);
        memmove(P->sq, P->sq + cap, sizeof(double) * cap);
        P->s.start -= cap;
        P->s.end -= cap;
        compacted = 1;
    }
    double *dst = P->rows + P->s.end * W;
    for (int c = 0; c < W; ++c) dst[c] = row[c];
    P->sq[P->s.end] = row_sq(row, P->q);
    P->s.end += 1;
    P->s.count += 1;
    if (P->s.end - P->s.start > cap) P->s.start += 1;
    return compacted;
}

/* heap of the N smallest squared distances (max at the root). The tie rule (AttractorPredictor.nearest_rows):
 * rows are ordered by (distance, position), so that among rows at equal distance the newer one (the larger
 * position: positions grow with the row number) is at the root and evicted first; the older one is kept. */
static inline int heap_after(const double *d, const long *p, int a, int b) {
    return d[a] > d[b] || (d[a] == d[b] && p[a] > p[b]);
}

static void heap_sift_down(double *d, long *p, int n, int i) {
    for (;;) {
        int l = 2 * i + 1, r = l + 1, big = i;
        if (l < n && heap_after(d, p, l, big)) big = l;
        if (r < n && heap_after(d, p, r, big)) big = r;
        if (big == i) return;
        double td = d[i]; d[i] = d[big]; d[big] = td;
        long tp = p[i]; p[i] = p[big]; p[big] = tp;
        i = big;
    }
}

static void heap_sift_up(double *d, long *p, int i) {
    while (i > 0) {
        int up = (i - 1) / 2;
        if (!heap_after(d, p, i, up)) return;
        double td = d[i]; d[i] = d[up]; d[up] = td;
        long tp = p[i]; p[i] = p[up]; p[up] = tp;
        i = up;
    }
}

/* keep (d, pos) when it is nearer than the farthest kept row, *worst (clipped at 0 first); a row at the same
 * distance is not kept: the scan runs in position order, so it is newer than every kept row (the tie rule) */
static inline void heap_offer(double *hd, long *hp, int N, double d, long pos, double *worst) {
    if (d < 0.0) d = 0.0;
    if (d < *worst) {
        hd[0] = d;
        hp[0] = pos;
        heap_sift_down(hd, hp, N, 0);
        *worst = hd[0];
    }
}

/* exact scan: the N valid rows nearest to x, as AttractorLibrary.squared_distances computes the distances */
static void exact_select(Pred *P, const double *x) {
    const int q = P->q, W = P->W, N = P->N;
    double m2x[KMAX_Q], xx = 0.0;
    for (int r = 0; r < q; ++r) {
        m2x[r] = -2.0 * x[r];
        xx += x[r] * x[r];
    }
    int n = 0;
    double *hd = P->heapd;
    long *hp = P->heap;
    long pos = P->s.start;
    const long end = P->s.end;
    /* fill the heap with the first N rows, then keep the N nearest: a row is a candidate only when
     * it is nearer than the farthest kept one (worst), which most rows are not */
    for (; pos < end && n < N; ++pos) {
        const double *row = P->rows + pos * W;
        double d = 0.0;
        for (int r = 0; r < q; ++r) d += row[r] * m2x[r];
        d += P->sq[pos];
        d += xx;
        if (d < 0.0) d = 0.0;
        hd[n] = d; hp[n] = pos; heap_sift_up(hd, hp, n); ++n;
    }
    double worst = hd[0];
    if (q == 3) { /* the paper's dimension, unrolled (same sums in the same order) */
        const double a0 = m2x[0], a1 = m2x[1], a2 = m2x[2];
        for (; pos < end; ++pos) {
            const double *row = P->rows + pos * W;
            double d = 0.0;
            d += row[0] * a0;
            d += row[1] * a1;
            d += row[2] * a2;
            heap_offer(hd, hp, N, d + P->sq[pos] + xx, pos, &worst);
        }
    } else {
        for (; pos < end; ++pos) {
            const double *row = P->rows + pos * W;
            double d = 0.0;
            for (int r = 0; r < q; ++r) d += row[r] * m2x[r];
            heap_offer(hd, hp, N, d + P->sq[pos] + xx, pos, &worst);
        }
    }
    for (int j = 0; j < N; ++j) P->tracked[j] = hp[j];
}

/* d(j+2) of the library row at position t (row x(j), d(j+1)), as AttractorPredictor.two_step_targets: the
 * target of the next row, which is x(j+1); for the newest row the history value of age theiler - 1 (>= 0: the
 * kernel is built with theiler >= 1 when two) */
static double two_step_target(const Pred *P, long t) {
    if (t + 1 < P->s.end) return P->rows[(t + 1) * P->W + P->q];
    return P->hist[P->s.i + P->theiler - 1];
}

/* the neighbours of x in P->tracked: an exact search (returns 1) or the time-successors of the last ones (0) */
static int select_neighbours(Pred *P, const double *x, int reseed) {
    P->s.countdown -= 1;
    if (P->exact || reseed || !P->s.has_tracked || P->s.countdown <= 0) {
        exact_select(P, x);
        P->s.has_tracked = 1;
        P->s.countdown = P->reseed_every;
        return 1;
    }
    for (int j = 0; j < P->N; ++j) P->tracked[j] += 1;
    return 0;
}

/* the tracked rows relative to the first one (D, with P->two the two-step targets as column W), f->r0, and their
 * column sums f->m and products f->S */
static void fit_moments(Pred *P, Fit *f) {
    const int W = P->W, N = P->N, WD = P->W + P->two;
    const double *first = P->rows + P->tracked[0] * W;
    for (int c = 0; c < W; ++c) f->r0[c] = first[c];
    if (P->two) f->r0[W] = two_step_target(P, P->tracked[0]);
    double *D = P->D;
    for (int j = 0; j < N; ++j) {
        const double *row = P->rows + P->tracked[j] * W;
        for (int c = 0; c < W; ++c) D[j * WD + c] = row[c] - f->r0[c];
        if (P->two) D[j * WD + W] = two_step_target(P, P->tracked[j]) - f->r0[W];
    }
    for (int a = 0; a < WD; ++a) {
        double sm = 0.0;
        for (int j = 0; j < N; ++j) sm += D[j * WD + a];
        f->m[a] = sm;
        for (int b = a; b < WD; ++b) {
            double s = 0.0;
            for (int j = 0; j < N; ++j) s += D[j * WD + a] * D[j * WD + b];
            f->S[a][b] = f->S[b][a] = s;
        }
    }
}

/* AttractorPredictor.find_neighbours; with P->two, D and the fit carry the two-step targets as column W */
static void neighbours(Pred *P, const double *x, int reseed, Fit *f) {
    const int q = P->q, N = P->N;
    int fresh = select_neighbours(P, x, reseed);
    fit_moments(P, f);
    double radius2 = 0.0;
    for (int r = 0; r < q; ++r) {
        double e = f->r0[r] - x[r];
        radius2 += f->S[r][r] / N + 2.0 * e * f->m[r] / N + e * e;
    }
    if (fresh) {
        P->s.radius2 = radius2;
    } else if (radius2 > 4.0 * P->s.radius2) {
        neighbours(P, x, 1, f);
        return;
    }
    f->radius2 = radius2;
}

/* one Jacobi rotation orthogonalising columns p and k of A (M x n), accumulated in V; 0 when they already are */
static int jacobi_rotate(double *A, double *V, int M, int n, int p, int k) {
    double alpha = 0.0, beta = 0.0, gamma = 0.0;
    for (int i = 0; i < M; ++i) {
        double ap = A[i * n + p], ak = A[i * n + k];
        alpha += ap * ap; beta += ak * ak; gamma += ap * ak;
    }
    if (gamma == 0.0 || fabs(gamma) <= 1e-15 * sqrt(alpha * beta)) return 0;
    double zeta = (beta - alpha) / (2.0 * gamma);
    double t = (zeta >= 0.0 ? 1.0 : -1.0) / (fabs(zeta) + sqrt(1.0 + zeta * zeta));
    double c = 1.0 / sqrt(1.0 + t * t), s = c * t;
    for (int i = 0; i < M; ++i) {
        double ap = A[i * n + p], ak = A[i * n + k];
        A[i * n + p] = c * ap - s * ak;
        A[i * n + k] = s * ap + c * ak;
    }
    for (int i = 0; i < n; ++i) {
        double vp = V[i * n + p], vk = V[i * n + k];
        V[i * n + p] = c * vp - s * vk;
        V[i * n + k] = s * vp + c * vk;
    }
    return 1;
}

static void jacobi_solve(const double *A, const double *V, int M, int n, const double *y, double *out);

/* min-norm least squares of the M x n row-major A (destroyed) against y, by one-sided Jacobi SVD; singular
 * values at or below eps * max(M, n) * s_max count as zero (numpy.linalg.lstsq's default rcond) */
static void jacobi_lstsq(double *A, int M, int n, const double *y, double *out) {
    double V[KMAX_Q * KMAX_Q];
    for (int i = 0; i < n * n; ++i) V[i] = 0.0;
    for (int i = 0; i < n; ++i) V[i * n + i] = 1.0;
    for (int sweep = 0; sweep < 80; ++sweep) {
        int rotated = 0;
        for (int p = 0; p < n - 1; ++p)
            for (int k = p + 1; k < n; ++k) rotated |= jacobi_rotate(A, V, M, n, p, k);
        if (!rotated) break;
    }
    jacobi_solve(A, V, M, n, y, out);
}

/* the min-norm solution from the orthogonalised columns of A (M x n) and the rotations V */
static void jacobi_solve(const double *A, const double *V, int M, int n, const double *y, double *out) {
    double sv[KMAX_Q], smax = 0.0;
    for (int j = 0; j < n; ++j) {
        double s2 = 0.0;
        for (int i = 0; i < M; ++i) s2 += A[i * n + j] * A[i * n + j];
        sv[j] = sqrt(s2);
        if (sv[j] > smax) smax = sv[j];
    }
    double cut = 2.220446049250313e-16 * (M > n ? M : n) * smax;
    for (int r = 0; r < n; ++r) out[r] = 0.0;
    for (int j = 0; j < n; ++j) {
        if (!(sv[j] > cut)) continue;
        double uy = 0.0;
        for (int i = 0; i < M; ++i) uy += A[i * n + j] * y[i];
        double w = uy / (sv[j] * sv[j]);
        for (int r = 0; r < n; ++r) out[r] += V[r * n + j] * w;
    }
}

/* AttractorPredictor.coefficients (solver lstsq) on the rows D - c, for target column col (q: d(j+1); q + 1: d(j+2)) */
static void solve_lstsq(Pred *P, const double *c, double *a, int col) {
    const int q = P->q, WD = P->W + P->two, N = P->N;
    double *A = P->Aw, *y = P->yw;
    double lam = 0.0;
    for (int j = 0; j < N; ++j) {
        for (int r = 0; r < q; ++r) {
            double z = P->D[j * WD + r] - c[r];
            A[j * q + r] = z;
            lam += z * z;
        }
        y[j] = P->D[j * WD + col] - c[col];
    }
    lam *= P->ridge;
    int M = N;
    if (lam > 0.0) {
        double s = sqrt(lam);
        for (int r = 0; r < q; ++r) {
            for (int k = 0; k < q; ++k) A[(N + r) * q + k] = r == k ? s : 0.0;
            y[N + r] = r == 0 ? s * P->prior : 0.0;
        }
        M = N + q;
    }
    jacobi_lstsq(A, M, q, y, a);
}

/* the closed forms of solve_shifted for q = 1 and 2 */
static int solve_shifted_12(double S[KMAX_F][KMAX_F], int q, double lam, double prior, double *out, int col) {
    if (q == 1) {
        double g = S[0][0] + lam;
        if (g <= 1e-300) return -1;
        out[0] = (S[0][col] + lam * prior) / g;
        return 0;
    }
    double a00 = S[0][0] + lam, a01 = S[0][1], a11 = S[1][1] + lam;
    double b0 = S[0][col] + lam * prior, b1 = S[1][col];
    double det = a00 * a11 - a01 * a01;
    if (det <= 1e-14 * a00 * a11 || det <= 1e-300) return -1;
    out[0] = (a11 * b0 - a01 * b1) / det;
    out[1] = (a00 * b1 - a01 * b0) / det;
    return 0;
}

/* the closed form of solve_shifted for q = 3 */
static int solve_shifted_3(double S[KMAX_F][KMAX_F], double lam, double prior, double *out, int col) {
    double a00 = S[0][0] + lam, a01 = S[0][1], a02 = S[0][2];
    double a11 = S[1][1] + lam, a12 = S[1][2], a22 = S[2][2] + lam;
    double b0 = S[0][col] + lam * prior, b1 = S[1][col], b2 = S[2][col];
    double c00 = a11 * a22 - a12 * a12;
    double c01 = a02 * a12 - a01 * a22;
    double c02 = a01 * a12 - a02 * a11;
    double det = a00 * c00 + a01 * c01 + a02 * c02;
    if (det <= 1e-14 * a00 * a11 * a22 || det <= 1e-300) return -1;
    double c11 = a00 * a22 - a02 * a02;
    double c12 = a01 * a02 - a00 * a12;
    double c22 = a00 * a11 - a01 * a01;
    out[0] = (c00 * b0 + c01 * b1 + c02 * b2) / det;
    out[1] = (c01 * b0 + c11 * b1 + c12 * b2) / det;
    out[2] = (c02 * b0 + c12 * b1 + c22 * b2) / det;
    return 0;
}

/* the lower Cholesky factor of the q x q matrix in L, in place (its lower triangle); -1 when not positive definite */
static int cholesky(double L[KMAX_Q][KMAX_Q], int q) {
    for (int j = 0; j < q; ++j) {
        double d = L[j][j];
        for (int k = 0; k < j; ++k) d -= L[j][k] * L[j][k];
        if (!(d > 0.0)) return -1;
        L[j][j] = sqrt(d);
        for (int i = j + 1; i < q; ++i) {
            double v = L[i][j];
            for (int k = 0; k < j; ++k) v -= L[i][k] * L[j][k];
            L[i][j] = v / L[j][j];
        }
    }
    return 0;
}

/* L L^T out = b for the lower factor L (forward, then back substitution) */
static void cholesky_solve(double L[KMAX_Q][KMAX_Q], int q, const double *b, double *out) {
    double z[KMAX_Q];
    for (int i = 0; i < q; ++i) {
        double v = b[i];
        for (int k = 0; k < i; ++k) v -= L[i][k] * z[k];
        z[i] = v / L[i][i];
    }
    for (int i = q - 1; i >= 0; --i) {
        double v = z[i];
        for (int k = i + 1; k < q; ++k) v -= L[k][i] * out[k];
        out[i] = v / L[i][i];
    }
}

/* solve_shifted for q > 3: Cholesky with the conditioning bound of predictors._COND_LIMIT */
static int solve_shifted_chol(double S[KMAX_F][KMAX_F], int q, double lam, double prior, double *out, int col) {
    if (q < 4 || q > KMAX_Q) return -1; /* not reached (q = 1..3 closed forms, q <= KMAX_Q checked) */
    double L[KMAX_Q][KMAX_Q], b[KMAX_Q];
    for (int r = 0; r < q; ++r) {
        for (int s = 0; s < q; ++s) {
            double g = S[r][s] + (r == s ? lam : 0.0);
            if (!isfinite(g)) return -1;
            L[r][s] = g;
        }
        b[r] = S[r][col] + (r == 0 ? lam * prior : 0.0);
    }
    if (cholesky(L, q) != 0) return -1;
    double lo = L[0][0], hi = L[0][0];
    for (int j = 1; j < q; ++j) {
        if (L[j][j] < lo) lo = L[j][j];
        if (L[j][j] > hi) hi = L[j][j];
    }
    if (!(lo > 0.0) || (hi / lo) * (hi / lo) > 1e10) return -1;
    cholesky_solve(L, q, b, out);
    return 0;
}

/* _solve_shifted: (G + lam I) a = r + lam prior e1, r = S[:q][col]; 0 on success, -1 when singular/ill-conditioned */
static int solve_shifted(double S[KMAX_F][KMAX_F], int q, double lam, double prior, double *out, int col) {
    if (q <= 2) return solve_shifted_12(S, q, lam, prior, out, col);
    if (q == 3) return solve_shifted_3(S, lam, prior, out, col);
    return solve_shifted_chol(S, q, lam, prior, out, col);
}

/* the fit coefficients of target column col (AttractorPredictor.coefficients) */
static void coefficients(Pred *P, Fit *f, const double *c, int col, double *a) {
    const int q = P->q;
    if (P->lstsq) {
        solve_lstsq(P, c, a, col);
    } else {
        double lam = 0.0;
        for (int r = 0; r < q; ++r) lam += f->S[r][r];
        lam = P->ridge * lam;
        if (solve_shifted(f->S, q, lam, P->prior, a, col) != 0) solve_lstsq(P, c, a, col);
    }
}

/* eq. 4 as printed: the expansion point c is the neighbour nearest x, f->S the scatter about it */
static void nearest_expansion(Pred *P, Fit *f, const double *x, double *c) {
    const int q = P->q, N = P->N, WD = P->W + P->two;
    {
        /* the nearest neighbour by the distance of the search, the older row first among equal ones (the tie rule,
         * AttractorPredictor.local_fit) */
        int jn = 0;
        double best = 0.0;
        for (int j = 0; j < N; ++j) {
            const double *row = P->rows + P->tracked[j] * P->W;
            double d = 0.0;
            for (int r = 0; r < q; ++r) {
                double e = row[r] - x[r];
                d += e * e;
            }
            if (j == 0 || d < best || (d == best && P->tracked[j] < P->tracked[jn])) { best = d; jn = j; }
        }
        for (int s = 0; s < WD; ++s) c[s] = P->D[jn * WD + s];
        for (int a = 0; a < WD; ++a)
            for (int b = a; b < WD; ++b) {
                double s = 0.0;
                for (int j = 0; j < N; ++j) s += (P->D[j * WD + a] - c[a]) * (P->D[j * WD + b] - c[b]);
                f->S[a][b] = f->S[b][a] = s;
            }
    }
}

/* the default expansion: c the neighbours' centroid, f->S their centred scatter */
static void centroid_expansion(Pred *P, Fit *f, double *c) {
    const int N = P->N, WD = P->W + P->two;
    for (int r = 0; r < WD; ++r) c[r] = f->m[r] / N;
    for (int r = 0; r < WD; ++r) {
        double cr = c[r] * N;
        for (int s = 0; s < WD; ++s) f->S[r][s] -= cr * c[s];
    }
}

/* AttractorPredictor.local_fit: the prediction of d(k+1); with P->two also that of d(k+2) in *d2 */
static double predict(Pred *P, Fit *f, const double *x, double *d2) {
    const int q = P->q;
    double c[KMAX_F];
    if (P->nearest) nearest_expansion(P, f, x, c);
    else centroid_expansion(P, f, c);
    double u[KMAX_Q];
    for (int r = 0; r < q; ++r) u[r] = x[r] - f->r0[r] - c[r];
    double base = f->r0[q] + c[q];
    double a[KMAX_Q];
    coefficients(P, f, c, q, a);
    for (int r = 0; r < q; ++r) base += a[r] * u[r];
    if (P->two) {
        double b2 = f->r0[q + 1] + c[q + 1];
        coefficients(P, f, c, q + 1, a);
        for (int r = 0; r < q; ++r) b2 += a[r] * u[r];
        *d2 = b2;
    }
    return base;
}

/* the attractor predictor's record of d(k) = v: the history ring, the running mean and m2, and the library row
 * whose successor is now known; returns the samples seen */
static long attractor_record(Pred *P, double v) {
    const long H = P->H;
    long i = P->s.i - 1;
    if (i < 0) i = H - 1;
    P->s.i = i;
    double *hist = P->hist;
    hist[i] = hist[i + H] = v;
    long n = P->s.seen = P->s.seen + 1;
    double delta = v - P->s.mean;
    P->s.mean += delta / (double)n;
    P->s.m2 += delta * (v - P->s.mean);
    const int q = P->q;
    if (n >= H) {
        long j = i + 1 + P->theiler;
        double row[KMAX_W];
        for (int r = 0; r < q; ++r) row[r] = hist[j + (long)r * P->lag];
        row[q] = hist[j - 1];
        if (lib_append(P, row) && P->s.has_tracked)
            for (int t = 0; t < P->N; ++t) P->tracked[t] -= P->cap;
    }
    return n;
}

/* AttractorPredictor.step after the record: the fallback v until the library holds min_library rows or when the
 * gate trips, else the local fit's prediction (and with P->two the two-step one in *d2) */
static double attractor_update(Pred *P, double v, double *d2) {
    const long n = attractor_record(P, v);
    const int q = P->q;
    const double *hist = P->hist;
    const long i = P->s.i;
    if (P->s.count < P->min_library) {
        P->s.ready = 0;
        return v;
    }
    P->s.ready = 1;
    double x[KMAX_Q];
    for (int r = 0; r < q; ++r) x[r] = hist[i + (long)r * P->lag];
    Fit f;
    neighbours(P, x, 0, &f);
    if (P->gate2 > 0.0) {
        double limit = P->gate2 * (P->s.m2 / (double)n);
        if (f.radius2 > limit && !P->exact) neighbours(P, x, 1, &f);
        if (f.radius2 > limit) {
            P->s.gated = 1;
            return v;
        }
    }
    P->s.gated = 0;
    return predict(P, &f, x, d2);
}

/* the predictors' update(value): d(k) in, prediction of d(k+1) out; with d2 (update2, output_delay = 1) also
 * the prediction of d(k+2) in *d2: none 0, estimate d(k), linear 3 d(k) - 2 d(k-1), attractor the two-step fit
 * (P->two), the fallbacks d(k) */
static double pred_update(Pred *P, double v, double *d2) {
    double two_unused;
    if (d2 == NULL) d2 = &two_unused;
    switch (P->kind) {
    case K_NONE: *d2 = 0.0; return 0.0;
    case K_ESTIMATE: *d2 = v; return v;
    case K_LINEAR: {
        double last = P->s.last;
        int had = P->s.has_last;
        P->s.last = v;
        P->s.has_last = 1;
        *d2 = had ? 3.0 * v - 2.0 * last : v;
        return had ? 2.0 * v - last : v;
    }
    default: break;
    }
    *d2 = v; /* the fallbacks of attractor_update */
    return attractor_update(P, v, d2);
}

/* EvidenceBlend._weigh: the averages and the weight from the estimate v = d(k) */
static void blend_weigh(BlendRun *b, double alpha, double v) {
    if (b->started) {
        double e = v - b->d_prev;
        double s = b->s_prev;
        b->C += alpha * (e * s - b->C);
        b->V += alpha * (s * s - b->V);
        double w = b->V > 0.0 ? b->C / b->V : 0.0;
        b->w = w > 1.0 ? 1.0 : (w > 0.0 ? w : 0.0);
    }
    b->started = 1;
    b->d_prev = v;
}

/* EvidenceBlend.feed (d2 NULL) and feed2: the fed-back value for estimate v and prediction p1 (and p2 in *d2) */
static double blend_feed(BlendRun *b, double alpha, double v, double p1, double *d2) {
    blend_weigh(b, alpha, v);
    double r = p1 - v;
    double s = 0.5 * (r + b->r_prev);
    b->r_prev = r;
    b->s_prev = s;
    double d1 = v + b->w * s;
    if (d2 != NULL) {
        double r2 = *d2 - v;
        double s2 = 0.5 * (r2 + b->r2_prev);
        b->r2_prev = r2;
        *d2 = v + b->w * s2;
    }
    return d1;
}

/* the value fed back: the predictor's, through the evidence blend when the axis has one */
static double pred_feedback(Pred *P, double v, double *d2) {
    double p = pred_update(P, v, d2);
    if (P->blend_alpha > 0.0) p = blend_feed(&P->s.blend, P->blend_alpha, v, p, d2);
    return p;
}

void adob_reset(AdobKernel *K) {
    memset(&K->s, 0, sizeof K->s);
    memset(&K->dl, 0, sizeof K->dl);
    memset(&K->ang, 0, sizeof K->ang);
    memset(&K->au, 0, sizeof K->au);
    K->au.switch_k = -1;
    for (int ax = 0; ax < 2; ++ax)
        if (K->actuated[ax]) pred_reset(&K->pred[ax]);
}

/* SineReference.at */
static void sine_at(double amp, double freq, double ramp, double t, double out[3]) {
    double w = 2.0 * M_PI * freq;
    double sn = sin(w * t), cs = cos(w * t);
    double r, dr, ddr;
    if (ramp > 0.0 && t < ramp) {
        double T = ramp;
        double s = (t > 0.0 ? t : 0.0) / T;
        r = 3 * s * s - 2 * pow(s, 3.0);
        dr = (6 * s - 6 * s * s) / T;
        ddr = (6 - 12 * s) / (T * T);
    } else {
        r = 1.0; dr = 0.0; ddr = 0.0;
    }
    double A = amp;
    out[0] = A * r * sn;
    out[1] = A * (dr * sn + r * w * cs);
    out[2] = A * (ddr * sn + 2 * dr * w * cs - r * w * w * sn);
}

/* control_law.pd_torque */
static double pd_torque(double Jn, const double ref[3], double theta, double omega, double kp, double kd,
                        double d_fb, double tmax) {
    double a_ref = ref[2] + kp * (ref[0] - theta) + kd * (ref[1] - omega);
    double u = Jn * a_ref + d_fb;
    if (u > tmax) return tmax;
    if (u < -tmax) return -tmax;
    return u;
}

/* Controller._delayed_torque: u(k) of actuated axis ax with output_delay = 1, d2 in *d_fb. d1 and d2 from the
 * predictor; the state at t_k+1 predicted under the torque in flight u(k-1) and d1 with the nominal model; the PD
 * law on it and on the reference at t_k+1 (ref: the reference at t_k). */
static double delayed_torque(AdobKernel *K, int ax, double d_hat, double raw, const double ref[3], double Jn,
                             double theta, double omega, double *d_fb) {
    const double Ts = K->Ts;
    double u_fl = K->dl.u_pend[ax], Jn_fl = K->dl.Jn_pend[ax];
    double d2;
    double d1 = pred_feedback(&K->pred[ax], d_hat, &d2);
    if (K->pred[ax].kind == K_ESTIMATE && !K->rate_angle) d1 = raw; /* the freshest persistence forecast */
    double acc = (u_fl - d1) / Jn_fl;
    double dv = Ts * acc;
    double omega_p = omega + dv;
    double theta_p = theta + Ts * (omega + 0.5 * dv);
    double ref_p[3];
    if (K->ref_internal) {
        sine_at(K->ref_amp[ax], K->ref_freq[ax], K->ref_ramp, (double)(K->s.k + 1) * Ts, ref_p);
    } else {
        ref_p[0] = ref[0] + Ts * ref[1];
        ref_p[1] = ref[1];
        ref_p[2] = 0.0;
    }
    *d_fb = d2;
    return pd_torque(Jn, ref_p, theta_p, omega_p, K->kp[ax], K->kd[ax], d2, K->tmax[ax]);
}

/* ---------------------------------------------------------------------------------------------------------- */
/* output_delay = auto: dobcore.delay_detector, the same arithmetic in the same order (bit for bit)              */
/* ---------------------------------------------------------------------------------------------------------- */

#define DETECT_FORGET 0.98 /* delay_detector.FORGET */
#define DETECT_RATIO 20.0  /* delay_detector.RATIO */
#define DETECT_WARMUP 5    /* delay_detector.WARMUP */
#define DETECT_SATURATED 0.5 /* delay_detector.SATURATED */

/* AxisEvidence.observe: omega(k) in, before u(k) is known */
static void evidence_observe(Evidence *e, double omega) {
    if (e->seen >= 2) {
        double y = (omega - e->w1) - (e->w1 - e->w2);
        double x0 = e->u1 - e->u2;
        double x1 = e->u2 - e->u3;
        const double f = DETECT_FORGET;
        e->sxx0 = f * e->sxx0 + x0 * x0;
        e->sxx1 = f * e->sxx1 + x1 * x1;
        e->sx0y = f * e->sx0y + x0 * y;
        e->sx1y = f * e->sx1y + x1 * y;
        e->syy = f * e->syy + y * y;
        e->n += 1;
    }
    e->seen += 1;
    e->w2 = e->w1;
    e->w1 = omega;
}

/* AxisEvidence.residuals */
static void evidence_residuals(const Evidence *e, double *r0, double *r1) {
    *r0 = e->sxx0 > 0.0 ? e->syy - e->sx0y * e->sx0y / e->sxx0 : e->syy;
    *r1 = e->sxx1 > 0.0 ? e->syy - e->sx1y * e->sx1y / e->sxx1 : e->syy;
}

static void detect_switch(AutoRun *a, long long k, int delay, double ratio, int saturated) {
    a->delay = delay;
    a->switched = 1;
    a->switch_k = k;
    a->switch_ratio = ratio;
    a->switch_saturated = saturated;
    if (saturated) a->saturation = 0.0;
}

/* the decision on the summed residual energies r0, r1 at sample k (DelayDetector.observe's tail) */
static void detect_decide(AutoRun *a, long long k, double r0, double r1) {
    if (a->delay == 0 && r0 > DETECT_RATIO * r1)
        detect_switch(a, k, 1, r1 > 0.0 ? r0 / r1 : INFINITY, 0);
    else if (a->delay == 1 && r1 > DETECT_RATIO * r0)
        detect_switch(a, k, 0, r0 > 0.0 ? r1 / r0 : INFINITY, 0);
    else if (a->delay == 1 && a->saturation > DETECT_SATURATED && !(r0 > DETECT_RATIO * r1))
        detect_switch(a, k, 0, r0 > 0.0 ? r1 / r0 : INFINITY, 1);
}

/* DelayDetector.observe: the rates omega(k) of both axes; returns the delay to compensate in this sample */
static int detect_observe(AdobKernel *K, const double *omega) {
    AutoRun *a = &K->au;
    double r0 = 0.0, r1 = 0.0;
    int first = -1;
    for (int ax = 0; ax < 2; ++ax) {
        if (!K->actuated[ax]) continue;
        if (first < 0) first = ax;
        double a0, a1;
        evidence_observe(&a->ev[ax], omega[ax]);
        evidence_residuals(&a->ev[ax], &a0, &a1);
        r0 += a0;
        r1 += a1;
    }
    a->switched = 0;
    if (first >= 0 && a->ev[first].n >= DETECT_WARMUP) detect_decide(a, K->s.k, r0, r1);
    return (int)a->delay;
}

/* DelayDetector.output: the torques u(k), and whether one is at its limit */
static void detect_output(AdobKernel *K, const double *u) {
    int saturated = 0;
    for (int ax = 0; ax < 2; ++ax) {
        if (!K->actuated[ax]) continue;
        Evidence *e = &K->au.ev[ax];
        e->u3 = e->u2;
        e->u2 = e->u1;
        e->u1 = u[ax];
        if (fabs(u[ax]) >= K->tmax[ax]) saturated = 1;
    }
    K->au.saturation = DETECT_FORGET * K->au.saturation + (1.0 - DETECT_FORGET) * (saturated ? 1.0 : 0.0);
}

/* ---------------------------------------------------------------------------------------------------------- */

/* DisturbanceObserver.update; its raw estimate in *raw (0 at the first update) */
static double obs_update(const AdobKernel *K, Obs *o, double omega, double *raw) {
    *raw = 0.0;
    if (o->started) {
        *raw = o->u_prev - o->Jn_prev * (omega - o->omega_prev) / K->Ts;
        o->d_hat = K->pole * o->d_hat + K->gain * *raw;
    }
    o->started = 1;
    o->omega_prev = omega;
    return o->d_hat;
}

/* AngleObserver.update_angle (rate_source = angle): d_hat(k) from the second difference of the angle, paired with
 * the torques of the last two intervals (rate_angle = 2, angle_lead: moved forward by half a sample); the rate at
 * t_k for the PD law in *omega_hat */
static double obs_angle_update(AdobKernel *K, int ax, Obs *o, double theta, double *omega_hat) {
    AngleRun *a = &K->ang;
    const double Ts = K->Ts;
    const int64_t n = a->n[ax];
    double w = n >= 1 ? (theta - a->theta_prev[ax]) / Ts : 0.0;
    if (n >= 2) {
        double i1 = 1.0 / o->Jn_prev, i2 = 1.0 / a->Jn_prev2[ax];
        double e = (o->u_prev * i1 + a->u_prev2[ax] * i2 - 2.0 * (w - a->w_prev[ax]) / Ts) / (i1 + i2);
        double raw = K->rate_angle == 2 && n >= 3 ? 1.5 * e - 0.5 * a->e_prev[ax] : e; /* angle_lead: forward */
        o->d_hat = K->pole * o->d_hat + K->gain * raw;
        a->e_prev[ax] = e;
    }
    *omega_hat = n >= 1 ? w + 0.5 * Ts * (o->u_prev - o->d_hat) / o->Jn_prev : 0.0;
    a->theta_prev[ax] = theta;
    a->w_prev[ax] = w;
    a->n[ax] = n < 3 ? n + 1 : 3;
    o->started = 1;
    return o->d_hat;
}

/* DisturbanceObserver.applied / AngleObserver.applied: the torque over the coming interval and its inertia */
static void obs_applied(AdobKernel *K, int ax, Obs *o, double u, double Jn) {
    if (K->rate_angle) {
        K->ang.u_prev2[ax] = o->u_prev;
        K->ang.Jn_prev2[ax] = o->Jn_prev;
    }
    o->u_prev = u;
    o->Jn_prev = Jn;
}

/* Controller._estimate: d_hat(k) of the delay in use (with auto both hypotheses' observers run), its raw estimate
 * in *raw */
static double kernel_estimate(AdobKernel *K, int ax, const double *in, int delayed, double *raw, double *omega) {
    *omega = in[2 + ax];
    *raw = 0.0;
    double d_hat = K->rate_angle ? obs_angle_update(K, ax, &K->s.obs[ax], in[ax], omega)
                                 : obs_update(K, &K->s.obs[ax], *omega, raw);
    if (K->delay < 0) { /* auto reads the measured rate (rate_angle = 0: check_config) */
        double late_raw;
        double late = obs_update(K, &K->au.late[ax], *omega, &late_raw);
        if (delayed) {
            *raw = late_raw;
            return late;
        }
    }
    return d_hat;
}

/* Controller._applied: the torque over [t_k, t_k+1) to each observer: u(k) with 0, u(k-1) through the delay line
 * with 1, each hypothesis's own with auto */
static void kernel_applied(AdobKernel *K, int ax, double u, double Jn) {
    Obs *o = &K->s.obs[ax];
    if (K->delay == 0) {
        obs_applied(K, ax, o, u, Jn);
        return;
    }
    if (K->delay < 0) {
        obs_applied(K, ax, o, u, Jn);
        o = &K->au.late[ax];
        o->u_prev = K->dl.u_pend[ax];
        o->Jn_prev = K->dl.Jn_pend[ax];
    } else {
        obs_applied(K, ax, o, K->dl.u_pend[ax], K->dl.Jn_pend[ax]);
    }
    K->dl.u_pend[ax] = u;
    K->dl.Jn_pend[ax] = Jn;
}

/* Controller._reference: the internal sine at t, or the input reference rin with its rate */
static void kernel_reference(AdobKernel *K, int ax, double t, double rin, double ref[3]) {
    if (K->ref_internal) {
        sine_at(K->ref_amp[ax], K->ref_freq[ax], K->ref_ramp, t, ref);
        return;
    }
    ref[0] = rin;
    ref[1] = K->s.ref_prev_set[ax] ? (rin - K->s.ref_prev[ax]) / K->Ts : 0.0;
    ref[2] = 0.0;
    K->s.ref_prev[ax] = rin;
    K->s.ref_prev_set[ax] = 1;
}

/* Controller.sample on finite inputs: in = theta1, theta2, omega1, omega2, ref1_in, ref2_in; out = tau1, tau2,
 * d_est1, d_est2, d_fb1, d_fb2, ref1, ref2, predictor_ready. */
static void kernel_step(AdobKernel *K, const double *in, double *out) {
    double t = (double)K->s.k * K->Ts;
    double c2 = cos(in[1]);
    const int autod = K->delay < 0;
    const int delayed = (autod ? detect_observe(K, in + 2) : K->delay) == 1;
    const int line = autod || delayed; /* the one-sample line (u(k-1), Jn(k-1)) is kept */
    for (int ax = 0; ax < 2; ++ax) {
        double raw, omega;
        double d_hat = kernel_estimate(K, ax, in, delayed, &raw, &omega);
        double ref[3];
        kernel_reference(K, ax, t, in[4 + ax], ref);
        double Jn = K->Jn_a[ax] + K->Jn_b[ax] * c2;
        double u = 0.0, d_fb = 0.0;
        if (line && K->s.k == 0) { /* over [t_0, t_1) the plant holds the initial output 0 */
            K->dl.u_pend[ax] = 0.0;
            K->dl.Jn_pend[ax] = Jn;
        }
        if (K->actuated[ax]) {
            if (delayed) {
                u = delayed_torque(K, ax, d_hat, raw, ref, Jn, in[ax], omega, &d_fb);
            } else {
                d_fb = pred_feedback(&K->pred[ax], d_hat, NULL);
                u = pd_torque(Jn, ref, in[ax], omega, K->kp[ax], K->kd[ax], d_fb, K->tmax[ax]);
            }
        }
        kernel_applied(K, ax, u, Jn);
        out[ax] = u;
        out[2 + ax] = d_hat;
        out[4 + ax] = d_fb;
        out[6 + ax] = ref[0];
    }
    if (autod) detect_output(K, out);
    K->s.k += 1;
    int ready = 1;
    for (int ax = 0; ax < 2; ++ax)
        if (K->actuated[ax] && K->pred[ax].kind == K_ATTRACTOR && !K->pred[ax].s.ready) ready = 0;
    out[8] = ready ? 1.0 : 0.0;
}

/* Everything one sample changes in a predictor, saved before it so that a sample whose output is not finite can
 * be undone: the running numbers, the history slot it writes (and its mirror), the library position it writes
 * (the one after the end, or position cap when the append compacts) and the tracked neighbours (kept in
 * P->tracked_undo). A compaction is undone by the running numbers alone (start and end move back up by cap):
 * it moved the upper half of the storage down without changing the upper half, apart from the position the
 * new row went to, which is restored. Only the lower half, below start and never read, keeps the moved copy. */
typedef struct {
    PredRun s;
    long hist_slot, row_pos;
    double hist_old[2], row_old[KMAX_W], sq_old;
} PredUndo;

typedef struct {
    CtrlRun s;
    DelayRun dl;
    AutoRun au;
    AngleRun ang;
    PredUndo pred[2];
} KernelUndo;

static void pred_save(Pred *P, PredUndo *u) {
    memcpy(&u->s, &P->s, sizeof u->s);
    if (P->kind != K_ATTRACTOR) return;
    const long H = P->H, W = P->W;
    u->hist_slot = P->s.i > 0 ? P->s.i - 1 : H - 1; /* where pred_update writes d(k) */
    u->hist_old[0] = P->hist[u->hist_slot];
    u->hist_old[1] = P->hist[u->hist_slot + H];
    u->row_pos = P->s.end == 2 * P->cap ? P->cap : P->s.end; /* where lib_append writes the row */
    memcpy(u->row_old, P->rows + u->row_pos * W, sizeof(double) * (size_t)W);
    u->sq_old = P->sq[u->row_pos];
    memcpy(P->tracked_undo, P->tracked, sizeof(long) * (size_t)P->N);
}

static void pred_undo(Pred *P, const PredUndo *u) {
    memcpy(&P->s, &u->s, sizeof P->s);
    if (P->kind != K_ATTRACTOR) return;
    P->hist[u->hist_slot] = u->hist_old[0];
    P->hist[u->hist_slot + P->H] = u->hist_old[1];
    memcpy(P->rows + u->row_pos * P->W, u->row_old, sizeof(double) * (size_t)P->W);
    P->sq[u->row_pos] = u->sq_old;
    memcpy(P->tracked, P->tracked_undo, sizeof(long) * (size_t)P->N);
}

static void kernel_save(AdobKernel *K, KernelUndo *u) {
    memcpy(&u->s, &K->s, sizeof u->s);
    memcpy(&u->dl, &K->dl, sizeof u->dl);
    memcpy(&u->au, &K->au, sizeof u->au);
    memcpy(&u->ang, &K->ang, sizeof u->ang);
    for (int ax = 0; ax < 2; ++ax)
        if (K->actuated[ax]) pred_save(&K->pred[ax], &u->pred[ax]);
}

static void kernel_undo(AdobKernel *K, const KernelUndo *u) {
    memcpy(&K->s, &u->s, sizeof K->s);
    memcpy(&K->dl, &u->dl, sizeof K->dl);
    memcpy(&K->au, &u->au, sizeof K->au);
    memcpy(&K->ang, &u->ang, sizeof K->ang);
    for (int ax = 0; ax < 2; ++ax)
        if (K->actuated[ax]) pred_undo(&K->pred[ax], &u->pred[ax]);
}

/* One sample: 0 with the 9 outputs in out; or -(i + 1) for a non-finite input i (nothing changed), or
 * -(N_IN + j + 1) when output j (0..7) came out non-finite (the sample undone, out not written). Every value
 * the observer, the references and the predictors' history and library keep is an input or an output of a
 * successful sample (Jn_prev: finite by the check in adob_init), so they only ever hold finite values (what
 * adob_state_read insists on). */
int adob_sample(AdobKernel *K, const double *in, double *out) {
    for (int i = 0; i < N_IN; ++i)
        if (!isfinite(in[i])) return -(i + 1);
    KernelUndo undo;
    double res[N_OUT];
    kernel_save(K, &undo);
    kernel_step(K, in, res);
    for (int j = 0; j < N_OUT - 1; ++j) { /* predictor_ready is 0 or 1 */
        if (!isfinite(res[j])) {
            kernel_undo(K, &undo);
            return -(N_IN + j + 1);
        }
    }
    memcpy(out, res, sizeof res);
    return 0;
}

/* ---------------------------------------------------------------------------------------------------------- */
/* the state image                                                                                              */
/* ---------------------------------------------------------------------------------------------------------- */

/* Layout (format version 4, STATE_MAGIC): a sequence of 8-byte little-endian fields, int64 (two's complement) or
 * IEEE-754 float64, the same on every platform and compiler; no struct is copied as it is, each field is written
 * and read on its own (img_put_i64 / img_put_f64, img_get_i64 / img_get_f64). In order:
 *   header      magic (u64), ctrl_size, pred_size, kind, q, N, cap (library_size), H (history length)   64 bytes
 *   controller  CTRL_FIELDS                                                                             120 bytes
 *   delay line  DELAY_FIELDS, with output_delay = 1 and auto                                             32 bytes
 *   detector    AUTO_FIELDS, with output_delay = auto only                                              320 bytes
 *   delay line  DELAY_FIELDS, with output_delay = 1 only                                                 32 bytes
 *   angle       ANGLE_FIELDS, with rate_source = angle only                                               96 bytes
 *   per actuated axis: PRED_FIELDS (176 bytes) and, for an attractor predictor, its arrays rows (2 cap x W
 *               float64) | sq (2 cap float64) | hist (2 H float64) | tracked (N int64)
 * The header's sizes and parameters identify the kind of kernel that wrote it: ctrl_size is the size of the
 * controller block, with the delay line and the detector after it included, so it also tells the output delay (an
 * image of output_delay = 0 has neither, one of 1 no detector). Flags are int64 0 or 1. */

/* the fields of the running state in image order: F a float64, I an int64 */
#define OBS_FIELDS(F, I, o) F(o.d_hat) F(o.omega_prev) F(o.u_prev) F(o.Jn_prev) I(o.started)
#define CTRL_FIELDS(F, I)                                                                                         \
    I(k) OBS_FIELDS(F, I, obs[0]) OBS_FIELDS(F, I, obs[1]) F(ref_prev[0]) F(ref_prev[1]) I(ref_prev_set[0])         \
    I(ref_prev_set[1])
#define DELAY_FIELDS(F, I) F(u_pend[0]) F(u_pend[1]) F(Jn_pend[0]) F(Jn_pend[1])
#define EVIDENCE_FIELDS(F, I, e)                                                                                  \
    F(e.w1) F(e.w2) F(e.u1) F(e.u2) F(e.u3) F(e.sxx0) F(e.sxx1) F(e.sx0y) F(e.sx1y) F(e.syy) I(e.seen) I(e.n)
#define AUTO_FIELDS(F, I)                                                                                         \
    OBS_FIELDS(F, I, late[0]) OBS_FIELDS(F, I, late[1]) EVIDENCE_FIELDS(F, I, ev[0]) EVIDENCE_FIELDS(F, I, ev[1])  \
    I(delay) I(switched) I(switch_k) F(switch_ratio) I(switch_saturated) F(saturation)
#define ANGLE_FIELDS(F, I)                                                                                        \
    F(theta_prev[0]) F(theta_prev[1]) F(w_prev[0]) F(w_prev[1]) F(u_prev2[0]) F(u_prev2[1]) F(Jn_prev2[0])          \
    F(Jn_prev2[1]) F(e_prev[0]) F(e_prev[1]) I(n[0]) I(n[1])
#define PRED_FIELDS(F, I)                                                                                         \
    F(last) I(has_last) I(count) I(start) I(end) I(i) I(seen) I(has_tracked) I(countdown) F(radius2) F(mean) F(m2)  \
    I(ready) I(gated) F(blend.C) F(blend.V) F(blend.w) F(blend.d_prev) F(blend.s_prev) F(blend.r_prev)           \
    F(blend.r2_prev) I(blend.started)
#define FIELD_SIZE(f) +8
enum {
    IMAGE_HEADER_SIZE = 64,
    CTRL_BLOCK = 0 CTRL_FIELDS(FIELD_SIZE, FIELD_SIZE),
    DELAY_BLOCK = 0 DELAY_FIELDS(FIELD_SIZE, FIELD_SIZE),
    AUTO_BLOCK = 0 AUTO_FIELDS(FIELD_SIZE, FIELD_SIZE),
    ANGLE_BLOCK = 0 ANGLE_FIELDS(FIELD_SIZE, FIELD_SIZE),
    PRED_BLOCK = 0 PRED_FIELDS(FIELD_SIZE, FIELD_SIZE)
};
#undef FIELD_SIZE

typedef struct {
    uint64_t magic;
    int64_t ctrl_size, pred_size;
    int64_t kind, q, N, cap, H;
} StateHeader;

/* 8-byte little-endian fields: on a little-endian machine (all that this project builds for: x86-64 linux64 and
 * win64) the bytes of the value as they are, elsewhere assembled byte by byte (-DADOB_LITTLE_ENDIAN=0 takes that
 * path anywhere: tests/kernel/test_kernel_sanitizers.py checks that it writes and reads the same bytes) */
#ifndef ADOB_LITTLE_ENDIAN
#if (defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__) || defined(_WIN32)
#define ADOB_LITTLE_ENDIAN 1
#else
#define ADOB_LITTLE_ENDIAN 0
#endif
#endif

static void img_put_u64(unsigned char **p, uint64_t u) {
    unsigned char *q = *p;
#if ADOB_LITTLE_ENDIAN
    memcpy(q, &u, 8);
#else
    for (int b = 0; b < 8; ++b) q[b] = (unsigned char)(u >> (8 * b));
#endif
    *p = q + 8;
}

static void img_put_i64(unsigned char **p, int64_t v) { img_put_u64(p, (uint64_t)v); }

static void img_put_f64(unsigned char **p, double x) {
    uint64_t u;
    memcpy(&u, &x, 8);
    img_put_u64(p, u);
}

static uint64_t img_get_u64(const unsigned char **p) {
    const unsigned char *q = *p;
    uint64_t u = 0;
#if ADOB_LITTLE_ENDIAN
    memcpy(&u, q, 8);
#else
    for (int b = 7; b >= 0; --b) u = (u << 8) | q[b];
#endif
    *p = q + 8;
    return u;
}

/* two's complement without implementation-defined conversions of values >= 2^63 */
static int64_t img_get_i64(const unsigned char **p) {
    const uint64_t u = img_get_u64(p);
    return u <= (uint64_t)INT64_MAX ? (int64_t)u : -(int64_t)(~u) - 1;
}

static double img_get_f64(const unsigned char **p) {
    const uint64_t u = img_get_u64(p);
    double x;
    memcpy(&x, &u, 8);
    return x;
}

static size_t pred_arrays_size(const Pred *P) {
    if (P->kind != K_ATTRACTOR) return 0;
    return 8 * (size_t)(2 * P->cap * P->W + 2 * P->cap + 2 * P->H + P->N);
}

/* the controller block, the delay line after it with output_delay = 1 and auto, the detector with auto */
static size_t ctrl_block_size(int delay) {
    return CTRL_BLOCK + (delay != 0 ? DELAY_BLOCK : 0) + (delay < 0 ? AUTO_BLOCK : 0);
}

/* the controller block as the header counts it: the delay line and, with rate_source = angle, the angle block */
static size_t ctrl_size_of(const AdobKernel *K) { return ctrl_block_size(K->delay) + (K->rate_angle ? ANGLE_BLOCK : 0); }

size_t adob_state_size(const AdobKernel *K) {
    size_t size = IMAGE_HEADER_SIZE + ctrl_size_of(K);
    for (int ax = 0; ax < 2; ++ax)
        if (K->actuated[ax]) size += PRED_BLOCK + pred_arrays_size(&K->pred[ax]);
    return size;
}

static StateHeader state_header(const AdobKernel *K) {
    const Pred *P0 = K->actuated[0] ? &K->pred[0] : &K->pred[1];
    StateHeader h = {STATE_MAGIC, (int64_t)ctrl_size_of(K), PRED_BLOCK, P0->kind, P0->q, P0->N,
                     P0->cap, P0->H};
    return h;
}

/* ---------------------------------------------------------------------------------------------------------- */
/* reading a state image: an image is untrusted (it may come from disk), so adob_state_read parses it into an Image,  */
/* checks every field against what the kernel can have produced, and only then copies it into the kernel        */
/* ---------------------------------------------------------------------------------------------------------- */
/*
 * What is checked (ax: an actuated axis; k: the image's sample counter):
 *   header      magic (and image version), block sizes, predictor kind, q, N, library_size (cap), history length
 *               H: this kernel's
 *   k           0..2^53 (k * Ts stays a whole number of samples; k + 1 cannot overflow)
 *   observer    started = (k > 0); d_hat, omega_prev, u_prev, Jn_prev finite, all 0 before the first sample;
 *               |u_prev| <= tau_max (0 on an unactuated axis); Jn_prev within Jn - |Jn_cos| .. Jn + |Jn_cos|
 *   reference   ref_prev_set = (k > 0 and ref_source = input); ref_prev finite, 0 while not set
 *   delay line  (output_delay = 1, auto) u_pend, Jn_pend finite, 0 before the first sample, after it within the
 *               bounds of the observer's u_prev, Jn_prev
 *   detector    (auto) the observers of hypothesis 1 as the observer; per actuated axis the evidence finite, the
 *               energies >= 0, rates seen = k, samples of evidence = max(k - 2, 0), torques within the limit; an
 *               unactuated axis's all 0; decision 0 or 1, switched 0 or 1, switch sample -1..k-1 (-1 and ratio 0
 *               with decision 0 and no switch yet), ratio not NaN and >= 0, fall-back flag 0 or 1 (0 with
 *               decision 1), saturation share within 0..1
 *   predictor   the fields its kind never writes are 0; linear: has_last = (k > 0), last finite
 *   attractor   seen = k; the history head, rows appended, library start and end within their ranges
 *               (head < H, end <= 2 cap, start <= end, rows kept = end - start <= cap and <= rows appended) and
 *               equal to what seen samples imply (lib_layout); ready = tracked = (rows appended >=
 *               min_library); gated only when ready with a gate; re-seed countdown 0 before, within
 *               min(1, reseed_every)..reseed_every after; radius2 0 before; mean, m2 0 before the first sample;
 *               every stored library row (all 2 cap positions, also the stale ones) finite, with sq bit-equal
 *               to row_sq of its row; every history value finite and bit-equal to its mirror; each tracked
 *               neighbour within start..end-1 once tracked, 0 before.
 *   blend       (check_blend) all 0 without an evidence blend or before the first sample; with one started,
 *               weight within 0..1, last estimate and increments finite, two-step increment 0 unless output_delay = 1
 * Non-finite values that an image may legitimately hold: none in the filters, references, history or library
 * (adob_sample undoes any sample with a non-finite output, so only finite estimates are ever stored, and
 * adob_init refuses a nominal inertia that can overflow). Derived statistics of huge but finite estimates
 * (|d| above ~1e154) can overflow, exactly as in the Python predictor: sq (to +inf, checked by recomputation),
 * the running mean and m2 of d and the re-seed radius2 (to +-inf or NaN). mean, m2 and radius2 are accepted
 * whatever their value once the predictor is running: they only enter comparisons (the distance gate and the
 * re-seed test), never an index, and an output they spoil is caught by adob_sample.
 */

#define KMAX_K (1LL << 53)
#define FOREIGN "the state was saved by a kernel of other parameters or another build"

/* The message of the check that refused an image ("state image: [axis <ax + 1>] <message>"), per thread so that
 * kernels in different threads do not mix their messages; adob_state_read copies it out. */
#if defined(_MSC_VER)
#define ADOB_THREAD_LOCAL __declspec(thread)
#elif defined(__STDC_VERSION__) && __STDC_VERSION__ >= 201112L
#define ADOB_THREAD_LOCAL _Thread_local
#else
#define ADOB_THREAD_LOCAL __thread
#endif
static ADOB_THREAD_LOCAL char refuse_msg[480];

/* record why an image is refused; returns -1. ax < 0: not about one axis. */
#if defined(__GNUC__)
__attribute__((format(printf, 2, 3)))
#endif
static int refuse(int ax, const char *fmt, ...) {
    char msg[400];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    if (ax < 0)
        snprintf(refuse_msg, sizeof refuse_msg, "state image: %s", msg);
    else
        snprintf(refuse_msg, sizeof refuse_msg, "state image: axis %d %s", ax + 1, msg);
    return -1;
}

static int check_range(int ax, const char *what, long long v, long long lo, long long hi) {
    if (v < lo || v > hi) return refuse(ax, "%s %lld is outside %lld..%lld", what, v, lo, hi);
    return 0;
}

static int check_equal(int ax, const char *what, long long v, long long want, const char *why) {
    if (v != want) return refuse(ax, "%s %lld is not %lld (%s)", what, v, want, why);
    return 0;
}

static int check_finite(int ax, const char *what, double v) {
    if (!isfinite(v)) return refuse(ax, "%s %g is not finite", what, v);
    return 0;
}

static int check_zero(int ax, const char *what, double v, const char *why) {
    if (v != 0.0) return refuse(ax, "%s %.17g is not 0 (%s)", what, v, why);
    return 0;
}

/* element idx of an array of 8-byte little-endian fields of the image starting at base */
static double image_f64(const unsigned char *base, long idx) {
    const unsigned char *p = base + 8 * (size_t)idx;
    return img_get_f64(&p);
}

static int64_t image_i64(const unsigned char *base, long idx) {
    const unsigned char *p = base + 8 * (size_t)idx;
    return img_get_i64(&p);
}

static int same_bits(double a, double b) { return memcmp(&a, &b, sizeof a) == 0; }

#define BEFORE_FIRST "before the first sample"

/* a torque the kernel output on axis ax (|u| <= tau_max, 0 on an unactuated axis) and the nominal inertia of that
 * axis it went with (within Jn - |Jn_cos| .. Jn + |Jn_cos|); what: "observer" or "delay line" */
static int check_torque_inertia(const AdobKernel *K, int ax, const char *what, const char *u_name, double u,
                                const char *Jn_name, double Jn) {
    const double umax = K->actuated[ax] ? fabs(K->tmax[ax]) : 0.0;
    if (fabs(u) > umax)
        return refuse(ax, "%s %s %.17g is outside -%.17g..%.17g (the torque limit)", what, u_name, u, umax, umax);
    const double lo = K->Jn_a[ax] - fabs(K->Jn_b[ax]), hi = K->Jn_a[ax] + fabs(K->Jn_b[ax]);
    if (!(Jn >= lo && Jn <= hi))
        return refuse(ax, "%s %s %.17g is outside %.17g..%.17g (Jn - |Jn_cos| .. Jn + |Jn_cos|)", what, Jn_name, Jn,
                      lo, hi);
    return 0;
}

static int check_observer(const AdobKernel *K, const Obs *o, int ax, int begun) {
    if (check_equal(ax, "observer started", o->started, begun, "1 from the first sample on, k > 0") ||
        check_finite(ax, "observer d_hat", o->d_hat) || check_finite(ax, "observer omega_prev", o->omega_prev) ||
        check_finite(ax, "observer u_prev", o->u_prev) || check_finite(ax, "observer Jn_prev", o->Jn_prev))
        return -1;
    if (!begun)
        return check_zero(ax, "observer d_hat", o->d_hat, BEFORE_FIRST) ||
               check_zero(ax, "observer omega_prev", o->omega_prev, BEFORE_FIRST) ||
               check_zero(ax, "observer u_prev", o->u_prev, BEFORE_FIRST) ||
               check_zero(ax, "observer Jn_prev", o->Jn_prev, BEFORE_FIRST) ? -1 : 0;
    return check_torque_inertia(K, ax, "observer", "u_prev", o->u_prev, "Jn_prev", o->Jn_prev);
}

/* output_delay = 1: the torque in flight and its inertia, 0 before the first sample, an output and its Jn after */
static int check_delay_line(const AdobKernel *K, const DelayRun *d, int begun) {
    for (int ax = 0; ax < 2; ++ax) {
        if (check_finite(ax, "delay line u_pend", d->u_pend[ax]) ||
            check_finite(ax, "delay line Jn_pend", d->Jn_pend[ax]))
            return -1;
        if (!begun) {
            if (check_zero(ax, "delay line u_pend", d->u_pend[ax], BEFORE_FIRST) ||
                check_zero(ax, "delay line Jn_pend", d->Jn_pend[ax], BEFORE_FIRST))
                return -1;
        } else if (check_torque_inertia(K, ax, "delay line", "u_pend", d->u_pend[ax], "Jn_pend", d->Jn_pend[ax])) {
            return -1;
        }
    }
    return 0;
}

/* output_delay = auto: the evidence of an unactuated axis, all 0 */
static int check_evidence_unused(const Evidence *e, const double *f, int ax) {
    for (int j = 0; j < 10; ++j)
        if (f[j] != 0.0) return refuse(ax, "detector evidence is not 0 (the axis is not actuated)");
    return check_equal(ax, "detector rates seen", e->seen, 0, "the axis is not actuated") ||
           check_equal(ax, "detector samples of evidence", e->n, 0, "the axis is not actuated") ? -1 : 0;
}

/* output_delay = auto: one axis's evidence (AxisEvidence) */
static int check_evidence(const AdobKernel *K, const Evidence *e, int ax, long long k) {
    const double f[] = {e->w1, e->w2, e->u1, e->u2, e->u3, e->sxx0, e->sxx1, e->sx0y, e->sx1y, e->syy};
    if (!K->actuated[ax]) return check_evidence_unused(e, f, ax);
    for (int j = 0; j < 10; ++j)
        if (check_finite(ax, "detector evidence", f[j])) return -1;
    if (!(e->sxx0 >= 0.0 && e->sxx1 >= 0.0 && e->syy >= 0.0))
        return refuse(ax, "detector energies %g, %g, %g are not >= 0", e->sxx0, e->sxx1, e->syy);
    const double umax = fabs(K->tmax[ax]);
    if (fabs(e->u1) > umax || fabs(e->u2) > umax || fabs(e->u3) > umax)
        return refuse(ax, "detector torques %g, %g, %g are outside -%g..%g (the torque limit)", e->u1, e->u2, e->u3,
                      umax, umax);
    return check_equal(ax, "detector rates seen", e->seen, k, "one per sample") ||
           check_equal(ax, "detector samples of evidence", e->n, k > 2 ? k - 2 : 0, "one per sample from the third")
               ? -1 : 0;
}

/* the decision, its last switch and the saturation share */
static int check_decision(const AutoRun *a, long long k) {
    if (check_range(-1, "detector decision", a->delay, 0, 1) || check_range(-1, "detector switched", a->switched, 0, 1) ||
        check_range(-1, "detector switch sample", a->switch_k, -1, k - 1))
        return -1;
    if (a->switch_k < 0 && (a->delay != 0 || a->switched || a->switch_ratio != 0.0))
        return refuse(-1, "detector decision %lld, switched %lld, ratio %g without a switch (switch sample -1)",
                      (long long)a->delay, (long long)a->switched, a->switch_ratio);
    if (!(a->switch_ratio >= 0.0)) return refuse(-1, "detector ratio %g is not >= 0", a->switch_ratio);
    if (check_range(-1, "detector fall-back flag", a->switch_saturated, 0, a->delay == 0 ? 1 : 0)) return -1;
    if (!(a->saturation >= 0.0 && a->saturation <= 1.0))
        return refuse(-1, "detector saturation share %g is not within 0..1", a->saturation);
    return 0;
}

static int check_detector(const AdobKernel *K, const AutoRun *a, long long k) {
    for (int ax = 0; ax < 2; ++ax)
        if (check_observer(K, &a->late[ax], ax, k > 0) || check_evidence(K, &a->ev[ax], ax, k)) return -1;
    return check_decision(a, k);
}

/* rate_source = angle, axis ax: samples seen min(k, 3); every value finite; the last mean rate 0 until k = 2 and
 * the torque and inertia before the last 0 until k = 2, an output and its Jn after; the last unshifted estimate 0
 * until k = 3; the last angle 0 before the first sample */
/* shape: a flat sequence of checks, one per field */
static int check_angle_axis(const AdobKernel *K, const AngleRun *a, long long k, int ax) {
    if (check_equal(ax, "angle samples seen", a->n[ax], k < 3 ? k : 3, "min(k, 3)") ||
        check_finite(ax, "angle theta_prev", a->theta_prev[ax]) || check_finite(ax, "angle w_prev", a->w_prev[ax]) ||
        check_finite(ax, "angle u_prev2", a->u_prev2[ax]) || check_finite(ax, "angle Jn_prev2", a->Jn_prev2[ax]) ||
        check_finite(ax, "angle e_prev", a->e_prev[ax]))
        return -1;
    if (k < 1 && check_zero(ax, "angle theta_prev", a->theta_prev[ax], BEFORE_FIRST)) return -1;
    if (k < 3 && check_zero(ax, "angle e_prev", a->e_prev[ax], "before the third sample")) return -1;
    if (k >= 2) return check_torque_inertia(K, ax, "angle", "u_prev2", a->u_prev2[ax], "Jn_prev2", a->Jn_prev2[ax]);
    return check_zero(ax, "angle w_prev", a->w_prev[ax], "before the second sample") ||
           check_zero(ax, "angle u_prev2", a->u_prev2[ax], "before the second sample") ||
           check_zero(ax, "angle Jn_prev2", a->Jn_prev2[ax], "before the second sample") ? -1 : 0;
}

static int check_angle(const AdobKernel *K, const AngleRun *a, long long k) {
    return check_angle_axis(K, a, k, 0) || check_angle_axis(K, a, k, 1) ? -1 : 0;
}

static int check_reference(const AdobKernel *K, const CtrlRun *c, int ax, int begun) {
    const int set = begun && !K->ref_internal;
    if (check_equal(ax, "reference ref_prev_set", c->ref_prev_set[ax], set,
                    "1 from the first sample on with ref_source = input, else 0") ||
        check_finite(ax, "reference ref_prev", c->ref_prev[ax]))
        return -1;
    return set ? 0 : check_zero(ax, "reference ref_prev", c->ref_prev[ax], "no reference read yet");
}

static int check_ctrl(const AdobKernel *K, const CtrlRun *c) {
    if (check_range(-1, "sample counter k", c->k, 0, KMAX_K)) return -1;
    const int begun = c->k > 0;
    for (int ax = 0; ax < 2; ++ax)
        if (check_observer(K, &c->obs[ax], ax, begun) || check_reference(K, c, ax, begun)) return -1;
    return 0;
}

/* the fields of PredRun that a predictor of this kind never writes: 0, as reset left them */
/* shape: a flat list of fields that must be zero, one comparison per field */
static int check_unused(const PredRun *s, int kind, int ax) {
    if (kind != K_LINEAR && (s->last != 0.0 || s->has_last != 0))
        return refuse(ax, "predictor fields last, has_last are not 0 (unused by this kind of predictor)");
    if (kind != K_ATTRACTOR &&
        (s->count || s->start || s->end || s->i || s->seen || s->has_tracked || s->countdown || s->ready ||
         s->gated || s->radius2 != 0.0 || s->mean != 0.0 || s->m2 != 0.0))
        return refuse(ax, "attractor predictor fields are not 0 (unused by this kind of predictor)");
    return 0;
}

/* the evidence blend: all 0 without one (or before the first sample); with one, started from the first sample on,
 * the weight within 0..1, the last estimate and increments finite (outputs and inputs of successful samples), the
 * two-step increment 0 unless output_delay = 1. The averages C, V only enter the weight, which is clipped (a NaN
 * gives 0), so, like mean and m2, they are accepted whatever their value once the blend runs. */
static int blend_is_zero(const BlendRun *b) {
    return !b->started && b->C == 0.0 && b->V == 0.0 && b->w == 0.0 && b->d_prev == 0.0 && b->s_prev == 0.0 &&
           b->r_prev == 0.0 && b->r2_prev == 0.0;
}

static int check_blend(const Pred *P, const PredRun *s, long long k, int ax) {
    const BlendRun *b = &s->blend;
    if (!(P->kind == K_ATTRACTOR && P->blend_alpha > 0.0 && k > 0))
        return blend_is_zero(b) ? 0 : refuse(ax, "evidence blend fields are not 0 (%s)",
                                             k > 0 ? "this predictor has no blend" : BEFORE_FIRST);
    if (check_equal(ax, "evidence blend started", b->started, 1, "1 from the first sample on") ||
        check_finite(ax, "evidence blend last estimate", b->d_prev) ||
        check_finite(ax, "evidence blend applied increment", b->s_prev) ||
        check_finite(ax, "evidence blend increment", b->r_prev) ||
        check_finite(ax, "evidence blend two-step increment", b->r2_prev))
        return -1;
    if (!(b->w >= 0.0 && b->w <= 1.0)) return refuse(ax, "evidence blend weight %g is not within 0..1", b->w);
    return P->two ? 0 : check_zero(ax, "evidence blend two-step increment", b->r2_prev,
                                   "no two-step fit (output_delay = 0)");
}

static int check_linear(const PredRun *s, long long k, int ax) {
    if (check_equal(ax, "linear predictor has_last", s->has_last, k > 0, "1 from the first sample on") ||
        check_finite(ax, "linear predictor last", s->last))
        return -1;
    return k > 0 ? 0 : check_zero(ax, "linear predictor last", s->last, BEFORE_FIRST);
}

/* What seen samples since reset imply: each sample moves the history head back by one (i = -seen mod H) and,
 * from the H-th on, appends one row; the library keeps the newest min(count, cap) rows and compacts when its
 * end reaches 2 cap (so end = count up to 2 cap, then cycles through cap + 1 .. 2 cap). */
typedef struct {
    long head, count, start, end;
} LibLayout;

static LibLayout lib_layout(const Pred *P, long seen) {
    const long H = P->H, cap = P->cap;
    LibLayout L;
    L.head = (H - seen % H) % H;
    L.count = seen >= H ? seen - H + 1 : 0;
    L.end = L.count <= cap ? L.count : cap + 1 + (L.count - cap - 1) % cap;
    L.start = L.end - (L.count < cap ? L.count : cap);
    return L;
}

static int check_counters(const Pred *P, const PredRun *s, long long k, int ax) {
    const long cap = P->cap;
    const long long seen_max = KMAX_K < (long long)LONG_MAX ? KMAX_K : (long long)LONG_MAX - 1;
    if (check_range(ax, "samples seen", s->seen, 0, seen_max) ||
        check_equal(ax, "samples seen", s->seen, k, "each sample updates the predictor, so it equals k") ||
        check_range(ax, "history head", s->i, 0, P->H - 1) ||
        check_range(ax, "library rows appended", s->count, 0, s->seen) ||
        check_range(ax, "library end", s->end, 0, 2 * cap) || check_range(ax, "library start", s->start, 0, s->end))
        return -1;
    const long long kept = s->end - s->start;
    if (kept > cap) return refuse(ax, "library rows kept %lld (end - start) exceed the capacity %ld", kept, cap);
    if (kept > s->count)
        return refuse(ax, "library rows kept %lld exceed the rows appended %lld", kept, (long long)s->count);
    const LibLayout L = lib_layout(P, (long)s->seen); /* seen <= seen_max: a long */
    if (s->i != L.head || s->count != L.count || s->start != L.start || s->end != L.end)
        return refuse(ax, "history head, library rows appended, start, end = %lld, %lld, %lld, %lld do not follow "
                      "from %lld samples seen (%ld, %ld, %ld, %ld)", (long long)s->i, (long long)s->count,
                      (long long)s->start, (long long)s->end, (long long)s->seen, L.head, L.count, L.start, L.end);
    return 0;
}

static int check_attractor_flags(const Pred *P, const PredRun *s, int ax) {
    const int on = s->count >= P->min_library; /* switched on: from then on every sample tracks neighbours */
    const char *why = on ? "the library holds min_library rows" : "the library holds fewer than min_library rows";
    if (check_equal(ax, "predictor ready", s->ready, on, why) ||
        check_equal(ax, "neighbours tracked", s->has_tracked, on, why) ||
        check_range(ax, "gated", s->gated, 0, on && P->gate2 > 0.0))
        return -1;
    if (s->seen == 0 && (check_zero(ax, "running mean", s->mean, BEFORE_FIRST) ||
                         check_zero(ax, "running m2", s->m2, BEFORE_FIRST)))
        return -1;
    if (!on)
        return check_equal(ax, "re-seed countdown", s->countdown, 0, why) ||
               check_zero(ax, "neighbourhood radius2", s->radius2, why) ? -1 : 0;
    return check_range(ax, "re-seed countdown", s->countdown, P->reseed_every < 1 ? P->reseed_every : 1,
                       P->reseed_every);
}

/* every stored row (valid or stale) is finite and its squared norm is the one lib_append computes from it */
static int check_rows(const Pred *P, const unsigned char *rows, const unsigned char *sq, int ax) {
    const int W = P->W;
    double row[KMAX_W];
    for (long p = 0; p < 2 * P->cap; ++p) {
        for (int c = 0; c < W; ++c) {
            row[c] = image_f64(rows, p * W + c);
            if (!isfinite(row[c])) return refuse(ax, "library row %ld column %d %g is not finite", p, c, row[c]);
        }
        const double want = row_sq(row, P->q), got = image_f64(sq, p);
        if (!same_bits(got, want))
            return refuse(ax, "library squared norm %.17g of row %ld is not the %.17g of the row", got, p, want);
    }
    return 0;
}

static int check_hist(const Pred *P, const unsigned char *hist, int ax) {
    const long H = P->H;
    for (long j = 0; j < 2 * H; ++j) {
        const double v = image_f64(hist, j);
        if (!isfinite(v)) return refuse(ax, "history value %ld %g is not finite", j, v);
    }
    for (long j = 0; j < H; ++j)
        if (!same_bits(image_f64(hist, j), image_f64(hist, j + H)))
            return refuse(ax, "history value %ld differs from its mirror, value %ld", j, j + H);
    return 0;
}

static int check_tracked(const Pred *P, const PredRun *s, const unsigned char *tracked, int ax) {
    const long long lo = s->has_tracked ? s->start : 0, hi = s->has_tracked ? s->end - 1 : 0;
    for (int j = 0; j < P->N; ++j) {
        const long long t = image_i64(tracked, j);
        if (t < lo || t > hi)
            return refuse(ax, "tracked neighbour %d position %lld is outside %lld..%lld (%s)", j, t, lo, hi,
                          s->has_tracked ? "the valid library rows" : "none tracked yet");
    }
    return 0;
}

static int check_pred(const Pred *P, const PredRun *s, const unsigned char *arrays, long long k, int ax) {
    if (check_unused(s, P->kind, ax) || check_blend(P, s, k, ax)) return -1;
    if (P->kind == K_LINEAR) return check_linear(s, k, ax);
    if (P->kind != K_ATTRACTOR) return 0;
    const unsigned char *rows = arrays;
    const unsigned char *sq = rows + 8 * (size_t)(2 * P->cap * P->W);
    const unsigned char *hist = sq + 8 * (size_t)(2 * P->cap);
    const unsigned char *tracked = hist + 8 * (size_t)(2 * P->H);
    if (check_counters(P, s, k, ax) || check_attractor_flags(P, s, ax) || check_rows(P, rows, sq, ax) ||
        check_hist(P, hist, ax) || check_tracked(P, s, tracked, ax))
        return -1;
    return 0;
}

/* an image parsed, not yet checked: the fields read into the structs, the arrays still in the image */
typedef struct {
    CtrlRun ctrl;
    DelayRun dl; /* output_delay = 1 and auto; zero otherwise */
    AutoRun au;  /* output_delay = auto; zero otherwise */
    AngleRun ang; /* rate_source = angle; zero otherwise */
    PredRun pred[2];
    const unsigned char *arrays[2]; /* an attractor axis's arrays inside the image; NULL otherwise */
} Image;

#define MAGIC_VERSION(m) ((unsigned)((m) & 0xffffu))
#define MAGIC_NAME(m) ((m) >> 16) /* "ADOBK2" */

static int check_header(const AdobKernel *K, const StateHeader *h) {
    const StateHeader want = state_header(K);
    if (MAGIC_NAME(h->magic) == MAGIC_NAME(want.magic) && h->magic != want.magic)
        return refuse(-1, "format version %u is not supported: this kernel reads version %u (version 4 adds "
                      "output_delay = auto; version 3 is a little-endian layout of 8-byte fields, the same on "
                      "every platform; version 2 was in the native byte order and C struct layout of the build "
                      "that wrote it)",
                      MAGIC_VERSION(h->magic), MAGIC_VERSION(want.magic));
    if (h->magic != want.magic)
        return refuse(-1, "header magic %#llx is not %#llx (" FOREIGN ")", (unsigned long long)h->magic,
                      (unsigned long long)want.magic);
    for (int delay = -1; delay <= 1; ++delay) /* a controller block of another output delay */
        if (delay != K->delay && h->ctrl_size == (long long)ctrl_block_size(delay))
            return refuse(-1, "header controller block size %lld is that of output_delay = %d, not this kernel's "
                          "output_delay = %d (" FOREIGN ")", (long long)h->ctrl_size, delay, K->delay);
    static const char *const names[] = {"controller block size (+ the delay line and the detector)",
                                        "predictor block size", "predictor kind", "q", "N",
                                        "library_size", "history length H"};
    const long long got[] = {h->ctrl_size, h->pred_size, h->kind, h->q, h->N, h->cap, h->H};
    const long long exp[] = {want.ctrl_size, want.pred_size, want.kind, want.q, want.N, want.cap, want.H};
    for (int f = 0; f < 7; ++f)
        if (got[f] != exp[f])
            return refuse(-1, "header %s %lld is not this kernel's %lld (" FOREIGN ")", names[f], got[f], exp[f]);
    return 0;
}

static StateHeader read_header(const unsigned char *p) {
    StateHeader h;
    h.magic = img_get_u64(&p);
    h.ctrl_size = img_get_i64(&p), h.pred_size = img_get_i64(&p), h.kind = img_get_i64(&p), h.q = img_get_i64(&p);
    h.N = img_get_i64(&p), h.cap = img_get_i64(&p), h.H = img_get_i64(&p);
    return h;
}

#define GET_F(f) r->f = img_get_f64(p);
#define GET_I(f) r->f = img_get_i64(p);
static void read_ctrl(const unsigned char **p, CtrlRun *r) { CTRL_FIELDS(GET_F, GET_I) }
static void read_delay(const unsigned char **p, DelayRun *r) { DELAY_FIELDS(GET_F, GET_I) }
static void read_auto(const unsigned char **p, AutoRun *r) { AUTO_FIELDS(GET_F, GET_I) }
static void read_angle(const unsigned char **p, AngleRun *r) { ANGLE_FIELDS(GET_F, GET_I) }
static void read_pred(const unsigned char **p, PredRun *r) { PRED_FIELDS(GET_F, GET_I) }
#undef GET_F
#undef GET_I

static int image_parse(const AdobKernel *K, const unsigned char *p, size_t len, Image *im) {
    const size_t size = adob_state_size(K);
    if (len >= IMAGE_HEADER_SIZE) {
        const StateHeader h = read_header(p);
        if (check_header(K, &h)) return -1;
    }
    if (len != size)
        return refuse(-1, "%zu bytes is not the %zu bytes of this kernel's state (truncated, padded, or " FOREIGN ")",
                      len, size);
    memset(im, 0, sizeof *im);
    p += IMAGE_HEADER_SIZE;
    read_ctrl(&p, &im->ctrl);
    if (K->delay) read_delay(&p, &im->dl);
    if (K->delay < 0) read_auto(&p, &im->au);
    if (K->rate_angle) read_angle(&p, &im->ang);
    for (int ax = 0; ax < 2; ++ax) {
        if (!K->actuated[ax]) continue;
        read_pred(&p, &im->pred[ax]);
        if (K->pred[ax].kind != K_ATTRACTOR) continue;
        im->arrays[ax] = p;
        p += pred_arrays_size(&K->pred[ax]);
    }
    return 0;
}

static int image_check(const AdobKernel *K, const Image *im) {
    if (check_ctrl(K, &im->ctrl) || (K->delay && check_delay_line(K, &im->dl, im->ctrl.k > 0)) ||
        (K->delay < 0 && check_detector(K, &im->au, im->ctrl.k)))
        return -1;
    if (K->rate_angle && check_angle(K, &im->ang, im->ctrl.k)) return -1;
    for (int ax = 0; ax < 2; ++ax)
        if (K->actuated[ax] && check_pred(&K->pred[ax], &im->pred[ax], im->arrays[ax], im->ctrl.k, ax)) return -1;
    return 0;
}

/* n float64 fields into dst (on a little-endian machine the array's bytes are its image: one copy) */
static void read_f64s(const unsigned char **p, double *dst, long n) {
#if ADOB_LITTLE_ENDIAN
    memcpy(dst, *p, 8 * (size_t)n);
    *p += 8 * (size_t)n;
#else
    for (long j = 0; j < n; ++j) dst[j] = img_get_f64(p);
#endif
}

static void image_commit(AdobKernel *K, const Image *im) {
    K->s = im->ctrl;
    K->dl = im->dl;
    if (K->delay < 0) K->au = im->au;
    K->ang = im->ang;
    for (int ax = 0; ax < 2; ++ax) {
        if (!K->actuated[ax]) continue;
        Pred *P = &K->pred[ax];
        P->s = im->pred[ax];
        if (P->kind != K_ATTRACTOR) continue;
        const unsigned char *p = im->arrays[ax];
        read_f64s(&p, P->rows, 2 * P->cap * P->W);
        read_f64s(&p, P->sq, 2 * P->cap);
        read_f64s(&p, P->hist, 2 * P->H);
        for (int j = 0; j < P->N; ++j) P->tracked[j] = (long)img_get_i64(&p); /* checked: within start..end - 1 */
    }
}

/* writing: the same fields in the same order */
#define PUT_F(f) img_put_f64(p, r->f);
#define PUT_I(f) img_put_i64(p, r->f);
static void write_ctrl(unsigned char **p, const CtrlRun *r) { CTRL_FIELDS(PUT_F, PUT_I) }
static void write_delay(unsigned char **p, const DelayRun *r) { DELAY_FIELDS(PUT_F, PUT_I) }
static void write_auto(unsigned char **p, const AutoRun *r) { AUTO_FIELDS(PUT_F, PUT_I) }
static void write_angle(unsigned char **p, const AngleRun *r) { ANGLE_FIELDS(PUT_F, PUT_I) }
static void write_pred(unsigned char **p, const PredRun *r) { PRED_FIELDS(PUT_F, PUT_I) }
#undef PUT_F
#undef PUT_I

static void write_header(unsigned char **p, const StateHeader *h) {
    img_put_u64(p, h->magic);
    img_put_i64(p, h->ctrl_size), img_put_i64(p, h->pred_size), img_put_i64(p, h->kind), img_put_i64(p, h->q);
    img_put_i64(p, h->N), img_put_i64(p, h->cap), img_put_i64(p, h->H);
}

static void write_f64s(unsigned char **p, const double *src, long n) {
#if ADOB_LITTLE_ENDIAN
    memcpy(*p, src, 8 * (size_t)n);
    *p += 8 * (size_t)n;
#else
    for (long j = 0; j < n; ++j) img_put_f64(p, src[j]);
#endif
}

/* ---------------------------------------------------------------------------------------------------------- */
/* the kernel's interface (adob_kernel.h)                                                                      */
/* ---------------------------------------------------------------------------------------------------------- */

/* names of the outputs in exchange order (dobcore.signals.EXCHANGE_OUTPUTS, through adob_config.h) */
const char *const ADOB_OUTPUT_NAMES[ADOB_N_OUT] = ADOB_OUTPUT_NAME_LIST;
const char *const ADOB_CONFIG_NAMES[] = {
#define ADOB_NAME(type, name) #name,
    ADOB_CONFIG_FIELDS(ADOB_NAME)
#undef ADOB_NAME
    NULL};

/* the image of the running state, adob_state_size(K) bytes, into buf (the layout above) */
void adob_state_write(const AdobKernel *K, char *buf) {
    unsigned char *p = (unsigned char *)buf;
    const StateHeader h = state_header(K);
    write_header(&p, &h);
    write_ctrl(&p, &K->s);
    if (K->delay) write_delay(&p, &K->dl);
    if (K->delay < 0) write_auto(&p, &K->au);
    if (K->rate_angle) write_angle(&p, &K->ang);
    for (int ax = 0; ax < 2; ++ax) {
        if (!K->actuated[ax]) continue;
        const Pred *P = &K->pred[ax];
        write_pred(&p, &P->s);
        if (P->kind != K_ATTRACTOR) continue;
        write_f64s(&p, P->rows, 2 * P->cap * P->W);
        write_f64s(&p, P->sq, 2 * P->cap);
        write_f64s(&p, P->hist, 2 * P->H);
        for (int j = 0; j < P->N; ++j) img_put_i64(&p, P->tracked[j]);
    }
}

/* restore an image of adob_state_write: parse, check every field, then commit. 0; or -1 with the reason in err and
 * nothing changed */
int adob_state_read(AdobKernel *K, const char *buf, size_t len, char *err, size_t err_size) {
    Image im;
    if (image_parse(K, (const unsigned char *)buf, len, &im) != 0 || image_check(K, &im) != 0) {
        if (err != NULL && err_size > 0) snprintf(err, err_size, "%s", refuse_msg);
        return -1;
    }
    image_commit(K, &im);
    return 0;
}

/* the message for a negative code of adob_sample */
void adob_sample_message(const AdobKernel *K, int rc, char *msg, size_t msg_size) {
    int i = -rc - 1;
    if (i >= 0 && i < N_IN)
        snprintf(msg, msg_size, "input %d is not finite", i);
    else if (i >= N_IN && i < N_IN + N_OUT - 1)
        snprintf(msg, msg_size, "output %s came out non-finite at sample %lld (the sample was undone)",
                 ADOB_OUTPUT_NAMES[i - N_IN], (long long)K->s.k);
    else
        snprintf(msg, msg_size, "sample code %d is not one adob_sample returns", rc);
}

/* the output delay compensated in the last sample: the detector's decision with auto, else the setting */
int adob_delay_in_use(const AdobKernel *K) { return K->delay < 0 ? (int)K->au.delay : K->delay; }

/* the sample of the last switch of output_delay = auto's decision (-1: none yet, or not auto), with its logEvents
 * message in msg (delay_detector.switch_message's words); the FMUs log it once, when the sample changes */
long long adob_delay_message(const AdobKernel *K, char *msg, size_t msg_size) {
    const AutoRun *a = &K->au;
    if (K->delay >= 0 || a->switch_k < 0) return -1;
    const char *found = a->delay == 1 ? "the torque reaches the plant one sample after it is output (a Jacobi master at h = Ts)"
                        : a->switch_saturated ? "the torque stayed at its limit without decisive evidence of a late output"
                                              : "the torque reaches the plant in the sample it is output";
    const char *action = a->delay == 1 ? "compensating a one-sample output delay" : "no output delay compensation";
    snprintf(msg, msg_size, "output_delay = auto: %s; %s from sample %lld (t = %.6g s); evidence: residual ratio "
             "%.3g of the other hypothesis over the last ~50 samples", found, action, (long long)a->switch_k,
             (double)a->switch_k * K->Ts, a->switch_ratio);
    return (long long)a->switch_k;
}

/* every actuated attractor predictor is on */
int adob_ready(const AdobKernel *K) {
    for (int ax = 0; ax < 2; ++ax)
        if (K->actuated[ax] && K->pred[ax].kind == K_ATTRACTOR && !K->pred[ax].s.ready) return 0;
    return 1;
}

/* (rows ever appended, rows kept) of the library of axis ax (0 or 1) */
void adob_library_count(const AdobKernel *K, int ax, long *count, long *kept) {
    const Pred *P = &K->pred[ax];
    *count = P->s.count;
    *kept = P->s.end - P->s.start;
}

void adob_free(AdobKernel *K) {
    pred_free(&K->pred[0]);
    pred_free(&K->pred[1]);
}

#if defined(__GNUC__)
__attribute__((format(printf, 3, 4)))
#endif
static int config_error(char *err, size_t err_size, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    if (err != NULL && err_size > 0) vsnprintf(err, err_size, fmt, ap);
    va_end(ap);
    return -1;
}

/* the checks the kernel itself needs (the Python side, dobcore.params, validates every value for the user) */
/* shape: a flat table of configuration checks, one condition per field and message */
static int check_config(const AdobConfig *c, char *err, size_t n) {
    if (c->output_delay < -1 || c->output_delay > 1)
        return config_error(err, n, "output_delay = %d is not allowed: -1 (auto), 0 or 1", c->output_delay);
    if (c->rate_angle < 0 || c->rate_angle > 2)
        return config_error(err, n, "rate_angle = %d is not allowed: 0, 1 or 2", c->rate_angle);
    if (c->output_delay < 0 && c->rate_angle)
        return config_error(err, n, "output_delay = -1 (auto) needs the measured rate: 0 or 1 with rate_angle = %d",
                            c->rate_angle);
    if (c->kind < K_NONE || c->kind > K_ATTRACTOR)
        return config_error(err, n, "predictor kind code %d is not allowed: %d..%d", c->kind, K_NONE, K_ATTRACTOR);
    if (c->kind == K_ATTRACTOR) {
        if (c->output_delay != 0 && c->theiler < 1)
            return config_error(err, n, "theiler >= 1 sample is needed with output_delay = %d (two-step fit)",
                                c->output_delay);
        if (c->q < 1 || c->q > KMAX_Q)
            return config_error(err, n, "q = %d is not allowed by the compiled kernel: 1..%d", c->q, KMAX_Q);
        if (c->N < c->q + 1 || c->lag < 1 || c->theiler < 0 || c->cap < c->N + c->theiler + 1 ||
            c->min_library < c->N || c->reseed_every < 0 || !(c->blend_alpha >= 0.0 && c->blend_alpha <= 1.0))
            return config_error(err, n, "attractor parameters not validated (N, lag, theiler, cap, min_library, "
                                "reseed_every, blend_alpha)");
    }
    /* Jn = Jn_a + Jn_b cos(theta2) is carried to the next sample (Jn_prev) without being an output: it must not
     * overflow, so that every value the kernel carries stays finite */
    if (!isfinite(c->Jn1 + fabs(c->Jn1_cos)))
        return config_error(err, n, "the nominal inertia of axis 1, Jn1 + |Jn1_cos|, is not finite");
    if (!isfinite(c->Jn2 + fabs(c->Jn2_cos)))
        return config_error(err, n, "the nominal inertia of axis 2, Jn2 + |Jn2_cos|, is not finite");
    return 0;
}

static int init_pred(Pred *P, const AdobConfig *c) {
    P->kind = c->kind;
    if (c->kind != K_ATTRACTOR) return 0;
    P->q = c->q; P->N = c->N; P->lag = c->lag; P->theiler = c->theiler;
    P->H = (c->q - 1) * c->lag + c->theiler + 2;
    P->cap = c->cap; P->reseed_every = c->reseed_every; P->min_library = c->min_library;
    P->prior = c->prior; P->ridge = c->ridge; P->gate2 = c->gate2;
    P->blend_alpha = c->blend_alpha;
    P->nearest = c->nearest != 0; P->exact = c->exact != 0; P->lstsq = c->lstsq != 0;
    P->two = c->output_delay != 0; /* 1, or auto, which may switch to 1 */
    return pred_alloc(P);
}

/* configure K from c (K zeroed, or initialised before: its storage is released first). 0; -1 with a message in err
 * for a configuration the kernel cannot run; -2 when the storage cannot be allocated. */
int adob_init(AdobKernel *K, const AdobConfig *c, char *err, size_t err_size) {
    adob_free(K);
    if (check_config(c, err, err_size) != 0) return -1;
    K->Ts = c->Ts; K->pole = c->pole; K->gain = c->gain;
    K->Jn_a[0] = c->Jn1; K->Jn_b[0] = c->Jn1_cos; K->Jn_a[1] = c->Jn2; K->Jn_b[1] = c->Jn2_cos;
    K->kp[0] = c->kp1; K->kd[0] = c->kd1; K->tmax[0] = c->tau_max1;
    K->kp[1] = c->kp2; K->kd[1] = c->kd2; K->tmax[1] = c->tau_max2;
    K->actuated[0] = c->actuated1 != 0; K->actuated[1] = c->actuated2 != 0;
    K->ref_internal = c->ref_internal != 0;
    K->ref_amp[0] = c->ref_amp1; K->ref_freq[0] = c->ref_freq1;
    K->ref_amp[1] = c->ref_amp2; K->ref_freq[1] = c->ref_freq2; K->ref_ramp = c->ref_ramp;
    K->delay = c->output_delay;
    K->rate_angle = c->rate_angle;
    for (int ax = 0; ax < 2; ++ax) {
        memset(&K->pred[ax], 0, sizeof K->pred[ax]);
        if (K->actuated[ax] && init_pred(&K->pred[ax], c) != 0) {
            adob_free(K);
            snprintf(err, err_size, "out of memory for the predictors' storage");
            return -2;
        }
    }
    adob_reset(K);
    return 0;
}

/* One-step predictions of a recorded series through one predictor of configuration c (output_delay and the
 * evidence blend ignored: the predictor alone, as dobcore.predictors.predict_series runs it): out[k] predicts
 * series[k + 1] from series[0..k]. The offline embedding validation runs on this. 0; -1 with a message in err
 * (a configuration the kernel cannot run, a non-finite value); -2 when the storage cannot be allocated. */
int adob_predict_series(const AdobConfig *c, const double *series, size_t n, double *out, char *err, size_t err_size) {
    AdobConfig one = *c;
    one.output_delay = 0;
    if (check_config(&one, err, err_size) != 0) return -1;
    for (size_t k = 0; k < n; ++k)
        if (!isfinite(series[k])) return config_error(err, err_size, "series value %zu is not finite", k);
    Pred P;
    memset(&P, 0, sizeof P);
    if (init_pred(&P, &one) != 0) {
        pred_free(&P);
        snprintf(err, err_size, "out of memory for the predictor's storage");
        return -2;
    }
    pred_reset(&P);
    for (size_t k = 0; k < n; ++k) out[k] = pred_update(&P, series[k], NULL);
    pred_free(&P);
    return 0;
}
