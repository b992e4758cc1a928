/* A primal-dual interior-point QP solver for the RTI's shifted QP (included by hpipm_shim.c; rti.py RICCATI_NOTE).
 *
 * The QP is HPIPM's OCP QP (hpipm_shim.c's stored blocks, HPIPM's conventions) for the size of the Eco-CACC with
 * one input: nx = 2 states, nu = 3 stage inputs (the wheel force and the two L1 slacks), at most TQ_NGMAX general
 * rows per stage, x_0 fixed by equal bounds:
 *
 *   min  sum_k ½[x;u]ᵀ[Q Sᵀ; S R][x;u] + qᵀx + rᵀu
 *   s.t. x_{k+1} = A x_k + B u_k + b,  lbx <= x[idxbx] <= ubx,  lbu <= u[idxbu] <= ubu,  lg <= C x + D u <= ug.
 *
 * Bounds at ±inf (HPIPM_INF, what the shim passes for an unbounded variable or row side) are dropped, every other
 * bound is one one-sided inequality dᵀz >= e (z = [x; u] of the stage) with slack t >= 0 and multiplier λ >= 0.
 * Mehrotra's predictor-corrector on the KKT conditions (Lagrangian f + Σ πᵀ(A x + B u + b − x⁺) − Σ λ(dᵀz − e − t)),
 * one step length for primal and dual; each Newton system is an equality-constrained OCP with the stage Hessians
 * H + Σ (λ/t) d dᵀ, solved by the classical Riccati recursion written out for these sizes: one factorisation per
 * iteration (a 3x3 Cholesky and 2x2 products per stage), two vector passes (predictor, corrector). π is solved
 * for directly (not as a step), as the dynamics are linear. Everything lives in the workspace created once.
 *
 * Outputs in HPIPM's convention as the shim reads them (hpipm_shim.c): the primal solution, π_k (CasADi's multiplier
 * of the rows F − x_{k+1}), per box or row lam_ub − lam_lb. The multiplier of the fixed x_0 is what stationarity
 * leaves for it (what HPIPM's equal bounds give).
 *
 * Failure (returned, never a bad answer): not converged within iter_max, a non-finite residual, a Cholesky pivot
 * that is not positive (the Newton system's reduced Hessian not positive definite), x_0 not fixed, an equality
 * among the other bounds; the caller then solves the same QP with HPIPM. The QP is not convex on many RTI steps
 * (rti.py RICCATI_NOTE): a converged IPM can stop at another KKT point than HPIPM's, so the shim takes its step only
 * if the new iterate passes a stationarity threshold (accept_stat), else HPIPM's.
 */

#define TQ_NX 2
#define TQ_NU 3
#define TQ_NZ 5
#define TQ_NGMAX 8
#define TQ_MMAX (2 * (TQ_NZ + TQ_NGMAX))

enum { TQ_OK = 0, TQ_MAXITER = 1, TQ_NOTPD = 2, TQ_NAN = 3, TQ_DATA = 4 };

typedef struct {
    /* data of one step */
    double A[TQ_NX * TQ_NX], B[TQ_NX * TQ_NU], b[TQ_NX];   /* column-major */
    double H[TQ_NZ * TQ_NZ], g[TQ_NZ];                      /* z = [x; u], column-major, full */
    int mb, m;                                              /* box rows first (mb), then general rows (m - mb) */
    int bvar[2 * TQ_NZ];                                    /* box row: the variable (index in z) */
    double sgn[TQ_MMAX];                                    /* +1 lower bound, -1 upper bound */
    int grow[2 * TQ_NGMAX];                                 /* general row: HPIPM's row index */
    double d[2 * TQ_NGMAX][TQ_NZ];                          /* general row, signed: dᵀz >= e */
    double e[TQ_MMAX];
    /* iterate and Newton step */
    double z[TQ_NZ], pi[TQ_NX], lam[TQ_MMAX], t[TQ_MMAX];
    double dz[TQ_NZ], pin[TQ_NX], dlam[TQ_MMAX], dt[TQ_MMAX];
    double rd[TQ_NZ], rb[TQ_NX], rp[TQ_MMAX], rc[TQ_MMAX];
    /* Riccati factorisation */
    double P[TQ_NX * TQ_NX], p[TQ_NX], L[TQ_NU * TQ_NU], Y[TQ_NU * TQ_NX], y[TQ_NU];
} tq_stage_t;

