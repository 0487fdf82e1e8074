/* ${banner} */
#ifndef ${P}_OBSERVER_H
#define ${P}_OBSERVER_H

#include "${name}.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Offset-free Kalman observer of controller "${name}" (mpcgen/observer.py has the maths).
 * Observer state s = [x; d; b]: the model's states (${states}), ${nd} constant
 * disturbance(s) (${disturbance}) and ${nb} derivative-measurement bias(es).
 * Measurement y (${P}_OBS_NM values): ${measured}.
 * Each update: predict s = Ao s + Bo u + co, P = Ao P Ao' + W; with a fresh frame, the
 * innovation nu = y - (Cm s + Dm u + em) is gated (|nu_i| > ${gate} sqrt(S_ii) on any channel,
 * S = Cm P Cm' + V, rejects the frame unless ${P}_OBS_GATE_RESET frames in a row were rejected),
 * then s += K nu with K = P Cm' S^-1 and P = (I - K Cm) P (I - K Cm)' + K V K'.
 * P starts at the steady-state posterior of the discrete Riccati equation (plus
 * diag(observer.initial_std^2) when the config gives one: then the full filter runs from
 * there until P is back at the steady state, as after a gap), so with a fresh
 * frame at every step this is the steady-state Kalman filter, and it runs as one: while P is
 * at steady state the gain and covariances are the precomputed ones (no matrix products);
 * after a missed or gated frame P evolves, and it returns to the steady state when it is
 * back within 1e-2 (of its largest entry) of it. Measurements are
 * ${P}_OBS_DELAY steps old: the filter runs at the measurement time and the estimate x is its
 * prediction over the inputs applied since, kept in a ring buffer. */
#define ${P}_OBS_NS ${ns} /* observer states */
#define ${P}_OBS_NM ${nm} /* measured values */
#define ${P}_OBS_NXM ${nxm} /* model states */
#define ${P}_OBS_ND ${nd} /* disturbance states */
#define ${P}_OBS_NU ${nu} /* inputs */
#define ${P}_OBS_NY ${ny} /* model outputs (for ystd) */
#define ${P}_OBS_DELAY ${delay} /* measurement delay after init, observer steps */
#define ${P}_OBS_MAX_DELAY ${max_delay} /* the most ${p}_observer_set_delay accepts */
#define ${P}_OBS_PERIOD ${period} /* observer period, s */
#define ${P}_OBS_GATE_RESET ${gate_reset}

/* Status codes of ${p}_observer_update. */
#define ${P}_OBS_CORRECTED 0      /* fresh frame used */
#define ${P}_OBS_PREDICTED 1      /* no fresh frame: predicted through */
#define ${P}_OBS_GATED 2          /* fresh frame rejected by the innovation gate, predicted */
#define ${P}_OBS_BAD_INPUT (-1)   /* non-finite or absurd y or u: nothing changed */
#define ${P}_OBS_NUMERICAL_ERROR (-2) /* the update failed (below): the filter restarted, lost;
                                       * the estimate's time did not move */

/* Caller-owned memory of the observer: sizeof(${p}_observer) bytes, in static or automatic
 * storage. Callers may read the fields up to steady; the internal_ fields are the update's
 * scratch and no part of the API. */
typedef struct {
    mpcgen_real x[${P}_OBS_NS]; /* the current estimate [x; d; b] */
    mpcgen_real xd[${P}_OBS_NS]; /* the estimate at the measurement time */
    mpcgen_real P[${P}_OBS_NS * ${P}_OBS_NS]; /* covariance of xd, row-major */
    mpcgen_real ubuf[(${P}_OBS_MAX_DELAY + 1) * ${P}_OBS_NU]; /* applied inputs, a ring */
    int head; /* the ring's oldest slot */
    int delay; /* measurement delay, steps */
    mpcgen_real ystd[${P}_OBS_NY]; /* std of each model output (of xd) */
    int gated; /* frames gated in a row */
    int steady; /* 1: P is the steady-state posterior */
    int lost; /* 1: init refused x0 or an update failed, until a correction succeeds */
    mpcgen_real internal_xd[${P}_OBS_NS];
    mpcgen_real internal_P[${P}_OBS_NS * ${P}_OBS_NS];
    mpcgen_real internal_T[${P}_OBS_NS * ${P}_OBS_NS];
    mpcgen_real internal_K[${P}_OBS_NS * ${P}_OBS_NM];
    mpcgen_real internal_S[${P}_OBS_NM * ${P}_OBS_NM];
    mpcgen_real internal_nu[${P}_OBS_NM];
    mpcgen_real internal_TP[${P}_OBS_NS * ${P}_OBS_NS];
} ${p}_observer;

/* Estimate [x0; 0; 0] (x0: ${P}_OBS_NXM model states; NULL: zero), P at its start (above), the
 * input history u_ref (as if the controller's reference input had been applied). Returns
 * ${P}_OBS_CORRECTED, or ${P}_OBS_BAD_INPUT for an x0 with a non-finite value or one beyond the
 * input guard: the estimate then starts at zero and the observer is lost (not healthy) until
 * its first correction. */
int ${p}_observer_init(${p}_observer *o, const mpcgen_real *x0);

/* Set the measurement delay (steps of ${P}_OBS_PERIOD, 0..${P}_OBS_MAX_DELAY): a known latency
 * of the position source. Returns ${P}_OBS_BAD_INPUT (nothing changed) outside that range. */
int ${p}_observer_set_delay(${p}_observer *o, int steps);

/* One observer step. y: ${P}_OBS_NM measured values (read only when fresh is nonzero);
 * fresh: 1 for a new frame, 0 for a missed or repeated one (predicted through, y not read);
 * u: the ${P}_OBS_NU inputs actually applied over the step that just ended.
 * An update fails (${P}_OBS_NUMERICAL_ERROR) when the innovation covariance or the new
 * covariance is not finite and positive definite, or the new estimate is not finite and
 * within the input guard (an unstable model after a long gap, extreme covariances). The filter
 * then restarts: P is the restart covariance (the init covariance plus r^2 I, r as large as
 * keeps the first correction sound: mpcgen/observer.py), the next fresh frame is accepted
 * whatever its innovation, and the observer is lost (not healthy) until a correction
 * succeeds; the estimate is kept (zero when its prediction is not finite and within the
 * guard), and neither its time nor the input history moves: predict through (fresh = 0), as
 * after ${P}_OBS_BAD_INPUT. */
int ${p}_observer_update(${p}_observer *o, const mpcgen_real *y, int fresh, const mpcgen_real *u);

/* The MPC's arguments from the estimate: x (${P}_NX = model states and disturbances) and the
 * input target ud = u_ref + T d (${target}). */
void ${p}_observer_mpc_input(const ${p}_observer *o, const mpcgen_real *u_ref, mpcgen_real *x,
                            mpcgen_real *ud);

/* 1 when the observer is not lost (init and the updates since the last failure succeeded), the
 * estimate is finite and within the input guard, and every output's std is within ${max_std};
 * else 0. The covariance is finite and positive definite after every update (a candidate that
 * is not restarts the filter). */
int ${p}_observer_healthy(const ${p}_observer *o);

#ifdef __cplusplus
}
#endif

#endif /* ${P}_OBSERVER_H */
