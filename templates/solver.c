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
 * Cholesky factor extended by one row per added bound, and kept in the caller's workspace
 * from one call to the next. It starts from the unconstrained optimum or from the previous
 * call's active set, as it is or shifted by one move (whichever would have been the better
 * guess the call before); when that is the set the kept factor belongs to, nothing is
 * refactored. It stops at the optimum (every bound met to TOL (1 + |bound|): the widened
 * bounds lbt, ubt) or at the cap.
 *
 * The steps of one block's solve (cfg_block_qp): cfg_warm_start, then per iteration
 * cfg_most_violated, cfg_step_direction and cfg_dual_step (cfg_take_step moves along it).
 * The bounds are read from the caller's workspace (cfg_scratch.bounds: lb, ub, lbt, ubt as
 * cfg_set_bounds computes them from the controller's input bounds), so that they can change
 * at run time.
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
#if CFG_GRAD_SCALAR /* every block: one input, one output, no Dt, no WN (fewer bytes) */
    const mpcgen_real *wc = w + ymap[0];
    (void)ny; (void)Dt; (void)WN; (void)wN; (void)a; (void)c;
    for (m = 0; m < b->N; ++m) { /* the loop below for nu = ny = 1, term for term */
        mpcgen_real acc = F4 ? F4[m] : CFG_ZERO;
        for (j = 0; j < nx; ++j) {
            acc += F1[m * nx + j] * x[xmap[j]];
        }
        acc += R2[0] * ud[umap[0]];
        for (i = m; i < b->N; ++i) {
            acc += T[i - m] * wc[i * ny_all];
        }
        f[m] = acc;
    }
#else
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
#endif
}

/* The gradient of a block with its model (has_model: one input, one output): the outputs'
 * free response y_i = C A^(i+1) x, then f_m = F4[m] + R2 ud + sum_{i >= m} T[i-m] (w_i - y_i),
 * the sums of F1 x + T w with F1 = -sum_{i >= m} T[i-m] C A^(i+1), without storing F1. st:
 * [2 nx] scratch for the state. */
static void cfg_gradient_model(const cfg_block *b, const mpcgen_real *p, int nx_all, int ny_all,
                               mpcgen_real *f, mpcgen_real *st)
{
    const int nx = b->nx, N = b->N;
    const mpcgen_real *A = b->grad, *C = A + nx * nx, *T = C + nx, *R2 = T + N;
    const mpcgen_real *F4 = b->has_f4 ? R2 + 1 : 0;
    const mpcgen_real *x = p, *w = p + nx_all;
    const int *xmap = b->map + 1, *ymap = xmap + nx;
    const mpcgen_real r = R2[0] * p[nx_all + N * ny_all + b->map[0]];
    mpcgen_real *s0 = st, *s1 = st + nx;
    int i, j, l, m;
    for (j = 0; j < nx; ++j) {
        s0[j] = x[xmap[j]];
    }
    for (i = 0; i < N; ++i) { /* f[i] = w_i - y_i */
        mpcgen_real y = CFG_ZERO, *t = s0;
        for (j = 0; j < nx; ++j) {
            const mpcgen_real *Aj = A + j * nx;
            mpcgen_real acc = CFG_ZERO;
            for (l = 0; l < nx; ++l) {
                acc += Aj[l] * s0[l];
            }
            s1[j] = acc;
            y += C[j] * acc;
        }
        f[i] = w[i * ny_all + ymap[0]] - y;
        s0 = s1;
        s1 = t;
    }
    for (m = 0; m < N; ++m) { /* in place: f[m] is the last to need w_m - y_m */
        mpcgen_real acc = (F4 ? F4[m] : CFG_ZERO) + r;
        for (i = m; i < N; ++i) {
            acc += T[i - m] * f[i];
        }
        f[m] = acc;
    }
}