typedef struct {
    int N, iter_max, iter, status, nfix;
    double tol[4];            /* stationarity, equality, inequality (largest entries), complementarity (largest λ·t); scaled units */
    double fail[4];           /* the last failed pivot: stage, index, pivot, diagonal entry (diagnostics) */
    double mu0;               /* the start's complementarity: t = max(dᵀz − e, √mu0), λ = mu0 / t */
    double res[4];            /* residuals of the last iterate */
    double x0[TQ_NX];
    tq_stage_t *st;           /* N + 1 stages */
} tq_t;

static tq_t *tq_create(int N, int iter_max, const double *tol) {
    tq_t *q = calloc(1, sizeof(tq_t));
    if (!q) return NULL;
    q->st = calloc((size_t)N + 1, sizeof(tq_stage_t));
    if (!q->st) { free(q); return NULL; }
    q->N = N;
    q->iter_max = iter_max;
    for (int i = 0; i < 4; i++) q->tol[i] = tol[i];
    q->mu0 = tol[4] > 0.0 ? tol[4] : 1.0;
    return q;
}

static void tq_free(tq_t *q) {
    if (!q) return;
    free(q->st);
    free(q);
}

/* the value of inequality row j of stage s at z (box rows ±z_v, general rows dᵀz; the row is value >= e) */
static inline double tq_row(const tq_stage_t *s, int j, int nz, const double *z) {
    if (j < s->mb) return s->sgn[j] * z[s->bvar[j]];
    const double *d = s->d[j - s->mb];
    double v = 0.0;
    for (int i = 0; i < nz; i++) v += d[i] * z[i];
    return v;
}

/* residuals: rd (stationarity without π), rb (dynamics), rp (inequalities); the convergence figures in q->res (largest
 * |entry| of each residual and the largest complementarity product λ·t); *mu_out the mean λ·t (Mehrotra's centring) */
static int tq_residuals(tq_t *q, double *mu_out) {
    int N = q->N;
    double stat = 0.0, eq = 0.0, ineq = 0.0, comp = 0.0, cmax = 0.0;
    int mtot = 0;
    for (int k = 0; k <= N; k++) {
        tq_stage_t *s = q->st + k;
        int nz = k < N ? TQ_NZ : TQ_NX;
        for (int i = 0; i < nz; i++) {
            double a = s->g[i];
            for (int j = 0; j < nz; j++) a += s->H[i + j * TQ_NZ] * s->z[j];
            s->rd[i] = a;
        }
        for (int j = 0; j < s->mb; j++) s->rd[s->bvar[j]] -= s->sgn[j] * s->lam[j];
        for (int j = s->mb; j < s->m; j++) {
            const double *d = s->d[j - s->mb];
            for (int i = 0; i < nz; i++) s->rd[i] -= d[i] * s->lam[j];
        }
        /* full stationarity with π (x_0's rows excluded: their multiplier is the fixing bound's) */
        for (int i = (k == 0 ? TQ_NX : 0); i < nz; i++) {
            double a = s->rd[i];
            if (k < N) for (int j = 0; j < TQ_NX; j++) a += (i < TQ_NX ? s->A[j + i * TQ_NX] : s->B[j + (i - TQ_NX) * TQ_NX]) * s->pi[j];
            if (k > 0 && i < TQ_NX) a -= q->st[k - 1].pi[i];
            a = fabs(a);
            stat = a > stat ? a : stat;
        }
        if (k < N) {
            const tq_stage_t *s1 = s + 1;
            for (int i = 0; i < TQ_NX; i++) {
                double a = s->b[i] - s1->z[i];
                for (int j = 0; j < TQ_NX; j++) a += s->A[i + j * TQ_NX] * s->z[j];
                for (int j = 0; j < TQ_NU; j++) a += s->B[i + j * TQ_NX] * s->z[TQ_NX + j];
                s->rb[i] = a;
                a = fabs(a);
                eq = a > eq ? a : eq;
            }
        }
        for (int j = 0; j < s->m; j++) {
            double a = tq_row(s, j, nz, s->z) - s->e[j] - s->t[j];
            s->rp[j] = a;
            a = fabs(a);
            ineq = a > ineq ? a : ineq;
            a = s->lam[j] * s->t[j];
            comp += a;
            cmax = a > cmax ? a : cmax;
        }
        mtot += s->m;
    }
    double mu = mtot > 0 ? comp / mtot : 0.0;
    q->res[0] = stat; q->res[1] = eq; q->res[2] = ineq; q->res[3] = cmax;   /* the largest λ·t, not the mean μ */
    *mu_out = mu;
    return isfinite(stat + eq + ineq + mu) ? 0 : -1;
}

