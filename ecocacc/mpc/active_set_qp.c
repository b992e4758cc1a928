/* A primal-dual active-set QP solver for the RTI's shifted QP, warm-started from the step's own start (included by
 * hpipm_shim.c after riccati_ipm.c, whose stage data it reads; rti.py ACTIVE_NOTE).
 *
 * The QP is the one riccati_ipm.c's tq_load puts into tq_stage_t (HPIPM's blocks, bounds at ±inf dropped, x_0 fixed,
 * every inequality one-sided: dᵀz >= e with z = [x; u] of a stage, nx = 2, nu = 3, general rows up to TQ_NGMAX).
 * A guess W of the active rows (as_setup) is solved as an equality-constrained OCP by one Riccati recursion
 * (as_factor), then W is updated as in the primal-dual active-set method (Hintermüller, Ito & Kunisch 2002): rows of
 * W with a negative multiplier leave, rows outside W that the new point violates enter (as_forward_update: with
 * the order rules there); W unchanged = a KKT point of the QP (primal feasible within tol_viol, multipliers >=
 * -tol_lam, complementarity exact: the active rows hold as equalities), whose reduced Hessians on W are positive
 * definite (checked at every stage): a strict local minimiser of the QP where the multipliers are positive.
 *
 * Rows are written on the stage whose inputs they involve: the state bounds of x_{k+1} become rows of stage k
 * through the dynamics x_{k+1} = A x_k + B u_k + b (their multiplier is the bound's; π_k is corrected by it, see
 * as_finish), so every stage's active rows fix part of its inputs u_k given x_k. The Riccati recursion with the
 * active rows as equalities: at stage k, with the cost-to-go ½xᵀPx + pᵀx of stage k+1,
 *   M = H + [A B]ᵀP[A B],  m = g + [A B]ᵀ(P b + p),  active rows D u + C x = e  (D: |W_k| x 3, full row rank)
 *   Dᵀ = Y R (Gram-Schmidt), Z an orthonormal basis of null(D), u = Y R⁻ᵀ(e − C x) + Z c,
 *   c from (ZᵀM_uu Z) c = −Zᵀ(M_uu Y R⁻ᵀ(e − C x) + M_ux x + m_u)   (a Cholesky: the reduced Hessian on the working
 *   set must be positive definite — the check the IPM's barrier Hessians cannot make where the QP is convex only
 *   through its active rows), λ_W = R⁻¹Yᵀ(M_uu u + M_ux x + m_u),
 * all affine in x: u = K x + κ, λ_W = Λ x + ℓ, and the next cost-to-go P = [I; K]ᵀM[I; K], p = [I; K]ᵀ(M[0; κ] + m).
 * A forward pass from x_0 gives z, λ and π_k = P_{k+1}x_{k+1} + p_{k+1}. One update costs one such recursion, from
 * the last stage whose active set changed down (the stages after it keep their factors: the same numbers), and one
 * forward pass (no allocation; the workspace is created once).
 *
 * Failure (returned; the caller then solves the same QP with HPIPM): more active rows at a stage than its 3 inputs or
 * linearly dependent ones after the first update (a rank problem: the pure state row they imply would have to be
 * pushed to the stage before, not done), a reduced Hessian that is not positive definite, no convergence within
 * iter_max updates, a non-finite value.
 */

#define AS_RMAX (2 * TQ_NU + 2 * TQ_NGMAX + 2 * TQ_NX)   /* rows on z_k: input bounds, general rows, x_{k+1} bounds */

enum { AS_OK = 0, AS_MAXITER = 1, AS_NOTPD = 2, AS_NAN = 3, AS_RANK = 5 };

