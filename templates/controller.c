/*
 * mpcgen solver core: explicit first-move law and box-constrained QP for one controller.
 *
 * This file is copied verbatim into each generated NAME.c, after the controller's data,
 * with the prefix "ctl_" / "CTL_" replaced by the controller's name. It is plain C99: no
 * malloc, no recursion, no variable-length arrays, every loop bounded by a compile-time
 * size or by the iteration cap.
 *
 * Problem (condensed MPC):  min_z  1/2 z'Hz + f'z   s.t.  lb <= z <= ub,
 * with the data precomputed offline so that the unconstrained optimum is
 *     z_unc = G p + g0,   p = [x; w; ud],        and  M = inv(H).
 *
 * QP algorithm: a dual active-set method (Goldfarb-Idnani) specialised to bounds. With an
 * active set A (indices with signs s_i = +1 at the upper bound, -1 at the lower bound) the
 * primal point is z = z_unc - M[:,A] nu, where nu solves M[A,A] nu = z_unc[A] - b[A], and
 * it is optimal when every s_i nu_i >= 0 (dual feasible) and lb <= z <= ub (primal feasible).
 * The method keeps dual feasibility and adds the most violated bound each iteration, with
 * partial steps that drop a bound whose multiplier would change sign. M[A,A] is kept as a
 * Cholesky factor updated by one row per added bound. It starts from the unconstrained
 * optimum or from the previous call's active set (shifted by one move), and stops at an
 * exact optimum (to the tolerance CTL_TOL on the bounds) or at the iteration cap.
 */

/* ---- sizes and helpers (CTL_* size macros come from the header) -------------------------- */

#define CTL_TRI(k) (((k) * ((k) + 1)) / 2) /* start of row k of a packed lower triangle */

/* z_unc rows [r0, r1) = G p + g0. The explicit law and the QP share this loop so that a QP
 * with no bound active returns bit for bit the explicit result. */
static void ctl_unconstrained(const mpcgen_real *p, int r0, int r1, mpcgen_real *z)
{
    int i, j;
    for (i = r0; i < r1; ++i) {
        mpcgen_real acc = ctl_g0[i];
        for (j = 0; j < CTL_NP; ++j) {
            acc += ctl_G[i][j] * p[j];
        }
        z[i] = acc;
    }
}

/* Gather p = [x; w; ud]; returns 0 when every entry is finite and within the guard. */
static int ctl_gather(const mpcgen_real *x, const mpcgen_real *w, const mpcgen_real *ud,
                      mpcgen_real *p)
{
    int i, ok = 1;
    for (i = 0; i < CTL_NX; ++i) {
        p[i] = x[i];
    }
    for (i = 0; i < CTL_N * CTL_NY; ++i) {
        p[CTL_NX + i] = w[i];
    }
    for (i = 0; i < CTL_NU; ++i) {
        p[CTL_NX + CTL_N * CTL_NY + i] = ud[i];
    }
    for (i = 0; i < CTL_NP; ++i) {
        /* false for NaN, +-Inf and absurd magnitudes alike */
        if (!(CTL_FABS(p[i]) <= CTL_GUARD)) {
            ok = 0;
        }
    }
    return ok ? 0 : -1;
}

static void ctl_safe_output(mpcgen_real *u)
{
    int i;
    for (i = 0; i < CTL_NU; ++i) {
        u[i] = ctl_uref_clipped[i];
    }
}

#define ctl_lb(i) (ctl_lbz[(i)])
#define ctl_ub(i) (ctl_ubz[(i)])

static int ctl_finite_moves(const mpcgen_real *u)
{
    int i;
    for (i = 0; i < CTL_NU; ++i) {
        if (!(CTL_FABS(u[i]) <= CTL_GUARD)) {
            return 0;
        }
    }
    return 1;
}

int ctl_explicit(const mpcgen_real *x, const mpcgen_real *w, const mpcgen_real *ud,
                 mpcgen_real *u)
{
    mpcgen_real p[CTL_NP];
    if (ctl_gather(x, w, ud, p) != 0) {
        ctl_safe_output(u);
        return CTL_BAD_INPUT;
    }
    ctl_unconstrained(p, 0, CTL_NU, u);
    if (!ctl_finite_moves(u)) {
        ctl_safe_output(u);
        return CTL_NUMERICAL_ERROR;
    }
    return CTL_SOLVED;
}

