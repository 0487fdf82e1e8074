/*
 * mpcgen bench driver for a generated controller: NAME_explicit or NAME_qp.
 * Compile with -DBENCH_CTL=name -DBENCH_CTLU=NAME -DBENCH_LAW_QP=0|1 and NAME.c.
 * Input per instance: p = [x; w; ud] (NAME_NP doubles). Output: the plan z (NZ) for the
 * QP, the first move u (NU) for the explicit law.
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

#define BENCH_NIN B_NP
#if BENCH_LAW_QP
#define BENCH_NOUT B_NZ
#else
#define BENCH_NOUT B_NU
#endif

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
#if BENCH_LAW_QP
    last_status = CTL_(_qp)(&ws, in, in + B_NX, in + B_NX + B_N * B_NY, u);
#else
    last_status = CTL_(_explicit)(in, in + B_NX, in + B_NX + B_N * B_NY, u);
#endif
}

static void bench_result(double *out, double *status, double *iterations)
{
    int i;
#if BENCH_LAW_QP
    for (i = 0; i < B_NZ; ++i) {
        out[i] = ws.z[i];
    }
    *iterations = ws.iterations;
#else
    for (i = 0; i < B_NU; ++i) {
        out[i] = u[i];
    }
    *iterations = 0;
#endif
    *status = last_status;
}