typedef struct {
    int nr;                          /* rows on z_k */
    double d[AS_RMAX][TQ_NZ], e[AS_RMAX];
    int next[AS_RMAX];               /* 1: a bound of x_{k+1} (tq row src of stage k + 1), 0: tq row src of stage k */
    int src[AS_RMAX];
    unsigned char act[AS_RMAX];
    double lam[AS_RMAX];             /* multiplier of each row (0 off the active set) */
    double val[AS_RMAX];             /* dᵀz − e at the last point */
    int na, ia[TQ_NU];               /* active rows of the last factorisation */
    double K[TQ_NU * TQ_NX], kap[TQ_NU], Lm[TQ_NU * TQ_NX], lk[TQ_NU];   /* u = K x + κ, λ_W = Λ x + ℓ */
    double P[TQ_NX * TQ_NX], p[TQ_NX];
    double z[TQ_NZ], pi[TQ_NX];
} as_stage_t;

typedef struct {
    int N, iter_max, iter, status;
    int kstart;                      /* the next factorisation from this stage down (the last update's last change) */
    double tol_viol, tol_lam, guess_lam, guess_box, guess_row;
    double fail[2];                  /* the last failure's stage and status */
    int enter_mode;                  /* 0: every violated row enters, 1: the first of each run of violated rows */
    int defer_mode;                  /* rows inside arcs with negative multipliers, when nothing else changes: 0 all leave,
                                        1 the last of each arc, 2 those of the arc latest in the horizon */
    int tail, tail_ok;               /* the last `tail` stages' guess: the last solve's active set there (if it solved) */
    unsigned char (*tail_act)[AS_RMAX];   /* tail stages */
    int *tail_nr;
    as_stage_t *st;                  /* N stages (k < N); the terminal cost-to-go is stage N's block of tq */
} as_t;

static as_t *as_create(int N, int iter_max, const double *tol) {
    as_t *a = calloc(1, sizeof(as_t));
    if (!a) return NULL;
    a->st = calloc((size_t)N + 1, sizeof(as_stage_t));
    if (!a->st) { free(a); return NULL; }
    a->N = N; a->iter_max = iter_max;
    a->tail_act = calloc((size_t)N, sizeof(*a->tail_act));
    a->tail_nr = calloc((size_t)N, sizeof(int));
    if (!a->tail_act || !a->tail_nr) { free(a->tail_act); free(a->tail_nr); free(a->st); free(a); return NULL; }
    a->tol_viol = tol[0]; a->tol_lam = tol[1]; a->guess_lam = tol[2]; a->guess_box = tol[3];
    a->tail = (int)tol[6];
    a->defer_mode = (int)tol[7];
    a->enter_mode = (int)tol[9];
    a->guess_row = tol[8] > 0.0 ? tol[8] : INFINITY;
    if (a->tail > N) a->tail = N;
    if (a->tail < 0) a->tail = 0;
    return a;
}

static void as_free(as_t *a) {
    if (!a) return;
    free(a->tail_act);
    free(a->tail_nr);
    free(a->st);
    free(a);
}

/* The rows of every stage from tq's stages (after tq_load), and the guess of the active set: a general row whose
 * multiplier in lam (the step's starting multipliers, RTI layout: per stage π (nx), rows (ngs − nx); HPIPM's sign:
 * lam_ug − lam_lg) has the row side's sign and |λ| > guess_lam and whose bound is at most guess_row from the start's
 * row value (e ≥ −guess_row), a bound at most guess_box from the start's variable; on the last `tail` stages the
 * last solve's active set at the same stage instead (the horizon's end does not move with the shift: with tail = 0,
 * 21 updates per QP on highway1 instead of 5). */
