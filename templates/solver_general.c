
/*
 * The general-inequality QP of a controller with output, rate or general constraints (or a
 * rate weight): appended to this file only when some controller of the config has them.
 *
 *     min  1/2 z'Hz + f'z   subject to   lo <= G z <= hi   (rows r < m; a side may be +-Inf)
 *
 * over z = [moves; slacks of the soft rows]. The same dual active-set method as the box QP
 * above, with rows in place of bounds: the data are the rows G and W = G M (row r of W is
 * M G_r', M = inv(H)), and S = G M G' (entry S_ij = G_i . W_j) takes the place of M. Both
 * are stored over the moves only: a soft row has one slack entry (coef at its slack), and
 * M's slack part is diagonal (hs = 1 / (2 rho)), so the slack terms are added sparsely. With an
 * active set A (signs +1 at hi, -1 at lo) the primal point is z = zunc - W_A' mult, where
 * S_AA mult = G_A zunc - b_A. Each iteration adds the most violated row (beyond the sides
 * widened by the tolerance, lot and hit); a row whose multiplier would change sign first
 * leaves. A violated row that depends linearly on the active rows moves only the
 * multipliers; when none of them can leave, no point meets every row: CFG_INFEASIBLE.
 */

/* a . b in four partial sums (which compilers pair into vector instructions; the rows'
 * dot products are most of the general path's work). */
static mpcgen_real cfg_dot(const mpcgen_real *a, const mpcgen_real *b, int n)
{
    mpcgen_real s0 = CFG_ZERO, s1 = CFG_ZERO, s2 = CFG_ZERO, s3 = CFG_ZERO;
    int i;
    for (i = 0; i + 4 <= n; i += 4) {
        s0 += a[i] * b[i];
        s1 += a[i + 1] * b[i + 1];
        s2 += a[i + 2] * b[i + 2];
        s3 += a[i + 3] * b[i + 3];
    }
    for (; i < n; ++i) {
        s0 += a[i] * b[i];
    }
    return (s0 + s1) + (s2 + s3);
}

/* Entry (i, j) of S = G M G' (over the span of row i's nonzero move entries). */
static mpcgen_real cfg_gs(const cfg_general *g, int i, int j)
{
    const int si = g->slack[i], c0 = g->span[3 * i];
    const mpcgen_real d =
        cfg_dot(g->G + g->span[3 * i + 2], g->W + j * g->nm + c0, g->span[3 * i + 1] - c0);
    return (si >= 0 && si == g->slack[j]) ? d + g->coef[i] * g->coef[j] * g->hs[si] : d;
}

/* G_r z over the moves and the row's slack. */
static mpcgen_real cfg_grow(const cfg_general *g, int r, const mpcgen_real *z)
{
    const int sr = g->slack[r], c0 = g->span[3 * r];
    const mpcgen_real d = cfg_dot(g->G + g->span[3 * r + 2], z + c0, g->span[3 * r + 1] - c0);
    return sr >= 0 ? d + g->coef[r] * z[g->nm + sr] : d;
}

/* The states predicted from x = 0 by the moves z: x_i at xs + i nx, i = 0..nm / nu. */
static void cfg_rollout(const cfg_general *g, const mpcgen_real *z, mpcgen_real *xs)
{
    const int nx = g->nx, nu = g->nu, n = g->nm / g->nu;
    int i, j, l;
    for (j = 0; j < nx; ++j) {
        xs[j] = CFG_ZERO;
    }
    for (i = 0; i < n; ++i, xs += nx, z += nu) {
        for (j = 0; j < nx; ++j) {
            const mpcgen_real *Aj = g->A + j * nx, *Bj = g->B + j * nu;
            mpcgen_real acc = CFG_ZERO;
            for (l = 0; l < nx; ++l) {
                acc += Aj[l] * xs[l];
            }
            for (l = 0; l < nu; ++l) {
                acc += Bj[l] * z[l];
            }
            xs[nx + j] = acc;
        }
    }
}

/* G_r z from the predicted states xs of z (cfg_rollout): O(nx) per row, where the row's
 * span of G is up to nm long. */
static mpcgen_real cfg_grow_x(const cfg_general *g, int r, const mpcgen_real *z,
                              const mpcgen_real *xs)
{
    const int sr = g->slack[r], st = g->xstep[r], c0 = g->uspan[3 * r], c1 = g->uspan[3 * r + 1];
    const mpcgen_real *U = g->U + g->uspan[3 * r + 2] - c0;
    mpcgen_real d = CFG_ZERO;
    int i;
    for (i = c0; i < c1; ++i) {
        d += U[i] * z[i];
    }
    if (st >= 0) {
        const mpcgen_real *c = g->cx + r * g->nx, *x = xs + st * g->nx;
        for (i = 0; i < g->nx; ++i) {
            d += c[i] * x[i];
        }
    }
    return sr >= 0 ? d + g->coef[r] * z[g->nm + sr] : d;
}

