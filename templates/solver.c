/*
 * mpcgen block solver, shared by every controller of one config (see solver.h): the
 * loop over a controller's independent blocks (cfg_blocks_solve), the box-constrained QP of
 * one block (cfg_block_qp) and, for controllers on the size route, the unconstrained optimum
 * from the Toeplitz gradient data (cfg_block_unconstrained; the speed route's gain products
 * are generated per controller). Compile-time switches CFG_SIZE_ROUTE / CFG_SPEED_ROUTE (set
 * from the config's routes) leave out the code no controller of the config uses.
 *
 * Compiled after its configuration and templates/solver.h: the generated CONFIG_solver.c is
 * this file verbatim after #include "CONFIG_solver.h", whose #defines give its cfg_ names the
 * config's prefix (cfg_block_qp is CONFIG_block_qp). On its own: cc -c -include
 * tests/c/solver_config.h templates/solver.c (tests/test_solver_template.py).
 * Plain C99: no malloc, no recursion, no variable-length arrays; loops are bounded by the
 * block's sizes (constant data) and by the iteration cap.
 *
 * QP algorithm: a dual active-set method (Goldfarb-Idnani) specialised to bounds. With an
 * active set A (indices with signs s_i = +1 at the upper bound, -1 at the lower bound) the
 * primal point is z = zunc - M[:,A] nu, where nu solves M[A,A] nu = zunc[A] - b[A], and it is
 * optimal when every s_i nu_i >= 0 (dual feasible) and lb <= z <= ub (primal feasible). The
 * method keeps dual feasibility and adds the most violated bound each iteration, with
 * partial steps that drop a bound whose multiplier would change sign. M[A,A] is kept as a
 * Cholesky factor extended by one row per added bound. It starts from the unconstrained
 * optimum or from the previous call's active set (shifted by one move), and stops at the
 * optimum (every bound met to TOL (1 + |bound|): the widened bounds lbt, ubt) or at the cap.
 * The bounds are read from the caller's workspace (cfg_scratch.bounds), so that they can
 * change at run time; the block's own bounds are their defaults.
 */
#include <math.h>

#define CFG_TRI(k) (((k) * ((k) + 1)) / 2) /* start of row k of a packed lower triangle */

/* Whether block b stores M packed: decided at compile time unless the config mixes routes
 * (CFG_SIZE_ROUTE: some controller has optimize = "size"; CFG_SPEED_ROUTE: some "speed"). */
#if CFG_SIZE_ROUTE && CFG_SPEED_ROUTE
#define CFG_PACKED(b) ((b)->packed)
#else
#define CFG_PACKED(b) CFG_SIZE_ROUTE
#endif

/* Entry (i, j) of the symmetric M: full and row-major (speed route) or its lower triangle
 * packed by rows (size route). */
static mpcgen_real cfg_m(const cfg_block *b, int i, int j)
{
    if (!CFG_PACKED(b)) {
        return b->M[i * b->nz + j];
    }
    return i >= j ? b->M[CFG_TRI(i) + j] : b->M[CFG_TRI(j) + i];
}

/* out += alpha M[:, c] of a packed M: row c of the triangle (entries i <= c), then down
 * column c (M is symmetric). */
static void cfg_col_axpy(const cfg_block *b, int c, mpcgen_real alpha, mpcgen_real *out)
{
    const mpcgen_real *row = b->M + CFG_TRI(c);
    int i, off;
    for (i = 0; i <= c; ++i) {
        out[i] += alpha * row[i];
    }
    for (off = CFG_TRI(c + 1) + c, i = c + 1; i < b->nz; ++i) {
        out[i] += alpha * b->M[off];
        off += i + 1; /* CFG_TRI(i + 1) + c */
    }
}

#if CFG_SIZE_ROUTE /* the speed route computes it in the controllers' code */
/* The gradient of the block's cost at zero moves, f = F1 x + T w + R2 ud + F4 (+ Dt, WN
 * terms: see cfg_block), into f[nz]. */