static void as_setup(as_t *a, const tq_t *T, const double *lam, int ngs) {
    int N = a->N;
    for (int k = 0; k < N; k++) {
        as_stage_t *q = a->st + k;
        const double *lr = lam + (size_t)k * ngs + TQ_NX;
        int n = 0;
        for (int pass = 0; pass < 2; pass++) {
            const tq_stage_t *s = T->st + k + pass;
            for (int j = 0; j < s->m; j++) {
                int xbox = j < s->mb && s->bvar[j] < TQ_NX;
                if (pass == 0 && xbox) continue;   /* a bound of x_k: stage k − 1's row (x_0 has none: fixed) */
                if (pass == 1 && !xbox) continue;
                double *d = q->d[n];
                int guess;
                if (pass == 1) {   /* sgn·x_{k+1}[v] >= e  <=>  sgn·(A_v x + B_v u) >= e − sgn·b_v */
                    const tq_stage_t *s0 = T->st + k;
                    int v = s->bvar[j];
                    double sg = s->sgn[j];
                    for (int c = 0; c < TQ_NX; c++) d[c] = sg * s0->A[v + c * TQ_NX];
                    for (int c = 0; c < TQ_NU; c++) d[TQ_NX + c] = sg * s0->B[v + c * TQ_NX];
                    q->e[n] = s->e[j] - sg * s0->b[v];
                    guess = s->e[j] >= -a->guess_box;
                } else if (j < s->mb) {
                    memset(d, 0, TQ_NZ * sizeof(double));
                    d[s->bvar[j]] = s->sgn[j];
                    q->e[n] = s->e[j];
                    guess = s->e[j] >= -a->guess_box;
                } else {
                    memcpy(d, s->d[j - s->mb], TQ_NZ * sizeof(double));
                    q->e[n] = s->e[j];
                    double l = lr[s->grow[j - s->mb]];   /* > 0: the upper side (sgn −1) active */
                    guess = (s->sgn[j] > 0 ? l < -a->guess_lam : l > a->guess_lam) && s->e[j] >= -a->guess_row;
                }
                q->next[n] = pass; q->src[n] = j; q->act[n] = (unsigned char)guess; q->lam[n] = 0.0;
                n++;
            }
        }
        q->nr = n;
        int it = k - (N - a->tail);
        if (it >= 0 && a->tail_ok && a->tail_nr[it] == n) memcpy(q->act, a->tail_act[it], n);
    }
}