void ctl_init(ctl_workspace *ws)
{
    int i;
    for (i = 0; i < CTL_NZ; ++i) {
        ws->active[i] = 0;
        ws->z[i] = ctl_uref_clipped[i % CTL_NU];
    }
    ws->iterations = 0;
    ws->max_iter = CTL_MAX_ITER;
    ws->warm_start = 1;
}

/* ---- Cholesky factor of M[A,A], packed by rows, in the order of ws->list ------------------ */

/* Append index q as row k: solves L y = M[A,q] and sets the diagonal. 0 on success. */
static int ctl_chol_append(ctl_workspace *ws, int k, int q)
{
    mpcgen_real *L = ws->L;
    mpcgen_real *row = L + CTL_TRI(k);
    mpcgen_real diag = ctl_M[q][q];
    int j, l;
    for (j = 0; j < k; ++j) {
        mpcgen_real acc = ctl_M[ws->list[j]][q];
        const mpcgen_real *rj = L + CTL_TRI(j);
        for (l = 0; l < j; ++l) {
            acc -= rj[l] * row[l];
        }
        row[j] = acc / rj[j];
        diag -= row[j] * row[j];
    }
    /* M is positive definite, so the Schur complement is positive; a tiny one means the
     * bound is numerically dependent on the active ones and is not added. */
    if (!(diag > CTL_PIVOT_TOL * ctl_M[q][q])) {
        return -1;
    }
    row[k] = CTL_SQRT(diag);
    return 0;
}

/* Remove list position r (of k entries): rows before r are unchanged, later rows are
 * recomputed from M. */
static void ctl_chol_remove(ctl_workspace *ws, int k, int r)
{
    mpcgen_real *L = ws->L;
    int i, j, l;
    for (i = r; i < k - 1; ++i) {
        mpcgen_real *ri = L + CTL_TRI(i);
        int qi;
        /* shift the list down as the rows are rebuilt (row i needs entries 0..i only) */
        ws->list[i] = ws->list[i + 1];
        ws->nu[i] = ws->nu[i + 1];
        qi = ws->list[i];
        for (j = 0; j <= i; ++j) {
            const mpcgen_real *rj = L + CTL_TRI(j);
            mpcgen_real acc = ctl_M[qi][ws->list[j]];
            for (l = 0; l < j; ++l) {
                acc -= ri[l] * rj[l];
            }
            if (j < i) {
                ri[j] = acc / rj[j];
            } else {
                /* stays positive: a principal submatrix of a positive definite matrix */
                ri[i] = CTL_SQRT(acc > CTL_ZERO ? acc : CTL_PIVOT_TOL * ctl_M[qi][qi]);
            }
        }
    }
}

/* Solve L L' out = b for the first k rows. */
static void ctl_chol_solve(const ctl_workspace *ws, int k, const mpcgen_real *b, mpcgen_real *out)
{
    const mpcgen_real *L = ws->L;
    int i, j;
    for (i = 0; i < k; ++i) {
        const mpcgen_real *ri = L + CTL_TRI(i);
        mpcgen_real acc = b[i];
        for (j = 0; j < i; ++j) {
            acc -= ri[j] * out[j];
        }
        out[i] = acc / ri[i];
    }
    for (i = k - 1; i >= 0; --i) {
        mpcgen_real acc = out[i];
        for (j = i + 1; j < k; ++j) {
            acc -= L[CTL_TRI(j) + i] * out[j];
        }
        out[i] = acc / L[CTL_TRI(i) + i];
    }
}

/* Multipliers of the active set and the primal point they give: nu = M[A,A]^-1 (z_unc[A] -
 * b[A]), z = z_unc - M[:,A] nu, with the active entries set exactly to their bounds. */
static void ctl_primal_from_active(ctl_workspace *ws, int k, const mpcgen_real *z_unc)
{
    int i, j;
    for (j = 0; j < k; ++j) {
        int q = ws->list[j];
        ws->tmp[j] = z_unc[q] - (ws->active[q] > 0 ? ctl_ub(q) : ctl_lb(q));
    }
    ctl_chol_solve(ws, k, ws->tmp, ws->nu);
    for (i = 0; i < CTL_NZ; ++i) {
        mpcgen_real acc = z_unc[i];
        for (j = 0; j < k; ++j) {
            acc -= ctl_M[i][ws->list[j]] * ws->nu[j];
        }
        ws->z[i] = acc;
    }
    for (j = 0; j < k; ++j) {
        int q = ws->list[j];
        ws->z[q] = ws->active[q] > 0 ? ctl_ub(q) : ctl_lb(q);
    }
}