/* out -= alpha W_r' (the row's column of M G'): dense over the moves, one slack entry. */
static void cfg_wsub(const cfg_general *g, int r, mpcgen_real alpha, mpcgen_real *restrict out)
{
    const mpcgen_real *restrict Wr = g->W + r * g->nm;
    const int sr = g->slack[r], n = g->nm;
    int i;
    for (i = 0; i + 4 <= n; i += 4) { /* four at a time: fewer loop steps (and vector pairs) */
        out[i] -= alpha * Wr[i];
        out[i + 1] -= alpha * Wr[i + 1];
        out[i + 2] -= alpha * Wr[i + 2];
        out[i + 3] -= alpha * Wr[i + 3];
    }
    for (; i < n; ++i) {
        out[i] -= alpha * Wr[i];
    }
    if (sr >= 0) {
        out[g->nm + sr] -= alpha * g->coef[r] * g->hs[sr];
    }
}

/* Append row q as row k of the factor of S_AA; 0 on success (cfg_chol_append with S). */
static int cfg_gchol_append(const cfg_general *g, const cfg_scratch *s, int k, int q)
{
    mpcgen_real *row = s->L + CFG_TRI(k);
    const mpcgen_real sqq = cfg_gs(g, q, q);
    mpcgen_real diag = sqq;
    int j;
    for (j = 0; j < k; ++j) {
        const mpcgen_real *rj = s->L + CFG_TRI(j);
        row[j] = (cfg_gs(g, s->list[j], q) - cfg_dot(rj, row, j)) / rj[j];
        diag -= row[j] * row[j];
    }
    if (!(diag > CFG_GPIVOT_TOL * sqq)) {
        return -1; /* numerically dependent on the active rows */
    }
    row[k] = CFG_SQRT(diag);
    return 0;
}

/* Remove list position r (of k entries): the later rows lose their column r, and the
 * trailing block takes the rank-one update with that column (L22 L22' + x x', Givens-like
 * steps; x in s->dvec, which the caller recomputes after a removal). */
static void cfg_gchol_remove(const cfg_scratch *s, int k, int r)
{
    mpcgen_real *x = s->dvec;
    const int nt = k - 1 - r;
    int i, j, t, u;
    for (i = r + 1; i < k; ++i) {
        const mpcgen_real *src = s->L + CFG_TRI(i);
        mpcgen_real *dst = s->L + CFG_TRI(i - 1); /* dst + i == src: copying forward is safe */
        x[i - r - 1] = src[r];
        for (j = 0; j < r; ++j) {
            dst[j] = src[j];
        }
        for (j = r + 1; j <= i; ++j) {
            dst[j - 1] = src[j];
        }
        s->list[i - 1] = s->list[i];
        s->mult[i - 1] = s->mult[i];
    }
    for (t = 0; t < nt; ++t) {
        const int c0 = r + t;
        mpcgen_real *d = s->L + CFG_TRI(c0) + c0;
        const mpcgen_real a = *d, b = x[t];
        const mpcgen_real rr = CFG_SQRT(a * a + b * b);
        const mpcgen_real c = rr / a, sn = b / a;
        *d = rr;
        for (u = t + 1; u < nt; ++u) {
            mpcgen_real *e = s->L + CFG_TRI(r + u) + c0;
            *e = (*e + sn * x[u]) / c;
            x[u] = c * x[u] - sn * *e;
        }
    }
}

/* y = L^-1 y in place (forward substitution over the first k rows of the factor). */
static void cfg_gforward(const cfg_scratch *s, int k, mpcgen_real *y)
{
    int i;
    for (i = 0; i < k; ++i) {
        const mpcgen_real *ri = s->L + CFG_TRI(i);
        y[i] = (y[i] - cfg_dot(ri, y, i)) / ri[i];
    }
}

/* out = L^-T y (back substitution by the factor's contiguous rows: each solved entry is
 * taken out of the earlier ones; y and out distinct). */
static void cfg_gback(const cfg_scratch *s, int k, const mpcgen_real *y, mpcgen_real *restrict out)
{
    int i, j;
    for (i = 0; i < k; ++i) {
        out[i] = y[i];
    }
    for (i = k - 1; i >= 0; --i) {
        const mpcgen_real *restrict ri = s->L + CFG_TRI(i);
        const mpcgen_real xi = out[i] / ri[i];
        out[i] = xi;
        for (j = 0; j + 4 <= i; j += 4) {
            out[j] -= ri[j] * xi;
            out[j + 1] -= ri[j + 1] * xi;
            out[j + 2] -= ri[j + 2] * xi;
            out[j + 3] -= ri[j + 3] * xi;
        }
        for (; j < i; ++j) {
            out[j] -= ri[j] * xi;
        }
    }
}