/* Backward Riccati recursion with the active rows as equalities; AS_OK or a failure status (stage in fail[0]). */
static int as_factor(as_t *a, const tq_t *T) {
    int N = a->N;
    const tq_stage_t *sN = T->st + N;
    double P[TQ_NX * TQ_NX], p[TQ_NX];
    for (int c = 0; c < TQ_NX; c++) {
        for (int i = 0; i < TQ_NX; i++) P[i + c * TQ_NX] = sN->H[i + c * TQ_NZ];
        p[c] = sN->g[c];
    }
    memcpy(a->st[N].P, P, sizeof(P)); memcpy(a->st[N].p, p, sizeof(p));
    int k0 = a->kstart < N - 1 ? a->kstart : N - 1;   /* the stages after the last change keep their factors */
    if (k0 < N - 1) { memcpy(P, a->st[k0 + 1].P, sizeof(P)); memcpy(p, a->st[k0 + 1].p, sizeof(p)); }
    for (int k = k0; k >= 0; k--) {
        const tq_stage_t *s = T->st + k;
        as_stage_t *q = a->st + k;
        double G[TQ_NX * TQ_NZ], PG[TQ_NX * TQ_NZ], M[TQ_NZ * TQ_NZ], m[TQ_NZ], Pbp[TQ_NX];
        for (int c = 0; c < TQ_NZ; c++)
            for (int i = 0; i < TQ_NX; i++) G[i + c * TQ_NX] = c < TQ_NX ? s->A[i + c * TQ_NX] : s->B[i + (c - TQ_NX) * TQ_NX];
        for (int c = 0; c < TQ_NZ; c++)
            for (int i = 0; i < TQ_NX; i++) PG[i + c * TQ_NX] = P[i] * G[c * TQ_NX] + P[i + TQ_NX] * G[1 + c * TQ_NX];
        for (int i = 0; i < TQ_NX; i++) Pbp[i] = P[i] * s->b[0] + P[i + TQ_NX] * s->b[1] + p[i];
        for (int c = 0; c < TQ_NZ; c++) {
            for (int i = c; i < TQ_NZ; i++) {
                double v = 0.5 * (s->H[i + c * TQ_NZ] + s->H[c + i * TQ_NZ]) + G[i * TQ_NX] * PG[c * TQ_NX]
                           + G[1 + i * TQ_NX] * PG[1 + c * TQ_NX];
                M[i + c * TQ_NZ] = M[c + i * TQ_NZ] = v;
            }
            m[c] = s->g[c] + G[c * TQ_NX] * Pbp[0] + G[1 + c * TQ_NX] * Pbp[1];
        }
#define MUU(i, j) M[TQ_NX + (i) + (TQ_NX + (j)) * TQ_NZ]
#define MUX(i, j) M[TQ_NX + (i) + (j) * TQ_NZ]
        /* the active rows' input parts: Dᵀ = Y R by Gram-Schmidt (twice), rank checked */
        int na = 0;
        double Y[TQ_NU][TQ_NU], R[TQ_NU][TQ_NU];
        for (int r = 0; r < q->nr; r++) {
            if (!q->act[r]) continue;
            /* a row of the guess that more rows fix already, or that depends on them, stays out (later: a failure) */
            if (na == TQ_NU) { if (a->iter == 0) { q->act[r] = 0; continue; }
                a->fail[0] = k; return AS_RANK; }
            const double *d = q->d[r] + TQ_NX;
            double v[TQ_NU], nd = 0.0;
            for (int i = 0; i < TQ_NU; i++) { v[i] = d[i]; nd += d[i] * d[i]; }
            for (int l = 0; l < na; l++) R[l][na] = 0.0;
            for (int pass = 0; pass < 2; pass++)
                for (int l = 0; l < na; l++) {
                    double c = Y[l][0] * v[0] + Y[l][1] * v[1] + Y[l][2] * v[2];
                    R[l][na] += c;
                    for (int i = 0; i < TQ_NU; i++) v[i] -= c * Y[l][i];
                }
            double nv = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
            if (!(nv > 1e-9 * sqrt(nd)) || !(nd > 0.0)) {
                if (a->iter == 0) { q->act[r] = 0; continue; }
                a->fail[0] = k; return AS_RANK;
            }
            R[na][na] = nv;
            for (int i = 0; i < TQ_NU; i++) Y[na][i] = v[i] / nv;
            q->ia[na++] = r;
        }
        q->na = na;
        /* Z: an orthonormal basis of the complement of span(Y) (the unit vector with the largest remainder each time) */
        int nzr = TQ_NU - na;
        double B3[TQ_NU][TQ_NU], Z[TQ_NU][TQ_NU];
        int nb = na;
        for (int l = 0; l < na; l++) memcpy(B3[l], Y[l], sizeof(B3[l]));
        for (int n = 0; n < nzr; n++) {
            double best = -1.0, vb[TQ_NU] = {0.0, 0.0, 0.0};
            for (int u = 0; u < TQ_NU; u++) {
                double v[TQ_NU] = {0.0, 0.0, 0.0};
                v[u] = 1.0;
                for (int pass = 0; pass < 2; pass++)
                    for (int l = 0; l < nb; l++) {
                        double c = B3[l][0] * v[0] + B3[l][1] * v[1] + B3[l][2] * v[2];
                        for (int i = 0; i < TQ_NU; i++) v[i] -= c * B3[l][i];
                    }
                double nv = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
                if (nv > best) { best = nv; memcpy(vb, v, sizeof(vb)); }
            }
            best = sqrt(best);
            for (int i = 0; i < TQ_NU; i++) Z[n][i] = B3[nb][i] = vb[i] / best;
            nb++;
        }
        /* a(x) = R⁻ᵀ(e − C x): a0 (na), a1 (na x 2); uY(x) = Yᵀa */
        double a0[TQ_NU], a1[TQ_NU][TQ_NX];
        for (int i = 0; i < na; i++) {
            const double *d = q->d[q->ia[i]];
            double r0 = q->e[q->ia[i]], r1[TQ_NX] = {-d[0], -d[1]};
            for (int l = 0; l < i; l++) {
                r0 -= R[l][i] * a0[l];
                for (int c = 0; c < TQ_NX; c++) r1[c] -= R[l][i] * a1[l][c];
            }
            a0[i] = r0 / R[i][i];
            for (int c = 0; c < TQ_NX; c++) a1[i][c] = r1[c] / R[i][i];
        }
        double uy0[TQ_NU], uy1[TQ_NU][TQ_NX];   /* Y a */
        for (int i = 0; i < TQ_NU; i++) {
            uy0[i] = 0.0; uy1[i][0] = uy1[i][1] = 0.0;
            for (int l = 0; l < na; l++) {
                uy0[i] += Y[l][i] * a0[l];
                for (int c = 0; c < TQ_NX; c++) uy1[i][c] += Y[l][i] * a1[l][c];
            }
        }
        /* reduced Hessian ZᵀM_uu Z, its Cholesky, c(x) */
        double c0[TQ_NU] = {0.0, 0.0, 0.0}, c1[TQ_NU][TQ_NX] = {{0.0}};
        if (nzr) {
            double MZ[TQ_NU][TQ_NU], HZ[TQ_NU][TQ_NU], L[TQ_NU][TQ_NU], g0[TQ_NU], g1[TQ_NU][TQ_NX];
            for (int n = 0; n < nzr; n++)
                for (int i = 0; i < TQ_NU; i++) MZ[n][i] = MUU(i, 0) * Z[n][0] + MUU(i, 1) * Z[n][1] + MUU(i, 2) * Z[n][2];
            for (int n = 0; n < nzr; n++)
                for (int l = 0; l < nzr; l++) HZ[n][l] = Z[n][0] * MZ[l][0] + Z[n][1] * MZ[l][1] + Z[n][2] * MZ[l][2];
            for (int j = 0; j < nzr; j++) {
                double dj = HZ[j][j];
                for (int l = 0; l < j; l++) dj -= L[j][l] * L[j][l];
                double scale = fabs(HZ[j][j]) > 1.0 ? fabs(HZ[j][j]) : 1.0;
                if (!(dj > 1e-12 * scale)) { a->fail[0] = k; return AS_NOTPD; }
                dj = sqrt(dj);
                L[j][j] = dj;
                for (int i = j + 1; i < nzr; i++) {
                    double v = HZ[i][j];
                    for (int l = 0; l < j; l++) v -= L[i][l] * L[j][l];
                    L[i][j] = v / dj;
                }
            }
            /* rhs = Zᵀ(M_uu uY(x) + M_ux x + m_u) = g0 + g1 x */
            double w0[TQ_NU], w1[TQ_NU][TQ_NX];
            for (int i = 0; i < TQ_NU; i++) {
                w0[i] = m[TQ_NX + i];
                for (int c = 0; c < TQ_NX; c++) w1[i][c] = MUX(i, c);
                for (int l = 0; l < TQ_NU; l++) {
                    w0[i] += MUU(i, l) * uy0[l];
                    for (int c = 0; c < TQ_NX; c++) w1[i][c] += MUU(i, l) * uy1[l][c];
                }
            }
            for (int n = 0; n < nzr; n++) {
                g0[n] = Z[n][0] * w0[0] + Z[n][1] * w0[1] + Z[n][2] * w0[2];
                for (int c = 0; c < TQ_NX; c++) g1[n][c] = Z[n][0] * w1[0][c] + Z[n][1] * w1[1][c] + Z[n][2] * w1[2][c];
            }
            /* c = −(L Lᵀ)⁻¹ g, for g0 and both columns of g1 */
            for (int col = 0; col <= TQ_NX; col++) {
                double y[TQ_NU];
                for (int i = 0; i < nzr; i++) {
                    double v = col == 0 ? g0[i] : g1[i][col - 1];
                    for (int l = 0; l < i; l++) v -= L[i][l] * y[l];
                    y[i] = v / L[i][i];
                }
                for (int i = nzr - 1; i >= 0; i--) {
                    double v = y[i];
                    for (int l = i + 1; l < nzr; l++) v -= L[l][i] * y[l];
                    y[i] = v / L[i][i];
                }
                for (int i = 0; i < nzr; i++) {
                    if (col == 0) c0[i] = -y[i]; else c1[i][col - 1] = -y[i];
                }
            }
        }
        /* u = K x + κ */
        for (int i = 0; i < TQ_NU; i++) {
            double v0 = uy0[i], v1[TQ_NX] = {uy1[i][0], uy1[i][1]};
            for (int n = 0; n < nzr; n++) {
                v0 += Z[n][i] * c0[n];
                for (int c = 0; c < TQ_NX; c++) v1[c] += Z[n][i] * c1[n][c];
            }
            q->kap[i] = v0;
            for (int c = 0; c < TQ_NX; c++) q->K[i + c * TQ_NU] = v1[c];
        }
        /* λ_W = R⁻¹Yᵀ(M_uu u + M_ux x + m_u) */
        if (na) {
            double r0[TQ_NU], r1[TQ_NU][TQ_NX];
            for (int i = 0; i < TQ_NU; i++) {
                r0[i] = m[TQ_NX + i];
                for (int c = 0; c < TQ_NX; c++) r1[i][c] = MUX(i, c);
                for (int l = 0; l < TQ_NU; l++) {
                    r0[i] += MUU(i, l) * q->kap[l];
                    for (int c = 0; c < TQ_NX; c++) r1[i][c] += MUU(i, l) * q->K[l + c * TQ_NU];
                }
            }
            double t0[TQ_NU], t1[TQ_NU][TQ_NX];
            for (int l = 0; l < na; l++) {
                t0[l] = Y[l][0] * r0[0] + Y[l][1] * r0[1] + Y[l][2] * r0[2];
                for (int c = 0; c < TQ_NX; c++) t1[l][c] = Y[l][0] * r1[0][c] + Y[l][1] * r1[1][c] + Y[l][2] * r1[2][c];
            }
            for (int i = na - 1; i >= 0; i--) {   /* R λ = t */
                double v0 = t0[i], v1[TQ_NX] = {t1[i][0], t1[i][1]};
                for (int l = i + 1; l < na; l++) {
                    v0 -= R[i][l] * q->lk[l];
                    for (int c = 0; c < TQ_NX; c++) v1[c] -= R[i][l] * q->Lm[l + c * TQ_NU];
                }
                q->lk[i] = v0 / R[i][i];
                for (int c = 0; c < TQ_NX; c++) q->Lm[i + c * TQ_NU] = v1[c] / R[i][i];
            }
        }
        /* P = [I; K]ᵀM[I; K], p = [I; K]ᵀ(M[0; κ] + m) */
        double MK[TQ_NZ][TQ_NX], mk[TQ_NZ];   /* M[I; K] (5 x 2), M[0; κ] + m */
        for (int i = 0; i < TQ_NZ; i++) {
            mk[i] = m[i];
            for (int l = 0; l < TQ_NU; l++) mk[i] += M[i + (TQ_NX + l) * TQ_NZ] * q->kap[l];
            for (int c = 0; c < TQ_NX; c++) {
                double v = M[i + c * TQ_NZ];
                for (int l = 0; l < TQ_NU; l++) v += M[i + (TQ_NX + l) * TQ_NZ] * q->K[l + c * TQ_NU];
                MK[i][c] = v;
            }
        }
        for (int c = 0; c < TQ_NX; c++) {
            for (int i = 0; i < TQ_NX; i++) {
                double v = MK[i][c];
                for (int l = 0; l < TQ_NU; l++) v += q->K[l + i * TQ_NU] * MK[TQ_NX + l][c];
                P[i + c * TQ_NX] = v;
            }
            double v = mk[c];
            for (int l = 0; l < TQ_NU; l++) v += q->K[l + c * TQ_NU] * mk[TQ_NX + l];
            p[c] = v;
        }
        double off = 0.5 * (P[1] + P[2]);
        P[1] = P[2] = off;
        memcpy(q->P, P, sizeof(P)); memcpy(q->p, p, sizeof(p));
#undef MUU
#undef MUX
    }
    return AS_OK;
}