int ctl_qp(ctl_workspace *ws, const mpcgen_real *x, const mpcgen_real *w, const mpcgen_real *ud,
           mpcgen_real *u)
{
    mpcgen_real p[CTL_NP];
    mpcgen_real z_unc[CTL_NZ];
    signed char warm[CTL_NZ];
    int i, j, k = 0, iter = 0, status = CTL_SOLVED, capped = 0;

    if (ctl_gather(x, w, ud, p) != 0) {
        ctl_safe_output(u);
        return CTL_BAD_INPUT; /* the workspace is left untouched */
    }
    ctl_unconstrained(p, 0, CTL_NZ, z_unc);

    /* Warm start: the previous active set shifted by one move (the plan moves on by one
     * sample), the last move keeping its own. */
    for (i = 0; i < CTL_NZ; ++i) {
        warm[i] = 0;
        if (ws->warm_start) {
            warm[i] = (i + CTL_NU < CTL_NZ) ? ws->active[i + CTL_NU] : ws->active[i];
        }
        ws->active[i] = 0;
    }
    for (i = 0; i < CTL_NZ; ++i) {
        if (warm[i] != 0) {
            ws->active[i] = warm[i];
            ws->list[k] = i;
            if (ctl_chol_append(ws, k, i) == 0) {
                ++k;
            } else {
                ws->active[i] = 0;
            }
        }
    }
    /* Drop warm-start bounds until the multipliers are dual feasible (terminates: k falls). */
    while (k > 0) {
        int worst = -1;
        mpcgen_real most = CTL_ZERO;
        ctl_primal_from_active(ws, k, z_unc);
        for (j = 0; j < k; ++j) {
            mpcgen_real s_nu = ws->active[ws->list[j]] > 0 ? ws->nu[j] : -ws->nu[j];
            if (s_nu < most) {
                most = s_nu;
                worst = j;
            }
        }
        if (worst < 0) {
            break;
        }
        ws->active[ws->list[worst]] = 0;
        ctl_chol_remove(ws, k, worst);
        --k;
    }
    if (k == 0) {
        for (i = 0; i < CTL_NZ; ++i) {
            ws->z[i] = z_unc[i];
        }
    }

    /* Dual active-set iterations. */
    for (;;) {
        int q = -1, sq = 0;
        mpcgen_real worst = CTL_ZERO, bq = CTL_ZERO, t_acc = CTL_ZERO;
        for (i = 0; i < CTL_NZ; ++i) {
            if (ws->active[i] == 0) {
                mpcgen_real hi = ws->z[i] - ctl_ub(i);
                mpcgen_real lo = ctl_lb(i) - ws->z[i];
                mpcgen_real tol = CTL_TOL * (CTL_ONE + CTL_FABS(hi > lo ? ctl_ub(i) : ctl_lb(i)));
                if (hi > tol && hi - tol > worst) {
                    worst = hi - tol; q = i; sq = 1; bq = ctl_ub(i);
                } else if (lo > tol && lo - tol > worst) {
                    worst = lo - tol; q = i; sq = -1; bq = ctl_lb(i);
                }
            }
        }
        if (q < 0) {
            break; /* primal feasible and dual feasible: optimal */
        }
        /* Raise the multiplier of bound q until it is met; a bound whose multiplier would
         * change sign first leaves the active set (a partial step). */
        for (;;) {
            mpcgen_real sigma, t_full, t_dual = CTL_ZERO;
            int block = -1;
            if (iter >= ws->max_iter || k >= CTL_NZ) {
                capped = 1;
                break;
            }
            ++iter;
            for (j = 0; j < k; ++j) {
                ws->tmp[j] = ctl_M[ws->list[j]][q];
            }
            ctl_chol_solve(ws, k, ws->tmp, ws->dvec); /* d = M[A,A]^-1 M[A,q] */
            for (i = 0; i < CTL_NZ; ++i) {           /* primal direction per unit multiplier */
                mpcgen_real acc = ctl_M[i][q];
                for (j = 0; j < k; ++j) {
                    acc -= ctl_M[i][ws->list[j]] * ws->dvec[j];
                }
                ws->zdir[i] = acc;
            }
            sigma = ws->zdir[q];
            if (!(sigma > CTL_PIVOT_TOL * ctl_M[q][q])) {
                capped = 1; /* q is numerically dependent on the active bounds */
                break;
            }
            t_full = (sq > 0 ? ws->z[q] - bq : bq - ws->z[q]) / sigma;
            for (j = 0; j < k; ++j) {
                int sj = ws->active[ws->list[j]];
                mpcgen_real rate = (sj * sq > 0) ? ws->dvec[j] : -ws->dvec[j];
                if (rate > CTL_ZERO) {
                    mpcgen_real s_nu = sj > 0 ? ws->nu[j] : -ws->nu[j];
                    mpcgen_real t = (s_nu > CTL_ZERO ? s_nu : CTL_ZERO) / rate;
                    if (block < 0 || t < t_dual) {
                        t_dual = t;
                        block = j;
                    }
                }
            }
            if (block < 0 || t_full <= t_dual) {
                mpcgen_real step = sq > 0 ? t_full : -t_full;
                for (i = 0; i < CTL_NZ; ++i) {
                    ws->z[i] -= step * ws->zdir[i];
                }
                for (j = 0; j < k; ++j) {
                    ws->nu[j] -= step * ws->dvec[j];
                }
                ws->list[k] = q;
                if (ctl_chol_append(ws, k, q) != 0) {
                    capped = 1;
                    break;
                }
                ws->active[q] = (signed char)sq;
                ws->nu[k] = sq > 0 ? t_acc + t_full : -(t_acc + t_full);
                ws->z[q] = bq;
                ++k;
                break;
            } else {
                mpcgen_real step = sq > 0 ? t_dual : -t_dual;
                for (i = 0; i < CTL_NZ; ++i) {
                    ws->z[i] -= step * ws->zdir[i];
                }
                for (j = 0; j < k; ++j) {
                    ws->nu[j] -= step * ws->dvec[j];
                }
                t_acc += t_dual;
                ws->active[ws->list[block]] = 0;
                ctl_chol_remove(ws, k, block);
                --k;
            }
        }
        if (capped) {
            break;
        }
    }

    /* Final point recomputed from the active set for accuracy, then kept within bounds
     * (a no-op at the optimum; makes a capped result feasible). */
    if (k > 0) {
        ctl_primal_from_active(ws, k, z_unc);
    } else if (capped) {
        for (i = 0; i < CTL_NZ; ++i) {
            ws->z[i] = z_unc[i];
        }
    }
    for (i = 0; i < CTL_NZ; ++i) {
        if (ws->z[i] > ctl_ub(i)) {
            ws->z[i] = ctl_ub(i);
        } else if (ws->z[i] < ctl_lb(i)) {
            ws->z[i] = ctl_lb(i);
        }
    }
    ws->iterations = iter;
    for (i = 0; i < CTL_NU; ++i) {
        u[i] = ws->z[i];
    }
    if (!ctl_finite_moves(u)) {
        ctl_init(ws);
        ctl_safe_output(u);
        return CTL_NUMERICAL_ERROR;
    }
    if (capped) {
        status = CTL_MAX_ITER_REACHED;
    } else if (k > 0) {
        status = CTL_SOLVED_ACTIVE;
    }
    return status;
}

