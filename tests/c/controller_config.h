/*
 * A configuration of templates/controller.c for compiling it on its own (tests/
 * test_solver_template.py): what NAME.h and the data of NAME.c give it, for a controller of
 * one state, one input and one output, N = 2, one block, spelled with the template's own
 * names (ctl_X, CTL_X); and the two functions the generator writes after the template.
 */
#ifndef CONTROLLER_CONFIG_H
#define CONTROLLER_CONFIG_H

#include "solver_config.h"

/* what NAME.h gives */
#define CTL_NX 1
#define CTL_NU 1
#define CTL_NY 1
#define CTL_N 2
#define CTL_NZ 2
#define CTL_NP 4
#define CTL_MAX_ITER 10
#define CTL_NBLOCKS 1
#define CTL_NZB 2
#define CTL_NL 3
#define CTL_SOLVED 0
#define CTL_SOLVED_ACTIVE 1
#define CTL_MAX_ITER_REACHED 2
#define CTL_OUT_OF_BOUNDS 3
#define CTL_BAD_INPUT (-1)
#define CTL_NUMERICAL_ERROR (-2)
typedef struct {
    signed char active[CTL_NZ];
    mpcgen_real z[CTL_NZ];
    mpcgen_real u_min[CTL_NU];
    mpcgen_real u_max[CTL_NU];
    mpcgen_real u_safe[CTL_NU];
    int iterations;
    int max_iter;
    int warm_start;
    int internal_i[CTL_NZ + CTL_NBLOCKS];
    signed char internal_c[CTL_NZ];
    mpcgen_real internal_r[2 * CTL_NZ + 4 * CTL_NZB + CTL_NL + 4 * CTL_NU];
} ctl_workspace;

/* the configuration NAME.c defines */
#define CTL_LAW_QP 1
#define CTL_LAW_PWA 0
#define CTL_FABS fabs
#define CTL_ZERO 0.0
#define CTL_ONE 1.0
#define CTL_TOL 1e-10
#define CTL_INF HUGE_VAL
#define CTL_GUARD 1000000.0
#define CTL_SPEED 1

/* NAME.c's data */
const mpcgen_real ctl_u_min[CTL_NU] = {-1.0};
const mpcgen_real ctl_u_max[CTL_NU] = {1.0};
const mpcgen_real ctl_u_ref[CTL_NU] = {0.0};
static const mpcgen_real ctl_uref_clipped[CTL_NU] = {0.0};
static const int ctl_b0_map[1] = {0};
static const mpcgen_real ctl_b0_G[8] = {-1.0, -0.5, 0.5, 0.25, 0.5, 0.25, 0.0, 0.0};
static const mpcgen_real ctl_b0_M[4] = {0.5, 0.1, 0.1, 0.5};
static const cfg_block ctl_blocks[CTL_NBLOCKS] = {
    { .N = 2, .nu = 1, .nx = 0, .ny = 0, .nz = 2, .packed = 0, .has_f4 = 0,
      .map = ctl_b0_map, .grad = 0, .M = ctl_b0_M },
};
static const int ctl_block_offset[CTL_NBLOCKS] = {0};
static const cfg_controller ctl_problem = {
    CTL_NBLOCKS, CTL_NU, CTL_NX, CTL_NY, ctl_blocks, ctl_block_offset
};

/* the functions the generator writes (defined here, before the template declares them) */
static void ctl_first_move(const mpcgen_real *x, const mpcgen_real *w, const mpcgen_real *ud,
                           mpcgen_real *u)
{
    u[0] = ctl_b0_G[0] * x[0] + ctl_b0_G[2] * w[0] + ctl_b0_G[4] * w[1] + ctl_b0_G[6] * ud[0];
}

static void ctl_gains(const mpcgen_real *p, mpcgen_real *z)
{
    int i, j;
    for (i = 0; i < 2; ++i) {
        z[i] = CTL_ZERO;
        for (j = 0; j < 4; ++j) {
            z[i] += ctl_b0_G[j * 2 + i] * p[j];
        }
    }
}

#endif
