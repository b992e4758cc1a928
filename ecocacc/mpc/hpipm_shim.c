/* Direct HPIPM calls for the Eco-CACC RTI (ecocacc/mpc/hpipm_direct.py compiles and loads this file).
 *
 * One shim instance holds HPIPM's dim, qp, sol, ipm arg and ipm workspace, created once (one malloc);
 * each solve copies one flat array of stage blocks in (layout below), solves, and writes the primal
 * step and the multipliers out in the RTI's own layout (rti.py): per stage k < N the variables
 * [x_k, u_k] and the rows [dynamics (nx), general rows (ng)], then x_N.
 *
 * Input layout, stage k < N (column-major blocks, dims of the stage):
 *   A (nx1*nx) B (nx1*nu) b (nx1) Q (nx*nx) S (nu*nx) R (nu*nu) q (nx) r (nu)
 *   lbx (nbx) ubx (nbx) lbu (nbu) ubu (nbu) C (ng*nx) D (ng*nu) lg (ng) ug (ng)
 * stage N: Q q lbx ubx (and C lg ug if ng[N] > 0; nu[N] must be 0).
 * HPIPM's problem: min sum ½[u;x]ᵀ[R S; Sᵀ Q][u;x] + rᵀu + qᵀx, x_{k+1} = A x_k + B u_k + b,
 * lbx ≤ x[idxbx] ≤ ubx, lbu ≤ u[idxbu] ≤ ubu, lg ≤ C x + D u ≤ ug.
 * Output: dw (variables as above), lam_a (per stage k < N: pi_k (CasADi's multiplier of the dynamics
 * rows written F − x_{k+1}, Lagrangian f + λᵀg), lam_ug − lam_lg), lam_x (lam_ub − lam_lb per boxed variable, 0 otherwise).
 */
#include <stdlib.h>
#include <math.h>
#include <string.h>
#include <time.h>

#include "hpipm_d_ocp_qp.h"
#include "hpipm_d_ocp_qp_dim.h"
#include "hpipm_d_ocp_qp_ipm.h"
#include "hpipm_d_ocp_qp_sol.h"
#include "hpipm_d_part_cond.h"

#define NMAX_STAGE 64   /* largest nx, nu, nb or ng of a stage (stack buffers) */

#include "riccati_ipm.c"  /* the structure-exploiting IPM for the shifted QP (rti.py RICCATI_NOTE) */
#include "active_set_qp.c"  /* the active-set QP solver warm-started from the step's start (rti.py ACTIVE_NOTE) */

typedef struct {
    int N;
    int *nx, *nu, *nbx, *nbu, *ng, *ns;
    int **idxbx, **idxbu;
    struct d_ocp_qp_dim dim;
    struct d_ocp_qp qp;
    struct d_ocp_qp_sol sol;
    struct d_ocp_qp_ipm_arg arg;
    struct d_ocp_qp_ipm_ws ws;
    void *mem, *dim_mem, *ws_mem;
    /* partial condensing (tol[5] = N2 > 0 blocks): HPIPM's IPM solves the partially condensed QP (qp2) and the
     * solution is expanded back into sol; arg and ws are then of the condensed dimensions (dim2) */
    int N2;
    struct d_ocp_qp_dim dim2;
    struct d_ocp_qp qp2;
    struct d_ocp_qp_sol sol2;
    struct d_part_cond_qp_arg pc_arg;
    struct d_part_cond_qp_ws pc_ws;
    int *block_size;
    void *pc_mem, *pc_ws_mem;
    int *idx;
    int last_iter;
    int last_status;
} shim_t;

static size_t align64(size_t n) { return (n + 63) & ~(size_t)63; }

/* options: mode (0 speed_abs, 1 speed, 2 balance, 3 robust), iter_max, warm_start, itref_corr_max (<0: default),
 * tolerances tol[0..3] = stat, eq, ineq, comp (<= 0: default), tol[4] = Riccati algorithm (< 0: default), tol[5] = N2,
 * the blocks of HPIPM's partial condensing (<= 0 or >= N: none), tol[6] = the condensing's Riccati algorithm (< 0:
 * HPIPM's default, square root). Box indices: idxbx/idxbu concatenated over stages. */
