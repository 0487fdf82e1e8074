/*
 * Explicit MPC (law "pwa", mpcgen/pwa.py): the first move of the box QP's optimum as a
 * piecewise-affine function of the parameter, found by point location. Copied verbatim into
 * NAME_pwa.c after the controller's data and the #defines that give this file's names the
 * controller's (ctl_X is NAME_X).
 *
 * zu = [G p[pmap] + g0; 1] is the QP's unconstrained optimum; the tree's nodes each compare
 * one hyperplane h . zu with 0 (child 0: <= 0, child 1: > 0; a child < 0 is leaf -child - 1),
 * and the leaf's critical regions are checked in turn, each completely: per variable one row
 * a (its value when free, its signed multiplier when at a bound) with lo <= a . zu <= hi
 * (the data's sides are widened by the tolerance). The first region that holds gives the
 * plan: a free variable's row is its value (clipped to its bound), an active one sits at its
 * bound. The cost is fixed by
 * the tree's depth and the leaves' lengths: no loop depends on anything but them. The dot
 * products ctl_pwa_dot (NZ + 1 terms) and ctl_pwa_dot_p (NG terms) are generated straight-line
 * before this file.
 */

int ctl_pwa_plan(const mpcgen_real *x, const mpcgen_real *w, const mpcgen_real *ud,
                 mpcgen_real *z, signed char *active)
{
    mpcgen_real p[CTL_PWA_NX + CTL_PWA_NW + CTL_PWA_NUD], pg[CTL_PWA_NG];
    mpcgen_real zu[CTL_PWA_NZ + 1], v[CTL_PWA_NZ];
    int i, j, k, node, leaf;
    for (i = 0; i < CTL_PWA_NX; ++i) {
        p[i] = x[i];
    }
    for (i = 0; i < CTL_PWA_NW; ++i) {
        p[CTL_PWA_NX + i] = w[i];
    }
    for (i = 0; i < CTL_PWA_NUD; ++i) {
        p[CTL_PWA_NX + CTL_PWA_NW + i] = ud[i];
    }
    for (j = 0; j < CTL_PWA_NG; ++j) {
        pg[j] = p[ctl_pwa_pmap[j]];
    }
    for (i = 0; i < CTL_PWA_NZ; ++i) {
        const mpcgen_real s = ctl_pwa_g0[i] + ctl_pwa_dot_p(&ctl_pwa_G[i * CTL_PWA_NG], pg);
        if (!(s - s == 0)) { /* NaN or infinite: no law */
            return CTL_PWA_BAD_INPUT;
        }
        zu[i] = s;
    }
    zu[CTL_PWA_NZ] = 1;
    node = 0;
    while (node >= 0) {
        const mpcgen_real *h = &ctl_pwa_plane[node * (CTL_PWA_NZ + 1)];
        node = ctl_pwa_child[2 * node + (ctl_pwa_dot(h, zu) > 0 ? 1 : 0)];
    }
    leaf = -node - 1;
    for (k = ctl_pwa_leaf_first[leaf]; k < ctl_pwa_leaf_first[leaf + 1]; ++k) {
        const int r = ctl_pwa_leaf_region[k];
        int inside = 1;
        for (j = 0; j < CTL_PWA_NZ && inside; ++j) {
            const int rj = r * CTL_PWA_NZ + j;
            v[j] = ctl_pwa_dot(&ctl_pwa_row[rj * (CTL_PWA_NZ + 1)], zu);
            inside = v[j] >= ctl_pwa_lo[rj] && v[j] <= ctl_pwa_hi[rj];
        }
        if (inside) {
            int status = ctl_pwa_bounds_active[r] ? CTL_PWA_SOLVED_ACTIVE : CTL_PWA_SOLVED;
            for (j = 0; j < CTL_PWA_NZ; ++j) { /* block order j = i NU + a: z[i NU + umap[a]] */
                const signed char a = ctl_pwa_active[r * CTL_PWA_NZ + j];
                const int q = (j / CTL_PWA_NU) * CTL_PWA_NU + ctl_pwa_umap[j % CTL_PWA_NU];
                const mpcgen_real lb = ctl_pwa_lb[j], ub = ctl_pwa_ub[j];
                mpcgen_real zj = a > 0 ? ub : (a < 0 ? lb : v[j]);
                if (zj < lb || zj > ub) { /* within the tolerance beyond a bound: clipped */
                    zj = zj < lb ? lb : ub;
                    status = CTL_PWA_SOLVED_ACTIVE;
                }
                z[q] = zj;
                active[j] = a;
            }
            return status;
        }
    }
    return CTL_PWA_OUTSIDE;
}

int ctl_pwa(const mpcgen_real *x, const mpcgen_real *w, const mpcgen_real *ud, mpcgen_real *u)
{
    mpcgen_real z[CTL_PWA_NZ];
    signed char active[CTL_PWA_NZ];
    const int status = ctl_pwa_plan(x, w, ud, z, active);
    int i;
    if (status == CTL_PWA_SOLVED || status == CTL_PWA_SOLVED_ACTIVE) {
        for (i = 0; i < CTL_PWA_NU; ++i) {
            u[i] = z[i];
        }
    }
    return status;
}
