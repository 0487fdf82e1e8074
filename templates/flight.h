/* ${banner} */
#ifndef ${P}_FLIGHT_H
#define ${P}_FLIGHT_H

/*
 * ${p}_flight: the flight software of config "${name}": the cascade of ${alt} -> ${pos} ->
 * ${att} with its observers, as the SIL flies it (firmware_sim.flight.FlightStack is its
 * reference implementation; tests/test_flight_c.py compares the two tick by tick).
 *
 * One call of ${p}_flight_step per base tick at which anything may happen (every tick is
 * always right; ${p}_flight_next_tick says when the next thing happens). Inside a step:
 *   1. late commands that fall due are applied (deadline policy "${policy}"),
 *   2. the loops due run, outer to inner: the observers (${observers}),
 *      then the MPCs ${alt} (${alt_hz} Hz), ${pos} (${pos_hz} Hz), ${att} (${att_hz} Hz),
 *   3. the command in force goes through tilt compensation, the mixer and the PWM chain.
 * A loop of period P ticks is released at ticks 0, P, 2P, ...; a release that falls between
 * two calls runs once at the first call after it.
 *
 * What each loop does:
 *   - observers: a frame is fresh when meas.frame advanced; the position observers read the
 *     mocap position and the accelerometer turned into the world frame, R(phi, theta, yaw) f
 *     - g e3, delayed to the frames' latency; their input is the one applied (U1; the IMU's
 *     tilt in the world frame). The attitude observer reads the IMU angles, the yaw carried
 *     over the latency by the gyro, and the body rates. A rejected frame is predicted through.
 *   - latency: ${latency}
 *   - reference governor: while any observer is unhealthy the position references hold the
 *     estimated position; once healthy they blend back onto the trajectory over ${rejoin} s
 *     (a smoothstep).
 *   - input feed-forward: ${feedforward}
 *   - ${att} references: ${att_reference}; rotated into the body frame at the carried yaw.
 *   - thrust: ${tilt}
 *   - PWM = T_m U (the vehicle's pwm_map)${battery}, each clipped to [0, 1].
 *
 * Timing on the target: a solve costs ${base_us} us + ${iter_us} us per QP iteration; over its
 * loop's budget (${budgets}) it is a deadline miss, counted, and under "${policy}"
 * ${policy_doc}.
 *
 * Memory: everything lives in the caller's ${p}_flight_workspace (no heap, no static state:
 * two workspaces fly two vehicles). Time is kept in double (tick * ${dt} s) in every precision.
 */

