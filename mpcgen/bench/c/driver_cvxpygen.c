/*
 * mpcgen bench driver for cvxpygen's generated C (around OSQP) of the public benchmark's
 * condensed QP with the parameter vector p: each solve sets p entry by entry
 * (cpg_update_p), then cpg_solve (cvxpygen's canonicalization of the changed parameters into
 * OSQP's q, l, u, and OSQP's solve, warm started from the previous solution). Compile with
 * -DBENCH_NP= -DBENCH_NZ= and the generated sources. Input: p. Output: the plan z.
 */
#define _POSIX_C_SOURCE 199309L
#include "cpg_solve.h"
#include "cpg_workspace.h"

#define BENCH_NIN BENCH_NP
#define BENCH_NOUT BENCH_NZ
#include "bench_common.h"

static void bench_setup(const char *problem_file)
{
    (void)problem_file;
}

static void bench_reset(void)
{
}

void bench_solve(const double *in)
{
    int i;
    for (i = 0; i < BENCH_NP; ++i) {
        cpg_update_p(i, in[i]);
    }
    cpg_solve();
}

static void bench_result(double *out, double *status, double *iterations)
{
    int i;
    for (i = 0; i < BENCH_NZ; ++i) {
        out[i] = CPG_Result.prim->z[i];
    }
    *status = 0;
    *iterations = CPG_Result.info->iter;
}