static void cfg_gradient(const cfg_block *b, const mpcgen_real *p, int nx_all, int ny_all,
                         mpcgen_real *f)
{
    const int nu = b->nu, nx = b->nx, ny = b->ny, n = b->nz;
    const mpcgen_real *x = p, *w = p + nx_all, *ud = p + nx_all + b->N * ny_all;
    const mpcgen_real *F1 = b->grad, *T = F1 + n * nx, *R2 = T + b->N * nu * ny;
    const mpcgen_real *F4 = b->has_f4 ? R2 + nu * nu : 0;
    const mpcgen_real *Dt = b->has_d ? R2 + nu * nu + (F4 ? n : 0) : 0;
    const mpcgen_real *WN = b->has_wn ? R2 + nu * nu + (F4 ? n : 0) + (Dt ? nu * ny : 0) : 0;
    const mpcgen_real *wN = w + (b->N - 1) * ny_all;
    const int *umap = b->map, *xmap = umap + nu, *ymap = xmap + nx;
    int m, a, c, i, j;
    for (m = 0; m < b->N; ++m) {
        for (a = 0; a < nu; ++a) {
            const int r = m * nu + a;
            mpcgen_real acc = F4 ? F4[r] : CFG_ZERO;
            for (j = 0; j < nx; ++j) {
                acc += F1[r * nx + j] * x[xmap[j]];
            }
            for (j = 0; j < nu; ++j) {
                acc += R2[a * nu + j] * ud[umap[j]];
            }
            /* move m reaches the outputs of steps i >= m through T[i - m] */
            if (nu == 1 && ny == 1) { /* one input, one output: a strided dot product */
                const mpcgen_real *wc = w + ymap[0];
                for (i = m; i < b->N; ++i) {
                    acc += T[i - m] * wc[i * ny_all];
                }
            } else {
                for (i = m; i < b->N; ++i) {
                    const mpcgen_real *Td = T + ((i - m) * nu + a) * ny;
                    const mpcgen_real *wi = w + i * ny_all;
                    for (c = 0; c < ny; ++c) {
                        acc += Td[c] * wi[ymap[c]];
                    }
                }
            }
            if (Dt && m > 0) { /* the output of step m holds move m (feedthrough) */
                const mpcgen_real *wi = w + (m - 1) * ny_all;
                for (c = 0; c < ny; ++c) {
                    acc += Dt[a * ny + c] * wi[ymap[c]];
                }
            }
            if (WN) { /* the last reference: terminal cost, the held move's feedthrough */
                for (c = 0; c < ny; ++c) {
                    acc += WN[r * ny + c] * wN[ymap[c]];
                }
            }
            f[r] = acc;
        }
    }
}

void cfg_block_unconstrained(const cfg_block *b, const mpcgen_real *p, int nx_all, int ny_all,
                             const cfg_scratch *s)
{
    const int n = b->nz;
    const mpcgen_real *f = s->tmp;
    int i, j;
    cfg_gradient(b, p, nx_all, ny_all, s->tmp);
    for (i = 0; i < n; ++i) { /* zunc = -M f over the packed triangle: each entry once */
        const mpcgen_real *Mi = b->M + CFG_TRI(i);
        mpcgen_real acc = CFG_ZERO;
        for (j = 0; j < i; ++j) {
            acc -= Mi[j] * f[j];
            s->zunc[j] -= Mi[j] * f[i];
        }
        s->zunc[i] = acc - Mi[i] * f[i];
    }
}

#endif /* CFG_SIZE_ROUTE */

/* z = src clipped to the block's bounds (bounds: its [4 nu] run-time bounds, see
 * cfg_scratch); -1 (z unfinished) when an entry of src is NaN or Inf, checked before the
 * clip would hide it. z may be src. */
