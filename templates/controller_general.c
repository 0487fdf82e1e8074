/*
 * mpcgen controller entry points of a controller with output, rate or general constraints
 * (or a rate weight): the QP "min 1/2 z'Hz + f'z, lo <= G z <= hi" over the moves and the
 * slacks of its soft rows, solved by the shared solver's general-inequality path
 * (cfg_general_qp). Copied verbatim into NAME.c after the controller's data and the
 * #defines that give this file's names the controller's prefix (ctl_qp is NAME_qp, CTL_NX is
 * NAME_NX); its configuration, defined in NAME.c: CTL_FABS, CTL_ZERO, CTL_ONE, CTL_TOL,
 * CTL_INF, CTL_GUARD, CTL_HAS_DU, CTL_HAS_Y, CTL_ROW_DU, CTL_ROW_Y, CTL_K0(i), CTL_NB (the
 * free moves per input: N, or the blocks of a blocked controller), CTL_MOVE_OF(i) (the free
 * move that step i holds: i, or its block), CTL_SLACK_UNC(i) (slack i's unconstrained value,
 * -l1 / (2 rho) of an exact L1 weight l1, else zero), and CTL_TRACK
 * (1: the reference's share of the plan by the tracking pass, over CTL_NT states, from the
 * data ctl_ta, ctl_tb, ctl_tk, ctl_th, ctl_tq, ctl_tn, ctl_kw1; 0: the dense K over w) and
 * CTL_XS_REALS (the solver's scratch for the predicted states, (N + 1) NX or 0).
 *
 * The QP's moves are the CTL_NM = CTL_NB NU free moves (all CTL_NZ moves without blocking);
 * the plan ws->z holds every step's. Rows (mpcgen/condense.py, ConstraintRows): input
 * bounds (free move i, input a: row i NU + a), then rate bounds (from CTL_ROW_DU, same order), output bounds (from CTL_ROW_Y: step i =
 * 1..N, output j at CTL_ROW_Y + (i - 1) NY + j), then the constraint tables. Their sides are
 * lo = lo0 + E [x; u_prev] and hi = hi0 + E [x; u_prev]; lo0 and hi0 live in the workspace
 * (the setters change them).
 */

/* The workspace's internal part (NAME.h sizes it): the solver's scratch, as pointers into
 * the internal_ fields. */
#define CTL_WS_ACT(ws) ((ws)->internal_c)       /* [NC] the active set being built */
#define CTL_WS_LIST(ws) ((ws)->internal_i)      /* [NV] */
#define CTL_WS_MULT(ws) ((ws)->internal_r)      /* [NV] */
#define CTL_WS_L(ws) (CTL_WS_MULT(ws) + CTL_NV) /* [NV (NV + 1) / 2] */
#define CTL_WS_TMP(ws) (CTL_WS_L(ws) + CTL_NV * (CTL_NV + 1) / 2) /* [NV] */
#define CTL_WS_DVEC(ws) (CTL_WS_TMP(ws) + CTL_NV)                 /* [NV] */
#define CTL_WS_ZDIR(ws) (CTL_WS_DVEC(ws) + CTL_NV)                /* [NV] */
#define CTL_WS_ZUNC(ws) (CTL_WS_ZDIR(ws) + CTL_NV)                /* [NV] */
#define CTL_WS_ZS(ws) (CTL_WS_ZUNC(ws) + CTL_NV)                  /* [NV] the QP's optimum */
#define CTL_WS_LO(ws) (CTL_WS_ZS(ws) + CTL_NV)                    /* [NC] the sides of this solve */
#define CTL_WS_HI(ws) (CTL_WS_LO(ws) + CTL_NC)                    /* [NC] */
#define CTL_WS_LOT(ws) (CTL_WS_HI(ws) + CTL_NC)                   /* [NC] the same, widened */
#define CTL_WS_HIT(ws) (CTL_WS_LOT(ws) + CTL_NC)                  /* [NC] */
#define CTL_WS_XS(ws) (CTL_WS_HIT(ws) + CTL_NC) /* [CTL_XS_REALS] predicted states */
#define CTL_WS_REALS (4 * CTL_NC + 6 * CTL_NV + CTL_NV * (CTL_NV + 1) / 2 + CTL_XS_REALS)
/* NAME.h's internal_r holds exactly that (a negative array size if not) */
typedef char ctl_internal_size
    [sizeof(((ctl_workspace *)0)->internal_r) == CTL_WS_REALS * sizeof(mpcgen_real) ? 1 : -1];

