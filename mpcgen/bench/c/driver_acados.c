/*
 * mpcgen bench driver for a controller posed as an acados OCP (acados' generated solver,
 * mpcgen/bench/acados/ocp_codegen.py: the same linear model, cost, bounds and horizon;
 * SQP-RTI, one iteration, HPIPM with full or partial condensing). The solver is created once
 * per sequence and keeps its iterate between solves (its warm start). Each solve sets the
 * instance's x_0 (the bounds of stage 0), the references of every stage, yref_k = [w_k; u^d]
 * for k = 0..N-1 (the output part of stage 0 has weight 0) and yref_N = w_N, and solves; the
 * plan is the N moves. The status is acados' (0 success, 2 the QP solver's iteration cap,
 * ...), the iterations those of HPIPM in the one QP.
 *
 * Compile with -DAC_NAME=prefix of the generated solver, -DAC_HEADER="acados_solver_...h",
 * -DAC_NX, -DAC_NU, -DAC_NY, -DAC_N, and the generated sources.
 * Input per instance: p = [x; w (N ny); ud]. Output: the plan (N nu).
 */
#define _POSIX_C_SOURCE 199309L
#include "acados_c/ocp_nlp_interface.h"
#include AC_HEADER

#define AC_NP (AC_NX + AC_N * AC_NY + AC_NU)
#define BENCH_NIN AC_NP
#define BENCH_NOUT (AC_N * AC_NU)
#include "bench_common.h"

#define AC_CAT2(a, b) a##b
#define AC_CAT(a, b) AC_CAT2(a, b)
#define AC_FN(f) AC_CAT(AC_NAME, f)

static AC_CAT(AC_NAME, _solver_capsule) *cap;
static ocp_nlp_config *cfg;
static ocp_nlp_dims *dims;
static ocp_nlp_in *nin;
static ocp_nlp_out *nout;
static ocp_nlp_solver *solver;
static int last_status;

static void bench_setup(const char *problem_file)
{
    (void)problem_file;
}

static void bench_reset(void)
{
    if (cap != NULL) {
        AC_FN(_acados_free)(cap);
        AC_FN(_acados_free_capsule)(cap);
    }
    cap = AC_FN(_acados_create_capsule)();
    if (cap == NULL || AC_FN(_acados_create)(cap) != 0) {
        fprintf(stderr, "bench: acados create failed\n");
        exit(3);
    }
    cfg = AC_FN(_acados_get_nlp_config)(cap);
    dims = AC_FN(_acados_get_nlp_dims)(cap);
    nin = AC_FN(_acados_get_nlp_in)(cap);
    nout = AC_FN(_acados_get_nlp_out)(cap);
    solver = AC_FN(_acados_get_nlp_solver)(cap);
}

void bench_solve(const double *in)
{
    double x0[AC_NX], yref[AC_NY + AC_NU];
    const double *w = in + AC_NX, *ud = in + AC_NX + AC_N * AC_NY;
    int k, i;
    for (i = 0; i < AC_NX; ++i) {
        x0[i] = in[i];
    }
    ocp_nlp_constraints_model_set(cfg, dims, nin, 0, "lbx", x0);
    ocp_nlp_constraints_model_set(cfg, dims, nin, 0, "ubx", x0);
    for (k = 0; k < AC_N; ++k) {
        for (i = 0; i < AC_NY; ++i) {
            yref[i] = k > 0 ? w[(k - 1) * AC_NY + i] : 0.0;
        }
        for (i = 0; i < AC_NU; ++i) {
            yref[AC_NY + i] = ud[i];
        }
        ocp_nlp_cost_model_set(cfg, dims, nin, k, "yref", yref);
    }
    ocp_nlp_cost_model_set(cfg, dims, nin, AC_N, "yref", (void *)(w + (AC_N - 1) * AC_NY));
    last_status = AC_FN(_acados_solve)(cap);
}

static void bench_result(double *out, double *status, double *iterations)
{
    int k, qp_iter = 0;
    for (k = 0; k < AC_N; ++k) {
        ocp_nlp_out_get(cfg, dims, nout, k, "u", out + k * AC_NU);
    }
    ocp_nlp_get(cfg, solver, "qp_iter", &qp_iter);
    *status = last_status;
    *iterations = qp_iter;
}