/* The Riccati factorisation of the Newton system (Hessians H + Σ (λ/t) d dᵀ). Returns 0, or -1 at a pivot <= 0. */
static int tq_factor(tq_t *q) {
    int N = q->N;
    double Ht[TQ_NZ * TQ_NZ];
    for (int k = N; k >= 0; k--) {
        tq_stage_t *s = q->st + k;
        int nz = k < N ? TQ_NZ : TQ_NX;
        for (int i = 0; i < TQ_NZ * TQ_NZ; i++) Ht[i] = s->H[i];
        for (int j = 0; j < s->mb; j++) { int v = s->bvar[j]; Ht[v + v * TQ_NZ] += s->lam[j] / s->t[j]; }
        for (int j = s->mb; j < s->m; j++) {
            const double *d = s->d[j - s->mb];
            double w = s->lam[j] / s->t[j];
            for (int c = 0; c < nz; c++) {
                double wc = w * d[c];
                if (wc == 0.0) continue;
                for (int i = 0; i < nz; i++) Ht[i + c * TQ_NZ] += wc * d[i];
            }
        }
        if (k == N) {
            for (int c = 0; c < TQ_NX; c++) for (int i = 0; i < TQ_NX; i++) s->P[i + c * TQ_NX] = Ht[i + c * TQ_NZ];
            continue;
        }
        const double *P1 = s[1].P;
        double PA[TQ_NX * TQ_NX], PB[TQ_NX * TQ_NU], Qp[TQ_NX * TQ_NX], Sp[TQ_NU * TQ_NX], R[TQ_NU * TQ_NU];
        for (int c = 0; c < TQ_NX; c++)
            for (int i = 0; i < TQ_NX; i++) PA[i + c * TQ_NX] = P1[i] * s->A[c * TQ_NX] + P1[i + TQ_NX] * s->A[1 + c * TQ_NX];
        for (int c = 0; c < TQ_NU; c++)
            for (int i = 0; i < TQ_NX; i++) PB[i + c * TQ_NX] = P1[i] * s->B[c * TQ_NX] + P1[i + TQ_NX] * s->B[1 + c * TQ_NX];
        for (int c = 0; c < TQ_NX; c++)
            for (int i = 0; i < TQ_NX; i++)
                Qp[i + c * TQ_NX] = Ht[i + c * TQ_NZ] + s->A[i * TQ_NX] * PA[c * TQ_NX] + s->A[1 + i * TQ_NX] * PA[1 + c * TQ_NX];
        for (int c = 0; c < TQ_NX; c++)
            for (int i = 0; i < TQ_NU; i++)
                Sp[i + c * TQ_NU] = Ht[TQ_NX + i + c * TQ_NZ] + s->B[i * TQ_NX] * PA[c * TQ_NX] + s->B[1 + i * TQ_NX] * PA[1 + c * TQ_NX];
        for (int c = 0; c < TQ_NU; c++)
            for (int i = c; i < TQ_NU; i++)
                R[i + c * TQ_NU] = Ht[TQ_NX + i + (TQ_NX + c) * TQ_NZ] + s->B[i * TQ_NX] * PB[c * TQ_NX]
                                   + s->B[1 + i * TQ_NX] * PB[1 + c * TQ_NX];
        /* Cholesky R = L Lᵀ (lower) */
        double *L = s->L;
        for (int j = 0; j < TQ_NU; j++) {
            double dj = R[j + j * TQ_NU];
            for (int l = 0; l < j; l++) dj -= L[j + l * TQ_NU] * L[j + l * TQ_NU];
            if (!(dj > 1e-14 * fabs(R[j + j * TQ_NU])) || !(dj > 0.0)) {
                q->fail[0] = k; q->fail[1] = j; q->fail[2] = dj; q->fail[3] = R[j + j * TQ_NU];
                return -1;
            }
            dj = sqrt(dj);
            L[j + j * TQ_NU] = dj;
            for (int i = j + 1; i < TQ_NU; i++) {
                double a = R[i + j * TQ_NU];
                for (int l = 0; l < j; l++) a -= L[i + l * TQ_NU] * L[j + l * TQ_NU];
                L[i + j * TQ_NU] = a / dj;
            }
        }
        /* Y = L⁻¹ S', P = Q' − YᵀY */
        for (int c = 0; c < TQ_NX; c++)
            for (int i = 0; i < TQ_NU; i++) {
                double a = Sp[i + c * TQ_NU];
                for (int l = 0; l < i; l++) a -= L[i + l * TQ_NU] * s->Y[l + c * TQ_NU];
                s->Y[i + c * TQ_NU] = a / L[i + i * TQ_NU];
            }
        for (int c = 0; c < TQ_NX; c++)
            for (int i = 0; i < TQ_NX; i++) {
                double a = 0.5 * (Qp[i + c * TQ_NX] + Qp[c + i * TQ_NX]);
                for (int l = 0; l < TQ_NU; l++) a -= s->Y[l + i * TQ_NU] * s->Y[l + c * TQ_NU];
                s->P[i + c * TQ_NX] = a;
            }
    }
    return 0;
}