static int ctl_check_each(const mpcgen_real *v, int n)
{
    int i, ok = 1;
    for (i = 0; i < n; ++i) {
        ok &= CTL_FABS(v[i]) <= CTL_GUARD; /* false for NaN, +-Inf and absurd values */
    }
    return ok;
}

static int ctl_check(const mpcgen_real *x, const mpcgen_real *w, const mpcgen_real *ud)
{
    int ok = ctl_check_each(x, CTL_NX) && ctl_check_each(w, CTL_N * CTL_NY)
             && ctl_check_each(ud, CTL_NU);
    return ok ? 0 : -1;
}

static int ctl_finite(const mpcgen_real *v, int n)
{
    int i;
    for (i = 0; i < n; ++i) {
        if (!(v[i] - v[i] == CTL_ZERO)) { /* NaN or Inf */
            return 0;
        }
    }
    return 1;
}

#if CTL_TRACK
/* The reference's share of the unconstrained plan (K's columns of w) by the tracking pass
 * of mpcgen/tracking.py, O(N) in place of the dense O(N^2) product: backwards from the last
 * reference, the cost-to-go's linear term s over xi = [x; u_prev] (xi = x without a rate
 * weight) and each move's feed-forward k_i = H_i B^' s; then forwards from xi = 0, u_i = -K_i
 * xi - k_i (k_i kept in z until then). */
