/*
 * mpcgen bench driver for qpOASES (the C++ library of the package registry's cmeel-qpoases)
 * on the public benchmark's condensed QP, min 1/2 z'Hz + f'z, lo <= G z <= hi: the first
 * CP_MS rows bound one move each (z[i]: qpOASES' bounds lb, ub; the other moves are free),
 * the rest are general rows (qpOASES' A, lbA, ubA). A qpOASES::QProblem, default options
 * (print level none), initialised once per sequence; each solve builds f and the sides
 * (cp_build, the plain loops every driver of this benchmark uses) and hotstarts from the
 * previous active set and factorisation.
 * Input per instance: p. Output: the plan z.
 */
#define _POSIX_C_SOURCE 199309L
#include <qpOASES.hpp>

#include BENCH_DATA

#define BENCH_NIN CP_NP
#define BENCH_NOUT CP_NZ
extern "C" void bench_solve(const double *in);
#include "bench_common.h"

#define CP_NG (CP_M - CP_MS)
#ifndef QP_NWSR
#define QP_NWSR 1000
#endif

static qpOASES::QProblem *qp;
static double f[CP_NZ], lo[CP_M], hi[CP_M], lb[CP_NZ], ub[CP_NZ];
static int status, nwsr_used;

static void bench_setup(const char *problem_file)
{
    (void)problem_file;
}

static void to_bounds(void)
{
    for (int i = 0; i < CP_NZ; ++i) {
        lb[i] = i < CP_MS ? lo[i] : -1e20;
        ub[i] = i < CP_MS ? hi[i] : 1e20;
    }
}

static void bench_reset(void)
{
    qpOASES::Options opt;
    opt.printLevel = qpOASES::PL_NONE;
    delete qp;
    qp = new qpOASES::QProblem(CP_NZ, CP_NG);
    qp->setOptions(opt);
    memset(f, 0, sizeof f);
    memcpy(lo, cp_lo0, sizeof lo);
    memcpy(hi, cp_hi0, sizeof hi);
    to_bounds();
    qpOASES::int_t nwsr = QP_NWSR;
    if (qp->init(cp_H, f, cp_A, lb, ub, lo + CP_MS, hi + CP_MS, nwsr) != qpOASES::SUCCESSFUL_RETURN) {
        fprintf(stderr, "bench: qpOASES init failed\n");
        exit(3);
    }
}

extern "C" BENCH_NOINLINE void bench_solve(const double *in)
{
    qpOASES::int_t nwsr = QP_NWSR;
    cp_build(in, f, lo, hi);
    to_bounds();
    status = (int)qp->hotstart(f, lb, ub, lo + CP_MS, hi + CP_MS, nwsr);
    nwsr_used = (int)nwsr;
}

static void bench_result(double *out, double *st, double *iterations)
{
    qp->getPrimalSolution(out);
    *st = status;
    *iterations = nwsr_used;
}