void *ecocacc_hpipm_create(int N, const int *nx, const int *nu, const int *nbx, const int *nbu, const int *ng,
                           const int *ns, const int *idxbx_all, const int *idxbu_all, int mode, int iter_max, int warm_start,
                           int itref_corr_max, const double *tol) {
    if (N < 1 || N > 100000) return NULL;
    shim_t *s = calloc(1, sizeof(shim_t));
    if (!s) return NULL;
    s->N = N;
    int n1 = N + 1;
    s->nx = calloc(7 * n1, sizeof(int));
    s->nu = s->nx + n1; s->nbx = s->nu + n1; s->nbu = s->nbx + n1; s->ng = s->nbu + n1; s->ns = s->ng + n1;
    int nbtot = 0;
    for (int k = 0; k <= N; k++) {
        s->nx[k] = nx[k]; s->nu[k] = nu[k]; s->nbx[k] = nbx[k]; s->nbu[k] = nbu[k]; s->ng[k] = ng[k];
        s->ns[k] = ns ? ns[k] : 0;
        nbtot += nbx[k] + nbu[k];
        if (nx[k] > NMAX_STAGE || nu[k] > NMAX_STAGE || ng[k] > NMAX_STAGE) { free(s->nx); free(s); return NULL; }
    }
    int *idx = calloc(nbtot > 0 ? (size_t)nbtot : 1u, sizeof(int));
    s->idx = idx;
    s->idxbx = calloc(2 * n1, sizeof(int *));
    s->idxbu = s->idxbx + n1;
    int ox = 0, ou = 0, o = 0;
    for (int k = 0; k <= N; k++) {
        s->idxbx[k] = idx + o;
        for (int i = 0; i < nbx[k]; i++) idx[o++] = idxbx_all[ox++];
        s->idxbu[k] = idx + o;
        for (int i = 0; i < nbu[k]; i++) idx[o++] = idxbu_all[ou++];
    }
    size_t dim_size = align64(d_ocp_qp_dim_memsize(N));
    void *dim_mem = malloc(dim_size);
    s->dim_mem = dim_mem;
    d_ocp_qp_dim_create(N, &s->dim, dim_mem);
    d_ocp_qp_dim_set_all(s->nx, s->nu, s->nbx, s->nbu, s->ng, s->ns, &s->dim);
    int N2 = tol && tol[5] > 0 && tol[5] < N ? (int)tol[5] : 0;
    s->N2 = N2;
    struct d_ocp_qp_dim *dim_ipm = &s->dim;   /* the dimensions HPIPM's IPM works on */
    size_t pc_size = 0, qp2_size = 0, sol2_size = 0, dim2_size = 0, pcws_size = 0;
    if (N2) {   /* the partially condensed problem's dimensions, then its memory beside the full QP's */
        s->block_size = calloc(N2 + 1, sizeof(int));
        dim2_size = align64(d_ocp_qp_dim_memsize(N2));
        s->pc_mem = malloc(dim2_size + 64);
        if (!s->block_size || !s->pc_mem) return NULL;
        d_ocp_qp_dim_create(N2, &s->dim2, s->pc_mem);
        d_part_cond_qp_compute_block_size(N, N2, s->block_size);
        d_part_cond_qp_compute_dim(&s->dim, s->block_size, &s->dim2);
        dim_ipm = &s->dim2;
        pc_size = align64(d_part_cond_qp_arg_memsize(N2));
        qp2_size = align64(d_ocp_qp_memsize(&s->dim2));
        sol2_size = align64(d_ocp_qp_sol_memsize(&s->dim2));
    }
    size_t qp_size = align64(d_ocp_qp_memsize(&s->dim));
    size_t sol_size = align64(d_ocp_qp_sol_memsize(&s->dim));
    size_t arg_size = align64(d_ocp_qp_ipm_arg_memsize(dim_ipm));
    s->mem = NULL;
    char *m = malloc(qp_size + sol_size + arg_size + pc_size + qp2_size + sol2_size + 64);
    if (!m || !dim_mem) return NULL;
    s->mem = m;
    d_ocp_qp_create(&s->dim, &s->qp, m);
    d_ocp_qp_sol_create(&s->dim, &s->sol, m + qp_size);
    d_ocp_qp_ipm_arg_create(dim_ipm, &s->arg, m + qp_size + sol_size);
    if (N2) {
        char *m2 = m + qp_size + sol_size + arg_size;
        d_part_cond_qp_arg_create(N2, &s->pc_arg, m2);
        d_part_cond_qp_arg_set_default(&s->pc_arg);
        if (tol[6] >= 0) d_part_cond_qp_arg_set_ric_alg((int)tol[6], &s->pc_arg);
        d_ocp_qp_create(&s->dim2, &s->qp2, m2 + pc_size);
        d_ocp_qp_sol_create(&s->dim2, &s->sol2, m2 + pc_size + qp2_size);
        pcws_size = d_part_cond_qp_ws_memsize(&s->dim, s->block_size, &s->dim2, &s->pc_arg);
        void *pcw = malloc(pcws_size + 64);
        s->pc_ws_mem = pcw;
        if (!pcw) return NULL;
        d_part_cond_qp_ws_create(&s->dim, s->block_size, &s->dim2, &s->pc_arg, &s->pc_ws, pcw);
    }
    d_ocp_qp_ipm_arg_set_default((enum hpipm_mode)mode, &s->arg);
    d_ocp_qp_ipm_arg_set_iter_max(&iter_max, &s->arg);
    d_ocp_qp_ipm_arg_set_warm_start(&warm_start, &s->arg);
    if (itref_corr_max >= 0) s->arg.itref_corr_max = itref_corr_max;   /* no setter for it in this HPIPM */
    if (tol) {
        double t;
        if (tol[0] > 0) { t = tol[0]; d_ocp_qp_ipm_arg_set_tol_stat(&t, &s->arg); }
        if (tol[1] > 0) { t = tol[1]; d_ocp_qp_ipm_arg_set_tol_eq(&t, &s->arg); }
        if (tol[2] > 0) { t = tol[2]; d_ocp_qp_ipm_arg_set_tol_ineq(&t, &s->arg); }
        if (tol[3] > 0) { t = tol[3]; d_ocp_qp_ipm_arg_set_tol_comp(&t, &s->arg); }
        if (tol[4] >= 0) { int v = (int)tol[4]; d_ocp_qp_ipm_arg_set_ric_alg(&v, &s->arg); }   /* 0 classical, 1 square root */
    }
    size_t ws_size = d_ocp_qp_ipm_ws_memsize(dim_ipm, &s->arg);
    void *ws_mem = malloc(ws_size + 64);
    s->ws_mem = ws_mem;
    if (!ws_mem) return NULL;
    d_ocp_qp_ipm_ws_create(dim_ipm, &s->arg, &s->ws, ws_mem);
    d_ocp_qp_set_all_zero(&s->qp);
    for (int k = 0; k <= N; k++) {
        if (nbx[k]) d_ocp_qp_set_idxbx(k, s->idxbx[k], &s->qp);
        if (nbu[k]) d_ocp_qp_set_idxbu(k, s->idxbu[k], &s->qp);
    }
    return s;
}

/* Length of the input array (doubles). */
int ecocacc_hpipm_data_size(void *h) {
    shim_t *s = h;
    int n = 0;
    for (int k = 0; k <= s->N; k++) {
        int nx = s->nx[k], nu = s->nu[k], ng = s->ng[k];
        int nx1 = k < s->N ? s->nx[k + 1] : 0;
        if (k < s->N) n += nx1 * nx + nx1 * nu + nx1;
        n += nx * nx + nu * nx + nu * nu + nx + nu + 2 * s->nbx[k] + 2 * s->nbu[k] + ng * nx + ng * nu + 2 * ng;
    }
    return n;
}

/* One solve. Returns HPIPM's status (0 success, 1 max iterations, 2 min step, 3 NaN, 4 inconsistent eq). */
/* HPIPM on the QP set in s; its status (and iterations in last_iter) */
static int hpipm_run(shim_t *s) {
    if (s->N2) {   /* partial condensing: condense, solve the condensed QP, expand its solution */
        d_part_cond_qp_cond(&s->qp, &s->qp2, &s->pc_arg, &s->pc_ws);
        d_ocp_qp_ipm_solve(&s->qp2, &s->sol2, &s->arg, &s->ws);
        d_part_cond_qp_expand_sol(&s->qp, &s->sol2, &s->sol, &s->pc_arg, &s->pc_ws);
    } else {
        d_ocp_qp_ipm_solve(&s->qp, &s->sol, &s->arg, &s->ws);
    }
    d_ocp_qp_ipm_get_status(&s->ws, &s->last_status);
    d_ocp_qp_ipm_get_iter(&s->ws, &s->last_iter);
    return s->last_status;
}

