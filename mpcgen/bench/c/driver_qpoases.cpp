/*
 * mpcgen bench driver for qpOASES (the C++ library as the package registry's cmeel-qpoases
 * ships it) on a controller's QP, min 1/2 z'Hz + f'z, lb <= z <= ub, given as DQ_NB
 * independent blocks (the blocks mpcgen solves). Each block is a qpOASES::QProblemB (simple
 * bounds only), initialised once per sequence with f = 0 (QP_OPTIONS: qpOASES' default
 * options, or its MPC preset with -DQP_MPC; print level none); each solve builds the block's
 * linear term from the instance's parameters (the same plain loop as DAQP's driver,
 * dq_linear) and calls hotstart, which starts from the block's previous active set and
 * factorisation (qpOASES' online active set strategy). The working-set recalculations of
 * the blocks are summed; the status is the worst qpOASES return value of the blocks (0
 * SUCCESSFUL_RETURN).
 *
 * Compile with -DBENCH_DATA="file.h" (the data rendered for the DAQP driver).
 * Input per instance: p. Output: the plan z (DQ_NZ), in the controller's order.
 */
#define _POSIX_C_SOURCE 199309L
#include <qpOASES.hpp>

#include BENCH_DATA

#define BENCH_NIN DQ_NP
#define BENCH_NOUT DQ_NZ
extern "C" void bench_solve(const double *in);
#include "bench_common.h"

#ifndef QP_NWSR
#define QP_NWSR 1000
#endif

static qpOASES::QProblemB *qp[DQ_NB];
static double f[DQ_NZ], z[DQ_NZ];
static int status[DQ_NB], nwsr_used[DQ_NB];

static void bench_setup(const char *problem_file)
{
    (void)problem_file;
}

static void bench_reset(void)
{
    for (int b = 0; b < DQ_NB; ++b) {
        const int n = dq_nz[b], o = dq_zoff[b];
        qpOASES::Options opt;
#ifdef QP_MPC
        opt.setToMPC();
#endif
        opt.printLevel = qpOASES::PL_NONE;
        delete qp[b];
        qp[b] = new qpOASES::QProblemB(n);
        qp[b]->setOptions(opt);
        for (int i = 0; i < n; ++i) {
            f[o + i] = 0.0;
        }
        qpOASES::int_t nwsr = QP_NWSR;
        if (qp[b]->init(dq_H + dq_hoff[b], f + o, dq_lb + o, dq_ub + o, nwsr) !=
            qpOASES::SUCCESSFUL_RETURN) {
            fprintf(stderr, "bench: qpOASES init of block %d failed\n", b);
            exit(3);
        }
    }
}

extern "C" BENCH_NOINLINE void bench_solve(const double *in)
{
    for (int b = 0; b < DQ_NB; ++b) {
        const int o = dq_zoff[b];
        qpOASES::int_t nwsr = QP_NWSR;
        dq_linear(b, in, f + o);
        status[b] = (int)qp[b]->hotstart(f + o, dq_lb + o, dq_ub + o, nwsr);
        nwsr_used[b] = (int)nwsr;
    }
}

static void bench_result(double *out, double *st, double *iterations)
{
    int worst = 0, it = 0;
    for (int b = 0; b < DQ_NB; ++b) {
        qp[b]->getPrimalSolution(z + dq_zoff[b]);
        for (int i = 0; i < dq_nz[b]; ++i) {
            out[dq_rows[dq_zoff[b] + i]] = z[dq_zoff[b] + i];
        }
        if (status[b] != 0 && worst == 0) {
            worst = status[b];
        }
        it += nwsr_used[b];
    }
    *st = worst;
    *iterations = it;
}