static int cfg_clip_plan(const cfg_block *b, const mpcgen_real *bounds, const mpcgen_real *src,
                         mpcgen_real *z)
{
    int i, a;
    for (i = 0, a = 0; i < b->nz; ++i) { /* a: the input of move entry i */
        const mpcgen_real lo = bounds[a], hi = bounds[b->nu + a], v = src[i];
        if (!(v - v == CFG_ZERO)) {
            return -1;
        }
        z[i] = v < lo ? lo : (v > hi ? hi : v);
        if (++a == b->nu) {
            a = 0;
        }
    }
    return 0;
}

static mpcgen_real cfg_bound(const cfg_block *b, const mpcgen_real *bounds, int i, int sign)
{
    return bounds[i % b->nu + (sign > 0 ? b->nu : 0)]; /* ub or lb */
}

/* Append index q as row k of the factor: solves L y = M[A,q], sets the diagonal. 0 on success. */
static int cfg_chol_append(const cfg_block *b, const cfg_scratch *s, int k, int q)
{
    mpcgen_real *row = s->L + CFG_TRI(k);
    const mpcgen_real mqq = cfg_m(b, q, q);
    mpcgen_real diag = mqq;
    int j, l;
    for (j = 0; j < k; ++j) {
        const mpcgen_real *rj = s->L + CFG_TRI(j);
        mpcgen_real acc = cfg_m(b, s->list[j], q);
        for (l = 0; l < j; ++l) {
            acc -= rj[l] * row[l];
        }
        row[j] = acc / rj[j];
        diag -= row[j] * row[j];
    }
    /* M is positive definite, so the Schur complement is positive; a tiny one means the
     * bound is numerically dependent on the active ones and is not added. */
    if (!(diag > CFG_PIVOT_TOL * mqq)) {
        return -1;
    }
    row[k] = CFG_SQRT(diag);
    return 0;
}

/* Remove list position r (of k entries): earlier rows are unchanged, later rows rebuilt. */
static void cfg_chol_remove(const cfg_block *b, const cfg_scratch *s, int k, int r)
{
    int i, j, l;
    for (i = r; i < k - 1; ++i) {
        mpcgen_real *ri = s->L + CFG_TRI(i);
        /* shift the list down as the rows are rebuilt (row i needs entries 0..i only) */
        s->list[i] = s->list[i + 1];
        s->mult[i] = s->mult[i + 1];
        for (j = 0; j <= i; ++j) {
            const mpcgen_real *rj = s->L + CFG_TRI(j);
            mpcgen_real acc = cfg_m(b, s->list[i], s->list[j]);
            for (l = 0; l < j; ++l) {
                acc -= ri[l] * rj[l];
            }
            if (j < i) {
                ri[j] = acc / rj[j];
            } else {
                /* stays positive: a principal submatrix of a positive definite matrix */
                ri[i] = CFG_SQRT(acc > CFG_ZERO ? acc : CFG_PIVOT_TOL * cfg_m(b, s->list[i], s->list[i]));
            }
        }
    }
}

/* Solve L L' out = rhs for the first k rows. */
static void cfg_chol_solve(const cfg_scratch *s, int k, const mpcgen_real *rhs, mpcgen_real *out)
{
    int i, j;
    for (i = 0; i < k; ++i) {
        const mpcgen_real *ri = s->L + CFG_TRI(i);
        mpcgen_real acc = rhs[i];
        for (j = 0; j < i; ++j) {
            acc -= ri[j] * out[j];
        }
        out[i] = acc / ri[i];
    }
    for (i = k - 1; i >= 0; --i) {
        mpcgen_real acc = out[i];
        for (j = i + 1; j < k; ++j) {
            acc -= s->L[CFG_TRI(j) + i] * out[j];
        }
        out[i] = acc / s->L[CFG_TRI(i) + i];
    }
}

