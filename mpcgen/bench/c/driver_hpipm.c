/*
 * mpcgen bench driver for HPIPM's dense QP solver (libhpipm and libblasfeo as the package
 * registry's comma-deps-acados ships them) on a controller's QP, min 1/2 z'Hz + f'z,
 * lb <= z <= ub, given as DQ_NB independent blocks (the blocks mpcgen solves). Each block is
 * its own dense QP (nv = nb = its size, no equalities, no general constraints) whose H,
 * bounds and interior-point arguments are set up once per sequence; each solve builds the
 * block's linear term from the instance's parameters (the same plain loop as DAQP's driver,
 * dq_linear), sets g and solves. The mode and tolerances are HP_MODE, HP_TOL (stationarity,
 * complementarity), HP_WARM (HPIPM's warm_start: 1 starts from the previous solution) and
 * HP_ITER_MAX, given at compile time. The iterations of the blocks are summed; the status
 * is the largest HPIPM status of the blocks (0 success, 1 max iterations, ...).
 *
 * Compile with -DBENCH_DATA="file.h" (the data rendered for the DAQP driver).
 * Input per instance: p. Output: the plan z (DQ_NZ), in the controller's order.
 */
#define _POSIX_C_SOURCE 199309L
#include "hpipm_d_dense_qp.h"
#include "hpipm_d_dense_qp_dim.h"
#include "hpipm_d_dense_qp_ipm.h"
#include "hpipm_d_dense_qp_sol.h"

#include BENCH_DATA

#define BENCH_NIN DQ_NP
#define BENCH_NOUT DQ_NZ
#include "bench_common.h"

#ifndef HP_MODE
#define HP_MODE SPEED
#endif
#ifndef HP_TOL
#define HP_TOL 1e-12
#endif
#ifndef HP_WARM
#define HP_WARM 0
#endif
#ifndef HP_ITER_MAX
#define HP_ITER_MAX 50
#endif

static struct d_dense_qp_dim dim[DQ_NB];
static struct d_dense_qp qp[DQ_NB];
static struct d_dense_qp_sol sol[DQ_NB];
static struct d_dense_qp_ipm_arg arg[DQ_NB];
static struct d_dense_qp_ipm_ws ws[DQ_NB];
static void *mem[DQ_NB][5];
static double f[DQ_NZ], z[DQ_NZ];
static int idxb[DQ_NZ];
static int status[DQ_NB], iters[DQ_NB];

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
    int b, i;
    (void)problem_file;
    for (b = 0; b < DQ_NB; ++b) {
        const int n = dq_nz[b];
        mem[b][0] = bench_alloc(d_dense_qp_dim_memsize());
        d_dense_qp_dim_create(&dim[b], mem[b][0]);
        d_dense_qp_dim_set_all(n, 0, n, 0, 0, 0, &dim[b]);
        mem[b][1] = bench_alloc(d_dense_qp_memsize(&dim[b]));
        d_dense_qp_create(&dim[b], &qp[b], mem[b][1]);
        mem[b][2] = bench_alloc(d_dense_qp_sol_memsize(&dim[b]));
        d_dense_qp_sol_create(&dim[b], &sol[b], mem[b][2]);
        mem[b][3] = bench_alloc(d_dense_qp_ipm_arg_memsize(&dim[b]));
        d_dense_qp_ipm_arg_create(&dim[b], &arg[b], mem[b][3]);
        mem[b][4] = NULL;
    }
    for (i = 0; i < DQ_NZ; ++i) {
        idxb[i] = 0;
    }
}

static void bench_reset(void)
{
    int b, i;
    for (b = 0; b < DQ_NB; ++b) {
        const int n = dq_nz[b], o = dq_zoff[b];
        double tol = HP_TOL, tol_eq = HP_TOL;
        int iter_max = HP_ITER_MAX, warm = HP_WARM;
        for (i = 0; i < n; ++i) {
            idxb[o + i] = i;
            f[o + i] = 0.0;
        }
        /* H is symmetric: column-major and row-major storage are the same */
        d_dense_qp_set_H(dq_H + dq_hoff[b], &qp[b]);
        d_dense_qp_set_g(f + o, &qp[b]);
        d_dense_qp_set_idxb(idxb + o, &qp[b]);
        d_dense_qp_set_lb(dq_lb + o, &qp[b]);
        d_dense_qp_set_ub(dq_ub + o, &qp[b]);
        d_dense_qp_ipm_arg_set_default(HP_MODE, &arg[b]);
        d_dense_qp_ipm_arg_set_iter_max(&iter_max, &arg[b]);
        d_dense_qp_ipm_arg_set_tol_stat(&tol, &arg[b]);
        d_dense_qp_ipm_arg_set_tol_eq(&tol_eq, &arg[b]);
        d_dense_qp_ipm_arg_set_tol_ineq(&tol, &arg[b]);
        d_dense_qp_ipm_arg_set_tol_comp(&tol, &arg[b]);
        d_dense_qp_ipm_arg_set_warm_start(&warm, &arg[b]);
        free(mem[b][4]);
        mem[b][4] = bench_alloc(d_dense_qp_ipm_ws_memsize(&dim[b], &arg[b]));
        d_dense_qp_ipm_ws_create(&dim[b], &arg[b], &ws[b], mem[b][4]);
    }
}

void bench_solve(const double *in)
{
    int b;
    for (b = 0; b < DQ_NB; ++b) {
        dq_linear(b, in, f + dq_zoff[b]);
        d_dense_qp_set_g(f + dq_zoff[b], &qp[b]);
        d_dense_qp_ipm_solve(&qp[b], &sol[b], &arg[b], &ws[b]);
    }
}

static void bench_result(double *out, double *st, double *iterations)
{
    int b, i, worst = 0, it = 0;
    for (b = 0; b < DQ_NB; ++b) {
        d_dense_qp_sol_get_v(&sol[b], z + dq_zoff[b]);
        d_dense_qp_ipm_get_status(&ws[b], &status[b]);
        d_dense_qp_ipm_get_iter(&ws[b], &iters[b]);
        for (i = 0; i < dq_nz[b]; ++i) {
            out[dq_rows[dq_zoff[b] + i]] = z[dq_zoff[b] + i];
        }
        if (status[b] > worst) {
            worst = status[b];
        }
        it += iters[b];
    }
    *st = worst;
    *iterations = it;
}