#include "${alt}.h"
#include "${pos}.h"
#include "${att}.h"
${observer_includes}
#ifdef __cplusplus
extern "C" {
#endif

#define ${P}_FLIGHT_DT ${dt} /* base tick, s (sim.physics_dt) */
#define ${P}_FLIGHT_NLOOPS 6 /* loops: observers of ${alt}, ${pos}, ${att}; MPCs ${alt}, ${pos}, ${att} */
#define ${P}_FLIGHT_ALT_OBSERVER ${alt_obs} /* 1: ${alt} has an observer */
#define ${P}_FLIGHT_POS_OBSERVER ${pos_obs} /* 1: ${pos} has an observer */
#define ${P}_FLIGHT_ATT_OBSERVER ${att_obs} /* 1: ${att} has an observer */
#define ${P}_FLIGHT_LATENCY_LAGS ${lags} /* latency estimator: lags 0..LAGS-1 frames */
#define ${P}_FLIGHT_HISTORY ${history} /* accelerometer and yaw-rate history, observer steps */

/* Loop indices of statuses, ran, misses and dropped. */
#define ${P}_FLIGHT_OBS_ALT 0
#define ${P}_FLIGHT_OBS_POS 1
#define ${P}_FLIGHT_OBS_ATT 2
#define ${P}_FLIGHT_ALT 3
#define ${P}_FLIGHT_POS 4
#define ${P}_FLIGHT_ATT 5

/* Return values of ${p}_flight_step. */
#define ${P}_FLIGHT_OK 0          /* the loops due ran (or none was due) */
#define ${P}_FLIGHT_OVERRUN 1     /* the tick jumped past a whole period of a loop: releases
                                     were skipped (each loop ran once) */
#define ${P}_FLIGHT_BAD_TICK (-1) /* tick before the last step's: nothing ran, the last
                                     output is repeated */

#define ${P}_FLIGHT_SKIPPED 99 /* an MPC's status when ws->skip made it follow its last plan */

/* Governor modes (output.mode). */
#define ${P}_FLIGHT_TRACK 0  /* references follow the trajectory */
#define ${P}_FLIGHT_HOLD 1   /* an observer is unhealthy: references hold a point */
#define ${P}_FLIGHT_REJOIN 2 /* healthy again: blending back onto the trajectory */

/* What the vehicle measures at a step (SI units, world frame z up, ZYX Euler angles). A
 * value that is not finite is missing: a NaN position or yaw marks a frame without one (the
 * observers predict through it), a NaN attitude skips tilt compensation. */
typedef struct {
    mpcgen_real position[3];       /* latest motion-capture position, m */
    mpcgen_real yaw;               /* latest motion-capture yaw, rad */
    long frame;                    /* motion-capture frame counter: advances with each new
                                      frame, so a repeated or missed frame is told apart */
    mpcgen_real velocity[3];       /* velocity estimate, m/s (read only by a loop without an
                                      observer) */
    mpcgen_real attitude[2];       /* IMU roll phi and pitch theta, rad */
    mpcgen_real rates[3];          /* gyro body rates p, q, r, rad/s */
    mpcgen_real specific_force[3]; /* accelerometer, body frame, m/s^2 ([0, 0, g] at hover) */
    mpcgen_real voltage;           /* battery voltage, V (<= 0 or NaN: no compensation) */
} ${p}_flight_measurements;

/* The trajectory, sampled by the caller where the loops that run at this step read it
 * (${p}_flight_due tells which; unused entries are not read). t = tick * DT. */
typedef struct {
    mpcgen_real position_now[3];              /* p_ref(t): the hold point of a hold that
                                                 starts during a rejoin */
    mpcgen_real altitude_z[${ALT}_N];              /* z_ref at ${horizon} ${ALT}_TS), i < ${ALT}_N */
    mpcgen_real xy_position[${POS}_N * 2];         /* x_ref, y_ref at ${horizon} ${POS}_TS): [2 i], [2 i + 1] */
    mpcgen_real altitude_ahead[9];                 /* p_ref, v_ref, a_ref (x y z each) at t + ${ALT}_TS */
    mpcgen_real xy_ahead[9];                 /* p_ref, v_ref, a_ref at t + ${POS}_TS */
    int derivatives;                          /* 1: *_ahead are given (input feed-forward) */
} ${p}_flight_reference;

/* What a step returns besides its status. */
typedef struct {
    mpcgen_real U[4];        /* U1 (N, after tilt compensation), tau_phi, tau_theta, tau_psi (N m) */
    mpcgen_real thrust[4];   /* rotor thrusts asked for, N (M1 rear-right, M2 front-right,
                                M3 rear-left, M4 front-left) */
    mpcgen_real pwm[4];      /* duty cycles in [0, 1], battery-compensated */
    int status[${P}_FLIGHT_NLOOPS]; /* last status of each loop (its controller's or observer's) */
    int ran;                 /* bit i set: loop i ran at this step */
    int mode;                /* governor mode */
    int healthy;             /* 1: every observer healthy */
    int latency;             /* the motion capture's latency in use, observer steps */
} ${p}_flight_output;

/* Caller-owned memory of the flight software. The fields are readable (the controllers'
 * workspaces and observers by their own headers); ${p}_flight_reset makes any content valid. */
typedef struct {
    ${alt}_workspace alt;
    ${pos}_workspace pos;
    ${att}_workspace att;
${observer_fields}
    long release[${P}_FLIGHT_NLOOPS]; /* tick of each loop's next release */
    long last_tick;          /* tick of the last step */
    /* commands in force */
    mpcgen_real U1;          /* ${alt}'s vertical force, N (before tilt compensation) */
    mpcgen_real tilt[2];     /* IMU phi, theta at the last step a loop ran, FC_TILT_LEAD ahead */
    mpcgen_real ang[${POS}_NU]; /* ${pos}'s command */
    mpcgen_real plan[${POS}_N * ${POS}_NU]; /* ${pos}'s plan and when it was made */
    double plan_t;
    mpcgen_real tau[3];      /* ${att}'s torques */
    mpcgen_real tau_act[3];  /* the torques the motors deliver (motor lag estimate) */
    /* late commands: one per MPC loop */
    long pend_tick[3];       /* apply tick, -1: none */
    int pend_order[3];
    mpcgen_real pend_u[3][${NU_MAX}];
    mpcgen_real pend_plan[${POS}_N * ${POS}_NU];
    double pend_t;
    /* shedding a solve: the next skip[j] releases of MPC j (0 ${alt}, 1 ${pos}, 2 ${att}) apply
     * its last plan's next move instead of solving (status ${P}_FLIGHT_SKIPPED): how a caller
     * sheds load, and how the SIL's fault campaign injects missed solves */
    int skip[3];
    int moves_skipped[3];
    int solved[3];
    int policy;              /* deadline policy: 0 late, 1 hold, 2 count; "${policy}" after
                                reset, the caller may change it */
    int misses[${P}_FLIGHT_NLOOPS]; /* deadline misses */
    int dropped[${P}_FLIGHT_NLOOPS]; /* commands dropped */
    int status[${P}_FLIGHT_NLOOPS];
    /* reference governor */
    int mode;
    int holds;               /* holds entered */
    mpcgen_real hold[3];
    double t_rejoin;
    /* observer feeds */
    long frame_seen[3];
    mpcgen_real acc[3][${P}_FLIGHT_HISTORY][3]; /* world accelerations, a ring per observer */
    int acc_head[3];
    int acc_delay[3];        /* observer steps of delay in use */
    int delay_due[3];        /* a latency change to apply at the next step, -1: none */
    mpcgen_real rate[${P}_FLIGHT_HISTORY]; /* yaw rates of the ${pos} observer's steps */
    int rate_head;
    int rate_n;              /* yaw rates summed over the latency */
    mpcgen_real last_yaw;
    /* latency estimator */
    int lat_on;
    int lat_lag;
    mpcgen_real lat_S[${P}_FLIGHT_LATENCY_LAGS];
    mpcgen_real lat_power;
    mpcgen_real lat_v[2], lat_m_prev[2], lat_a_prev[2];
    mpcgen_real lat_hm[2][2], lat_hi[2][2];
    mpcgen_real lat_i[${P}_FLIGHT_LATENCY_LAGS][2]; /* band-passed inertial, newest first */
    int lat_has_m, lat_has_a, lat_frames, lat_hold, lat_gap;
    mpcgen_real lat_fit;     /* the refined (fractional) lag, frames, once warm */
    int lat_has_fit;
    ${p}_flight_output out;  /* the last output */
} ${p}_flight_workspace;

/* vehicle.pwm_map T_m (4 x 4, row-major): PWM = T_m U at vehicle.pwm_map_voltage. */
extern const mpcgen_real ${p}_flight_pwm_map[16];

/* Start a flight from the measurements m (at rest): the controllers' workspaces initialised,
 * the observers at the measured state with the configured delay, every loop released at the
 * first step, tick counting from first_tick. */
void ${p}_flight_reset(${p}_flight_workspace *ws, const ${p}_flight_measurements *m,
                       long first_tick);

/* Bit i set: loop i would run at a step at tick. */
int ${p}_flight_due(const ${p}_flight_workspace *ws, long tick);

/* The next tick at which a loop is released or a late command falls due. */
long ${p}_flight_next_tick(const ${p}_flight_workspace *ws);

/* One step at tick (>= the last step's): see the top of this file. out may be NULL. */
int ${p}_flight_step(${p}_flight_workspace *ws, long tick, const ${p}_flight_measurements *m,
                     const ${p}_flight_reference *ref, ${p}_flight_output *out);

#ifdef __cplusplus
}
#endif

#endif /* ${P}_FLIGHT_H */