/* One Newton step for the complementarity right-hand side rc (in each stage): dz, pin (the new π), dt, dlam. */
static void tq_solve_step(tq_t *q) {
    int N = q->N;
    double gt[TQ_NZ];
    /* backward: p_k */
    for (int k = N; k >= 0; k--) {
        tq_stage_t *s = q->st + k;
        int nz = k < N ? TQ_NZ : TQ_NX;
        for (int i = 0; i < nz; i++) gt[i] = s->rd[i];
        for (int j = 0; j < s->mb; j++) gt[s->bvar[j]] += s->sgn[j] * (s->rc[j] + s->lam[j] * s->rp[j]) / s->t[j];
        for (int j = s->mb; j < s->m; j++) {
            const double *d = s->d[j - s->mb];
            double a = (s->rc[j] + s->lam[j] * s->rp[j]) / s->t[j];
            for (int i = 0; i < nz; i++) gt[i] += d[i] * a;
        }
        if (k == N) { s->p[0] = gt[0]; s->p[1] = gt[1]; continue; }
        const tq_stage_t *s1 = s + 1;
        double pb[TQ_NX], rr[TQ_NU];
        for (int i = 0; i < TQ_NX; i++) pb[i] = s1->p[i] + s1->P[i] * s->rb[0] + s1->P[i + TQ_NX] * s->rb[1];
        for (int i = 0; i < TQ_NU; i++) rr[i] = gt[TQ_NX + i] + s->B[i * TQ_NX] * pb[0] + s->B[1 + i * TQ_NX] * pb[1];
        for (int i = 0; i < TQ_NU; i++) {
            double a = rr[i];
            for (int l = 0; l < i; l++) a -= s->L[i + l * TQ_NU] * s->y[l];
            s->y[i] = a / s->L[i + i * TQ_NU];
        }
        for (int i = 0; i < TQ_NX; i++) {
            double a = gt[i] + s->A[i * TQ_NX] * pb[0] + s->A[1 + i * TQ_NX] * pb[1];
            for (int l = 0; l < TQ_NU; l++) a -= s->Y[l + i * TQ_NU] * s->y[l];
            s->p[i] = a;
        }
    }
    /* forward: du = −L⁻ᵀ(Y dx + y), dx⁺ = A dx + B du + rb (rb = the dynamics residual), π = P⁺ dx⁺ + p⁺ */
    q->st[0].dz[0] = q->st[0].dz[1] = 0.0;
    for (int k = 0; k <= N; k++) {
        tq_stage_t *s = q->st + k;
        int nz = k < N ? TQ_NZ : TQ_NX;
        if (k < N) {
            double v[TQ_NU], *du = s->dz + TQ_NX;
            for (int i = 0; i < TQ_NU; i++) v[i] = s->y[i] + s->Y[i] * s->dz[0] + s->Y[i + TQ_NU] * s->dz[1];
            for (int i = TQ_NU - 1; i >= 0; i--) {
                double a = v[i];
                for (int l = i + 1; l < TQ_NU; l++) a += s->L[l + i * TQ_NU] * du[l];
                du[i] = -a / s->L[i + i * TQ_NU];
            }
            tq_stage_t *s1 = s + 1;
            for (int i = 0; i < TQ_NX; i++) {
                double a = s->rb[i] + s->A[i] * s->dz[0] + s->A[i + TQ_NX] * s->dz[1];
                for (int l = 0; l < TQ_NU; l++) a += s->B[i + l * TQ_NX] * du[l];
                s1->dz[i] = a;
            }
            for (int i = 0; i < TQ_NX; i++) s->pin[i] = s1->P[i] * s1->dz[0] + s1->P[i + TQ_NX] * s1->dz[1] + s1->p[i];
        }
        for (int j = 0; j < s->m; j++) {
            double dtj = tq_row(s, j, nz, s->dz) + s->rp[j];
            s->dt[j] = dtj;
            s->dlam[j] = -(s->rc[j] + s->lam[j] * dtj) / s->t[j];
        }
    }
}