int ecocacc_hpipm_solve(void *h, const double *data, double *dw, double *lam_a, double *lam_x) {
    shim_t *s = h;
    struct d_ocp_qp *qp = &s->qp;
    const double *p = data;
    for (int k = 0; k <= s->N; k++) {
        int nx = s->nx[k], nu = s->nu[k], ng = s->ng[k], nbx = s->nbx[k], nbu = s->nbu[k];
        if (k < s->N) {
            int nx1 = s->nx[k + 1];
            d_ocp_qp_set_A(k, (double *)p, qp); p += nx1 * nx;
            d_ocp_qp_set_B(k, (double *)p, qp); p += nx1 * nu;
            d_ocp_qp_set_b(k, (double *)p, qp); p += nx1;
        }
        d_ocp_qp_set_Q(k, (double *)p, qp); p += nx * nx;
        if (nu) { d_ocp_qp_set_S(k, (double *)p, qp); } p += nu * nx;
        if (nu) { d_ocp_qp_set_R(k, (double *)p, qp); } p += nu * nu;
        d_ocp_qp_set_q(k, (double *)p, qp); p += nx;
        if (nu) { d_ocp_qp_set_r(k, (double *)p, qp); } p += nu;
        if (nbx) { d_ocp_qp_set_lbx(k, (double *)p, qp); d_ocp_qp_set_ubx(k, (double *)(p + nbx), qp); }
        p += 2 * nbx;
        if (nbu) { d_ocp_qp_set_lbu(k, (double *)p, qp); d_ocp_qp_set_ubu(k, (double *)(p + nbu), qp); }
        p += 2 * nbu;
        if (ng) {
            d_ocp_qp_set_C(k, (double *)p, qp); p += ng * nx;
            if (nu) d_ocp_qp_set_D(k, (double *)p, qp);
            p += ng * nu;
            d_ocp_qp_set_lg(k, (double *)p, qp); d_ocp_qp_set_ug(k, (double *)(p + ng), qp); p += 2 * ng;
        }
    }
    hpipm_run(s);
    double lb[NMAX_STAGE], ub[NMAX_STAGE], lg[NMAX_STAGE], ug[NMAX_STAGE];
    double *w = dw, *la = lam_a, *lx = lam_x;
    for (int k = 0; k <= s->N; k++) {
        int nx = s->nx[k], nu = s->nu[k], ng = s->ng[k], nbx = s->nbx[k], nbu = s->nbu[k];
        d_ocp_qp_sol_get_x(k, &s->sol, w);
        if (nu) d_ocp_qp_sol_get_u(k, &s->sol, w + nx);
        memset(lx, 0, (nx + nu) * sizeof(double));
        if (nbx + nbu) {
            d_ocp_qp_sol_get_lam_lb(k, &s->sol, lb);   /* [u bounds, x bounds] */
            d_ocp_qp_sol_get_lam_ub(k, &s->sol, ub);
            for (int i = 0; i < nbu; i++) lx[nx + s->idxbu[k][i]] = ub[i] - lb[i];
            for (int i = 0; i < nbx; i++) lx[s->idxbx[k][i]] = ub[nbu + i] - lb[nbu + i];
        }
        w += nx + nu;
        lx += nx + nu;
        if (k < s->N) {
            int nx1 = s->nx[k + 1];
            d_ocp_qp_sol_get_pi(k, &s->sol, la);   /* HPIPM's pi is CasADi's multiplier of the rows F − x_{k+1} */
            la += nx1;
        }
        if (ng) {
            d_ocp_qp_sol_get_lam_lg(k, &s->sol, lg);
            d_ocp_qp_sol_get_lam_ug(k, &s->sol, ug);
            for (int i = 0; i < ng; i++) la[i] = ug[i] - lg[i];
            la += ng;
        }
    }
    return s->last_status;
}

void ecocacc_hpipm_free(void *h) {
    shim_t *s = h;
    if (!s) return;
    free(s->ws_mem);
    free(s->pc_ws_mem);
    free(s->pc_mem);
    free(s->block_size);
    free(s->mem);
    free(s->dim_mem);
    free(s->idxbx);
    free(s->idx);
    free(s->nx);
    free(s);
}


/* ---------------------------------------------------------------------------------------------------
 * The whole RTI step in C (rti.py, direct path): the compiled CasADi stage functions called stage by
 * stage, the curvature shift's backward recursion, HPIPM, the shift's multiplier correction and the
 * KKT residual of the new iterate; the same computation as rti.py's CasADi step graph.
 *
 * CasADi-generated functions: int f(const double **arg, double **res, long long *iw, double *w, int mem),
 * work sizes from int f_work(long long *sz_arg, long long *sz_res, long long *sz_iw, long long *sz_w).
 * stage  (x, u, x1, p, gn, lam) -> (h nonzeros, grad, jac nonzeros, lba, uba)
 * kkt    (x, u, x1, p, gn, lam) -> (viol, gradL (nst + nx), cost)
 * term   (xN, pN) -> (hN (nx*nx), grad, cost)
 * shift  (E1, h, jac, lba) -> (E0, h_shifted, dgrad)        (optional)
 * ------------------------------------------------------------------------------------------------- */
typedef int (*casadi_fun_t)(const double **, double **, long long *, double *, int);
typedef int (*casadi_work_t)(long long *, long long *, long long *, long long *);

typedef struct {
    casadi_fun_t f;
    const double **arg;
    double **res;
    long long *iw;
    double *w;
} cfun_t;

static int cfun_init(cfun_t *c, void *f, void *work) {
    long long na = 0, nr = 0, ni = 0, nw = 0;
    c->f = (casadi_fun_t)f;
    if (((casadi_work_t)work)(&na, &nr, &ni, &nw)) return 1;
    c->arg = calloc(na + 1, sizeof(double *));
    c->res = calloc(nr + 1, sizeof(double *));
    c->iw = calloc(ni + 1, sizeof(long long));
    c->w = calloc(nw + 1, sizeof(double));
    return !(c->arg && c->res && c->iw && c->w);
}

static void cfun_free(cfun_t *c) { free(c->arg); free(c->res); free(c->iw); free(c->w); }

enum { QO_A, QO_B, QO_b, QO_Q, QO_S, QO_R, QO_q, QO_r, QO_LBX, QO_UBX, QO_LBU, QO_UBU, QO_C, QO_D, QO_LG, QO_UG,
       QO_Z, QO_z, QO_END };

typedef struct {
    shim_t *qp;
    int N, nx, nu, ng, nst, ngs, nz, nga, nnzh, nnzj, shifted;
    cfun_t stage, kkt, term, shift;
    int *hr, *hc, *jr, *jc;          /* row/column of each nonzero of the stage Hessian and Jacobian */
    double *lbw, *ubw;                /* constant bounds (scaled), x0 entries 0 */
    double v0_lo, v0_hi, v0_scale, inf, mu;
    double *h, *g, *jac, *lba, *uba, *E, *dw, *lq, *lx, *gl, *tmp;
    int *boxed;                       /* per variable: in HPIPM's box constraints */
    int soft;                         /* the two L1 slacks as HPIPM's soft constraints (see ecocacc_rti_create) */
    int nuq, ngq, js, jrow;           /* HPIPM's inputs and rows per stage; first slack (in u), first gap row */
    double *qd;                       /* the QP's stage blocks in HPIPM's conventions, qstride doubles a stage */
    int qstride, qo[QO_END];          /* offsets of the blocks in a stage (enum below) */
    tq_t *tq;                         /* the Riccati IPM (ecocacc_rti_set_ipm), NULL: HPIPM solves every QP */
    long n_ipm, n_ipm_fail, n_ipm_reject;   /* QPs the IPM solved / handed to HPIPM (not converged, not PD, ...) /
                                             solved, but the step above accept_stat or accept_viol: HPIPM's taken */
    double accept_stat, accept_viol;
    int used_ipm;                     /* the last step's QP: 1 solved by the IPM, 2 by the active-set solver, 0 by HPIPM */
    int ipm_on;                       /* the IPM is on (ecocacc_rti_set_ipm; tq may exist for the active-set solver only) */
    as_t *as;                         /* the active-set solver (ecocacc_rti_set_active), tried first; NULL: off */
    long n_as, n_as_fail;             /* QPs it solved / handed on (to the IPM if on, else HPIPM) */
    double t_part[4];                 /* thread-CPU s of the last step: stage functions + shift, blocks, HPIPM, rest */
} rti_t;

