/*
 * mpcgen bench driver for DAQP (compiled from the daqp source distribution at run time):
 * min 1/2 z'Hz + f'z, lb <= z <= ub as DAQP simple bounds (m = ms = NZ, no A), default
 * settings, set up once; each solve updates f (the LDP's v and d) and solves, warm started
 * from the previous working set. Compile with -DBENCH_NZ=.
 * PROBLEM file: H (NZ*NZ, row major), lb (NZ), ub (NZ) as doubles. Input per instance: f.
 */
#define _POSIX_C_SOURCE 199309L
#include "api.h"
#include "utils.h"

#define BENCH_NIN BENCH_NZ
#define BENCH_NOUT BENCH_NZ
#include "bench_common.h"

static DAQPProblem qp;
static DAQPSettings settings;
static DAQPWorkspace work;
static DAQPResult res;
static double *prob, f[BENCH_NZ], x[BENCH_NZ], lam[BENCH_NZ];
static int setup_flag, have_work;

static void bench_setup(const char *problem_file)
{
    prob = bench_read(problem_file, (long)BENCH_NZ * BENCH_NZ + 2L * BENCH_NZ);
}

static void bench_reset(void)
{
    if (have_work) {
        work.settings = NULL; /* ours, not the workspace's */
        free_daqp_workspace(&work);
        free_daqp_ldp(&work);
    }
    memset(&work, 0, sizeof work);
    memset(&qp, 0, sizeof qp);
    memset(f, 0, sizeof f);
    daqp_default_settings(&settings);
    work.settings = &settings;
    qp.n = BENCH_NZ;
    qp.m = BENCH_NZ;
    qp.ms = BENCH_NZ;
    qp.H = prob;
    qp.f = f;
    qp.A = NULL;
    qp.blower = prob + BENCH_NZ * BENCH_NZ;
    qp.bupper = prob + BENCH_NZ * BENCH_NZ + BENCH_NZ;
    qp.sense = NULL;
    setup_flag = setup_daqp(&qp, &work, NULL);
    if (setup_flag < 0) {
        fprintf(stderr, "bench: DAQP setup failed (%d)\n", setup_flag);
        exit(3);
    }
    have_work = 1;
    res.x = x;
    res.lam = lam;
}

void bench_solve(const double *in)
{
    memcpy(f, in, sizeof f);
    daqp_update_ldp(DAQP_UPDATE_v, &work, &qp);
    daqp_solve(&res, &work);
}

static void bench_result(double *out, double *status, double *iterations)
{
    memcpy(out, x, sizeof x);
    *status = res.exitflag;
    *iterations = res.iter;
}
