/*
 * A configuration of templates/observer.c for compiling it on its own (tests/
 * test_solver_template.py): what NAME_observer.h and the data of NAME_observer.c give it, for
 * an observer of two states (one model state, one disturbance), one measurement and one input,
 * spelled with the template's own names (ctl_X, CTL_X).
 */
#ifndef OBSERVER_CONFIG_H
#define OBSERVER_CONFIG_H

#include <math.h>

typedef double mpcgen_real;

/* what NAME_observer.h gives */
#define CTL_OBS_NS 2
#define CTL_OBS_NM 1
#define CTL_OBS_NXM 1
#define CTL_OBS_ND 1
#define CTL_OBS_NU 1
#define CTL_OBS_NY 1
#define CTL_OBS_DELAY 1
#define CTL_OBS_MAX_DELAY 3
#define CTL_OBS_GATE_RESET 5
#define CTL_OBS_CORRECTED 0
#define CTL_OBS_PREDICTED 1
#define CTL_OBS_GATED 2
#define CTL_OBS_BAD_INPUT (-1)
#define CTL_OBS_NUMERICAL_ERROR (-2)
typedef struct {
    mpcgen_real x[CTL_OBS_NS];
    mpcgen_real xd[CTL_OBS_NS];
    mpcgen_real P[CTL_OBS_NS * CTL_OBS_NS];
    mpcgen_real ubuf[(CTL_OBS_MAX_DELAY + 1) * CTL_OBS_NU];
    int head;
    int delay;
    mpcgen_real ystd[CTL_OBS_NY];
    int gated;
    int steady;
    int lost;
    mpcgen_real internal_xd[CTL_OBS_NS];
    mpcgen_real internal_P[CTL_OBS_NS * CTL_OBS_NS];
    mpcgen_real internal_T[CTL_OBS_NS * CTL_OBS_NS];
    mpcgen_real internal_K[CTL_OBS_NS * CTL_OBS_NM];
    mpcgen_real internal_S[CTL_OBS_NM * CTL_OBS_NM];
    mpcgen_real internal_nu[CTL_OBS_NM];
    mpcgen_real internal_TP[CTL_OBS_NS * CTL_OBS_NS];
} ctl_observer;

/* the configuration NAME_observer.c defines */
#define CTL_OBS_FABS fabs
#define CTL_OBS_SQRT sqrt
#define CTL_OBS_ZERO 0.0
#define CTL_OBS_ONE 1.0
#define CTL_OBS_HALF 0.5
#define CTL_OBS_GUARD 1000000.0
#define CTL_OBS_HUGE 1e300
#define CTL_OBS_PD_TOL 1e-12
#define CTL_OBS_GATE 5.0
#define CTL_OBS_MAX_STD 1e30
#define CTL_OBS_STEADY_TOL 1e-6
#define CTL_OBS_INIT_TRANSIENT 0

/* NAME_observer.c's data */
static const mpcgen_real ctl_obs_Ao[4] = {0.9, 0.1, 0.0, 1.0};
static const mpcgen_real ctl_obs_Bo[2] = {0.1, 0.0};
static const mpcgen_real ctl_obs_co[2] = {0.0, 0.0};
static const mpcgen_real ctl_obs_Cm[2] = {1.0, 0.0};
static const mpcgen_real ctl_obs_Dm[1] = {0.0};
static const mpcgen_real ctl_obs_em[1] = {0.0};
static const mpcgen_real ctl_obs_W[4] = {1e-4, 0.0, 0.0, 1e-6};
static const mpcgen_real ctl_obs_V[1] = {1e-2};
static const mpcgen_real ctl_obs_P0[4] = {1e-3, 1e-5, 1e-5, 1e-4};
static const mpcgen_real ctl_obs_Pp[4] = {1.1e-3, 1e-5, 1e-5, 1.1e-4};
static const mpcgen_real ctl_obs_Pr[4] = {1e-2, 0.0, 0.0, 1e-2};
static const mpcgen_real ctl_obs_L[2] = {0.1, 0.01};
static const mpcgen_real ctl_obs_Sss[1] = {1.1e-2};
static const mpcgen_real ctl_obs_T[1] = {-1.0};
static const mpcgen_real ctl_obs_u0[1] = {0.0};
static const mpcgen_real ctl_obs_Cy[2] = {1.0, 0.0};

#endif