static double cpu_s(void) {
    struct timespec ts;
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

void ecocacc_rti_free(void *h);

void *ecocacc_rti_create(int N, int nx, int nu, int ng, int nnzh, const int *hr, const int *hc, int nnzj,
                         const int *jr, const int *jc, const double *lbw, const double *ubw, double v0_lo,
                         double v0_hi, double v0_scale, double inf, double mu, void **funs, int shifted,
                         int box_all, int soft, int js, int jrow, int mode, int iter_max, int warm_start,
                         int itref_corr_max, const double *tol) {
    rti_t *r = calloc(1, sizeof(rti_t));
    if (!r) return NULL;
    r->N = N; r->nx = nx; r->nu = nu; r->ng = ng; r->nst = nx + nu; r->ngs = nx + ng;
    r->nz = N * r->nst + nx; r->nga = N * r->ngs; r->nnzh = nnzh; r->nnzj = nnzj; r->shifted = shifted;
    r->v0_lo = v0_lo; r->v0_hi = v0_hi; r->v0_scale = v0_scale; r->inf = inf; r->mu = mu;
    /* soft = 1: inputs js, js+1 are the L1 slacks σg, σv of rows jr, jr+1 (σg: row jr = a + σg >= lb, row jr+1
     * = a − σg <= ub, same a) and rows jr+2, jr+3 (σv); HPIPM gets one two-sided row per pair with HPIPM's own
     * slacks sl, su >= 0 (lb − sl <= a <= ub + su, linear cost zl = zu = the slack's) and σ' = sl + su: the same
     * QP (σ' needs to cover one side only, since lb < ub), with 2 inputs and 2 rows less per stage. */
    r->soft = soft; r->js = js; r->jrow = jrow;   /* js: also where extra[1] looks for the slacks */
    if (soft && (js != nu - 2 || jrow != ng - 4)) { free(r); return NULL; }   /* slacks last, their rows last */
    if (r->nst > NMAX_STAGE || r->ngs > NMAX_STAGE) { free(r); return NULL; }
    if (cfun_init(&r->stage, funs[0], funs[1]) || cfun_init(&r->kkt, funs[2], funs[3])
        || cfun_init(&r->term, funs[4], funs[5]) || (shifted && cfun_init(&r->shift, funs[6], funs[7]))) goto fail;
    r->hr = malloc(2 * (nnzh + nnzj) * sizeof(int));
    if (!r->hr) goto fail;
    r->hc = r->hr + nnzh; r->jr = r->hc + nnzh; r->jc = r->jr + nnzj;
    memcpy(r->hr, hr, nnzh * sizeof(int)); memcpy(r->hc, hc, nnzh * sizeof(int));
    memcpy(r->jr, jr, nnzj * sizeof(int)); memcpy(r->jc, jc, nnzj * sizeof(int));
    int nz = r->nz, nst = r->nst, ngs = r->ngs;
    size_t nd = 2 * (size_t)nz + (size_t)N * (nnzh + nst + nnzj + 2 * ngs + nst + nx) + (size_t)(N + 1) * nx * nx
                + 2 * (size_t)nz + r->nga + 8 * NMAX_STAGE * NMAX_STAGE + 16 * NMAX_STAGE;
    double *d = calloc(nd, sizeof(double));
    if (!d) goto fail;
    r->lbw = d; d += nz; r->ubw = d; d += nz;
    memcpy(r->lbw, lbw, nz * sizeof(double)); memcpy(r->ubw, ubw, nz * sizeof(double));
    r->h = d; d += (size_t)N * nnzh; r->g = d; d += (size_t)N * nst; r->jac = d; d += (size_t)N * nnzj;
    r->lba = d; d += (size_t)N * ngs; r->uba = d; d += (size_t)N * ngs;
    r->gl = d; d += (size_t)N * (nst + nx);
    r->E = d; d += (size_t)(N + 1) * nx * nx;
    r->dw = d; d += nz; r->lx = d; d += nz; r->lq = d; d += r->nga;
    r->tmp = d;
    int *nxs = malloc(6 * (N + 1) * sizeof(int)), *ibx = malloc((N + 1) * (nx + nu) * sizeof(int));
    int *nus = nxs + (N + 1), *ngv = nus + (N + 1), *nbx = ngv + (N + 1), *nbu = nbx + (N + 1);
    int *ibu = ibx + (N + 1) * nx, ox = 0, ou = 0;
    r->boxed = calloc(nz, sizeof(int));
    int *nsv = calloc(N + 1, sizeof(int));
    r->nuq = nu - 2 * r->soft; r->ngq = ng - 2 * r->soft;
    for (int k = 0; k <= N; k++) {
        nxs[k] = nx; nus[k] = k < N ? r->nuq : 0; ngv[k] = k < N ? r->ngq : 0; nbx[k] = 0; nbu[k] = 0;
        nsv[k] = k < N ? 2 * r->soft : 0;
        for (int i = 0; i < nx + (k < N ? nu : 0); i++) {
            int o = k * r->nst + i;
            /* a box on the variables with a finite bound (x0 always: fixed to the measurement) */
            /* box_all: every variable, infinite bounds at +-inf (as CasADi's plugin gives HPIPM the QP) */
            r->boxed[o] = (box_all || (k == 0 && i < nx) || isfinite(lbw[o]) || isfinite(ubw[o]))
                          && !(r->soft && i >= nx + r->js && i < nx + r->js + 2);   /* soft: slacks are HPIPM's */
            if (!r->boxed[o]) continue;
            if (i < nx) { ibx[ox++] = i; nbx[k]++; } else { ibu[ou++] = i - nx; nbu[k]++; }
        }
    }
    r->qp = ecocacc_hpipm_create(N, nxs, nus, nbx, nbu, ngv, nsv, ibx, ibu, mode, iter_max, warm_start,
                                 itref_corr_max, tol);
    if (r->qp && r->soft) {   /* soft rows: the merged gap row and the merged speed-difference row */
        double zero[2] = {0.0, 0.0};
        for (int k = 0; k < N; k++) {
            int nb = nbx[k] + nbu[k], idxs[2] = {nb + r->jrow, nb + r->jrow + 1};
            d_ocp_qp_set_idxs(k, idxs, &r->qp->qp);
            double one[2] = {1.0, 1.0};
            d_ocp_qp_set_lls(k, zero, &r->qp->qp);
            d_ocp_qp_set_lus(k, zero, &r->qp->qp);
            d_ocp_qp_set_lls_mask(k, one, &r->qp->qp);
            d_ocp_qp_set_lus_mask(k, one, &r->qp->qp);
        }
    }
    free(nxs); free(ibx); free(nsv);
    /* the stored QP (HPIPM's blocks of every stage, the same layout for the terminal stage) */
    int nq = r->nuq, gq = r->ngq, sz[QO_END] = {nx * nx, nx * nq, nx, nx * nx, nq * nx, nq * nq, nx, nq, nx, nx, nq, nq,
                                                 gq * nx, gq * nq, gq, gq, 2, 2};
    int o = 0;
    for (int i = 0; i < QO_END; i++) { r->qo[i] = o; o += sz[i]; }
    r->qstride = o;
    r->qd = calloc((size_t)(N + 1) * o, sizeof(double));
    if (!r->qd || !r->qp) goto fail;
    return r;
fail:   /* what was allocated so far (the rest is NULL: r is calloc'ed) */
    ecocacc_rti_free(r);
    return NULL;
}

/* Solve the shifted QP by the Riccati IPM (riccati_ipm.c) from now on, HPIPM when the IPM fails. tol: stationarity,
 * equality, inequality, complementarity, tol[4] the start's mu0, tol[5] and tol[6] the largest stationarity and
 * violation of the new iterate with which the IPM's step is taken (else HPIPM's). Returns 0, or -1 where the IPM
 * does not apply (sizes, soft constraints). */
int ecocacc_rti_set_ipm(void *h, int iter_max, const double *tol) {
    rti_t *r = h;
    if (r->nx != TQ_NX || r->nuq != TQ_NU || r->ngq > TQ_NGMAX || r->soft) return -1;
    tq_free(r->tq);
    r->tq = tq_create(r->N, iter_max, tol);
    r->accept_stat = tol[5]; r->accept_viol = tol[6];
    r->ipm_on = r->tq != NULL;
    return r->tq ? 0 : -1;
}

/* Solve the shifted QP by the active-set solver (active_set_qp.c) first from now on; where it fails, the IPM if it is
 * on, else HPIPM. tol (active_set_qp.c as_create): [tol_viol, tol_lam, guess_lam, guess_box, accept_stat, accept_viol,
 * tail, defer_mode, guess_row, enter_mode]; accept_stat / accept_viol: the largest stationarity and violation of the
 * new iterate with which its step is taken (else HPIPM's). Returns 0, or -1 where it does not apply (the IPM's sizes,
 * soft constraints). */
int ecocacc_rti_set_active(void *h, int iter_max, const double *tol) {
    rti_t *r = h;
    if (r->nx != TQ_NX || r->nuq != TQ_NU || r->ngq > TQ_NGMAX || r->soft) return -1;
    if (!r->tq) {   /* the IPM's stage data only */
        double t[5] = {0.0, 0.0, 0.0, 0.0, 1.0};
        r->tq = tq_create(r->N, 0, t);
        if (!r->tq) return -1;
        r->accept_stat = tol[4]; r->accept_viol = tol[5];
    } else {   /* both: the tighter acceptance */
        r->accept_stat = tol[4] < r->accept_stat ? tol[4] : r->accept_stat;
        r->accept_viol = tol[5] < r->accept_viol ? tol[5] : r->accept_viol;
    }
    as_free(r->as);
    r->as = as_create(r->N, iter_max, tol);
    return r->as ? 0 : -1;
}

static double clip(double v, double inf) { return v > inf ? inf : (v < -inf ? -inf : v); }

/* HPIPM's box bounds of stage k (the boxed variables of its n = nx + nu, states first) into the stored QP q. */
static void set_box(rti_t *r, int k, int n, const double *w, double v0c, double *q) {
    int nx = r->nx, jx = 0, ju = 0;
    double *lx = q + r->qo[QO_LBX], *ux = q + r->qo[QO_UBX], *lu = q + r->qo[QO_LBU], *uu = q + r->qo[QO_UBU];
    for (int i = 0; i < n; i++) {
        int o = k * r->nst + i;
        if (!r->boxed[o]) continue;
        double l = r->lbw[o], u = r->ubw[o];
        if (o == 0) l = u = v0c;
        if (i < nx) { lx[jx] = clip(l - w[o], r->inf); ux[jx++] = clip(u - w[o], r->inf); }
        else { lu[ju] = clip(l - w[o], r->inf); uu[ju++] = clip(u - w[o], r->inf); }
    }
}

/* The stored QP into HPIPM's d_ocp_qp. */
static void push_hpipm(rti_t *r) {
    struct d_ocp_qp *qp = &r->qp->qp;
    shim_t *s = r->qp;
    const int *o = r->qo;
    for (int k = 0; k <= r->N; k++) {
        double *q = r->qd + (size_t)k * r->qstride;
        if (k < r->N) {
            d_ocp_qp_set_A(k, q + o[QO_A], qp); d_ocp_qp_set_B(k, q + o[QO_B], qp); d_ocp_qp_set_b(k, q + o[QO_b], qp);
            d_ocp_qp_set_S(k, q + o[QO_S], qp); d_ocp_qp_set_R(k, q + o[QO_R], qp); d_ocp_qp_set_r(k, q + o[QO_r], qp);
            d_ocp_qp_set_C(k, q + o[QO_C], qp); d_ocp_qp_set_D(k, q + o[QO_D], qp);
            d_ocp_qp_set_lg(k, q + o[QO_LG], qp); d_ocp_qp_set_ug(k, q + o[QO_UG], qp);
            if (s->nbu[k]) { d_ocp_qp_set_lbu(k, q + o[QO_LBU], qp); d_ocp_qp_set_ubu(k, q + o[QO_UBU], qp); }
            if (r->soft) {
                d_ocp_qp_set_Zl(k, q + o[QO_Z], qp); d_ocp_qp_set_Zu(k, q + o[QO_Z], qp);
                d_ocp_qp_set_zl(k, q + o[QO_z], qp); d_ocp_qp_set_zu(k, q + o[QO_z], qp);
            }
        }
        d_ocp_qp_set_Q(k, q + o[QO_Q], qp); d_ocp_qp_set_q(k, q + o[QO_q], qp);
        if (s->nbx[k]) { d_ocp_qp_set_lbx(k, q + o[QO_LBX], qp); d_ocp_qp_set_ubx(k, q + o[QO_UBX], qp); }
    }
}

/* The stored QP into the IPM's stages, bounds at ±inf dropped, and the IPM's starting point (Δw = 0, x_0 at its
 * fixed value). Returns 0, TQ_NOTPD where a stage block is not positive definite, or TQ_DATA where the IPM does not
 * apply (x_0 not fixed, another equal or crossed pair of bounds). */
static int tq_load(rti_t *r) {
    tq_t *T = r->tq;
    shim_t *sh = r->qp;
    const int *o = r->qo;
    int N = r->N, gq = r->ngq;
    double inf = r->inf;
    for (int k = 0; k <= N; k++) {
        const double *q = r->qd + (size_t)k * r->qstride;
        tq_stage_t *s = T->st + k;
        int nz = k < N ? TQ_NZ : TQ_NX;
        memset(s->H, 0, sizeof(s->H));
        for (int c = 0; c < TQ_NX; c++) for (int i = 0; i < TQ_NX; i++) s->H[i + c * TQ_NZ] = q[o[QO_Q] + i + c * TQ_NX];
        for (int i = 0; i < TQ_NX; i++) s->g[i] = q[o[QO_q] + i];
        if (k < N) {
            memcpy(s->A, q + o[QO_A], sizeof(s->A)); memcpy(s->B, q + o[QO_B], sizeof(s->B));
            memcpy(s->b, q + o[QO_b], sizeof(s->b));
            for (int c = 0; c < TQ_NX; c++)
                for (int i = 0; i < TQ_NU; i++)
                    s->H[TQ_NX + i + c * TQ_NZ] = s->H[c + (TQ_NX + i) * TQ_NZ] = q[o[QO_S] + i + c * TQ_NU];
            for (int c = 0; c < TQ_NU; c++)
                for (int i = 0; i < TQ_NU; i++) s->H[TQ_NX + i + (TQ_NX + c) * TQ_NZ] = q[o[QO_R] + i + c * TQ_NU];
            for (int i = 0; i < TQ_NU; i++) s->g[TQ_NX + i] = q[o[QO_r] + i];
        }
        /* x_0 is fixed: stage 0's inputs only */
        int m = 0;
        for (int pass = 0; pass < 2; pass++) {   /* box rows: states, then inputs */
            int nb = pass ? (k < N ? sh->nbu[k] : 0) : sh->nbx[k];
            const double *lo = q + o[pass ? QO_LBU : QO_LBX], *hi = q + o[pass ? QO_UBU : QO_UBX];
            for (int j = 0; j < nb; j++) {
                int v = pass ? TQ_NX + sh->idxbu[k][j] : sh->idxbx[k][j];
                double l = lo[j], u = hi[j];
                if (k == 0 && v < TQ_NX) {
                    if (l != u) return TQ_DATA;
                    T->x0[v] = l;
                    continue;
                }
                if (!(l <= u) || (l == u)) return TQ_DATA;
                if (l > -inf) { s->bvar[m] = v; s->sgn[m] = 1.0; s->e[m++] = l; }
                if (u < inf) { s->bvar[m] = v; s->sgn[m] = -1.0; s->e[m++] = -u; }
            }
        }
        s->mb = m;
        if (k < N) {
            for (int j = 0; j < gq; j++) {
                double l = q[o[QO_LG] + j], u = q[o[QO_UG] + j];
                if (!(l <= u) || (l == u)) return TQ_DATA;
                for (int side = 0; side < 2; side++) {
                    double sg = side ? -1.0 : 1.0;
                    if (side ? !(u < inf) : !(l > -inf)) continue;
                    int i = m - s->mb;
                    for (int c = 0; c < TQ_NX; c++) s->d[i][c] = sg * q[o[QO_C] + j + c * gq];
                    for (int c = 0; c < TQ_NU; c++) s->d[i][TQ_NX + c] = sg * q[o[QO_D] + j + c * gq];
                    s->grow[i] = j; s->sgn[m] = sg; s->e[m++] = side ? -u : l;
                }
            }
        }
        s->m = m;
        /* start: Δw = 0 (x_0 fixed), π = 0, t = max(dᵀz − e, √mu0), λ = mu0/t */
        memset(s->z, 0, sizeof(s->z));
        memset(s->pi, 0, sizeof(s->pi));
    }
    T->st[0].z[0] = T->x0[0]; T->st[0].z[1] = T->x0[1];
    double t0 = sqrt(T->mu0);
    for (int k = 0; k <= N; k++) {
        tq_stage_t *s = T->st + k;
        int nz = k < N ? TQ_NZ : TQ_NX;
        for (int j = 0; j < s->m; j++) {
            double v = tq_row(s, j, nz, s->z) - s->e[j];
            s->t[j] = v > t0 ? v : t0;
            s->lam[j] = T->mu0 / s->t[j];
        }
    }
    return TQ_OK;
}

/* The IPM's solution in the RTI's layout (as read_hpipm): dw, lx (lam_ub − lam_lb per variable), lq (π, rows). */
static void read_ipm(rti_t *r, double *dw, double *lx, double *lq) {
    tq_t *T = r->tq;
    int N = r->N, nst = r->nst, ngs = r->ngs, nx = r->nx;
    for (int k = 0; k <= N; k++) {
        const tq_stage_t *s = T->st + k;
        int nz = k < N ? TQ_NZ : TQ_NX;
        double *lxk = lx + k * nst;
        memcpy(dw + k * nst, s->z, nz * sizeof(double));
        memset(lxk, 0, nz * sizeof(double));
        for (int j = 0; j < s->mb; j++) lxk[s->bvar[j]] -= s->sgn[j] * s->lam[j];
        if (k < N) {
            double *lr = lq + k * ngs;
            memcpy(lr, s->pi, nx * sizeof(double));
            memset(lr + nx, 0, r->ngq * sizeof(double));
            for (int j = s->mb; j < s->m; j++) lr[nx + s->grow[j - s->mb]] -= s->sgn[j] * s->lam[j];
        }
    }
    /* x_0: the fixing bound's multiplier is what stationarity leaves (the residuals are of this iterate) */
    const tq_stage_t *s = T->st;
    for (int i = 0; i < TQ_NX; i++) {
        double a = s->rd[i];
        for (int j = 0; j < TQ_NX; j++) a += s->A[j + i * TQ_NX] * s->pi[j];
        lx[i] = -a;
    }
}

/* HPIPM's solution in the RTI's layout: dw, lx (lam_ub − lam_lb per boxed variable), lq (π, rows; soft: merged). */
static void read_hpipm(rti_t *r, const double *w, double *dw, double *lx, double *lq) {
    int N = r->N, nx = r->nx, nu = r->nu, nst = r->nst, ngs = r->ngs;
    shim_t *s = r->qp;
    double *lo = r->tmp, *hi = lo + 8 * NMAX_STAGE;
    for (int k = 0; k <= N; k++) {
        int nuk = k < N ? nu : 0, nuq = k < N ? r->nuq : 0, ngq = r->ngq, jr = r->jrow;
        d_ocp_qp_sol_get_x(k, &s->sol, dw + k * nst);
        if (nuq) d_ocp_qp_sol_get_u(k, &s->sol, dw + k * nst + nx);
        d_ocp_qp_sol_get_lam_lb(k, &s->sol, lo);   /* [u bounds, x bounds] of the boxed variables */
        d_ocp_qp_sol_get_lam_ub(k, &s->sol, hi);
        int nbu = s->nbu[k], ju = 0, jx = 0;
        for (int i = 0; i < nx + nuk; i++) {
            int o = k * nst + i;
            if (!r->boxed[o]) { lx[o] = 0.0; continue; }
            int j = i < nx ? nbu + jx++ : ju++;
            lx[o] = hi[j] - lo[j];
        }
        if (k < N) {
            double *lgv = lo + 2 * NMAX_STAGE, *ugv = hi + 6 * NMAX_STAGE;
            d_ocp_qp_sol_get_pi(k, &s->sol, lq + k * ngs);
            d_ocp_qp_sol_get_lam_lg(k, &s->sol, lgv);
            d_ocp_qp_sol_get_lam_ug(k, &s->sol, ugv);
            double *lr = lq + k * ngs + nx;
            for (int q = 0; q < ngq; q++) {
                if (r->soft && q >= jr) {
                    int src = jr + 2 * (q - jr);
                    lr[src] = -lgv[q]; lr[src + 1] = ugv[q];
                } else {
                    lr[q] = ugv[q] - lgv[q];
                }
            }
            if (r->soft) {   /* σ' = sl + su; the bound multiplier of σ >= 0 from σ's stationarity */
                double sl[2], su[2];
                d_ocp_qp_sol_get_sl(k, &s->sol, sl);
                d_ocp_qp_sol_get_su(k, &s->sol, su);
                int o = k * nst + nx + r->js;
                const double *gk = r->g + k * nst + nx + r->js;
                for (int i = 0; i < 2; i++) {
                    double eps = r->qd[(size_t)k * r->qstride + r->qo[QO_Z] + i], d = sl[i] + su[i] - w[o + i];
                    dw[o + i] = d;
                    lx[o + i] = -gk[i] - eps * d + lgv[jr + i] + ugv[jr + i];
                }
            }
        }
    }
}

/* HPIPM on the stored QP; its status */
static int solve_hpipm(rti_t *r) {
    push_hpipm(r);
    return hpipm_run(r->qp);
}

/* One RTI step from (w, lam) with parameters p = [g_0..g_N, vt_0..vt_N] and the measured speed v0.
 * Out: w_next, lam_next, info = [violation, stationarity, |step|, cost], gradL, extra = [1 if every entry of
 * w_next and lam_next is finite else 0, the largest L1 slack of w_next]. Returns the QP's status (0 solved; HPIPM's
 * status when HPIPM solved it). */
int ecocacc_rti_step(void *h, const double *w, const double *lam, const double *p, double v0, double *w_next,
                     double *lam_next, double *info, double *gradL, double *extra) {
    rti_t *r = h;
    int N = r->N, nx = r->nx, nu = r->nu, nst = r->nst, ngs = r->ngs, nz = r->nz;
    const double *G = p, *VT = p + N + 1;
    double pk[3], pN[3] = {G[N], VT[N], VT[N]}, hN[NMAX_STAGE * NMAX_STAGE], gN[NMAX_STAGE], cost = 0.0;
    double *H = r->tmp, *J = H + NMAX_STAGE * NMAX_STAGE, *blk = J + NMAX_STAGE * NMAX_STAGE;
    double t0 = cpu_s(), t1, t2, t3;
    /* stage functions */
    cfun_t *c = &r->stage;
    for (int k = 0; k < N; k++) {
        pk[0] = G[k]; pk[1] = VT[k]; pk[2] = VT[k + 1];
        c->arg[0] = w + k * nst; c->arg[1] = w + k * nst + nx; c->arg[2] = w + (k + 1) * nst; c->arg[3] = pk;
        c->arg[4] = G + k + 1; c->arg[5] = lam + k * ngs;
        c->res[0] = r->h + k * r->nnzh; c->res[1] = r->g + k * nst; c->res[2] = r->jac + k * r->nnzj;
        c->res[3] = r->lba + k * ngs; c->res[4] = r->uba + k * ngs;
        if (c->f(c->arg, c->res, c->iw, c->w, 0)) return -1;
    }
    c = &r->term;
    c->arg[0] = w + N * nst; c->arg[1] = pN; c->res[0] = hN; c->res[1] = gN; c->res[2] = NULL;
    if (c->f(c->arg, c->res, c->iw, c->w, 0)) return -1;
    double *E = r->E;   /* E_0 .. E_N (nx*nx each, column-major) */
    if (r->shifted) {
        double *EN = E + N * nx * nx, dg[NMAX_STAGE];
        for (int i = 0; i < nx * nx; i++) EN[i] = hN[i] - ((i % (nx + 1)) == 0 ? r->mu : 0.0);
        c = &r->shift;
        for (int k = N - 1; k >= 0; k--) {
            c->arg[0] = E + (k + 1) * nx * nx; c->arg[1] = r->h + k * r->nnzh; c->arg[2] = r->jac + k * r->nnzj;
            c->arg[3] = r->lba + k * ngs;
            c->res[0] = E + k * nx * nx; c->res[1] = blk; c->res[2] = dg;
            if (c->f(c->arg, c->res, c->iw, c->w, 0)) return -1;
            memcpy(r->h + k * r->nnzh, blk, r->nnzh * sizeof(double));
            for (int i = 0; i < nst; i++) r->g[k * nst + i] += dg[i];
        }
        for (int i = 0; i < nx * nx; i++) hN[i] = (i % (nx + 1)) == 0 ? r->mu : 0.0;
    }
    t1 = cpu_s();
    /* the QP's blocks (HPIPM's conventions), stored for the IPM and for HPIPM */
    double v0c = (v0 < r->v0_lo ? r->v0_lo : (v0 > r->v0_hi ? r->v0_hi : v0)) / r->v0_scale;
    const int *qo = r->qo;
    for (int k = 0; k < N; k++) {
        double *q = r->qd + (size_t)k * r->qstride;
        memset(H, 0, nst * nst * sizeof(double));
        memset(J, 0, ngs * nst * sizeof(double));
        const double *hk = r->h + k * r->nnzh, *jk = r->jac + k * r->nnzj, *lb = r->lba + k * ngs;
        const double *ub = r->uba + k * ngs, *gk = r->g + k * nst;
        for (int i = 0; i < r->nnzh; i++) H[r->hr[i] + r->hc[i] * nst] = hk[i];
        for (int i = 0; i < r->nnzj; i++) J[r->jr[i] + r->jc[i] * ngs] = jk[i];
        int nuq = r->nuq, ngq = r->ngq, jr = r->jrow;
        const double *sig = w + k * nst + nx + r->js;   /* σg, σv (soft) */
        /* A (nx x nx), B (nx x nuq): rows 0..nx-1 of J */
        double *A = q + qo[QO_A], *B = q + qo[QO_B], *b = q + qo[QO_b], *Q = q + qo[QO_Q], *S = q + qo[QO_S];
        double *R = q + qo[QO_R], *C = q + qo[QO_C], *D = q + qo[QO_D], *lo = q + qo[QO_LG], *hi = q + qo[QO_UG];
        for (int j = 0; j < nx; j++) for (int i = 0; i < nx; i++) A[i + j * nx] = J[i + j * ngs];
        for (int j = 0; j < nuq; j++) for (int i = 0; i < nx; i++) B[i + j * nx] = J[i + (nx + j) * ngs];
        for (int i = 0; i < nx; i++) b[i] = -lb[i];
        for (int j = 0; j < nx; j++) for (int i = 0; i < nx; i++) Q[i + j * nx] = H[i + j * nst];
        for (int j = 0; j < nx; j++) for (int i = 0; i < nuq; i++) S[i + j * nuq] = H[nx + i + j * nst];
        for (int j = 0; j < nuq; j++) for (int i = 0; i < nuq; i++) R[i + j * nuq] = H[nx + i + (nx + j) * nst];
        memcpy(q + qo[QO_q], gk, nx * sizeof(double));
        memcpy(q + qo[QO_r], gk + nx, nuq * sizeof(double));
        set_box(r, k, nst, w, v0c, q);
        /* general rows: HPIPM's row q from the stage's row src (soft: a gap / speed-difference pair merged) */
        for (int iq = 0; iq < ngq; iq++) {
            int src = nx + ((r->soft && iq >= jr) ? jr + 2 * (iq - jr) : iq);
            for (int j = 0; j < nx; j++) C[iq + j * ngq] = J[src + j * ngs];
            for (int j = 0; j < nuq; j++) D[iq + j * ngq] = J[src + (nx + j) * ngs];
            if (r->soft && iq >= jr) {
                double sq = sig[iq - jr];
                lo[iq] = lb[src] + sq; hi[iq] = ub[src + 1] - sq;
            } else {
                lo[iq] = lb[src]; hi[iq] = ub[src];
            }
            lo[iq] = clip(lo[iq], r->inf); hi[iq] = clip(hi[iq], r->inf);
        }
        if (r->soft) {   /* the slacks' cost g σ' + ½ε(σ' − σ)² up to a constant: Z = ε, z = g − εσ */
            int o = nx + r->js;
            double *Z = q + qo[QO_Z], *z = q + qo[QO_z];
            Z[0] = H[o + o * nst]; Z[1] = H[(o + 1) + (o + 1) * nst];
            z[0] = gk[o] - Z[0] * sig[0]; z[1] = gk[o + 1] - Z[1] * sig[1];
        }
    }
    double *qN = r->qd + (size_t)N * r->qstride;
    memcpy(qN + qo[QO_Q], hN, nx * nx * sizeof(double));
    memcpy(qN + qo[QO_q], gN, nx * sizeof(double));
    set_box(r, N, nx, w, v0c, qN);
    /* solve (the IPM, HPIPM if it fails or is off), read the step and the multipliers (RTI layout) */
    double *dw = r->dw, *lx = r->lx, *lq = lam_next;
    int status;
    t2 = cpu_s();
    t3 = 0.0;
    double viol, dmax, cN, stat;
    /* the IPM's step is taken only if the new iterate's stationarity and violation are at most accept_stat /
     * accept_viol (riccati_ipm.c: on a QP that is not convex it can stop at another KKT point than HPIPM's);
     * otherwise the same QP again by HPIPM, whose step is taken as it is (the caller's KKT check judges it) */
    int use_tq = r->tq != NULL;
    for (int try_ipm = use_tq;; try_ipm = 0) {
    double ts = cpu_s();
    cost = 0.0;
    r->used_ipm = 0;
    if (try_ipm) {
        int st = tq_load(r);
        if (st == TQ_OK && r->as) {   /* the active-set solver first (its start: the step's own w, lam) */
            if (as_solve(r->as, r->tq, lam, ngs) == AS_OK) {
                read_ipm(r, dw, lx, lq);
                r->used_ipm = 2;
                r->n_as++;
                status = 0;
            } else {
                r->n_as_fail++;
                if (r->ipm_on) tq_load(r);   /* the IPM's start (as_solve left its solution attempt in the stages) */
            }
        }
        if (!r->used_ipm && r->ipm_on) {
            if (st == TQ_OK) st = tq_ipm(r->tq);
            else r->tq->status = st, r->tq->iter = 0;
            if (st == TQ_OK) {
                read_ipm(r, dw, lx, lq);
                r->used_ipm = 1;
                r->n_ipm++;
                status = 0;
            } else {
                r->n_ipm_fail++;
            }
        }
    }
    if (!r->used_ipm) {
        status = solve_hpipm(r);
        read_hpipm(r, w, dw, lx, lq);
    }
    t3 += cpu_s() - ts;
    if (r->shifted) {   /* multipliers of the unshifted QP (rti.py SHIFT_NOTE) */
        for (int k = 0; k < N; k++) {
            const double *E1 = E + (k + 1) * nx * nx, *dx1 = dw + (k + 1) * nst;
            for (int i = 0; i < nx; i++) {
                double a = 0.0;
                for (int j = 0; j < nx; j++) a += E1[i + j * nx] * dx1[j];
                lq[k * ngs + i] += a;
            }
        }
        for (int i = 0; i < nx; i++) {
            double a = 0.0;
            for (int j = 0; j < nx; j++) a += E[i + j * nx] * dw[j];
            lx[i] -= a;
        }
    }
    /* the new iterate and its KKT residual */
    viol = 0.0; dmax = 0.0;
    for (int i = 0; i < nz; i++) {
        w_next[i] = w[i] + dw[i];
        double l = r->lbw[i], u = r->ubw[i];
        if (i == 0) l = u = v0c;
        double v = w_next[i] < l ? l - w_next[i] : (w_next[i] > u ? w_next[i] - u : 0.0);
        viol = v > viol ? v : viol;
        double a = fabs(dw[i]);
        dmax = a > dmax ? a : dmax;
    }
    c = &r->kkt;
    for (int k = 0; k < N; k++) {
        double vk = 0.0, ck = 0.0;
        pk[0] = G[k]; pk[1] = VT[k]; pk[2] = VT[k + 1];
        c->arg[0] = w_next + k * nst; c->arg[1] = w_next + k * nst + nx; c->arg[2] = w_next + (k + 1) * nst;
        c->arg[3] = pk; c->arg[4] = G + k + 1; c->arg[5] = lam_next + k * ngs;
        c->res[0] = &vk; c->res[1] = r->gl + k * (nst + nx); c->res[2] = &ck;
        if (c->f(c->arg, c->res, c->iw, c->w, 0)) return -1;
        viol = vk > viol ? vk : viol;
        cost += ck;
    }
    c = &r->term;
    cN = 0.0;
    c->arg[0] = w_next + N * nst; c->arg[1] = pN; c->res[0] = NULL; c->res[1] = gN; c->res[2] = &cN;
    if (c->f(c->arg, c->res, c->iw, c->w, 0)) return -1;
    stat = 0.0;
    for (int k = 0; k <= N; k++) {
        int n = k < N ? nst : nx;
        for (int i = 0; i < n; i++) {
            double a = (k < N ? r->gl[k * (nst + nx) + i] : gN[i]) + lx[k * nst + i];
            if (i < nx && k > 0) a += r->gl[(k - 1) * (nst + nx) + nst + i];
            gradL[k * nst + i] = a;
            a = fabs(a);
            stat = a > stat ? a : stat;
        }
    }
    if (r->used_ipm && !(stat <= r->accept_stat && viol <= r->accept_viol)) { r->n_ipm_reject++; continue; }
    break;
    }
    info[0] = viol; info[1] = stat; info[2] = dmax; info[3] = cost + cN;
    double fin = 0.0, smax = -INFINITY;
    for (int i = 0; i < nz; i++) fin += w_next[i] * 0.0;      /* NaN or inf anywhere: fin is NaN */
    for (int i = 0; i < r->nga; i++) fin += lam_next[i] * 0.0;
    for (int k = 0; k < N; k++)
        for (int i = 0; i < 2; i++) {
            double v = w_next[k * nst + nx + r->js + i];
            smax = v > smax ? v : smax;
        }
    extra[0] = fin == 0.0 ? 1.0 : 0.0; extra[1] = smax;
    double t4 = cpu_s();
    r->t_part[0] = t1 - t0; r->t_part[1] = t2 - t1; r->t_part[2] = t3; r->t_part[3] = t4 - t2 - t3;
    return status;
}

/* iterations of the last step's QP solver (the IPM's when it solved the QP, else HPIPM's) */
int ecocacc_rti_last_iter(void *h) {
    rti_t *r = h;
    return r->used_ipm == 2 ? r->as->iter : (r->used_ipm ? r->tq->iter : r->qp->last_iter);
}

/* the IPM's figures: [QPs it solved, QPs handed to HPIPM, its last status (TQ_*), its last iterations, the last
 * step's QP solved by it (1/0), its last residuals (stationarity, equality, inequality, complementarity), its last failed pivot (stage,
 * index, pivot, diagonal), IPM steps rejected by accept_stat / accept_viol, pivots left out in the last solve] */
void ecocacc_rti_ipm_stats(void *h, double *out) {
    rti_t *r = h;
    memset(out, 0, 14 * sizeof(double));
    if (!r->tq) return;
    out[0] = (double)r->n_ipm; out[1] = (double)r->n_ipm_fail; out[2] = r->tq->status; out[3] = r->tq->iter;
    out[4] = r->used_ipm == 1;
    for (int i = 0; i < 4; i++) out[5 + i] = r->tq->res[i];
    for (int i = 0; i < 4; i++) out[9 + i] = r->tq->fail[i];
    out[13] = (double)r->n_ipm_reject;
}

/* the active-set solver's figures: [QPs it solved, QPs handed on, its last status (AS_*), its last iterations
 * (factorisations), the last step's QP solved by it (1/0), its last failure's stage and status] */
void ecocacc_rti_active_stats(void *h, double *out) {
    rti_t *r = h;
    memset(out, 0, 7 * sizeof(double));
    if (!r->as) return;
    out[0] = (double)r->n_as; out[1] = (double)r->n_as_fail; out[2] = r->as->status; out[3] = r->as->iter;
    out[4] = r->used_ipm == 2; out[5] = r->as->fail[0]; out[6] = r->as->fail[1];
}

void ecocacc_rti_last_times(void *h, double *t) { memcpy(t, ((rti_t *)h)->t_part, 4 * sizeof(double)); }

void ecocacc_rti_free(void *h) {
    rti_t *r = h;
    if (!r) return;
    ecocacc_hpipm_free(r->qp);
    cfun_free(&r->stage); cfun_free(&r->kkt); cfun_free(&r->term);
    if (r->shifted) cfun_free(&r->shift);
    free(r->hr);
    free(r->lbw);
    free(r->boxed);
    free(r->qd);
    tq_free(r->tq);
    as_free(r->as);
    free(r);
}
