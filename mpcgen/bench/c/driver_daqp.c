/*
 * mpcgen bench driver for DAQP (compiled from the daqp source distribution at run time) on
 * a controller's QP, min 1/2 z'Hz + f'z, lb <= z <= ub, given as DQ_NB independent blocks
 * (DQ_NB = 1: the whole QP). Each block is its own DAQP problem with simple bounds (m = ms =
 * its size, no A), default settings, set up once per sequence; each solve builds the
 * block's linear term from the instance's parameters, f_b = F4_b + F_b p[pmap_b] (a plain
 * loop with compile-time sizes), updates the LDP's v and d and solves, warm started from
 * the block's previous working set (DAQP keeps it between solves). The iterations of the
 * blocks are summed; the status is the least exit flag of the blocks.
 *
 * Compile with -DBENCH_DATA="file.h", the data rendered by mpcgen bench: DQ_NB, DQ_NZ
 * (all variables), DQ_NP (parameters p = [x; w; ud]), per block dq_nz[], dq_rows[] (its
 * variables in the controller's z), its H (row-major), lb, ub in dq_H/dq_lb/dq_ub at the
 * offsets dq_hoff[]/dq_zoff[], and void dq_linear(int b, const double *p, double *f).
 * Input per instance: p. Output: the plan z (DQ_NZ), in the controller's order.
 */
#define _POSIX_C_SOURCE 199309L
#include "api.h"
#include "utils.h"

#include BENCH_DATA

#define BENCH_NIN DQ_NP
#define BENCH_NOUT DQ_NZ
#include "bench_common.h"

static DAQPProblem qp[DQ_NB];
static DAQPSettings settings[DQ_NB];
static DAQPWorkspace work[DQ_NB];
static DAQPResult res[DQ_NB];
static double f[DQ_NZ], x[DQ_NZ], lam[DQ_NZ];
static int have_work;

static void bench_setup(const char *problem_file)
{
    (void)problem_file;
}

static void bench_reset(void)
{
    int b;
    for (b = 0; b < DQ_NB; ++b) {
        const int o = dq_zoff[b];
        int flag;
        if (have_work) {
            work[b].settings = NULL; /* ours, not the workspace's */
            free_daqp_workspace(&work[b]);
            free_daqp_ldp(&work[b]);
        }
        memset(&work[b], 0, sizeof work[b]);
        memset(&qp[b], 0, sizeof qp[b]);
        daqp_default_settings(&settings[b]);
        work[b].settings = &settings[b];
        qp[b].n = dq_nz[b];
        qp[b].m = dq_nz[b];
        qp[b].ms = dq_nz[b];
        qp[b].H = dq_H + dq_hoff[b];
        qp[b].f = f + o;
        qp[b].A = NULL;
        qp[b].blower = dq_lb + o;
        qp[b].bupper = dq_ub + o;
        qp[b].sense = NULL;
        memset(f + o, 0, sizeof(double) * (size_t)dq_nz[b]);
        flag = setup_daqp(&qp[b], &work[b], NULL);
        if (flag < 0) {
            fprintf(stderr, "bench: DAQP setup of block %d failed (%d)\n", b, flag);
            exit(3);
        }
        res[b].x = x + o;
        res[b].lam = lam + o;
    }
    have_work = 1;
}

void bench_solve(const double *in)
{
    int b;
    for (b = 0; b < DQ_NB; ++b) {
        dq_linear(b, in, f + dq_zoff[b]);
        daqp_update_ldp(DAQP_UPDATE_v, &work[b], &qp[b]);
        daqp_solve(&res[b], &work[b]);
    }
}

static void bench_result(double *out, double *status, double *iterations)
{
    int b, i, flag = res[0].exitflag, iter = 0;
    for (b = 0; b < DQ_NB; ++b) {
        for (i = 0; i < dq_nz[b]; ++i) {
            out[dq_rows[dq_zoff[b] + i]] = x[dq_zoff[b] + i];
        }
        if (res[b].exitflag < flag) {
            flag = res[b].exitflag;
        }
        iter += res[b].iter;
    }
    *status = flag;
    *iterations = iter;
}
