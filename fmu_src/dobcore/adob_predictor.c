/*
 * adob_predictor.c -- the predictor of one axis (dobcore.predictors, dobcore.embedding): a section of adob_kernel.c,
 * which #includes it where it stood; not a translation unit of its own (it uses the kernel's types and includes).
 */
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