static void ctl_plan_ref(const mpcgen_real *w, mpcgen_real *restrict z)
{
    mpcgen_real s[CTL_NT], t[CTL_NT], b[CTL_NU];
    int i, j, l, a;
    for (j = 0; j < CTL_NT; ++j) {
        s[j] = CTL_ZERO;
    }
    for (j = 0; j < CTL_NX; ++j) {
        for (l = 0; l < CTL_NY; ++l) {
            s[j] -= ctl_tn[j * CTL_NY + l] * w[(CTL_N - 1) * CTL_NY + l];
        }
    }
    for (i = CTL_N - 1; i >= 0; --i) {
        const mpcgen_real *Ki = ctl_tk + i * CTL_NU * CTL_NT, *Hi = ctl_th + i * CTL_NU * CTL_NU;
        for (a = 0; a < CTL_NU; ++a) { /* b = B^' s */
#if CTL_NT > CTL_NX
            mpcgen_real acc = s[CTL_NX + a];
#else
            mpcgen_real acc = CTL_ZERO;
#endif
            for (j = 0; j < CTL_NX; ++j) {
                acc += ctl_tb[j * CTL_NU + a] * s[j];
            }
            b[a] = acc;
        }
        for (a = 0; a < CTL_NU; ++a) {
            mpcgen_real acc = CTL_ZERO;
            for (l = 0; l < CTL_NU; ++l) {
                acc += Hi[a * CTL_NU + l] * b[l];
            }
            z[i * CTL_NU + a] = acc;
        }
        if (i == 0) {
            break;
        }
        for (j = 0; j < CTL_NT; ++j) { /* s = A^' s - K_i' b - C'Q w_i */
            mpcgen_real acc = CTL_ZERO;
            for (a = 0; a < CTL_NU; ++a) {
                acc -= Ki[a * CTL_NT + j] * b[a];
            }
            if (j < CTL_NX) {
                for (l = 0; l < CTL_NX; ++l) {
                    acc += ctl_ta[l * CTL_NX + j] * s[l];
                }
                for (l = 0; l < CTL_NY; ++l) {
                    acc -= ctl_tq[j * CTL_NY + l] * w[(i - 1) * CTL_NY + l];
                }
            }
            t[j] = acc;
        }
        for (j = 0; j < CTL_NT; ++j) {
            s[j] = t[j];
        }
    }
    for (j = 0; j < CTL_NT; ++j) { /* s is now xi */
        s[j] = CTL_ZERO;
    }
    for (i = 0; i < CTL_N; ++i) {
        const mpcgen_real *Ki = ctl_tk + i * CTL_NU * CTL_NT;
        for (a = 0; a < CTL_NU; ++a) {
            mpcgen_real acc = -z[i * CTL_NU + a];
            for (j = 0; j < CTL_NT; ++j) {
                acc -= Ki[a * CTL_NT + j] * s[j];
            }
            b[a] = acc;
            z[i * CTL_NU + a] = acc;
        }
        for (j = 0; j < CTL_NX; ++j) {
            mpcgen_real acc = CTL_ZERO;
            for (l = 0; l < CTL_NX; ++l) {
                acc += ctl_ta[j * CTL_NX + l] * s[l];
            }
            for (a = 0; a < CTL_NU; ++a) {
                acc += ctl_tb[j * CTL_NU + a] * b[a];
            }
            t[j] = acc;
        }
        for (j = 0; j < CTL_NX; ++j) {
            s[j] = t[j];
        }
        for (j = CTL_NX; j < CTL_NT; ++j) {
            s[j] = b[j - CTL_NX];
        }
    }
}
#define CTL_KW_COLS 0 /* K's columns: [x; ud; u_prev] */
#else
#define CTL_KW_COLS (CTL_N * CTL_NY) /* K's columns: [x; w; ud; u_prev] */
#endif

/* The unconstrained plan K [x; w; ud; u_prev] + k0 into z (compile-time sizes, and z
 * restrict: it aliases neither K nor the parameters, so the column updates vectorise). */
static void ctl_plan_unc(const mpcgen_real *x, const mpcgen_real *w, const mpcgen_real *ud,
                         const mpcgen_real *u_prev, mpcgen_real *restrict z)
{
    const mpcgen_real *restrict K = ctl_K;
    int i, j;
#if CTL_TRACK
    ctl_plan_ref(w, z);
    for (i = 0; i < CTL_NM; ++i) {
        z[i] += CTL_K0(i);
    }
#else
    for (i = 0; i < CTL_NM; ++i) {
        z[i] = CTL_K0(i);
    }
#endif
    for (j = 0; j < CTL_NX; ++j, K += CTL_NM) {
        for (i = 0; i < CTL_NM; ++i) {
            z[i] += K[i] * x[j];
        }
    }
    for (j = 0; j < CTL_KW_COLS; ++j, K += CTL_NM) {
        for (i = 0; i < CTL_NM; ++i) {
            z[i] += K[i] * w[j];
        }
    }
    for (j = 0; j < CTL_NU; ++j, K += CTL_NM) {
        for (i = 0; i < CTL_NM; ++i) {
            z[i] += K[i] * ud[j];
        }
    }
    for (j = 0; j < CTL_NU; ++j, K += CTL_NM) {
        for (i = 0; i < CTL_NM; ++i) {
            z[i] += K[i] * u_prev[j];
        }
    }
}

/* The first move of that plan (row a of K for each input a; with the tracking pass, the
 * reference's share from the first rows of K_w, ctl_kw1). */
