/*
 * mpcgen bench driver for HPIPM's dense QP solver (libhpipm, libblasfeo of the package
 * registry's comma-deps-acados) on the public benchmark's condensed QP,
 * min 1/2 z'Hz + f'z, lo <= G z <= hi: the first CP_MS rows bound one move each (z[i],
 * HPIPM's box constraints, idxb = i), the rest are general rows (HPIPM's C, lg, ug). Set up
 * once per sequence; each solve builds f and the sides (cp_build, the plain loops every
 * driver of this benchmark uses), sets g, the bounds and the general sides and solves. The
 * mode and tolerances come from HP_MODE, HP_TOL, HP_WARM, HP_ITER_MAX (compile time).
 * Input per instance: p. Output: the plan z.
 */
#define _POSIX_C_SOURCE 199309L
#include "hpipm_d_dense_qp.h"
#include "hpipm_d_dense_qp_dim.h"
#include "hpipm_d_dense_qp_ipm.h"
#include "hpipm_d_dense_qp_sol.h"

#include BENCH_DATA

#define BENCH_NIN CP_NP
#define BENCH_NOUT CP_NZ
#include "bench_common.h"

#define CP_NG (CP_M - CP_MS)

static struct d_dense_qp_dim dim;
static struct d_dense_qp qp;
static struct d_dense_qp_sol sol;
static struct d_dense_qp_ipm_arg arg;
static struct d_dense_qp_ipm_ws ws;
static void *wsmem;
static double f[CP_NZ], lo[CP_M], hi[CP_M], Ccol[CP_NG > 0 ? CP_NG * CP_NZ : 1];
static int idxb[CP_MS > 0 ? CP_MS : 1];

static void *bench_alloc(hpipm_size_t size)
{
    void *p = calloc(1, (size_t)size + 64);
    if (p == NULL) {
        fprintf(stderr, "bench: out of memory\n");
        exit(3);
    }
    return p;
}

static void bench_setup(const char *problem_file)
{
    int i, j;
    (void)problem_file;
    d_dense_qp_dim_create(&dim, bench_alloc(d_dense_qp_dim_memsize()));
    d_dense_qp_dim_set_all(CP_NZ, 0, CP_MS, CP_NG, 0, 0, &dim);
    d_dense_qp_create(&dim, &qp, bench_alloc(d_dense_qp_memsize(&dim)));
    d_dense_qp_sol_create(&dim, &sol, bench_alloc(d_dense_qp_sol_memsize(&dim)));
    d_dense_qp_ipm_arg_create(&dim, &arg, bench_alloc(d_dense_qp_ipm_arg_memsize(&dim)));
    for (i = 0; i < CP_MS; ++i) {
        idxb[i] = i;
    }
    for (i = 0; i < CP_NG; ++i) { /* cp_A is row-major (CP_NG x CP_NZ); HPIPM's C column-major */
        for (j = 0; j < CP_NZ; ++j) {
            Ccol[j * CP_NG + i] = cp_A[i * CP_NZ + j];
        }
    }
}

static void bench_reset(void)
{
    double tol = HP_TOL;
    int iter_max = HP_ITER_MAX, warm = HP_WARM;
    memset(f, 0, sizeof f);
    memcpy(lo, cp_lo0, sizeof lo);
    memcpy(hi, cp_hi0, sizeof hi);
    d_dense_qp_set_H(cp_H, &qp);
    d_dense_qp_set_g(f, &qp);
    d_dense_qp_set_idxb(idxb, &qp);
    d_dense_qp_set_lb(lo, &qp);
    d_dense_qp_set_ub(hi, &qp);
    if (CP_NG > 0) {
        d_dense_qp_set_C(Ccol, &qp);
        d_dense_qp_set_lg(lo + CP_MS, &qp);
        d_dense_qp_set_ug(hi + CP_MS, &qp);
    }
    d_dense_qp_ipm_arg_set_default(HP_MODE, &arg);
    d_dense_qp_ipm_arg_set_iter_max(&iter_max, &arg);
    d_dense_qp_ipm_arg_set_tol_stat(&tol, &arg);
    d_dense_qp_ipm_arg_set_tol_eq(&tol, &arg);
    d_dense_qp_ipm_arg_set_tol_ineq(&tol, &arg);
    d_dense_qp_ipm_arg_set_tol_comp(&tol, &arg);
    d_dense_qp_ipm_arg_set_warm_start(&warm, &arg);
    free(wsmem);
    wsmem = bench_alloc(d_dense_qp_ipm_ws_memsize(&dim, &arg));
    d_dense_qp_ipm_ws_create(&dim, &arg, &ws, wsmem);
}

void bench_solve(const double *in)
{
    cp_build(in, f, lo, hi);
    d_dense_qp_set_g(f, &qp);
    d_dense_qp_set_lb(lo, &qp);
    d_dense_qp_set_ub(hi, &qp);
    if (CP_NG > 0) {
        d_dense_qp_set_lg(lo + CP_MS, &qp);
        d_dense_qp_set_ug(hi + CP_MS, &qp);
    }
    d_dense_qp_ipm_solve(&qp, &sol, &arg, &ws);
}

static void bench_result(double *out, double *status, double *iterations)
{
    int st = 0, it = 0;
    d_dense_qp_sol_get_v(&sol, out);
    d_dense_qp_ipm_get_status(&ws, &st);
    d_dense_qp_ipm_get_iter(&ws, &it);
    *status = st;
    *iterations = it;
}
