/*
 * A configuration of templates/controller_general.c for compiling it on its own (tests/
 * test_solver_template.py): what NAME.h and the data of NAME.c give it, for a controller of
 * one state, one input and one output, N = 2, with input, rate and output rows (no slacks),
 * spelled with the template's own names (ctl_X, CTL_X).
 */
#ifndef CONTROLLER_GENERAL_CONFIG_H
#define CONTROLLER_GENERAL_CONFIG_H

#include "solver_config.h"

/* what NAME.h gives */
#define CTL_NX 1
#define CTL_NU 1
#define CTL_NY 1
#define CTL_N 2
#define CTL_NZ 2
#define CTL_NM 2 /* free moves (no blocking) */
#define CTL_NV 2
#define CTL_NC 6
#define CTL_MAX_ITER 10
#define CTL_SOLVED 0
#define CTL_SOLVED_ACTIVE 1
#define CTL_MAX_ITER_REACHED 2
#define CTL_OUT_OF_BOUNDS 3
#define CTL_BAD_INPUT (-1)
#define CTL_NUMERICAL_ERROR (-2)
#define CTL_INFEASIBLE (-3)
typedef struct {
    signed char active[CTL_NC];
    mpcgen_real z[CTL_NZ];
    mpcgen_real u_prev[CTL_NU];
    mpcgen_real u_min[CTL_NU];
    mpcgen_real u_max[CTL_NU];
    mpcgen_real u_safe[CTL_NU];
    mpcgen_real lo0[CTL_NC];
    mpcgen_real hi0[CTL_NC];
    int iterations;
    int max_iter;
    int warm_start;
    int plan_steps;
    signed char internal_c[CTL_NC];
    int internal_i[CTL_NV];
    mpcgen_real internal_r[4 * CTL_NC + 6 * CTL_NV + CTL_NV * (CTL_NV + 1) / 2 + 3];
} ctl_workspace;

/* the configuration NAME.c defines */
#define CTL_FABS fabs
#define CTL_ZERO 0.0
#define CTL_ONE 1.0
#define CTL_TOL 1e-10
#define CTL_INF HUGE_VAL
#define CTL_GUARD 1000000.0
#define CTL_HAS_DU 1
#define CTL_HAS_Y 1
#define CTL_ROW_DU 2
#define CTL_ROW_Y 4
#define CTL_K0(i) CTL_ZERO
#define CTL_NB 2 /* free moves per input: N */
#define CTL_MOVE_OF(i) (i)
#define CTL_SLACK_UNC(i) CTL_ZERO /* no slacks */
#define CTL_TRACK 0
#define CTL_NT 1
#define CTL_XS_REALS 3 /* (N + 1) NX: the rows' values from the predicted states */

/* NAME.c's data: K over [x; w; ud; u_prev], rows u0, u1, du0, du1, y1, y2 */
const mpcgen_real ctl_u_min[CTL_NU] = {-1.0};
const mpcgen_real ctl_u_max[CTL_NU] = {1.0};
const mpcgen_real ctl_u_ref[CTL_NU] = {0.0};
static const mpcgen_real ctl_uref_clipped[CTL_NU] = {0.0};
static const mpcgen_real ctl_K[10] = {-1.0, -0.5, 0.5, 0.25, 0.5, 0.25, 0.0, 0.0, 0.1, 0.0};
static const mpcgen_real ctl_G[8] = {1, 1, 1, -1, 1, 0.1, 0.2, 0.1}; /* rows' spans */
static const mpcgen_real ctl_W[12] = {0.5, 0.1, 0.1, 0.5, 0.5, 0.1, -0.4, 0.4, 0.05, 0.01, 0.11, 0.07};
static const int ctl_slack[6] = {-1, -1, -1, -1, -1, -1};
static const mpcgen_real ctl_coef[6] = {0, 0, 0, 0, 0, 0};
static const mpcgen_real ctl_hs[1] = {0};
static const int ctl_span[18] = {0, 1, 0, 1, 2, 1, 0, 1, 2, 0, 2, 3, 0, 1, 5, 0, 2, 6};
static const mpcgen_real ctl_lo0[6] = {-1, -1, -0.5, -0.5, -2, -2};
static const mpcgen_real ctl_hi0[6] = {1, 1, 0.5, 0.5, 2, 2};
static const mpcgen_real ctl_off[6] = {0, 0, 0, 0, 0, 0};
static const mpcgen_real ctl_E[12] = {0, 0, 0, 0, 0, 1, 0, 0, -0.9, 0, -0.81, 0};
static const int ctl_nxt[6] = {1, 1, 3, 3, 5, 5};
/* the same rows from the predicted states: y1, y2 are 0.1 x1, 0.1 x2 with x_{i+1} = 2 x_i + u_i
 * from x = 0 (G rows 0.1 and 0.2, 0.1); the other rows are direct (compile-only data) */
static const mpcgen_real ctl_A[1] = {2.0};
static const mpcgen_real ctl_B[1] = {1.0};
static const int ctl_xstep[6] = {-1, -1, -1, -1, 1, 2};
static const mpcgen_real ctl_cx[6] = {0, 0, 0, 0, 0.1, 0.1};
static const mpcgen_real ctl_U[4] = {1, 1, 1, -1};
static const int ctl_uspan[18] = {0, 1, 0, 1, 2, 1, 0, 1, 2, 0, 2, 3, 0, 0, 4, 0, 0, 4};
static const mpcgen_real ctl_rscale[6] = {1, 1, 1, 1, 1, 1};
static const cfg_general ctl_rowqp = {2, 2, 6, ctl_G, ctl_W, ctl_nxt, ctl_slack, ctl_coef, ctl_hs,
                                      ctl_span, 1, 1, ctl_A, ctl_B, ctl_xstep, ctl_cx, ctl_U,
                                      ctl_uspan, ctl_rscale};

#endif