static void ctl_first_move(const mpcgen_real *x, const mpcgen_real *w, const mpcgen_real *ud,
                           const mpcgen_real *u_prev, mpcgen_real *u)
{
    int a, j;
    for (a = 0; a < CTL_NU; ++a) {
        const mpcgen_real *K = ctl_K + a;
        mpcgen_real acc = CTL_K0(a);
        for (j = 0; j < CTL_NX; ++j, K += CTL_NM) {
            acc += *K * x[j];
        }
#if CTL_TRACK
        for (j = 0; j < CTL_N * CTL_NY; ++j) {
            acc += ctl_kw1[a * CTL_N * CTL_NY + j] * w[j];
        }
#endif
        for (j = 0; j < CTL_KW_COLS; ++j, K += CTL_NM) {
            acc += *K * w[j];
        }
        for (j = 0; j < CTL_NU; ++j, K += CTL_NM) {
            acc += *K * ud[j];
        }
        for (j = 0; j < CTL_NU; ++j, K += CTL_NM) {
            acc += *K * u_prev[j];
        }
        u[a] = acc;
    }
}

int ctl_explicit(const mpcgen_real *x, const mpcgen_real *w, const mpcgen_real *ud, mpcgen_real *u)
{
    int i;
    if (ctl_check(x, w, ud) == 0) {
        ctl_first_move(x, w, ud, ctl_uref_clipped, u);
        if (ctl_finite(u, CTL_NU)) {
            int out = 0;
            for (i = 0; i < CTL_NU; ++i) {
                out |= u[i] < ctl_u_min[i] || u[i] > ctl_u_max[i];
            }
            return out ? CTL_OUT_OF_BOUNDS : CTL_SOLVED;
        }
    }
    for (i = 0; i < CTL_NU; ++i) {
        u[i] = ctl_uref_clipped[i];
    }
    return ctl_check(x, w, ud) == 0 ? CTL_NUMERICAL_ERROR : CTL_BAD_INPUT;
}

/* The workspace as after init, but for the bounds in force and u_prev: no row active in
 * the warm start, the plan at the safe output, the default cap. */
static void ctl_reset(ctl_workspace *ws)
{
    int i;
    for (i = 0; i < CTL_NC; ++i) {
        ws->active[i] = 0;
    }
    for (i = 0; i < CTL_NZ; ++i) {
        ws->z[i] = ws->u_safe[i % CTL_NU];
    }
    ws->iterations = 0;
    ws->max_iter = CTL_MAX_ITER;
    ws->warm_start = 1;
    ws->plan_steps = 0;
}

void ctl_init(ctl_workspace *ws)
{
    int i;
    for (i = 0; i < CTL_NU; ++i) {
        ws->u_min[i] = ctl_u_min[i];
        ws->u_max[i] = ctl_u_max[i];
        ws->u_safe[i] = ctl_uref_clipped[i];
        ws->u_prev[i] = ctl_uref_clipped[i];
    }
    for (i = 0; i < CTL_NC; ++i) {
        ws->lo0[i] = ctl_lo0[i];
        ws->hi0[i] = ctl_hi0[i];
    }
    ctl_reset(ws);
}

/* 1 when lo[j] <= hi[j] for every j (false for NaN), lo[j] < +Inf and hi[j] > -Inf (a side
 * at the wrong infinity, as (+Inf, +Inf), is no bound but an empty set); finite: both
 * finite too. */
static int ctl_bounds_ok(const mpcgen_real *lo, const mpcgen_real *hi, int n, int finite)
{
    int j;
    for (j = 0; j < n; ++j) {
        if (!(lo[j] <= hi[j]) || !(lo[j] < CTL_INF && hi[j] > -CTL_INF)
            || (finite && !(lo[j] > -CTL_INF && hi[j] < CTL_INF))) {
            return 0;
        }
    }
    return 1;
}