/* The law of the config: "explicit" clips the unconstrained plan (the paper's law), "qp"
 * solves the box-constrained problem. Both leave the plan in ws->z. */
int ctl_solve(ctl_workspace *ws, const mpcgen_real *x, const mpcgen_real *w,
              const mpcgen_real *ud, mpcgen_real *u)
{
#if CTL_LAW_QP
    return ctl_qp(ws, x, w, ud, u);
#else
    mpcgen_real p[CTL_NP];
    int i, clipped = 0;
    if (ctl_gather(x, w, ud, p) != 0) {
        ctl_safe_output(u);
        return CTL_BAD_INPUT;
    }
    ctl_unconstrained(p, 0, CTL_NZ, ws->z);
    for (i = 0; i < CTL_NZ; ++i) {
        if (ws->z[i] > ctl_ub(i)) {
            ws->z[i] = ctl_ub(i);
            clipped |= i < CTL_NU;
        } else if (ws->z[i] < ctl_lb(i)) {
            ws->z[i] = ctl_lb(i);
            clipped |= i < CTL_NU;
        }
    }
    for (i = 0; i < CTL_NU; ++i) {
        u[i] = ws->z[i];
    }
    if (!ctl_finite_moves(u)) {
        ctl_safe_output(u);
        return CTL_NUMERICAL_ERROR;
    }
    ws->iterations = 0;
    return clipped ? CTL_SOLVED_ACTIVE : CTL_SOLVED;
#endif
}
