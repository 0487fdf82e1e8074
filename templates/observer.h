/* ${banner} */
#ifndef CTL_OBSERVER_H
#define CTL_OBSERVER_H

#include "${name}.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Offset-free Kalman observer of controller "${name}" (mpcgen/observer.py has the maths).
 * Observer state s = [x; d; b]: the model's states (${states}), ${nd} constant
 * disturbance(s) (${disturbance}) and ${nb} derivative-measurement bias(es).
 * Measurement y (CTL_OBS_NM values): ${measured}.
 * Each update: predict s = Ao s + Bo u + co, P = Ao P Ao' + W; with a fresh frame, the
 * innovation nu = y - (Cm s + Dm u + em) is gated (|nu_i| > ${gate} sqrt(S_ii) on any channel,
 * S = Cm P Cm' + V, rejects the frame unless CTL_OBS_GATE_RESET frames in a row were rejected),
 * then s += K nu with K = P Cm' S^-1 and P = (I - K Cm) P (I - K Cm)' + K V K'.
 * P starts at the steady-state posterior of the discrete Riccati equation, so with a fresh
 * frame at every step this is the steady-state Kalman filter, and it runs as one: while P is
 * at steady state the gain and covariances are the precomputed ones (no matrix products);
 * after a missed or gated frame P evolves, and it returns to the steady state when it is
 * back within 1e-2 (of its largest entry) of it. Measurements are
 * CTL_OBS_DELAY steps old: the filter runs at the measurement time and the estimate x is its
 * prediction over the inputs applied since, kept in a ring buffer. */
#define CTL_OBS_NS ${ns} /* observer states */
#define CTL_OBS_NM ${nm} /* measured values */
#define CTL_OBS_NXM ${nxm} /* model states */
#define CTL_OBS_ND ${nd} /* disturbance states */
#define CTL_OBS_NU ${nu} /* inputs */
#define CTL_OBS_NY ${ny} /* model outputs (for ystd) */
#define CTL_OBS_DELAY ${delay} /* measurement delay after init, observer steps */
#define CTL_OBS_MAX_DELAY ${max_delay} /* the most CTL_observer_set_delay accepts */
#define CTL_OBS_PERIOD ${period} /* observer period, s */
#define CTL_OBS_GATE_RESET ${gate_reset}

/* Status codes of CTL_observer_update. */
#define CTL_OBS_CORRECTED 0      /* fresh frame used */
#define CTL_OBS_PREDICTED 1      /* no fresh frame: predicted through */
#define CTL_OBS_GATED 2          /* fresh frame rejected by the innovation gate, predicted */
#define CTL_OBS_BAD_INPUT (-1)   /* non-finite or absurd y or u: nothing changed */
#define CTL_OBS_NUMERICAL_ERROR (-2) /* innovation covariance not positive: nothing changed */

/* Caller-owned memory of the observer. */
typedef struct {
    mpcgen_real x[CTL_OBS_NS];               /* the current estimate [x; d; b] */
    mpcgen_real xd[CTL_OBS_NS];              /* the estimate at the measurement time */
    mpcgen_real P[CTL_OBS_NS * CTL_OBS_NS];  /* covariance of xd, row-major */
    mpcgen_real ubuf[(CTL_OBS_MAX_DELAY + 1) * CTL_OBS_NU]; /* applied inputs, a ring */
    int head;                                /* the ring's oldest slot */
    int delay;                               /* measurement delay, steps */
    mpcgen_real ystd[CTL_OBS_NY];            /* std of each model output (of xd) */
    int gated;                               /* frames gated in a row */
    int steady;                              /* 1: P is the steady-state posterior */
    mpcgen_real s_xd[CTL_OBS_NS];            /* scratch */
    mpcgen_real s_P[CTL_OBS_NS * CTL_OBS_NS];
    mpcgen_real s_T[CTL_OBS_NS * CTL_OBS_NS];
    mpcgen_real s_K[CTL_OBS_NS * CTL_OBS_NM];
    mpcgen_real s_S[CTL_OBS_NM * CTL_OBS_NM];
    mpcgen_real s_nu[CTL_OBS_NM];
    mpcgen_real s_TP[CTL_OBS_NS * CTL_OBS_NS];
} ctl_observer;

/* Estimate [x0; 0; 0] (x0: CTL_OBS_NXM model states; NULL: zero), P at steady state, the
 * input history u_ref (as if the controller's reference input had been applied). */
void ctl_observer_init(ctl_observer *o, const mpcgen_real *x0);

/* Set the measurement delay (steps of CTL_OBS_PERIOD, 0..CTL_OBS_MAX_DELAY): a known latency
 * of the position source. Returns CTL_OBS_BAD_INPUT (nothing changed) outside that range. */
int ctl_observer_set_delay(ctl_observer *o, int steps);

/* One observer step. y: CTL_OBS_NM measured values (read only when fresh is nonzero);
 * fresh: 1 for a new frame, 0 for a missed or repeated one (predicted through, y not read);
 * u: the CTL_OBS_NU inputs actually applied over the step that just ended. */
int ctl_observer_update(ctl_observer *o, const mpcgen_real *y, int fresh, const mpcgen_real *u);

/* The MPC's arguments from the estimate: x (CTL_NX = model states and disturbances) and the
 * input target ud = u_ref + T d (${target}). */
void ctl_observer_mpc_input(const ctl_observer *o, const mpcgen_real *u_ref, mpcgen_real *x,
                            mpcgen_real *ud);

/* 1 when every output's std is within ${max_std}, else 0. */
int ctl_observer_healthy(const ctl_observer *o);

#ifdef __cplusplus
}
#endif

#endif /* CTL_OBSERVER_H */
