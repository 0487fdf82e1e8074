/*
 * mpcgen bench driver for OSQP's generated C (osqp's codegen, embedded mode "vectors") on
 * the public benchmark's condensed QP, prefix cp_: each solve builds f = Fp p + f0 and the
 * sides (cp_build, rendered by public_peers.render_condensed, as in the DAQP driver), updates q, l and u and
 * solves, warm started from the previous x, y (OSQP's warm_starting). Compile with
 * -DBENCH_DATA="file.h" and the generated sources. Input: p. Output: the plan z.
 */
#define _POSIX_C_SOURCE 199309L
#include "osqp.h"
#include "cp_workspace.h"

#include BENCH_DATA

#define BENCH_NIN CP_NP
#define BENCH_NOUT CP_NZ
#include "bench_common.h"

static OSQPFloat zeros_x[CP_NZ], zeros_y[CP_M], f[CP_NZ], lo[CP_M], hi[CP_M];

static void bench_setup(const char *problem_file)
{
    (void)problem_file;
}

static void bench_reset(void)
{
    osqp_warm_start(&cp_solver, zeros_x, zeros_y);
}

void bench_solve(const double *in)
{
    cp_build(in, f, lo, hi);
    osqp_update_data_vec(&cp_solver, f, lo, hi);
    osqp_solve(&cp_solver);
}

static void bench_result(double *out, double *status, double *iterations)
{
    int i;
    for (i = 0; i < CP_NZ; ++i) {
        out[i] = (double)cp_solver.solution->x[i];
    }
    *status = (double)cp_solver.info->status_val;
    *iterations = (double)cp_solver.info->iter;
}
