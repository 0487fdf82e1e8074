/*
 * mpcgen bench driver for TinyMPC's generated C++ (tinympc's code generator, Eigen) on the
 * public benchmark's MPC in TinyMPC's own form: states [x; u_prev], input the move
 * u_k - u_{k-1} (the rate weight is TinyMPC's R, the input bounds are bounds on the state
 * u_prev of knots 1..N), box bounds on the constrained states, N + 1 knots, its reference
 * the states whose outputs are the references (tm_ref, data header). Each solve writes x0 and
 * the reference of every knot into the solver's workspace and solves, warm started from the
 * previous iterates (TinyMPC keeps them). malloc is wrapped to count the heap Eigen takes
 * for the generated (dynamic-size) matrices before main (its workspace; the
 * temporaries of each solve are not counted). Compile with
 * -DBENCH_DATA="file.h" (TM_NX, TM_NP, TM_NW, TM_NY, TM_N, TM_IU, tm_ref) and the sources.
 * Input per instance: p = [x; w; ud; u_prev]. Output: the N moves.
 */
#define _POSIX_C_SOURCE 199309L
#include <cstddef>
#include <cstdlib>
#include "tinympc/tiny_api.hpp"
#include "tinympc/tiny_data.hpp"

#include BENCH_DATA

#define BENCH_NIN TM_NP
#define BENCH_NOUT TM_N
#define BENCH_HEAP
static long bench_heap_bytes;
extern "C" void bench_solve(const double *in);
#include "bench_common.h"

static int counting = 1; /* the static initialisers' allocations: the workspace */

extern "C" {
void *__real_malloc(size_t n);
void *__wrap_malloc(size_t n);
void *__wrap_malloc(size_t n)
{
    if (counting) {
        bench_heap_bytes += (long)n;
    }
    return __real_malloc(n);
}
}

static void bench_setup(const char *problem_file)
{
    (void)problem_file;
    counting = 0;
}

static void bench_reset(void)
{
    TinyWorkspace *w = tiny_solver.work;
    w->x.setZero();
    w->u.setZero();
    w->v.setZero();
    w->vnew.setZero();
    w->z.setZero();
    w->znew.setZero();
    w->g.setZero();
    w->y.setZero();
}

void bench_solve(const double *in)
{
    TinyWorkspace *w = tiny_solver.work;
    int i, k;
    for (i = 0; i < TM_NX; ++i) {
        w->x(i, 0) = in[i];
    }
    w->x(TM_NX, 0) = in[TM_NP - 1];
    for (k = 0; k <= TM_N; ++k) { /* knot k's reference: step k's (knot 0: step 1's) */
        const double *wk = in + TM_NX + (k > 0 ? k - 1 : 0) * TM_NY;
        for (i = 0; i <= TM_NX; ++i) {
            double acc = tm_ref0[i];
            int j;
            for (j = 0; j < TM_NY; ++j) {
                acc += tm_ref[i][j] * wk[j];
            }
            w->Xref(i, k) = acc;
        }
    }
    tiny_solve(&tiny_solver);
}

static void bench_result(double *out, double *status, double *iterations)
{
    int k;
    for (k = 0; k < TM_N; ++k) {
        out[k] = tiny_solver.solution->x(TM_NX, k + 1);
    }
    *status = tiny_solver.solution->solved;
    *iterations = tiny_solver.solution->iter;
}
