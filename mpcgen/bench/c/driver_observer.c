/*
 * mpcgen bench driver for a generated observer: NAME_observer_update.
 * Compile with -DBENCH_CTL=name -DBENCH_CTLU=NAME, NAME_observer.c.
 * Input per step: [fresh; y (NM); u (NU)]. Output: the estimate x (NS).
 */
#define _POSIX_C_SOURCE 199309L
#include BENCH_HEADER

#define BENCH_CAT2_(a, b) a##b
#define BENCH_CAT_(a, b) BENCH_CAT2_(a, b)
#define CTL_(s) BENCH_CAT_(BENCH_CTL, s)
#define CTLU_(s) BENCH_CAT_(BENCH_CTLU, s)

#define B_NS CTLU_(_OBS_NS)
#define B_NM CTLU_(_OBS_NM)
#define B_NU CTLU_(_OBS_NU)

#define BENCH_NIN (1 + B_NM + B_NU)
#define BENCH_NOUT B_NS

#include "bench_common.h"

static CTL_(_observer) obs;
static int last_status;

static void bench_setup(const char *problem_file)
{
    (void)problem_file;
    CTL_(_observer_init)(&obs, 0);
}

static void bench_reset(void)
{
    CTL_(_observer_init)(&obs, 0);
}

void bench_solve(const double *in)
{
    last_status = CTL_(_observer_update)(&obs, in + 1, in[0] != 0.0, in + 1 + B_NM);
}

static void bench_result(double *out, double *status, double *iterations)
{
    int i;
    for (i = 0; i < B_NS; ++i) {
        out[i] = obs.x[i];
    }
    *status = last_status;
    *iterations = 0;
}

