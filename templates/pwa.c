/*
 * Explicit MPC (law "pwa", mpcgen/pwa.py): the first move of the box QP's optimum as a
 * piecewise-affine function of the parameter, found by point location. Copied verbatim into
 * NAME_pwa.c after the controller's data and the #defines that give this file's names the
 * controller's (ctl_X is NAME_X).
 *
 * zu = [G p[pmap] + g0; 1] is the QP's unconstrained optimum; the tree's nodes each compare
 * one hyperplane h . zu with 0 (child 0: <= 0, child 1: > 0; a child < 0 is leaf -child - 1),
 * and the leaf's critical regions are checked in turn with all their halfspaces
 * (row . zu <= CTL_PWA_TOL). The first region that holds gives u = L zu. The cost is fixed by
 * the tree's depth and the leaves' lengths: no loop depends on anything but them.
 */

static mpcgen_real ctl_pwa_dot(const mpcgen_real *a, const mpcgen_real *zu)
{
    mpcgen_real s = 0;
    int i;
    for (i = 0; i <= CTL_PWA_NZ; ++i) {
        s += a[i] * zu[i];
    }
    return s;
}

int ctl_pwa(const mpcgen_real *x, const mpcgen_real *w, const mpcgen_real *ud, mpcgen_real *u)
{
    mpcgen_real p[CTL_PWA_NX + CTL_PWA_NW + CTL_PWA_NUD];
    mpcgen_real zu[CTL_PWA_NZ + 1];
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
    for (i = 0; i < CTL_PWA_NZ; ++i) {
        mpcgen_real s = ctl_pwa_g0[i];
        for (j = 0; j < CTL_PWA_NG; ++j) {
            s += ctl_pwa_G[i * CTL_PWA_NG + j] * p[ctl_pwa_pmap[j]];
        }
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
        for (j = ctl_pwa_row_first[r]; j < ctl_pwa_row_first[r + 1] && inside; ++j) {
            inside = ctl_pwa_dot(&ctl_pwa_row[j * (CTL_PWA_NZ + 1)], zu) <= CTL_PWA_TOL;
        }
        if (inside) {
            for (i = 0; i < CTL_PWA_NU; ++i) {
                u[ctl_pwa_umap[i]] = ctl_pwa_dot(&ctl_pwa_law[(r * CTL_PWA_NU + i) * (CTL_PWA_NZ + 1)], zu);
            }
            return ctl_pwa_bounds_active[r] ? CTL_PWA_SOLVED_ACTIVE : CTL_PWA_SOLVED;
        }
    }
    return CTL_PWA_OUTSIDE;
}