/* Forward pass from x_0 (z, π, λ and each row's value dᵀz − e), then the active-set update; the number of rows that
 * entered or left (-1: non-finite values). Decided from k = N − 1 down:
 * - an active row with a negative multiplier leaves only at the end of its arc (the same row of stage k + 1 not active
 *   after its own update). A gap row bounds a distance, which the force of stage k moves little (its effect is on the
 *   next speed and so on the distance two samples on), and the multipliers along an arc of such rows follow from the
 *   arc's last stage backwards, alternating in sign where that end is wrong; only when nothing else changes do the
 *   rows inside arcs leave (defer_mode 2: those of the arc latest in the horizon);
 * - an inactive row the point violates enters; with enter_mode 1 only the first of a run of violated rows of one
 *   kind at consecutive stages (after a touch the plan drifts, and the rows after the first are violated with it).
 * Closed loop, first 1100 highway1 steps, mean updates per QP (rti.py ACTIVE_NOTE): plain PDAS (every change at
 * once) with tail 2: QPs not solved in 40 updates 169 of 1098; with the rules above 5.3 updates, none. */
static int as_forward_update(as_t *a, const tq_t *T) {
    int N = a->N, changes = 0, deferred = 0;
    double x[TQ_NX] = {T->x0[0], T->x0[1]}, chk = 0.0;
    for (int k = 0; k < N; k++) {
        const tq_stage_t *s = T->st + k;
        as_stage_t *q = a->st + k;
        double *z = q->z;
        z[0] = x[0]; z[1] = x[1];
        for (int i = 0; i < TQ_NU; i++) z[TQ_NX + i] = q->K[i] * x[0] + q->K[i + TQ_NU] * x[1] + q->kap[i];
        for (int i = 0; i < TQ_NX; i++) {
            double v = s->b[i] + s->A[i] * z[0] + s->A[i + TQ_NX] * z[1];
            for (int l = 0; l < TQ_NU; l++) v += s->B[i + l * TQ_NX] * z[TQ_NX + l];
            x[i] = v;
        }
        const double *P1 = a->st[k + 1].P, *p1 = a->st[k + 1].p;
        for (int i = 0; i < TQ_NX; i++) q->pi[i] = P1[i] * x[0] + P1[i + TQ_NX] * x[1] + p1[i];
        for (int r = 0; r < q->nr; r++) q->lam[r] = 0.0;
        for (int i = 0; i < q->na; i++)
            q->lam[q->ia[i]] = q->Lm[i] * z[0] + q->Lm[i + TQ_NU] * z[1] + q->lk[i];
        for (int r = 0; r < q->nr; r++) {
            const double *d = q->d[r];
            double v = d[0] * z[0] + d[1] * z[1] + d[2] * z[2] + d[3] * z[3] + d[4] * z[4] - q->e[r];
            q->val[r] = v;
            chk += v + q->lam[r];
        }
    }
    memcpy(a->st[N].z, x, sizeof(x));
    if (!isfinite(chk)) return -1;
    int kmax = -1;   /* the last stage whose active set changed */
    for (int k = N - 1; k >= 0; k--) {
        as_stage_t *q = a->st + k, *q1 = k + 1 < N ? q + 1 : NULL;
        for (int r = 0; r < q->nr; r++) {
            if (q->act[r]) {
                if (!(q->lam[r] < -a->tol_lam)) continue;
                int inner = q1 && r < q1->nr && q1->next[r] == q->next[r] && q1->src[r] == q->src[r] && q1->act[r];
                if (inner) { deferred++; continue; }
                q->act[r] = 0; changes++;
                if (k > kmax) kmax = k;
            } else if (q->val[r] < -a->tol_viol) {
                if (a->enter_mode && k > 0) {   /* 1: the first of a run of violated rows of one kind enters */
                    const as_stage_t *q0 = q - 1;
                    if (r < q0->nr && q0->next[r] == q->next[r] && q0->src[r] == q->src[r] && !q0->act[r]
                        && q0->val[r] < -a->tol_viol) continue;
                }
                q->act[r] = 1; changes++;
                if (k > kmax) kmax = k;
            }
        }
    }
    if (changes == 0 && deferred) {   /* only rows inside arcs are left to leave: the last of each arc */
        unsigned char done[AS_RMAX];
        memset(done, 0, sizeof(done));
        for (int k = N - 1; k >= 0; k--) {
            as_stage_t *q = a->st + k;
            for (int r = 0; r < q->nr && r < AS_RMAX; r++) {
                if (!q->act[r]) { done[r] = 0; continue; }
                if (done[r] || !(q->lam[r] < -a->tol_lam)) continue;
                if (k > kmax) kmax = k;
                if (a->defer_mode == 0) { q->act[r] = 0; changes++; continue; }
                if (a->defer_mode == 1) { q->act[r] = 0; changes++; done[r] = 1; continue; }
                /* 2: the negative rows of the arc latest in the horizon (where the multipliers' errors come from) */
                for (int kk = k; kk >= 0 && r < a->st[kk].nr && a->st[kk].act[r]; kk--)
                    if (a->st[kk].lam[r] < -a->tol_lam) { a->st[kk].act[r] = 0; changes++; }
                a->kstart = kmax;
                return changes;
            }
        }
    }
    a->kstart = kmax;
    return changes;
}

