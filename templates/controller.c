/*
 * mpcgen controller entry points. Copied verbatim into each generated NAME.c, after the
 * controller's data and the #defines that give this file's names the controller's prefix
 * (ctl_qp is NAME_qp, CTL_NX is NAME_NX) and before the functions generated for the
 * controller (declared below). Its configuration, defined in NAME.c: CTL_LAW_QP, CTL_LAW_PWA, CTL_FABS,
 * CTL_ZERO, CTL_ONE, CTL_TOL, CTL_INF, CTL_GUARD, CTL_SPEED. The QP work is done block by
 * block by the shared solver (cfg_blocks_solve).
 */

/* Generated per controller (mpcgen/codegen/box.py), after this file: the explicit first move
 * (the speed route: u = K p + k0; the size route: the first moves of the blocks'
 * unconstrained plans, as cfg_block_unconstrained forms them) and, on the speed route, the
 * blocks' unconstrained plans into z. */
static void ctl_first_move(const mpcgen_real *x, const mpcgen_real *w, const mpcgen_real *ud,
                           mpcgen_real *u);
#if CTL_SPEED
static void ctl_gains(const mpcgen_real *p, mpcgen_real *z);
#endif

/* The workspace's internal part (NAME.h sizes it: NZ + NBLOCKS ints, NZ chars, CTL_WS_REALS
 * reals): the block solver's memory, as pointers into the internal_ fields. Kept from one
 * solve to the next: each block's active set in factor order, its size and its Cholesky
 * factor, and the active sets before the last ones (the warm start's guess). */
#define CTL_WS_LIST(ws) ((ws)->internal_i)                 /* [NZ] by block */
#define CTL_WS_NACT(ws) ((ws)->internal_i + CTL_NZ)        /* [NBLOCKS] */
#define CTL_WS_PREV(ws) ((ws)->internal_c)                 /* [NZ] by block */
#define CTL_WS_ZB(ws) ((ws)->internal_r)                   /* [NZ] the last plan, by block */
#define CTL_WS_MULT(ws) (CTL_WS_ZB(ws) + CTL_NZ)           /* [NZB] */
#define CTL_WS_L(ws) (CTL_WS_MULT(ws) + CTL_NZB)           /* [NL]: nz (nz + 1) / 2 per block */
#define CTL_WS_TMP(ws) (CTL_WS_L(ws) + CTL_NL)             /* [NZB] */
#define CTL_WS_DVEC(ws) (CTL_WS_TMP(ws) + CTL_NZB)         /* [NZB] */
#define CTL_WS_ZDIR(ws) (CTL_WS_DVEC(ws) + CTL_NZB)        /* [NZB] */
#define CTL_WS_ZUNC(ws) (CTL_WS_ZDIR(ws) + CTL_NZB)        /* [NZ] unconstrained plans */
#define CTL_WS_BOUNDS(ws) (CTL_WS_ZUNC(ws) + CTL_NZ)       /* [4 NU] bounds in force, by block:
                                                             lb, ub, widened lbt, ubt */
#define CTL_WS_REALS (2 * CTL_NZ + 4 * CTL_NZB + CTL_NL + 4 * CTL_NU)
/* NAME.h's internal_r holds exactly that (a negative array size if not) */
typedef char ctl_internal_size[sizeof(((ctl_workspace *)0)->internal_r)
                               == CTL_WS_REALS * sizeof(mpcgen_real) ? 1 : -1];

/* The exact check, entry by entry: |v| <= GUARD is false for NaN, +-Inf and absurd values. */
static int ctl_check_each(const mpcgen_real *v, int n)
{
    int i, ok = 1;
    for (i = 0; i < n; ++i) {
        ok &= CTL_FABS(v[i]) <= CTL_GUARD;
    }
    return ok;
}

/* 0 when every input is finite and within the guard. A sum of non-negative terms, rounded
 * or not, is at least each term, so sum |v| <= GUARD proves every entry valid (and is false
 * for NaN, Inf or an overflowing sum); only otherwise are the entries checked one by one (the size route
 * checks them one by one straight away: less code). */