/* Multipliers of the active set: M[A,A] mult = zunc[A] - b[A]. */
static void cfg_multipliers(const cfg_block *b, const cfg_scratch *s, int k, const signed char *active)
{
    int j;
    for (j = 0; j < k; ++j) {
        const int q = s->list[j];
        s->tmp[j] = s->zunc[q] - cfg_bound(b, s->bounds, q, active[q]);
    }
    cfg_chol_solve(s, k, s->tmp, s->mult);
}

/* The primal point of the multipliers, z = zunc - M[:,A] mult, active entries exactly at
 * their bounds. */
static void cfg_primal(const cfg_block *b, const cfg_scratch *s, int k, const signed char *active,
                       mpcgen_real *z)
{
    const int n = b->nz;
    int i, j;
    if (!CFG_PACKED(b)) { /* row by row: the active columns of the free rows (the active
                           * rows are set to their bounds below) */
        for (i = 0; i < n; ++i) {
            const mpcgen_real *Mi = b->M + i * n;
            mpcgen_real acc = s->zunc[i];
            if (active[i] != 0) {
                continue;
            }
            for (j = 0; j < k; ++j) {
                acc -= Mi[s->list[j]] * s->mult[j];
            }
            z[i] = acc;
        }
    } else { /* column by column */
        for (i = 0; i < n; ++i) {
            z[i] = s->zunc[i];
        }
        for (j = 0; j < k; ++j) {
            cfg_col_axpy(b, s->list[j], -s->mult[j], z);
        }
    }
    for (j = 0; j < k; ++j) {
        const int q = s->list[j];
        z[q] = cfg_bound(b, s->bounds, q, active[q]);
    }
}

