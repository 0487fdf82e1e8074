/*
 * mpcgen bench driver for a generated controller with general constraints (NAME_qp of
 * templates/controller_general.c), the public constrained benchmark. Compile with
 * -DBENCH_CTL=name -DBENCH_CTLU=NAME -DBENCH_HEADER='"name.h"' and NAME.c.
 * Input per instance: p = [x; w; ud; u_prev] (NAME_NP + NAME_NU doubles): u_prev, the input
 * applied before the instance, is copied into the workspace in the timed region. Output:
 * the plan (ws.z: the NZ moves, within the input bounds; move 0 is the applied input).
 */
#define _POSIX_C_SOURCE 199309L
#include BENCH_HEADER

#define BENCH_CAT2_(a, b) a##b
#define BENCH_CAT_(a, b) BENCH_CAT2_(a, b)
#define CTL_(s) BENCH_CAT_(BENCH_CTL, s)
#define CTLU_(s) BENCH_CAT_(BENCH_CTLU, s)

#define B_NX CTLU_(_NX)
#define B_NU CTLU_(_NU)
#define B_NY CTLU_(_NY)
#define B_N CTLU_(_N)
#define B_NZ CTLU_(_NZ)
#define B_NP CTLU_(_NP)

#define BENCH_NIN (B_NP + B_NU)
#define BENCH_NOUT B_NZ

#include "bench_common.h"

static CTL_(_workspace) ws;
static mpcgen_real u[B_NU];
static int last_status;

static void bench_setup(const char *problem_file)
{
    (void)problem_file;
    CTL_(_init)(&ws);
}

static void bench_reset(void)
{
    CTL_(_init)(&ws);
}

void bench_solve(const double *in)
{
    int a;
    for (a = 0; a < B_NU; ++a) {
        ws.u_prev[a] = in[B_NP + a];
    }
    last_status = CTL_(_qp)(&ws, in, in + B_NX, in + B_NX + B_N * B_NY, u);
}

static void bench_result(double *out, double *status, double *iterations)
{
    int i;
    for (i = 0; i < B_NZ; ++i) {
        out[i] = ws.z[i];
    }
    *iterations = ws.iterations;
    *status = last_status;
}