static int ctl_check(const mpcgen_real *x, const mpcgen_real *w, const mpcgen_real *ud)
{
#if CTL_SPEED
    /* four partial sums per loop, which compilers pair into vector instructions; written out
     * per input: a shared helper is not inlined and costs 60-90 instructions per call here */
    mpcgen_real s0 = CTL_ZERO, s1 = CTL_ZERO, s2 = CTL_ZERO, s3 = CTL_ZERO;
    int i;
    for (i = 0; i + 4 <= CTL_NX; i += 4) {
        s0 += CTL_FABS(x[i]);
        s1 += CTL_FABS(x[i + 1]);
        s2 += CTL_FABS(x[i + 2]);
        s3 += CTL_FABS(x[i + 3]);
    }
    for (; i < CTL_NX; ++i) {
        s0 += CTL_FABS(x[i]);
    }
    for (i = 0; i + 4 <= CTL_N * CTL_NY; i += 4) {
        s0 += CTL_FABS(w[i]);
        s1 += CTL_FABS(w[i + 1]);
        s2 += CTL_FABS(w[i + 2]);
        s3 += CTL_FABS(w[i + 3]);
    }
    for (; i < CTL_N * CTL_NY; ++i) {
        s0 += CTL_FABS(w[i]);
    }
    for (i = 0; i < CTL_NU; ++i) {
        s0 += CTL_FABS(ud[i]);
    }
    if ((s0 + s1) + (s2 + s3) <= CTL_GUARD) {
        return 0;
    }
#endif
    return ctl_check_each(x, CTL_NX) && ctl_check_each(w, CTL_N * CTL_NY)
           && ctl_check_each(ud, CTL_NU) ? 0 : -1;
}

/* p = [x; w; ud]: the parameters as the blocks read them. One loop per input: a plain copy
 * loop would become a libc call. */
static void ctl_copy(const mpcgen_real *x, const mpcgen_real *w, const mpcgen_real *ud,
                     mpcgen_real *p)
{
    int i;
    for (i = 0; i < CTL_NX; ++i) {
        p[i] = x[i];
    }
    for (i = 0; i < CTL_N * CTL_NY; ++i) {
        p[CTL_NX + i] = w[i];
    }
    for (i = 0; i < CTL_NU; ++i) {
        p[CTL_NX + CTL_N * CTL_NY + i] = ud[i];
    }
}

/* p = [x; w; ud]; returns 0 when every entry is finite and within the guard. */
static int ctl_gather(const mpcgen_real *x, const mpcgen_real *w, const mpcgen_real *ud,
                      mpcgen_real *p)
{
    ctl_copy(x, w, ud, p);
    return ctl_check(x, w, ud);
}

/* The safe output: u_ref clipped to the bounds (src: the config's or the run-time one). */
static void ctl_safe_output(const mpcgen_real *src, mpcgen_real *u)
{
    int i;
    for (i = 0; i < CTL_NU; ++i) {
        u[i] = src[i];
    }
}

static int ctl_finite_moves(const mpcgen_real *u)
{
    int i;
    for (i = 0; i < CTL_NU; ++i) {
        if (!(u[i] - u[i] == CTL_ZERO)) { /* NaN or Inf */
            return 0;
        }
    }
    return 1;
}

/* Clip the first move to the bounds in force; 1 when that changed it. */
static int ctl_clip_moves(const ctl_workspace *ws, mpcgen_real *u)
{
    int i, clipped = 0;
    for (i = 0; i < CTL_NU; ++i) {
        if (u[i] < ws->u_min[i]) {
            u[i] = ws->u_min[i];
            clipped = 1;
        } else if (u[i] > ws->u_max[i]) {
            u[i] = ws->u_max[i];
            clipped = 1;
        }
    }
    return clipped;
}

/* 1 when some entry of the first move lies outside the config's bounds. */
static int ctl_outside(const mpcgen_real *u)
{
    int i, out = 0;
    for (i = 0; i < CTL_NU; ++i) {
        out |= u[i] < ctl_u_min[i] || u[i] > ctl_u_max[i];
    }
    return out;
}