int ctl_set_u_bounds(ctl_workspace *ws, const mpcgen_real *u_min, const mpcgen_real *u_max)
{
    int i, a;
    if (!ctl_bounds_ok(u_min, u_max, CTL_NU, 1)) {
        return CTL_BAD_INPUT;
    }
    for (a = 0; a < CTL_NU; ++a) {
        const mpcgen_real r = ctl_u_ref[a];
        ws->u_min[a] = u_min[a];
        ws->u_max[a] = u_max[a];
        ws->u_safe[a] = r < u_min[a] ? u_min[a] : (r > u_max[a] ? u_max[a] : r);
    }
    for (i = 0; i < CTL_NB; ++i) {
        for (a = 0; a < CTL_NU; ++a) {
            ws->lo0[i * CTL_NU + a] = u_min[a];
            ws->hi0[i * CTL_NU + a] = u_max[a];
        }
    }
    return CTL_SOLVED;
}

#if CTL_HAS_DU
int ctl_set_du_bounds(ctl_workspace *ws, const mpcgen_real *du_min, const mpcgen_real *du_max)
{
    int i, a;
    if (!ctl_bounds_ok(du_min, du_max, CTL_NU, 0)) {
        return CTL_BAD_INPUT;
    }
    for (i = 0; i < CTL_NB; ++i) {
        for (a = 0; a < CTL_NU; ++a) {
            ws->lo0[CTL_ROW_DU + i * CTL_NU + a] = du_min[a];
            ws->hi0[CTL_ROW_DU + i * CTL_NU + a] = du_max[a];
        }
    }
    return CTL_SOLVED;
}
#endif

#if CTL_HAS_Y
int ctl_set_y_bounds(ctl_workspace *ws, const mpcgen_real *y_min, const mpcgen_real *y_max)
{
    int i, j;
    if (!ctl_bounds_ok(y_min, y_max, CTL_NY, 0)) {
        return CTL_BAD_INPUT;
    }
    for (i = 0; i < CTL_N; ++i) {
        for (j = 0; j < CTL_NY; ++j) {
            const int r = CTL_ROW_Y + i * CTL_NY + j;
            ws->lo0[r] = y_min[j] + ctl_off[r];
            ws->hi0[r] = y_max[j] + ctl_off[r];
        }
    }
    return CTL_SOLVED;
}
#endif

int ctl_set_u_prev(ctl_workspace *ws, const mpcgen_real *u_prev)
{
    int a;
    if (!ctl_check_each(u_prev, CTL_NU)) {
        return CTL_BAD_INPUT;
    }
    for (a = 0; a < CTL_NU; ++a) {
        ws->u_prev[a] = u_prev[a];
    }
    return CTL_SOLVED;
}

/* The output of an infeasible solve: the last solved plan shifted by one step when it has a
 * move left that lies within the input bounds in force (the plan in z shifts, its last move
 * held), else the safe output. Either becomes u_prev. */
static void ctl_fallback(ctl_workspace *ws, mpcgen_real *u)
{
    int i, ok = ws->plan_steps > 1;
    for (i = 0; i < CTL_NU && ok; ++i) {
        ok = ws->z[CTL_NU + i] >= ws->u_min[i] && ws->z[CTL_NU + i] <= ws->u_max[i];
    }
    if (ok) {
        for (i = 0; i + CTL_NU < CTL_NZ; ++i) {
            ws->z[i] = ws->z[i + CTL_NU];
        }
        ws->plan_steps -= 1;
    } else {
        ws->plan_steps = 0;
    }
    for (i = 0; i < CTL_NU; ++i) {
        u[i] = ok ? ws->z[i] : ws->u_safe[i];
        ws->u_prev[i] = u[i];
    }
}

