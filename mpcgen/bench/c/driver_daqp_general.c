/*
 * mpcgen bench driver for DAQP on the public benchmark's condensed QP,
 * min 1/2 z'Hz + f'z, lo <= G z <= hi: the first CP_MS rows are bounds on one move each
 * (DAQP's simple bounds), the rest general rows (DAQP's A). Default settings, set up once
 * per sequence; each solve builds f = Fp p + f0 and the sides lo0 + E q, hi0 + E q
 * (q = [x; u_prev]; cp_build, plain loops with compile-time sizes), updates the
 * LDP's v and d and solves (-DDQ_PRIMAL_TOL= tightens the primal tolerance), warm started from the previous working set (DAQP keeps it).
 * malloc and calloc are wrapped (-Wl,--wrap=malloc,--wrap=calloc) to count the heap DAQP
 * takes (its workspace). Input per instance: p. Output: the plan z.
 */
#define _POSIX_C_SOURCE 199309L
#include <stddef.h>
#include "api.h"
#include "utils.h"

#include BENCH_DATA

#define BENCH_NIN CP_NP
#define BENCH_NOUT CP_NZ
#define BENCH_HEAP
static long bench_heap_bytes;
#include "bench_common.h"

void *__real_malloc(size_t n);
void *__real_calloc(size_t k, size_t n);
void *__wrap_malloc(size_t n);
void *__wrap_calloc(size_t k, size_t n);
static int counting;

void *__wrap_malloc(size_t n)
{
    if (counting) {
        bench_heap_bytes += (long)n;
    }
    return __real_malloc(n);
}

void *__wrap_calloc(size_t k, size_t n)
{
    if (counting) {
        bench_heap_bytes += (long)(k * n);
    }
    return __real_calloc(k, n);
}

static DAQPProblem qp;
static DAQPSettings settings;
static DAQPWorkspace work;
static DAQPResult res;
static double f[CP_NZ], lo[CP_M], hi[CP_M], x[CP_NZ], lam[CP_M];
static int have_work;

static void bench_setup(const char *problem_file)
{
    (void)problem_file;
}

static void bench_reset(void)
{
    int flag;
    if (have_work) {
        work.settings = NULL; /* ours, not the workspace's */
        free_daqp_workspace(&work);
        free_daqp_ldp(&work);
    }
    memset(&work, 0, sizeof work);
    memset(&qp, 0, sizeof qp);
    daqp_default_settings(&settings);
#ifdef DQ_PRIMAL_TOL
    settings.primal_tol = DQ_PRIMAL_TOL; /* tightened (the bench's tuned variant) */
#endif
    work.settings = &settings;
    qp.n = CP_NZ;
    qp.m = CP_M;
    qp.ms = CP_MS;
    qp.H = cp_H;
    qp.f = f;
    qp.A = cp_A;
    qp.blower = lo;
    qp.bupper = hi;
    qp.sense = NULL;
    memcpy(lo, cp_lo0, sizeof lo);
    memcpy(hi, cp_hi0, sizeof hi);
    memset(f, 0, sizeof f);
    bench_heap_bytes = 0;
    counting = 1;
    flag = setup_daqp(&qp, &work, NULL);
    counting = 0;
    if (flag < 0) {
        fprintf(stderr, "bench: DAQP setup failed (%d)\n", flag);
        exit(3);
    }
    res.x = x;
    res.lam = lam;
    have_work = 1;
}

void bench_solve(const double *in)
{
    cp_build(in, f, lo, hi);
    daqp_update_ldp(DAQP_UPDATE_v + DAQP_UPDATE_d, &work, &qp);
    daqp_solve(&res, &work);
}

static void bench_result(double *out, double *status, double *iterations)
{
    int i;
    for (i = 0; i < CP_NZ; ++i) {
        out[i] = x[i];
    }
    *status = res.exitflag;
    *iterations = res.iter;
}