int ctl_explicit(const mpcgen_real *x, const mpcgen_real *w, const mpcgen_real *ud,
                 mpcgen_real *u)
{
    if (ctl_check(x, w, ud) != 0) {
        ctl_safe_output(ctl_uref_clipped, u);
        return CTL_BAD_INPUT;
    }
    ctl_first_move(x, w, ud, u);
    if (!ctl_finite_moves(u)) {
        ctl_safe_output(ctl_uref_clipped, u);
        return CTL_NUMERICAL_ERROR;
    }
    return ctl_outside(u) ? CTL_OUT_OF_BOUNDS : CTL_SOLVED;
}

/* The workspace as after init, but for the bounds in force: no bound active in the warm
 * start, the plan at the safe output, the default cap. */
static void ctl_reset(ctl_workspace *ws)
{
    int i;
    for (i = 0; i < CTL_NBLOCKS; ++i) {
        CTL_WS_NACT(ws)[i] = 0; /* no factor kept */
    }
    for (i = 0; i < CTL_NZ; ++i) {
        ws->active[i] = 0;
        CTL_WS_PREV(ws)[i] = 0;
        ws->z[i] = ws->u_safe[i % CTL_NU];
        CTL_WS_ZB(ws)[i] = ws->z[i];
    }
    ws->iterations = 0;
    ws->max_iter = CTL_MAX_ITER;
    ws->warm_start = 1;
}

int ctl_set_u_bounds(ctl_workspace *ws, const mpcgen_real *u_min, const mpcgen_real *u_max)
{
    int i;
    for (i = 0; i < CTL_NU; ++i) { /* false for NaN and for an infinite bound */
        if (!(u_min[i] <= u_max[i] && u_min[i] > -CTL_INF && u_max[i] < CTL_INF)) {
            return CTL_BAD_INPUT;
        }
    }
    for (i = 0; i < CTL_NU; ++i) {
        const mpcgen_real r = ctl_u_ref[i];
        ws->u_min[i] = u_min[i];
        ws->u_max[i] = u_max[i];
        ws->u_safe[i] = r < u_min[i] ? u_min[i] : (r > u_max[i] ? u_max[i] : r);
    }
    cfg_set_bounds(&ctl_problem, u_min, u_max, CTL_WS_BOUNDS(ws)); /* by block */
    return CTL_SOLVED;
}

void ctl_init(ctl_workspace *ws)
{
    (void)ctl_set_u_bounds(ws, ctl_u_min, ctl_u_max); /* the config's bounds (valid) */
    ctl_reset(ws);
}

/* Solve (qp != 0) or clip (qp == 0) every block; the plans go to ws->z. */
static int ctl_solve_blocks(ctl_workspace *ws, const mpcgen_real *p, int qp)
{
    cfg_scratch s;
    s.list = CTL_WS_LIST(ws);
    s.nact = CTL_WS_NACT(ws);
    s.prev = CTL_WS_PREV(ws);
    s.mult = CTL_WS_MULT(ws);
    s.L = CTL_WS_L(ws);
    s.tmp = CTL_WS_TMP(ws);
    s.dvec = CTL_WS_DVEC(ws);
    s.zdir = CTL_WS_ZDIR(ws);
    s.zunc = CTL_WS_ZUNC(ws);
    s.bounds = CTL_WS_BOUNDS(ws);
#if CTL_SPEED
    ctl_gains(p, CTL_WS_ZUNC(ws));
#endif
    return cfg_blocks_solve(&ctl_problem, p, qp, ws->active, CTL_WS_ZB(ws), ws->z, ws->max_iter,
                            ws->warm_start, &ws->iterations, &s);
}