/* The multipliers of the active rows, S_AA mult = G_A zunc - b_A, then the primal point
 * z = zunc - W_A' mult. */
static void cfg_gpoint(const cfg_general *g, const cfg_scratch *s, int k, const signed char *active,
                       const mpcgen_real *lo, const mpcgen_real *hi, mpcgen_real *z)
{
    const int n = g->nz;
    int i, j;
    for (j = 0; j < k; ++j) {
        const int q = s->list[j];
        s->tmp[j] = cfg_grow(g, q, s->zunc) - (active[q] > 0 ? hi[q] : lo[q]);
    }
    cfg_chol_solve(s, k, s->tmp, s->mult);
    for (i = 0; i < n; ++i) {
        z[i] = s->zunc[i];
    }
    for (j = 0; j < k; ++j) {
        cfg_wsub(g, s->list[j], s->mult[j], z);
    }
}

/* Row r, of value v, becomes the candidate (q, sq) when it is violated by more than worst,
 * the violation scaled by 1 / sqrt(S_rr). */
static void cfg_consider(const cfg_general *g, int r, mpcgen_real v, const mpcgen_real *lot,
                         const mpcgen_real *hit, mpcgen_real *worst, int *q, int *sq)
{
    const mpcgen_real up = v - hit[r], dn = lot[r] - v;
    if (up > CFG_ZERO && up * g->rscale[r] > *worst) {
        *worst = up * g->rscale[r];
        *q = r;
        *sq = 1;
    } else if (dn > CFG_ZERO && dn * g->rscale[r] > *worst) {
        *worst = dn * g->rscale[r];
        *q = r;
        *sq = -1;
    }
}