/* the largest step in (0, 1] that keeps t and λ non-negative */
static double tq_max_step(const tq_t *q) {
    double a = 1.0;
    for (int k = 0; k <= q->N; k++) {
        const tq_stage_t *s = q->st + k;
        for (int j = 0; j < s->m; j++) {
            if (s->dt[j] < 0.0 && a * s->dt[j] < -s->t[j]) a = -s->t[j] / s->dt[j];
            if (s->dlam[j] < 0.0 && a * s->dlam[j] < -s->lam[j]) a = -s->lam[j] / s->dlam[j];
        }
    }
    return a;
}

/* Solve the QP whose data tq_stage_t holds (z, π, λ, t initialised by the caller's set-up). */
static int tq_ipm(tq_t *q) {
    int N = q->N;
    double mu;
    q->iter = 0;
    for (int it = 0;; it++) {
        if (tq_residuals(q, &mu)) return q->status = TQ_NAN;
        if (q->res[0] <= q->tol[0] && q->res[1] <= q->tol[1] && q->res[2] <= q->tol[2] && q->res[3] <= q->tol[3])
            return q->status = TQ_OK;
        if (it >= q->iter_max) return q->status = TQ_MAXITER;
        q->iter = it + 1;
        if (tq_factor(q)) return q->status = TQ_NOTPD;
        /* predictor (affine scaling) */
        int mtot = 0;
        for (int k = 0; k <= N; k++) {
            tq_stage_t *s = q->st + k;
            for (int j = 0; j < s->m; j++) s->rc[j] = s->lam[j] * s->t[j];
            mtot += s->m;
        }
        tq_solve_step(q);
        double alpha = tq_max_step(q), mu_aff = 0.0;
        for (int k = 0; k <= N; k++) {
            tq_stage_t *s = q->st + k;
            for (int j = 0; j < s->m; j++) mu_aff += (s->lam[j] + alpha * s->dlam[j]) * (s->t[j] + alpha * s->dt[j]);
        }
        mu_aff = mtot > 0 ? mu_aff / mtot : 0.0;
        double sigma = mu > 0.0 ? mu_aff / mu : 0.0;
        sigma = sigma > 1.0 ? 1.0 : sigma * sigma * sigma;
        /* corrector */
        for (int k = 0; k <= N; k++) {
            tq_stage_t *s = q->st + k;
            for (int j = 0; j < s->m; j++) s->rc[j] = s->lam[j] * s->t[j] + s->dlam[j] * s->dt[j] - sigma * mu;
        }
        tq_solve_step(q);
        alpha = tq_max_step(q);
        alpha = alpha < 1.0 ? 0.995 * alpha : 1.0;
        if (!(alpha > 0.0)) return q->status = TQ_NAN;
        for (int k = 0; k <= N; k++) {
            tq_stage_t *s = q->st + k;
            int nz = k < N ? TQ_NZ : TQ_NX;
            for (int i = (k == 0 ? TQ_NX : 0); i < nz; i++) s->z[i] += alpha * s->dz[i];
            if (k < N) for (int i = 0; i < TQ_NX; i++) s->pi[i] += alpha * (s->pin[i] - s->pi[i]);
            for (int j = 0; j < s->m; j++) {
                s->t[j] += alpha * s->dt[j];
                s->lam[j] += alpha * s->dlam[j];
            }
        }
    }
}
