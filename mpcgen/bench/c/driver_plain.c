/*
 * mpcgen bench driver for the baseline of the explicit law: a plain C loop over the same
 * gain matrix, u = K [x; w; ud] + k0, K the first NU rows of G (rendered by mpcgen bench
 * into plain_NAME.c). Compile with -DB_NX= -DB_NW= -DB_NU= and plain_NAME.c.
 */
#define _POSIX_C_SOURCE 199309L

#define BENCH_NIN (B_NX + B_NW + B_NU)
#define BENCH_NOUT B_NU
#include "bench_common.h"

void plain_explicit(const double *x, const double *w, const double *ud, double *u);

static double u[B_NU];

static void bench_setup(const char *problem_file)
{
    (void)problem_file;
}

static void bench_reset(void)
{
}

void bench_solve(const double *in)
{
    plain_explicit(in, in + B_NX, in + B_NX + B_NW, u);
}

static void bench_result(double *out, double *status, double *iterations)
{
    int i;
    for (i = 0; i < B_NU; ++i) {
        out[i] = u[i];
    }
    *status = 0;
    *iterations = 0;
}