int cfg_block_qp(const cfg_block *b, signed char *active, mpcgen_real *z, int max_iter, int warm,
                 int *iters, const cfg_scratch *s)
{
    const int n = b->nz, nu = b->nu;
    int i, j, m, k = 0, iter = 0, capped = 0, fresh = 0; /* fresh: z was just rebuilt from A */

    /* Warm start: the previous active set shifted by one move (the plan moves on by one
     * sample), the last move keeping its own. Shifting forward in place is safe. */
    for (i = 0; i < n; ++i) { /* one loop: a plain copy loop would become a libc call */
        const signed char a = warm ? ((i + nu < n) ? active[i + nu] : active[i]) : 0;
        active[i] = a;
        if (a != 0) {
            s->list[k] = i;
            if (cfg_chol_append(b, s, k, i) == 0) {
                ++k;
            } else {
                active[i] = 0;
            }
        }
    }
    /* Drop warm-start bounds until the multipliers are dual feasible (k falls each time). */
    while (k > 0) {
        int worst = -1;
        mpcgen_real most = CFG_ZERO;
        cfg_multipliers(b, s, k, active);
        for (j = 0; j < k; ++j) {
            const mpcgen_real s_nu = active[s->list[j]] > 0 ? s->mult[j] : -s->mult[j];
            if (!(s_nu >= most)) { /* negative, or NaN: dropped (a NaN ends as an error) */
                most = s_nu;
                worst = j;
            }
        }
        if (worst < 0) {
            cfg_primal(b, s, k, active, z);
            fresh = 1;
            break;
        }
        active[s->list[worst]] = 0;
        cfg_chol_remove(b, s, k, worst);
        --k;
    }
    if (k == 0) {
        for (i = 0; i < n; ++i) {
            z[i] = s->zunc[i];
        }
    }

    for (;;) {
        int q = -1, sq = 0;
        mpcgen_real worst = CFG_ZERO, bq = CFG_ZERO, t_acc = CFG_ZERO;
        /* the most violated inactive bound, beyond the bounds widened by the tolerance */
#if CFG_SPEED_ROUTE
        if (nu == 1) { /* one input per block (decoupled axes): bounds hoisted, no input
                        * counter (the general loop below costs ~7 % more QP instructions) */
            const mpcgen_real lbt = s->bounds[2], ubt = s->bounds[3];
            for (i = 0; i < n; ++i) {
                const mpcgen_real hi = z[i] - ubt, lo = lbt - z[i];
                if (hi > worst && active[i] == 0) {
                    worst = hi; q = i; sq = 1;
                } else if (lo > worst && active[i] == 0) {
                    worst = lo; q = i; sq = -1;
                }
            }
        } else
#endif
        {
            const mpcgen_real *const lbt = s->bounds + 2 * nu, *const ubt = s->bounds + 3 * nu;
            for (m = 0, i = 0; m < b->N; ++m) {
                int a;
                for (a = 0; a < nu; ++a, ++i) {
                    if (active[i] == 0) {
                        const mpcgen_real hi = z[i] - ubt[a];
                        const mpcgen_real lo = lbt[a] - z[i];
                        if (hi > worst) {
                            worst = hi; q = i; sq = 1;
                        } else if (lo > worst) {
                            worst = lo; q = i; sq = -1;
                        }
                    }
                }
            }
        }
        bq = q >= 0 ? cfg_bound(b, s->bounds, q, sq) : CFG_ZERO;
        if (q < 0) {
            break; /* primal and dual feasible: optimal */
        }
        /* Raise the multiplier of bound q until it is met; a bound whose multiplier would
         * change sign first leaves the active set (a partial step). */
        for (;;) {
            const mpcgen_real mqq = cfg_m(b, q, q);
            mpcgen_real sigma, t_full, t_dual = CFG_ZERO, step;
            int block = -1;
            if (iter >= max_iter || k >= n) {
                capped = 1;
                break;
            }
            ++iter;
            fresh = 0;
            for (j = 0; j < k; ++j) {
                s->tmp[j] = cfg_m(b, s->list[j], q);
            }
            cfg_chol_solve(s, k, s->tmp, s->dvec); /* d = M[A,A]^-1 M[A,q] */
            if (!CFG_PACKED(b)) { /* primal direction per unit multiplier, row by row; zero
                                   * on the active rows (exactly: they stay at their bounds) */
                for (i = 0; i < n; ++i) {
                    const mpcgen_real *Mi = b->M + i * n;
                    mpcgen_real acc = Mi[q];
                    if (active[i] != 0) {
                        s->zdir[i] = CFG_ZERO;
                        continue;
                    }
                    for (j = 0; j < k; ++j) {
                        acc -= Mi[s->list[j]] * s->dvec[j];
                    }
                    s->zdir[i] = acc;
                }
            } else { /* column by column */
                for (i = 0; i < n; ++i) {
                    s->zdir[i] = CFG_ZERO;
                }
                cfg_col_axpy(b, q, CFG_ONE, s->zdir);
                for (j = 0; j < k; ++j) {
                    cfg_col_axpy(b, s->list[j], -s->dvec[j], s->zdir);
                }
            }
            sigma = s->zdir[q];
            if (!(sigma > CFG_PIVOT_TOL * mqq)) {
                capped = 1; /* q is numerically dependent on the active bounds */
                break;
            }
            t_full = (sq > 0 ? z[q] - bq : bq - z[q]) / sigma;
            for (j = 0; j < k; ++j) {
                const int sj = active[s->list[j]];
                const mpcgen_real rate = (sj * sq > 0) ? s->dvec[j] : -s->dvec[j];
                if (rate > CFG_ZERO) {
                    const mpcgen_real s_nu = sj > 0 ? s->mult[j] : -s->mult[j];
                    const mpcgen_real t = (s_nu > CFG_ZERO ? s_nu : CFG_ZERO) / rate;
                    if (block < 0 || t < t_dual) {
                        t_dual = t;
                        block = j;
                    }
                }
            }
            if (block >= 0 && t_dual < t_full) { /* partial step: bound `block` leaves */
                step = sq > 0 ? t_dual : -t_dual;
                for (i = 0; i < n; ++i) {
                    z[i] -= step * s->zdir[i];
                }
                for (j = 0; j < k; ++j) {
                    s->mult[j] -= step * s->dvec[j];
                }
                t_acc += t_dual;
                active[s->list[block]] = 0;
                cfg_chol_remove(b, s, k, block);
                --k;
                continue;
            }
            step = sq > 0 ? t_full : -t_full; /* full step: bound q joins */
            for (i = 0; i < n; ++i) {
                z[i] -= step * s->zdir[i];
            }
            for (j = 0; j < k; ++j) {
                s->mult[j] -= step * s->dvec[j];
            }
            s->list[k] = q;
            if (cfg_chol_append(b, s, k, q) != 0) {
                capped = 1;
                break;
            }
            active[q] = (signed char)sq;
            s->mult[k] = sq > 0 ? t_acc + t_full : -(t_acc + t_full);
            z[q] = bq;
            ++k;
            break;
        }
        if (capped) {
            break;
        }
    }

    /* Final point recomputed from the active set for accuracy, then kept within bounds
     * (a no-op at the optimum; makes a capped result feasible). */
    if (k > 0 && !fresh) {
        cfg_multipliers(b, s, k, active);
        cfg_primal(b, s, k, active, z);
    } else if (k == 0 && capped) {
        for (i = 0; i < n; ++i) {
            z[i] = s->zunc[i];
        }
    }
    *iters = iter;
    if (cfg_clip_plan(b, s->bounds, z, z) != 0) {
        return CFG_NUMERICAL_ERROR; /* NaN or Inf: a breakdown, never reported as solved */
    }
    if (capped) {
        return CFG_MAX_ITER_REACHED;
    }
    return k > 0 ? CFG_SOLVED_ACTIVE : CFG_SOLVED;
}