/* The solution into tq's stages (z, π in the original formulation, λ and t of every row) for read_ipm. */
static void as_finish(as_t *a, tq_t *T) {
    int N = a->N;
    for (int k = 0; k <= N; k++) {
        tq_stage_t *s = T->st + k;
        int nz = k < N ? TQ_NZ : TQ_NX;
        memcpy(s->z, a->st[k].z, nz * sizeof(double));
        for (int j = 0; j < s->m; j++) s->lam[j] = 0.0;
        if (k < N) memcpy(s->pi, a->st[k].pi, sizeof(s->pi));
    }
    for (int k = 0; k < N; k++) {
        const as_stage_t *q = a->st + k;
        for (int r = 0; r < q->nr; r++) {
            tq_stage_t *s = T->st + k + q->next[r];
            int j = q->src[r];
            s->lam[j] = q->lam[r];
            /* a bound of x_{k+1} written on stage k: π_k of the original QP = π'_k − sgn·λ e_v (rti.py ACTIVE_NOTE) */
            if (q->next[r]) T->st[k].pi[s->bvar[j]] -= s->sgn[j] * q->lam[r];
        }
    }
    for (int k = 0; k <= N; k++) {
        tq_stage_t *s = T->st + k;
        int nz = k < N ? TQ_NZ : TQ_NX;
        for (int j = 0; j < s->m; j++) s->t[j] = tq_row(s, j, nz, s->z) - s->e[j];
    }
}