void cfg_block_unconstrained(const cfg_block *b, const mpcgen_real *p, int nx_all, int ny_all,
                             const cfg_scratch *s)
{
    const int n = b->nz;
    const mpcgen_real *f = s->tmp;
    int i, j;
    if (b->has_model) {
        cfg_gradient_model(b, p, nx_all, ny_all, s->tmp, s->zunc); /* zunc: free until below */
    } else {
        cfg_gradient(b, p, nx_all, ny_all, s->tmp);
    }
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

/* src clipped to the block's bounds (bounds: its [4 nu] run-time bounds, see cfg_scratch)
 * into the block's plan zb and into the controller's plan z (move m of block input a at
 * z[m * stride + map[a]]); -1 (unfinished) when an entry of src is NaN or Inf, checked
 * before the clip would hide it. zb may be src. */
static int cfg_clip_plan(const cfg_block *b, const mpcgen_real *bounds, const mpcgen_real *src,
                         mpcgen_real *zb, mpcgen_real *z, int stride)
{
    int m, a, i;
#if CFG_SPEED_ROUTE
    if (b->nu == 1) { /* one input: bounds hoisted, a strided store */
        const mpcgen_real lo = bounds[0], hi = bounds[1];
        mpcgen_real *zc = z + b->map[0];
        for (m = 0; m < b->N; ++m) {
            const mpcgen_real v = src[m];
            const mpcgen_real c = v < lo ? lo : (v > hi ? hi : v);
            if (!(v - v == CFG_ZERO)) {
                return -1;
            }
            zb[m] = c;
            zc[m * stride] = c;
        }
        return 0;
    }
#endif
    for (m = 0, i = 0; m < b->N; ++m) {
        for (a = 0; a < b->nu; ++a, ++i) {
            const mpcgen_real lo = bounds[a], hi = bounds[b->nu + a], v = src[i];
            const mpcgen_real c = v < lo ? lo : (v > hi ? hi : v);
            if (!(v - v == CFG_ZERO)) {
                return -1;
            }
            zb[i] = c;
            z[m * stride + b->map[a]] = c;
        }
    }
    return 0;
}

static mpcgen_real cfg_bound(const cfg_block *b, const mpcgen_real *bounds, int i, int sign)
{
    const int a = b->nu == 1 ? 0 : i % b->nu; /* (one input: no division) */
    return bounds[a + (sign > 0 ? b->nu : 0)]; /* ub or lb */
}

/* Forward solve L y = M[A,q] over the k rows of the factor, y into row k (where q's row goes
 * when it joins); returns the Schur complement M[q,q] - y'y (M[q,q] - M[q,A] M[A,A]^-1 M[A,q],
 * the curvature of the dual along q). */
static mpcgen_real cfg_forward(const cfg_block *b, const cfg_scratch *s, int k, int q)
{
    mpcgen_real *y = s->L + CFG_TRI(k);
    mpcgen_real diag = cfg_m(b, q, q);
    const mpcgen_real *rj = s->L; /* row j of the factor */
    const mpcgen_real *Mq = b->M + q * b->nz; /* row q of a full M */
    int j, l;
    for (j = 0; j < k; rj += ++j) {
        mpcgen_real acc = CFG_PACKED(b) ? cfg_m(b, s->list[j], q) : Mq[s->list[j]];
        for (l = 0; l < j; ++l) {
            acc -= rj[l] * y[l];
        }
        y[j] = acc / rj[j];
        diag -= y[j] * y[j];
    }
    return diag;
}

/* Add q as row k of the factor (after cfg_forward(b, s, k, q) gave diag). M is positive
 * definite, so the Schur complement is positive; a tiny one means the bound is numerically
 * dependent on the active ones and is not added (-1). */
static int cfg_append(const cfg_block *b, const cfg_scratch *s, int k, int q, mpcgen_real diag)
{
    if (!(diag > CFG_PIVOT_TOL * cfg_m(b, q, q))) {
        return -1;
    }
    s->list[k] = q;
    s->L[CFG_TRI(k) + k] = CFG_SQRT(diag);
    return 0;
}

/* Remove list position r (of k entries). Rows before r are unchanged; the later rows move up
 * by one without their column r, x (into tmp), and their trailing triangle T becomes the
 * factor of T T' + x x' (a rank-one update, stable: the diagonal only grows). */
static void cfg_chol_remove(const cfg_scratch *s, int k, int r)
{
    mpcgen_real *x = s->tmp;
    int i, j, c;
    mpcgen_real *ri = s->L + CFG_TRI(r); /* row i; before old: the copy runs forward safely */
    for (i = r; i < k - 1; ri += ++i) {
        const mpcgen_real *old = ri + i + 1; /* row i + 1 */
        s->list[i] = s->list[i + 1];
        s->mult[i] = s->mult[i + 1];
        x[i] = old[r];
        for (c = 0; c <= i; ++c) {
            ri[c] = old[c + (c >= r)];
        }
    }
    for (j = r; j < k - 1; ++j) {
        mpcgen_real *rj = s->L + CFG_TRI(j);
        const mpcgen_real d = rj[j], rr = CFG_SQRT(d * d + x[j] * x[j]);
        const mpcgen_real cs = rr / d, sn = x[j] / d;
        rj[j] = rr;
        for (i = j + 1; i < k - 1; ++i) {
            mpcgen_real *lij = s->L + CFG_TRI(i) + j;
            *lij = (*lij + sn * x[i]) / cs;
            x[i] = cs * x[i] - sn * *lij;
        }
    }
}

/* Solve L' x = y for the first k rows in place (y becomes x), column by column: row i of
 * the factor is contiguous. */
static void cfg_backward(const cfg_scratch *s, int k, mpcgen_real *y)
{
    const mpcgen_real *ri = s->L + CFG_TRI(k - 1); /* row i of the factor */
    int i, j;
    for (i = k - 1; i >= 0; ri -= i--) {
        const mpcgen_real xi = y[i] / ri[i];
        y[i] = xi;
        for (j = 0; j < i; ++j) {
            y[j] -= ri[j] * xi;
        }
    }
}

/* Solve L L' out = rhs for the first k rows (out may be rhs). */
static void cfg_chol_solve(const cfg_scratch *s, int k, const mpcgen_real *rhs, mpcgen_real *out)
{
    const mpcgen_real *ri = s->L; /* row i of the factor */
    int i, j;
    for (i = 0; i < k; ri += ++i) {
        mpcgen_real acc = rhs[i];
        for (j = 0; j < i; ++j) {
            acc -= ri[j] * out[j];
        }
        out[i] = acc / ri[i];
    }
    cfg_backward(s, k, out);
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
        const mpcgen_real *Mi = b->M; /* row i */
        for (i = 0; i < n; ++i, Mi += n) {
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

#if CFG_SPEED_ROUTE
/* The complement form, for sets that leave at most CFG_FREE_MAX variables free (a block with
 * its Hessian H, speed route): with F the free variables, M[A,A]^-1 = H[A,A] - H[A,F]
 * H[F,F]^-1 H[F,A], so the multipliers, the point and the step directions follow from H and a
 * factor of the small H[F,F], without the factor of M[A,A] (whose rebuild after a shifted warm
 * start, and whose solves of size |A|, dominate when nearly every bound is active). */
#define CFG_FREE_MAX 4
#define CFG_FREE_KEPT 1

/* The free variables of active[] into fidx; their count, -1 when more than CFG_FREE_MAX. */
static int cfg_free_set(int n, const signed char *active, int *fidx)
{
    int i, f = 0;
    for (i = 0; i < n; ++i) {
        if (active[i] == 0) {
            if (f == CFG_FREE_MAX) {
                return -1;
            }
            fidx[f++] = i;
        }
    }
    return f;
}

/* x = H[F,F]^-1 x (f <= CFG_FREE_MAX): a Cholesky factor of H[F,F], then both solves. */
static void cfg_free_solve(const cfg_block *b, const int *fidx, int f, mpcgen_real *x)
{
    mpcgen_real lf[CFG_FREE_MAX * CFG_FREE_MAX] = {0}; /* only the lower triangle is read */
    int i, j, l;
    for (i = 0; i < f; ++i) {
        const mpcgen_real *Hi = b->H + fidx[i] * b->nz;
        for (j = 0; j <= i; ++j) {
            mpcgen_real acc = Hi[fidx[j]];
            for (l = 0; l < j; ++l) {
                acc -= lf[i * CFG_FREE_MAX + l] * lf[j * CFG_FREE_MAX + l];
            }
            lf[i * CFG_FREE_MAX + j] = j < i ? acc / lf[j * CFG_FREE_MAX + j] : CFG_SQRT(acc);
        }
    }
    for (i = 0; i < f; ++i) {
        for (l = 0; l < i; ++l) {
            x[i] -= lf[i * CFG_FREE_MAX + l] * x[l];
        }
        x[i] /= lf[i * CFG_FREE_MAX + i];
    }
    for (i = f - 1; i >= 0; --i) {
        x[i] /= lf[i * CFG_FREE_MAX + i];
        for (l = 0; l < i; ++l) {
            x[l] -= lf[i * CFG_FREE_MAX + l] * x[i];
        }
    }
}

/* Multipliers and point of the k active bounds in list, the f free variables in fidx: with
 * v = zunc - z (v[A] = zunc[A] - b[A], v[F] from H[F,:] v = 0), mult = (H v)[A]; z = zunc - v,
 * the active entries exactly at their bounds. v is kept in zdir. */
static void cfg_complement_point(const cfg_block *b, const cfg_scratch *s, int k,
                                 const signed char *active, const int *fidx, int f, mpcgen_real *z)
{
    const int n = b->nz;
    mpcgen_real *v = s->zdir, x[CFG_FREE_MAX];
    int i, j;
    for (j = 0; j < k; ++j) {
        const int q = s->list[j];
        v[q] = s->zunc[q] - cfg_bound(b, s->bounds, q, active[q]);
    }
    for (i = 0; i < f; ++i) {
        v[fidx[i]] = CFG_ZERO;
    }
    for (i = 0; i < f; ++i) { /* H[F,A] v[A] */
        const mpcgen_real *Hi = b->H + fidx[i] * n;
        mpcgen_real acc = CFG_ZERO;
        for (j = 0; j < n; ++j) {
            acc += Hi[j] * v[j];
        }
        x[i] = acc;
    }
    cfg_free_solve(b, fidx, f, x);
    for (i = 0; i < f; ++i) {
        v[fidx[i]] = -x[i];
        z[fidx[i]] = s->zunc[fidx[i]] + x[i];
    }
    for (j = 0; j < k; ++j) {
        const int q = s->list[j];
        const mpcgen_real *Hq = b->H + q * n;
        mpcgen_real acc = CFG_ZERO;
        for (i = 0; i < n; ++i) {
            acc += Hq[i] * v[i];
        }
        s->mult[j] = acc;
        z[q] = cfg_bound(b, s->bounds, q, active[q]);
    }
}

/* Step 3 in the complement form: zdir = H[F,F]^-1 e_q on the free rows (zero on the active
 * ones) and dvec = -H[A,F] zdir[F]; returns zdir[q]. */
static mpcgen_real cfg_complement_direction(const cfg_block *b, const cfg_scratch *s, int k,
                                            const int *fidx, int f, int q)
{
    const int n = b->nz;
    mpcgen_real x[CFG_FREE_MAX], sigma = CFG_ZERO;
    int i, j;
    for (i = 0; i < f; ++i) {
        x[i] = fidx[i] == q ? CFG_ONE : CFG_ZERO;
    }
    cfg_free_solve(b, fidx, f, x);
    for (i = 0; i < f; ++i) {
        s->zdir[fidx[i]] = x[i];
        if (fidx[i] == q) {
            sigma = x[i];
        }
    }
    for (j = 0; j < k; ++j) {
        const mpcgen_real *Hj = b->H + s->list[j] * n;
        mpcgen_real acc = CFG_ZERO;
        for (i = 0; i < f; ++i) {
            acc -= Hj[fidx[i]] * x[i];
        }
        s->dvec[j] = acc;
        s->zdir[s->list[j]] = CFG_ZERO;
    }
    return sigma;
}

/* Remove list position r (of k) without a factor: the last entry takes its place (the
 * complement form needs no order). */
static void cfg_list_remove(const cfg_scratch *s, int k, int r)
{
    s->list[r] = s->list[k - 1];
    s->mult[r] = s->mult[k - 1];
}

/* The factor of M[A,A] for the k bounds of list, in list order (leaving the complement
 * form); bounds it finds dependent leave the set. Returns the new size. */
static int cfg_factor_list(const cfg_block *b, signed char *active, const cfg_scratch *s, int k)
{
    int j, kk = 0;
    for (j = 0; j < k; ++j) {
        const int q = s->list[j];
        const mpcgen_real m = s->mult[j];
        if (cfg_append(b, s, kk, q, cfg_forward(b, s, kk, q)) == 0) {
            s->mult[kk++] = m;
        } else {
            active[q] = 0;
        }
    }
    return kk;
}
#endif

/* Step 1, the warm start: the active set the previous solve ended with, whose factor the
 * workspace still holds (s->list, s->L, *s->nact; checked against active[], rebuilt when they
 * disagree), or none (warm == 0). Bounds whose multipliers have the wrong sign are dropped
 * until the set is dual feasible; z is its primal point. Returns the size of the set. */
static int cfg_warm_start(const cfg_block *b, signed char *active, mpcgen_real *z, int warm,
                          const cfg_scratch *s, int *cm)
{
    const int n = b->nz, nu = b->nu;
    int i, j, k = 0, ok;
    if (warm) {
        /* The guess: the last set (active) or the last set shifted by one move, whichever
         * would have been the better guess for it from the set before (prev). */
        int miss_shift = 0, miss_same = 0;
        for (i = 0; i < n - nu; ++i) {
            const signed char a = active[i];
            miss_same += a != s->prev[i];
            miss_shift += a != s->prev[i + nu];
            s->prev[i] = a; /* s->prev[i + nu] is read before it is overwritten */
            k += a != 0;
        }
        for (; i < n; ++i) { /* the last move keeps its own */
            const signed char a = active[i];
            miss_same += a != s->prev[i];
            miss_shift += a != s->prev[i];
            s->prev[i] = a;
            k += a != 0;
        }
        if (miss_shift < miss_same) { /* the plan moved on by one sample: shift the set too */
            for (k = 0, i = 0; i < n; ++i) {
                const signed char a = i + nu < n ? active[i + nu] : active[i];
                active[i] = a;
                k += a != 0;
            }
        }
    } else {
        for (i = 0; i < n; ++i) {
            active[i] = 0;
            s->prev[i] = 0;
        }
    }
    ok = k == *s->nact;
    for (j = 0; ok && j < k; ++j) {
        const int q = s->list[j];
        ok = q >= 0 && q < n && active[q] != 0;
    }
#if CFG_SPEED_ROUTE
    *cm = 0;
    if (b->H && n - k <= (ok ? CFG_FREE_KEPT : CFG_FREE_MAX)) {
        /* nearly every bound active: the complement form, no factor (a kept factor is used
         * unless fewer still are free) */
        int fidx[CFG_FREE_MAX], f = cfg_free_set(n, active, fidx);
        {
            *cm = 1;
            if (!ok) {
                for (k = 0, i = 0; i < n; ++i) {
                    if (active[i] != 0) {
                        s->list[k++] = i;
                    }
                }
            }
            while (k > 0) {
                int worst = -1;
                cfg_complement_point(b, s, k, active, fidx, f, z);
                for (j = 0; j < k && worst < 0; ++j) {
                    const mpcgen_real s_nu = active[s->list[j]] > 0 ? s->mult[j] : -s->mult[j];
                    if (!(s_nu >= CFG_ZERO)) {
                        worst = j;
                    }
                }
                if (worst < 0) {
                    return k;
                }
                for (j = k - 1; j >= 0; --j) { /* every wrong sign leaves at once (the
                                                * list's last entry, checked, takes its place) */
                    const int q = s->list[j];
                    const mpcgen_real s_nu = active[q] > 0 ? s->mult[j] : -s->mult[j];
                    if (!(s_nu >= CFG_ZERO)) {
                        active[q] = 0;
                        cfg_list_remove(s, k, j);
                        --k;
                    }
                }
                f = cfg_free_set(n, active, fidx);
                if (f < 0) { /* too many free now: the factor after all */
                    *cm = 0;
                    k = cfg_factor_list(b, active, s, k);
                    ok = 1;
                    break;
                }
            }
            if (*cm) {
                for (i = 0; i < n; ++i) {
                    z[i] = s->zunc[i];
                }
                return 0;
            }
        }
    }
#else
    (void)cm;
#endif
    if (!ok) { /* rebuild the factor, in index order */
        for (k = 0, i = 0; i < n; ++i) {
            if (active[i] != 0) {
                if (cfg_append(b, s, k, i, cfg_forward(b, s, k, i)) == 0) {
                    ++k;
                } else {
                    active[i] = 0;
                }
            }
        }
    }
    while (k > 0) {
        int worst = -1, wrong = 0;
        mpcgen_real most = CFG_ZERO;
        cfg_multipliers(b, s, k, active);
        for (j = 0; j < k; ++j) {
            const mpcgen_real s_nu = active[s->list[j]] > 0 ? s->mult[j] : -s->mult[j];
            if (!(s_nu >= CFG_ZERO)) { /* negative, or NaN: dropped (a NaN ends as an error) */
                ++wrong;
                if (!(s_nu >= most)) {
                    most = s_nu;
                    worst = j;
                }
            }
        }
        if (worst < 0) {
            cfg_primal(b, s, k, active, z);
            return k;
        }
        if (wrong == 1) { /* one wrong sign: its row leaves the factor */
            active[s->list[worst]] = 0;
            cfg_chol_remove(s, k, worst);
            --k;
            continue;
        }
        /* several (a guess from an other regime, e.g. a saturation on the other side): all
         * of them leave at once, and the factor of the rest is rebuilt in list order */
        for (j = 0; j < k; ++j) {
            const int q = s->list[j];
            const mpcgen_real s_nu = active[q] > 0 ? s->mult[j] : -s->mult[j];
            if (!(s_nu >= CFG_ZERO)) {
                active[q] = 0;
            }
        }
        {
            int kk = 0;
            for (j = 0; j < k; ++j) {
                const int q = s->list[j]; /* read before cfg_append writes list[kk], kk <= j */
                if (active[q] != 0) {
                    if (cfg_append(b, s, kk, q, cfg_forward(b, s, kk, q)) == 0) {
                        ++kk;
                    } else {
                        active[q] = 0;
                    }
                }
            }
            k = kk;
        }
    }
    for (i = 0; i < n; ++i) {
        z[i] = s->zunc[i];
    }
    return 0;
}

/* Step 2, the most violated inactive bound, beyond the bounds widened by the tolerance:
 * its index (-1: none, z is optimal) and side (*sq: +1 upper, -1 lower). */
static int cfg_most_violated(const cfg_block *b, const signed char *active, const mpcgen_real *z,
                             const cfg_scratch *s, int *sq)
{
    const int nu = b->nu;
    int i, m, q = -1;
    mpcgen_real worst = CFG_ZERO;
#if CFG_SPEED_ROUTE
    if (nu == 1) { /* one input per block (decoupled axes): bounds hoisted, no input
                    * counter (the general loop below costs ~7 % more QP instructions) */
        const int n = b->nz;
        const mpcgen_real lbt = s->bounds[2], ubt = s->bounds[3];
        for (i = 0; i < n; ++i) {
            const mpcgen_real hi = z[i] - ubt, lo = lbt - z[i];
            if (hi > worst && active[i] == 0) {
                worst = hi; q = i; *sq = 1;
            } else if (lo > worst && active[i] == 0) {
                worst = lo; q = i; *sq = -1;
            }
        }
        return q;
    }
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
                        worst = hi; q = i; *sq = 1;
                    } else if (lo > worst) {
                        worst = lo; q = i; *sq = -1;
                    }
                }
            }
        }
    }
    return q;
}

