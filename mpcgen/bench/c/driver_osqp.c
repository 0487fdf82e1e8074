/*
 * mpcgen bench driver for OSQP's generated C (osqp's codegen, embedded mode 1 "vectors"):
 * each solve updates q and solves, warm started from the previous x, y (OSQP's
 * warm_starting). Compile with -DBENCH_NZ= -DBENCH_SOLVER=NAME_solver
 * -DBENCH_WORKSPACE_H='"NAME_workspace.h"' and the generated sources. Input: f.
 */
#define _POSIX_C_SOURCE 199309L
#include "osqp.h"
#include BENCH_WORKSPACE_H

#define BENCH_NIN BENCH_NZ
#define BENCH_NOUT BENCH_NZ
#include "bench_common.h"

static OSQPFloat zeros_x[BENCH_NZ], zeros_y[BENCH_NZ], q[BENCH_NZ];
static OSQPInt last_exit;

static void bench_setup(const char *problem_file)
{
    (void)problem_file;
}

static void bench_reset(void)
{
    osqp_warm_start(&BENCH_SOLVER, zeros_x, zeros_y);
}

void bench_solve(const double *in)
{
    int i;
    for (i = 0; i < BENCH_NZ; ++i) {
        q[i] = (OSQPFloat)in[i];
    }
    osqp_update_data_vec(&BENCH_SOLVER, q, OSQP_NULL, OSQP_NULL);
    last_exit = osqp_solve(&BENCH_SOLVER);
}

static void bench_result(double *out, double *status, double *iterations)
{
    int i;
    for (i = 0; i < BENCH_NZ; ++i) {
        out[i] = (double)BENCH_SOLVER.solution->x[i];
    }
    *status = (double)BENCH_SOLVER.info->status_val;
    *iterations = (double)BENCH_SOLVER.info->iter;
    (void)last_exit;
}