/* Solve the QP in T (loaded by tq_load) from the active-set guess of (lam, the bounds); AS_OK with the solution in
 * T's stages, or a failure status. */

static int as_solve(as_t *a, tq_t *T, const double *lam, int ngs) {
    as_setup(a, T, lam, ngs);
    a->iter = 0;
    a->kstart = a->N - 1;
    for (int it = 0;; it++) {
        int st = as_factor(a, T);
        a->iter = it + 1;
        if (st != AS_OK) {
            a->tail_ok = 0;
            a->fail[1] = st; return a->status = st; }
        int ch = as_forward_update(a, T);
        if (ch < 0) { a->fail[1] = AS_NAN; a->tail_ok = 0; return a->status = AS_NAN; }
        if (ch == 0) break;
        if (it + 1 >= a->iter_max) { a->fail[1] = AS_MAXITER; a->tail_ok = 0; return a->status = AS_MAXITER; }
    }
    for (int i = 0; i < a->tail; i++) {   /* the horizon's end stays where it is in the next step's guess */
        const as_stage_t *q = a->st + a->N - a->tail + i;
        a->tail_nr[i] = q->nr;
        memcpy(a->tail_act[i], q->act, q->nr);
    }
    a->tail_ok = 1;
    as_finish(a, T);
    double mu;
    if (tq_residuals(T, &mu)) return a->status = AS_NAN;
    return a->status = AS_OK;
}