int ctl_qp(ctl_workspace *ws, const mpcgen_real *x, const mpcgen_real *w, const mpcgen_real *ud,
           mpcgen_real *u)
{
    cfg_scratch s;
    mpcgen_real q[CTL_NX + CTL_NU];
    int i, j, status, iters = 0, clipped = 0;
    if (ctl_check(x, w, ud) != 0) {
        for (i = 0; i < CTL_NU; ++i) {
            u[i] = ws->u_safe[i];
        }
        return CTL_BAD_INPUT; /* the workspace is left untouched */
    }
    ctl_plan_unc(x, w, ud, ws->u_prev, CTL_WS_ZUNC(ws));
    for (i = CTL_NM; i < CTL_NV; ++i) {
        CTL_WS_ZUNC(ws)[i] = CTL_SLACK_UNC(i - CTL_NM); /* slacks: -l1 / (2 rho) */
    }
    for (j = 0; j < CTL_NX; ++j) {
        q[j] = x[j];
    }
    for (j = 0; j < CTL_NU; ++j) {
        q[CTL_NX + j] = ws->u_prev[j];
    }
    for (i = 0; i < CTL_NC; ++i) { /* the sides of the rows for this state */
        const mpcgen_real *Ei = ctl_E + i * (CTL_NX + CTL_NU);
        mpcgen_real e = CTL_ZERO, lo, hi;
        for (j = 0; j < CTL_NX + CTL_NU; ++j) {
            e += Ei[j] * q[j];
        }
        lo = ws->lo0[i] + e;
        hi = ws->hi0[i] + e;
        CTL_WS_LO(ws)[i] = lo;
        CTL_WS_HI(ws)[i] = hi;
        CTL_WS_LOT(ws)[i] = lo - CTL_TOL * (CTL_ONE + CTL_FABS(lo));
        CTL_WS_HIT(ws)[i] = hi + CTL_TOL * (CTL_ONE + CTL_FABS(hi));
        CTL_WS_ACT(ws)[i] = ws->active[i];
    }
    s.list = CTL_WS_LIST(ws);
    s.mult = CTL_WS_MULT(ws);
    s.L = CTL_WS_L(ws);
    s.tmp = CTL_WS_TMP(ws);
    s.dvec = CTL_WS_DVEC(ws);
    s.zdir = CTL_WS_ZDIR(ws);
    s.zunc = CTL_WS_ZUNC(ws);
    s.bounds = 0;
    status = cfg_general_qp(&ctl_rowqp, CTL_WS_LO(ws), CTL_WS_HI(ws), CTL_WS_LOT(ws),
                            CTL_WS_HIT(ws), CTL_WS_ACT(ws), CTL_WS_ZS(ws), ws->max_iter,
                            ws->warm_start, &iters, &s, CTL_WS_XS(ws));
    if (status == CTL_NUMERICAL_ERROR) {
        ctl_reset(ws);
        for (i = 0; i < CTL_NU; ++i) {
            u[i] = ws->u_safe[i];
        }
        return status;
    }
    if (status == CTL_INFEASIBLE) {
        ctl_fallback(ws, u);
        return status; /* the warm start untouched */
    }
    for (i = 0; i < CTL_NC; ++i) {
        ws->active[i] = CTL_WS_ACT(ws)[i];
    }
    for (i = 0; i < CTL_NZ; ++i) { /* the plan, within the input bounds */
        const int a = i % CTL_NU;
        const mpcgen_real v = CTL_WS_ZS(ws)[CTL_MOVE_OF(i / CTL_NU) * CTL_NU + a];
        ws->z[i] = v < ws->u_min[a] ? ws->u_min[a] : (v > ws->u_max[a] ? ws->u_max[a] : v);
        if (i < CTL_NU) {
            clipped |= ws->z[i] != v;
            u[i] = ws->z[i];
            ws->u_prev[i] = u[i];
        }
    }
    ws->iterations = iters;
    ws->plan_steps = CTL_N;
    if (status == CTL_SOLVED && clipped) {
        status = CTL_SOLVED_ACTIVE;
    }
    return status;
}

/* The law of the config: the QP (constraints beyond input bounds need it). */
int ctl_solve(ctl_workspace *ws, const mpcgen_real *x, const mpcgen_real *w, const mpcgen_real *ud,
              mpcgen_real *u)
{
    return ctl_qp(ws, x, w, ud, u);
}