int ctl_qp(ctl_workspace *ws, const mpcgen_real *x, const mpcgen_real *w, const mpcgen_real *ud,
           mpcgen_real *u)
{
    mpcgen_real p[CTL_NP];
    int status;
    if (ctl_gather(x, w, ud, p) != 0) {
        ctl_safe_output(ws->u_safe, u);
        return CTL_BAD_INPUT; /* the workspace is left untouched */
    }
    status = ctl_solve_blocks(ws, p, 1);
    if (status == CTL_SOLVED) {
        /* No bound active: exactly the explicit law, unless that move lies within the bound
         * tolerance beyond a bound; then it is clipped and a bound is active after all. */
#if CTL_SPEED
        ctl_first_move(x, w, ud, u);
#else
        cfg_plan_first_moves(&ctl_problem, CTL_WS_ZUNC(ws), u); /* what ctl_first_move
                                                                  * computes, computed */
#endif
        if (ctl_clip_moves(ws, u)) {
            status = CTL_SOLVED_ACTIVE;
        }
    } else {
        int i;
        for (i = 0; i < CTL_NU; ++i) {
            u[i] = ws->z[i];
        }
    }
    if (status == CTL_NUMERICAL_ERROR || !ctl_finite_moves(u)) {
        ctl_reset(ws);
        ctl_safe_output(ws->u_safe, u);
        return CTL_NUMERICAL_ERROR;
    }
    return status;
}

/* The law of the config: "explicit" clips the unconstrained plan (the paper's law), "qp"
 * solves the box-constrained problem, "pwa" evaluates the explicit MPC (NAME_pwa.c) and solves
 * the QP where it does not apply (run-time bounds other than the config's, or a parameter in
 * no critical region: CTL_QP_FALLBACK unless the QP reports worse). All leave the plan in
 * ws->z. */
int ctl_solve(ctl_workspace *ws, const mpcgen_real *x, const mpcgen_real *w,
              const mpcgen_real *ud, mpcgen_real *u)
{
#if CTL_LAW_PWA
    int i, status, config_bounds = 1;
    for (i = 0; i < CTL_NU; ++i) {
        config_bounds &= ws->u_min[i] == ctl_u_min[i] && ws->u_max[i] == ctl_u_max[i];
    }
    if (config_bounds) {
        if (ctl_check(x, w, ud) != 0) {
            ctl_safe_output(ws->u_safe, u);
            return CTL_BAD_INPUT;
        }
        status = ctl_pwa_plan(x, w, ud, ws->z, ws->active); /* the QP's warm start follows */
        if (status == CTL_PWA_SOLVED || status == CTL_PWA_SOLVED_ACTIVE) {
            for (i = 0; i < CTL_NU; ++i) {
                u[i] = ws->z[i];
            }
            ws->iterations = 0;
            return status == CTL_PWA_SOLVED ? CTL_SOLVED : CTL_SOLVED_ACTIVE;
        }
    }
    status = ctl_qp(ws, x, w, ud, u);
    return status == CTL_SOLVED || status == CTL_SOLVED_ACTIVE ? CTL_QP_FALLBACK : status;
#elif CTL_LAW_QP
    return ctl_qp(ws, x, w, ud, u);
#else
    mpcgen_real p[CTL_NP];
    int clipped;
    if (ctl_gather(x, w, ud, p) != 0) {
        ctl_safe_output(ws->u_safe, u);
        return CTL_BAD_INPUT;
    }
    if (ctl_solve_blocks(ws, p, 0) == CTL_NUMERICAL_ERROR) {
        ctl_reset(ws);
        ctl_safe_output(ws->u_safe, u);
        return CTL_NUMERICAL_ERROR;
    }
#if CTL_SPEED
    ctl_first_move(x, w, ud, u);
#else
    cfg_plan_first_moves(&ctl_problem, CTL_WS_ZUNC(ws), u);
#endif
    if (!ctl_finite_moves(u)) {
        ctl_reset(ws);
        ctl_safe_output(ws->u_safe, u);
        return CTL_NUMERICAL_ERROR;
    }
    clipped = ctl_clip_moves(ws, u);
    return clipped ? CTL_SOLVED_ACTIVE : CTL_SOLVED;
#endif
}