int cfg_general_qp(const cfg_general *g, const mpcgen_real *lo, const mpcgen_real *hi,
                   const mpcgen_real *lot, const mpcgen_real *hit, signed char *active,
                   mpcgen_real *z, int max_iter, int warm, int *iters, const cfg_scratch *s,
                   mpcgen_real *xs)
{
    const int n = g->nz, m = g->m;
    int i, j, r, k = 0, iter = 0, capped = 0, fresh = 0;

    /* Warm start: each row takes the previous activity of the same constraint one step
     * later (nxt[r] >= r, so forward in place is safe). */
    for (r = 0; r < m; ++r) {
        const signed char a = warm ? active[g->nxt[r]] : 0;
        active[r] = a;
        if (a != 0) {
            s->list[k] = r;
            if (k < n && cfg_gchol_append(g, s, k, r) == 0) {
                ++k;
            } else {
                active[r] = 0;
            }
        }
    }
    while (k > 0) { /* drop warm-start rows until the multipliers are dual feasible */
        int worst = -1;
        mpcgen_real most = CFG_ZERO;
        cfg_gpoint(g, s, k, active, lo, hi, z);
        for (j = 0; j < k; ++j) {
            const mpcgen_real s_nu = active[s->list[j]] > 0 ? s->mult[j] : -s->mult[j];
            if (!(s_nu >= most)) {
                most = s_nu;
                worst = j;
            }
        }
        if (worst < 0) {
            fresh = 1;
            break;
        }
        active[s->list[worst]] = 0;
        cfg_gchol_remove(s, k, worst);
        --k;
    }
    if (k == 0) {
        for (i = 0; i < n; ++i) {
            z[i] = s->zunc[i];
        }
    }

    for (;;) {
        int q = -1, sq = 0;
        mpcgen_real worst = CFG_ZERO, bq, t_acc = CFG_ZERO;
        if (g->nx > 0) { /* the most violated inactive row (violations in M's metric) */
            cfg_rollout(g, z, xs);
            for (r = 0; r < m; ++r) {
                if (active[r] == 0) {
                    cfg_consider(g, r, cfg_grow_x(g, r, z, xs), lot, hit, &worst, &q, &sq);
                }
            }
        } else {
            for (r = 0; r < m; ++r) {
                if (active[r] == 0) {
                    cfg_consider(g, r, cfg_grow(g, r, z), lot, hit, &worst, &q, &sq);
                }
            }
        }
        if (q < 0) {
            break; /* primal and dual feasible: optimal */
        }
        bq = sq > 0 ? hi[q] : lo[q];
        for (;;) {
            mpcgen_real sigma, t_full = CFG_ZERO, t_dual = CFG_ZERO, step;
            int block = -1, dependent;
            if (iter >= max_iter) {
                capped = 1;
                break;
            }
            ++iter;
            fresh = 0;
            for (j = 0; j < k; ++j) {
                s->tmp[j] = cfg_gs(g, s->list[j], q);
            }
            cfg_gforward(s, k, s->tmp);       /* y = L^-1 S_Aq: row q's row of the factor */
            cfg_gback(s, k, s->tmp, s->dvec); /* d = S_AA^-1 S_Aq */
            for (i = 0; i < n; ++i) {
                s->zdir[i] = CFG_ZERO;
            }
            cfg_wsub(g, q, -CFG_ONE, s->zdir);
            for (j = 0; j < k; ++j) { /* primal direction per unit multiplier */
                cfg_wsub(g, s->list[j], s->dvec[j], s->zdir);
            }
            sigma = cfg_grow(g, q, s->zdir);
            dependent = k >= n || !(sigma > CFG_GPIVOT_TOL * cfg_gs(g, q, q));
            if (!dependent) {
                const mpcgen_real v = cfg_grow(g, q, z);
                t_full = (sq > 0 ? v - bq : bq - v) / sigma;
            }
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
            if (dependent && block < 0) {
                *iters = iter;
                return CFG_INFEASIBLE; /* row q cannot be met together with the active rows */
            }
            if (block >= 0 && (dependent || t_dual < t_full)) { /* row `block` leaves */
                step = sq > 0 ? t_dual : -t_dual;
                if (!dependent) {
                    for (i = 0; i < n; ++i) {
                        z[i] -= step * s->zdir[i];
                    }
                }
                for (j = 0; j < k; ++j) {
                    s->mult[j] -= step * s->dvec[j];
                }
                t_acc += t_dual;
                active[s->list[block]] = 0;
                cfg_gchol_remove(s, k, block);
                --k;
                continue;
            }
            step = sq > 0 ? t_full : -t_full; /* full step: row q joins */
            for (i = 0; i < n; ++i) {
                z[i] -= step * s->zdir[i];
            }
            for (j = 0; j < k; ++j) {
                s->mult[j] -= step * s->dvec[j];
            }
            s->list[k] = q;
            { /* append row q to the factor: its row is y, its pivot S_qq - y'y */
                mpcgen_real *row = s->L + CFG_TRI(k);
                const mpcgen_real sqq = cfg_gs(g, q, q);
                mpcgen_real diag = sqq;
                for (j = 0; j < k; ++j) {
                    row[j] = s->tmp[j];
                    diag -= s->tmp[j] * s->tmp[j];
                }
                if (!(diag > CFG_GPIVOT_TOL * sqq)) {
                    capped = 1; /* numerically dependent on the active rows */
                    break;
                }
                row[k] = CFG_SQRT(diag);
            }
            active[q] = (signed char)sq;
            s->mult[k] = sq > 0 ? t_acc + t_full : -(t_acc + t_full);
            ++k;
            break;
        }
        if (capped) {
            break;
        }
    }
    if (k > 0 && !fresh) { /* the final point from the active set, for accuracy */
        cfg_gpoint(g, s, k, active, lo, hi, z);
    } else if (k == 0 && capped) {
        for (i = 0; i < n; ++i) {
            z[i] = s->zunc[i];
        }
    }
    *iters = iter;
    for (i = 0; i < n; ++i) {
        if (!(z[i] - z[i] == CFG_ZERO)) {
            return CFG_NUMERICAL_ERROR; /* NaN or Inf: a breakdown */
        }
    }
    /* A status >= 0 only with every row met within its tolerance, checked on the final point:
     * CHECK_TOL (1 + |side| + max |z|) (lot, hit widened by the rounding of the point's own scale,
     * e.g. the slacks of a state far outside soft rows). An ill-scaled row or slack weight
     * whose factor lost the row's accuracy is a numerical error, never a solution. */
    if (g->nx > 0) {
        cfg_rollout(g, z, xs);
    }
    {
        mpcgen_real zmax = CFG_ZERO;
        for (i = 0; i < n; ++i) {
            zmax = CFG_FABS(z[i]) > zmax ? CFG_FABS(z[i]) : zmax;
        }
        zmax *= CFG_CHECK_TOL;
        for (r = 0; r < m; ++r) {
            const mpcgen_real v = g->nx > 0 ? cfg_grow_x(g, r, z, xs) : cfg_grow(g, r, z);
            if (!(v >= lot[r] - zmax && v <= hit[r] + zmax)) {
                return CFG_NUMERICAL_ERROR;
            }
        }
    }
    if (capped) {
        return CFG_MAX_ITER_REACHED;
    }
    return k > 0 ? CFG_SOLVED_ACTIVE : CFG_SOLVED;
}