int cfg_blocks_solve(const cfg_controller *c, const mpcgen_real *p, int qp, signed char *active,
                     mpcgen_real *zb, mpcgen_real *z, int max_iter, int warm, int *iterations,
                     const cfg_scratch *s)
{
    int bi, m, a, status = CFG_SOLVED, total = 0;
    const mpcgen_real *bounds = s->bounds;
    for (bi = 0; bi < c->nblocks; ++bi) {
        const cfg_block *b = &c->blocks[bi];
        signed char *act = active + c->offset[bi];
        mpcgen_real *zbb = zb + c->offset[bi];
        int st = CFG_SOLVED, it = 0;
        cfg_scratch sb = *s;
        sb.zunc = s->zunc + c->offset[bi];
        sb.bounds = bounds; /* 4 nu per block, in block order */
        bounds += 4 * b->nu;
#if CFG_SIZE_ROUTE
        if (CFG_PACKED(b)) {
            cfg_block_unconstrained(b, p, c->nx, c->ny, &sb);
        }
#else
        (void)p; /* the speed route's plans are given */
#endif
        if (qp) {
            st = cfg_block_qp(b, act, zbb, max_iter - total, warm, &it, &sb);
        } else if (cfg_clip_plan(b, sb.bounds, sb.zunc, zbb) != 0) {
            st = CFG_NUMERICAL_ERROR;
        }
        total += it;
        if (st == CFG_NUMERICAL_ERROR) {
            return st;
        }
        if (st > status) {
            status = st;
        }
        if (b->nu == 1) { /* the block's moves into the controller's plan: a strided copy,
                           * two moves per pass (a third fewer instructions than one) */
            mpcgen_real *zc = z + b->map[0];
            const int nmove = b->N, stride = c->nu;
            for (m = 0; m + 1 < nmove; m += 2) {
                zc[m * stride] = zbb[m];
                zc[(m + 1) * stride] = zbb[m + 1];
            }
            if (m < nmove) {
                zc[m * stride] = zbb[m];
            }
        } else {
            for (m = 0; m < b->N; ++m) {
                for (a = 0; a < b->nu; ++a) {
                    z[m * c->nu + b->map[a]] = zbb[m * b->nu + a];
                }
            }
        }
    }
    *iterations = total;
    return status;
}