/* Step 3, the step direction of bound q against the k active ones: dvec = M[A,A]^-1 M[A,q]
 * (its forward half y left in row k of the factor) and the primal direction per unit
 * multiplier, zdir = M[:,q] - M[:,A] dvec (zero on the active rows). Returns zdir[q], the
 * step's curvature M[q,q] - M[q,A] dvec; *diag receives M[q,q] - y'y, the same in exact
 * arithmetic: the square of the factor's diagonal should q join. */
static mpcgen_real cfg_step_direction(const cfg_block *b, const signed char *active,
                                      const cfg_scratch *s, int k, int q, mpcgen_real *diag)
{
    const int n = b->nz;
    int i, j;
    const mpcgen_real *y = s->L + CFG_TRI(k);
    *diag = cfg_forward(b, s, k, q);
    for (j = 0; j < k; ++j) {
        s->dvec[j] = y[j];
    }
    cfg_backward(s, k, s->dvec);
    if (!CFG_PACKED(b)) { /* row by row; zero on the active rows (exactly: they stay at
                           * their bounds) */
        const mpcgen_real *Mi = b->M; /* row i */
        for (i = 0; i < n; ++i, Mi += n) {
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
    return s->zdir[q];
}

/* Step 4, the dual step: the largest multiplier step t (<= t_full) along the direction of
 * bound q (side sq) that keeps every active multiplier of its sign; the position of the
 * bound that blocks it (-1: none, the full step is taken), t into *t_dual. */
static int cfg_dual_step(const signed char *active, const cfg_scratch *s, int k, int sq,
                         mpcgen_real *t_dual)
{
    int j, block = -1;
    for (j = 0; j < k; ++j) {
        const int sj = active[s->list[j]];
        const mpcgen_real rate = (sj * sq > 0) ? s->dvec[j] : -s->dvec[j];
        if (rate > CFG_ZERO) {
            const mpcgen_real s_nu = sj > 0 ? s->mult[j] : -s->mult[j];
            const mpcgen_real t = (s_nu > CFG_ZERO ? s_nu : CFG_ZERO) / rate;
            if (block < 0 || t < *t_dual) {
                *t_dual = t;
                block = j;
            }
        }
    }
    return block;
}

/* z -= step zdir and mult -= step dvec: the primal and dual point moved along the step. */
static void cfg_take_step(const cfg_block *b, const cfg_scratch *s, int k, mpcgen_real step,
                          mpcgen_real *z)
{
    int i, j;
    for (i = 0; i < b->nz; ++i) {
        z[i] -= step * s->zdir[i];
    }
    for (j = 0; j < k; ++j) {
        s->mult[j] -= step * s->dvec[j];
    }
}

int cfg_block_qp(const cfg_block *b, signed char *active, mpcgen_real *z, int max_iter, int warm,
                 int *iters, const cfg_scratch *s)
{
    const int n = b->nz;
    int i, k, iter = 0, capped = 0, cm = 0;
    mpcgen_real drift = CFG_ZERO; /* sum of |multiplier step| M[q,q]: the steps' scale */
#if CFG_SPEED_ROUTE
    int fidx[CFG_FREE_MAX], f = 0;
#endif

    k = cfg_warm_start(b, active, z, warm, s, &cm);
    for (;;) {
        int sq = 0;
        const int q = cfg_most_violated(b, active, z, s, &sq);
        const mpcgen_real bq = q >= 0 ? cfg_bound(b, s->bounds, q, sq) : CFG_ZERO;
        mpcgen_real t_acc = CFG_ZERO;
        if (q < 0) {
            break; /* primal and dual feasible: optimal */
        }
        /* Raise the multiplier of bound q until it is met; a bound whose multiplier would
         * change sign first leaves the active set (a partial step). */
        for (;;) {
            const mpcgen_real mqq = cfg_m(b, q, q);
            mpcgen_real sigma, diag, t_full, t_dual = CFG_ZERO;
            int block;
            if (iter >= max_iter || k >= n) {
                capped = 1;
                break;
            }
            ++iter;
#if CFG_SPEED_ROUTE
            if (cm) {
                f = cfg_free_set(n, active, fidx);
                sigma = diag = cfg_complement_direction(b, s, k, fidx, f, q);
            } else
#endif
            sigma = cfg_step_direction(b, active, s, k, q, &diag);
            if (!(sigma > CFG_PIVOT_TOL * mqq)) {
                capped = 1; /* q is numerically dependent on the active bounds */
                break;
            }
            t_full = (sq > 0 ? z[q] - bq : bq - z[q]) / sigma;
            block = cfg_dual_step(active, s, k, sq, &t_dual);
            if (block >= 0 && t_dual < t_full) { /* partial step: bound `block` leaves */
                cfg_take_step(b, s, k, sq > 0 ? t_dual : -t_dual, z);
                t_acc += t_dual;
                drift += t_dual * mqq;
                active[s->list[block]] = 0;
#if CFG_SPEED_ROUTE
                if (cm) {
                    cfg_list_remove(s, k, block);
                    --k;
                    if (n - k > CFG_FREE_MAX) { /* too many free now: the factor after all */
                        const int kk = cfg_factor_list(b, active, s, k);
                        cm = 0;
                        if (kk != k) {
                            k = kk;
                            capped = 1;
                            break;
                        }
                    }
                    continue;
                }
#endif
                cfg_chol_remove(s, k, block);
                --k;
                continue;
            }
            cfg_take_step(b, s, k, sq > 0 ? t_full : -t_full, z); /* full step: q joins */
            drift += t_full * mqq;
            if (cm) {
                s->list[k] = q;
            } else if (cfg_append(b, s, k, q, diag) != 0) {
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
    *s->nact = cm ? -1 : k; /* the factor of this set stays for the next warm start */
    *iters = iter;
    if (capped || drift > CFG_DRIFT_MAX) { /* the point of the active set, recomputed: a
        * capped iterate may be partway; after large steps, for accuracy */
#if CFG_SPEED_ROUTE
        if (cm) {
            f = cfg_free_set(n, active, fidx);
            cfg_complement_point(b, s, k, active, fidx, f, z);
        } else
#endif
        if (k > 0) {
            cfg_multipliers(b, s, k, active);
            cfg_primal(b, s, k, active, z);
        } else {
            for (i = 0; i < n; ++i) {
                z[i] = s->zunc[i];
            }
        }
    }
    if (capped) { /* a feasible plan, not optimal: clipped here already (a NaN stays) */
        for (i = 0; i < n; ++i) {
            const mpcgen_real lo = s->bounds[i % b->nu], hi = s->bounds[b->nu + i % b->nu];
            z[i] = z[i] < lo ? lo : (z[i] > hi ? hi : z[i]);
        }
        return CFG_MAX_ITER_REACHED;
    }
    return k > 0 ? CFG_SOLVED_ACTIVE : CFG_SOLVED;
}

int cfg_blocks_solve(const cfg_controller *c, const mpcgen_real *p, int qp, signed char *active,
                     mpcgen_real *zb, mpcgen_real *z, int max_iter, int warm, int *iterations,
                     const cfg_scratch *s)
{
    int bi, status = CFG_SOLVED, total = 0;
    const mpcgen_real *bounds = s->bounds;
    mpcgen_real *L = s->L;
    for (bi = 0; bi < c->nblocks; ++bi) {
        const cfg_block *b = &c->blocks[bi];
        signed char *act = active + c->offset[bi];
        mpcgen_real *zbb = zb + c->offset[bi];
        int st = CFG_SOLVED, it = 0;
        cfg_scratch sb = *s;
        sb.zunc = s->zunc + c->offset[bi];
        sb.list = s->list + c->offset[bi];
        sb.nact = s->nact + bi;
        sb.prev = s->prev + c->offset[bi];
        sb.L = L; /* the blocks' factors, one after the other */
        L += CFG_TRI(b->nz);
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
        }
        if (cfg_clip_plan(b, sb.bounds, qp ? zbb : sb.zunc, zbb, z, c->nu) != 0) {
            return CFG_NUMERICAL_ERROR; /* NaN or Inf: a breakdown, never reported as solved */
        }
        total += it;
        if (st > status) {
            status = st;
        }
    }
    *iterations = total;
    return status;
}

void cfg_set_bounds(const cfg_controller *c, const mpcgen_real *u_min, const mpcgen_real *u_max,
                    mpcgen_real *bounds)
{
    int k, i;
    for (k = 0; k < c->nblocks; ++k) {
        const int nub = c->blocks[k].nu;
        for (i = 0; i < nub; ++i) {
            const mpcgen_real lb = u_min[c->blocks[k].map[i]], ub = u_max[c->blocks[k].map[i]];
            bounds[i] = lb;
            bounds[nub + i] = ub;
            bounds[2 * nub + i] = lb - CFG_TOL * (CFG_ONE + CFG_FABS(lb));
            bounds[3 * nub + i] = ub + CFG_TOL * (CFG_ONE + CFG_FABS(ub));
        }
        bounds += 4 * nub;
    }
}

#if CFG_SIZE_ROUTE
void cfg_plan_first_moves(const cfg_controller *c, const mpcgen_real *zunc, mpcgen_real *u)
{
    int k, a;
    for (k = 0; k < c->nblocks; ++k) {
        for (a = 0; a < c->blocks[k].nu; ++a) {
            u[c->blocks[k].map[a]] = zunc[c->offset[k] + a];
        }
    }
}

void cfg_first_moves(const cfg_controller *c, const mpcgen_real *p, mpcgen_real *zunc,
                     mpcgen_real *tmp, mpcgen_real *u)
{
    cfg_scratch s;
    int k;
    s.tmp = tmp;
    for (k = 0; k < c->nblocks; ++k) {
        s.zunc = zunc + c->offset[k];
        cfg_block_unconstrained(&c->blocks[k], p, c->nx, c->ny, &s);
    }
    cfg_plan_first_moves(c, zunc, u);
}
#endif
