/*
 * The flight software's steps (see NAME_flight.h). Copied verbatim into NAME_flight.c after
 * the configuration (FC_ macros, fc_ data) and the #defines that give this file's names the
 * config's: fl_X is NAME_flight_X, alt_X / pos_X / att_X are the altitude, x-y and attitude
 * controllers' X (ALT_X ... their macros). Its reference implementation is
 * firmware_sim.flight.FlightStack: each step below names the method it follows.
 */

#define FL_BIT(i) (1 << (i))

static mpcgen_real fl_clip(mpcgen_real v, mpcgen_real lo, mpcgen_real hi)
{
    return v < lo ? lo : (v > hi ? hi : v);
}

static int fl_finite(mpcgen_real v)
{
    return v == v && v - v == v - v; /* not NaN, not infinite */
}

/* ---- frames (firmware_sim.flight.frames) ------------------------------------------------ */

/* The yaw of the latest finite mocap frame, carried over the latency by the x-y observer's
 * last rate_n yaw rates (FlightStack._yaw). */
static mpcgen_real fl_yaw(const fl_workspace *ws)
{
    mpcgen_real sum = FC_ZERO;
    int j;
    for (j = ws->rate_n; j >= 1; --j) { /* oldest first, as Python's sum */
        sum += ws->rate[(ws->rate_head + FL_HISTORY - j) % FL_HISTORY];
    }
    return ws->last_yaw + (mpcgen_real)FC_POS_OBS_H * sum;
}

#if FC_ALT_OBS || FC_POS_OBS || FC_ATT_OBS
static void fl_world_accel(const fl_measurements *m, mpcgen_real yaw, mpcgen_real *a)
{
    mpcgen_real cf = FC_COS(m->attitude[0]), sf = FC_SIN(m->attitude[0]);
    mpcgen_real ct = FC_COS(m->attitude[1]), st = FC_SIN(m->attitude[1]);
    mpcgen_real cp = FC_COS(yaw), sp = FC_SIN(yaw);
    const mpcgen_real *f = m->specific_force;
    a[0] = cp * ct * f[0] + (cp * st * sf - sp * cf) * f[1] + (cp * st * cf + sp * sf) * f[2];
    a[1] = sp * ct * f[0] + (sp * st * sf + cp * cf) * f[1] + (sp * st * cf - cp * sf) * f[2];
    a[2] = -st * f[0] + ct * sf * f[1] + ct * cf * f[2];
    a[2] -= FC_G;
}
#endif

/* ---- latency estimator: templates/flight_latency.c, inserted here ---------------------- */
/* FLIGHT_LATENCY */

/* ---- observer feeds (FlightStack._observe, _follow_latency) ------------------------------ */

#if FC_ALT_OBS || FC_POS_OBS || FC_ATT_OBS
/* The world acceleration i steps back in observer j's ring (0: the newest). */
static const mpcgen_real *fl_acc_back(const fl_workspace *ws, int j, int i)
{
    return ws->acc[j][(ws->acc_head[j] + FL_HISTORY - 1 - i) % FL_HISTORY];
}

static void fl_acc_push(fl_workspace *ws, int j, const mpcgen_real *a)
{
    mpcgen_real *slot = ws->acc[j][ws->acc_head[j]];
    slot[0] = a[0];
    slot[1] = a[1];
    slot[2] = a[2];
    ws->acc_head[j] = (ws->acc_head[j] + 1) % FL_HISTORY;
}

#endif

#if FC_ALT_OBS || FC_POS_OBS
/* The latency learnt by the x-y observer's step becomes every mocap observer's delay at its
 * next step (its delayed accelerometer and the yaw's rates then read that far back). */
static void fl_follow_latency(fl_workspace *ws, int j, const fl_measurements *m,
                              const mpcgen_real *acc_now, int set_ok)
{
    if (ws->delay_due[j] >= 0) {
        if (set_ok) {
            ws->acc_delay[j] = ws->delay_due[j];
            if (j == FL_OBS_POS) {
                ws->rate_n = ws->delay_due[j];
            }
        }
        ws->delay_due[j] = -1;
    }
    if (j == FL_OBS_POS) {
        int lag = fl_lat_step(ws, acc_now, m->position, m->frame != ws->frame_seen[j]);
        if (lag != ws->acc_delay[j]) {
            ws->delay_due[FL_OBS_ALT] = FC_ALT_OBS ? lag : -1;
            ws->delay_due[FL_OBS_POS] = lag;
        }
    }
}

#endif /* FC_ALT_OBS || FC_POS_OBS */

#if FC_INVERSION
/* sim.tilt_inversion: the vertical thrust per unit mass the altitude model believes in,
 * (U1 + d) / m with d its observer's load on U1 (a mass or thrust-map error), within
 * [g / 2, 2 g] (FlightStack._specific_thrust). */
static mpcgen_real fl_specific_thrust(const fl_workspace *ws)
{
    mpcgen_real f = ws->U1;
#if FC_ALT_OBS && FC_LOAD_INDEX >= 0
    f += ws->obs_alt.x[FC_LOAD_INDEX];
#endif
    f /= (mpcgen_real)FC_MASS;
    if (!fl_finite(f)) {
        return FC_G;
    }
    return fl_clip(f, FC_HALF * FC_G, FC_TWO * FC_G);
}
#endif

#if FC_ALT_OBS
static int fl_observe_alt(fl_workspace *ws, const fl_measurements *m)
{
    mpcgen_real acc_now[3], y[ALT_OBS_NM], u[1];
    int i, fresh, status;
    const mpcgen_real *acc;
    fl_world_accel(m, fl_yaw(ws), acc_now);
    if (ws->lat_on) {
        int set_ok = 1;
        if (ws->delay_due[FL_OBS_ALT] >= 0) {
            set_ok = alt_observer_set_delay(&ws->obs_alt, ws->delay_due[FL_OBS_ALT]) >= 0;
        }
        fl_follow_latency(ws, FL_OBS_ALT, m, acc_now, set_ok);
    }
    fl_acc_push(ws, FL_OBS_ALT, acc_now);
    acc = fl_acc_back(ws, FL_OBS_ALT, ws->acc_delay[FL_OBS_ALT]);
    for (i = 0; i < ALT_OBS_NM; ++i) { /* position or delayed acceleration, by axis */
        int src = fc_alt_ysrc[i];
        y[i] = src < 3 ? m->position[src] : acc[src - 3];
    }
    u[0] = ws->U1;
    fresh = m->frame != ws->frame_seen[FL_OBS_ALT];
    ws->frame_seen[FL_OBS_ALT] = m->frame;
    status = alt_observer_update(&ws->obs_alt, y, fresh, u);
    if (status < 0) { /* a bad frame: rejected, then predicted through */
        alt_observer_update(&ws->obs_alt, y, 0, u);
    }
    return status;
}
#endif

#if FC_POS_OBS
static int fl_observe_pos(fl_workspace *ws, const fl_measurements *m)
{
    mpcgen_real acc_now[3], y[POS_OBS_NM], u[POS_NU], yaw, c, s;
    int i, fresh, status;
    const mpcgen_real *acc;
    fl_world_accel(m, fl_yaw(ws), acc_now);
    if (ws->lat_on) {
        int set_ok = 1;
        if (ws->delay_due[FL_OBS_POS] >= 0) {
            set_ok = pos_observer_set_delay(&ws->obs_pos, ws->delay_due[FL_OBS_POS]) >= 0;
        }
        fl_follow_latency(ws, FL_OBS_POS, m, acc_now, set_ok);
    }
    fl_acc_push(ws, FL_OBS_POS, acc_now);
    acc = fl_acc_back(ws, FL_OBS_POS, ws->acc_delay[FL_OBS_POS]);
    for (i = 0; i < POS_OBS_NM; ++i) {
        int src = fc_pos_ysrc[i];
        y[i] = src < 3 ? m->position[src] : acc[src - 3];
    }
    /* the x-y model's inputs are world-frame tilts: the IMU measures them */
    yaw = fl_yaw(ws);
    c = FC_COS(yaw);
    s = FC_SIN(yaw);
#if FC_INVERSION /* as the accelerations they give, over g (frames.tilt_measured) */
    {
        mpcgen_real fz = fl_specific_thrust(ws);
        mpcgen_real fx = fz * FC_TAN(m->attitude[1]);
        mpcgen_real fy = -fz * FC_TAN(m->attitude[0]) / FC_COS(m->attitude[1]);
        u[FC_POS_THETA] = (c * fx - s * fy) / FC_G;
        u[FC_POS_PHI] = -(s * fx + c * fy) / FC_G;
    }
#else
    u[FC_POS_THETA] = c * m->attitude[1] + s * m->attitude[0];
    u[FC_POS_PHI] = -s * m->attitude[1] + c * m->attitude[0];
#endif
    fresh = m->frame != ws->frame_seen[FL_OBS_POS];
    ws->frame_seen[FL_OBS_POS] = m->frame;
    /* the yaw rate of this step joins the latency window */
    ws->rate[ws->rate_head] = m->rates[2];
    ws->rate_head = (ws->rate_head + 1) % FL_HISTORY;
    status = pos_observer_update(&ws->obs_pos, y, fresh, u);
    if (status < 0) {
        pos_observer_update(&ws->obs_pos, y, 0, u);
    }
    return status;
}
#endif

#if FC_ATT_OBS
static int fl_observe_att(fl_workspace *ws, const fl_measurements *m)
{
    mpcgen_real acc_now[3], y[ATT_OBS_NM], u[3];
    int i, status;
    fl_world_accel(m, fl_yaw(ws), acc_now);
    fl_acc_push(ws, FL_OBS_ATT, acc_now);
    y[0] = m->attitude[0]; /* IMU angles, the latency-compensated yaw, IMU rates */
    y[1] = m->attitude[1];
    y[2] = fl_yaw(ws);
    for (i = 3; i < ATT_OBS_NM; ++i) {
        y[i] = m->rates[i - 3];
    }
    for (i = 0; i < 3; ++i) {
        u[i] = ws->tau[i];
    }
    if (m->frame == ws->frame_seen[FL_OBS_ATT]) { /* no mocap yaw: the estimate's prediction */
        y[2] = ws->obs_att.x[4] + ws->obs_att.x[5] * (mpcgen_real)FC_ATT_OBS_H;
    }
    ws->frame_seen[FL_OBS_ATT] = m->frame;
    status = att_observer_update(&ws->obs_att, y, 1, u); /* the IMU is always fresh */
    if (status < 0) {
        att_observer_update(&ws->obs_att, y, 0, u);
    }
    return status;
}
#endif

/* ---- reference governor (firmware_sim.flight.governor) ---------------------------------- */

static mpcgen_real fl_smoothstep(double a)
{
    mpcgen_real s = (mpcgen_real)(a < 0.0 ? 0.0 : (a > 1.0 ? 1.0 : a));
    return s * s * (FC_THREE - FC_TWO * s);
}

static mpcgen_real fl_blend_share(const fl_workspace *ws, double t)
{
    return fl_smoothstep((t - ws->t_rejoin) / FC_REJOIN);
}

/* The reference the loops see at time t for the trajectory's value traj on axis k. */
static mpcgen_real fl_blend(const fl_workspace *ws, double t, mpcgen_real traj, int k)
{
    mpcgen_real a;
    if (ws->mode == FL_TRACK) {
        return traj;
    }
    if (ws->mode == FL_HOLD) {
        return ws->hold[k];
    }
    a = fl_blend_share(ws, t);
    return (FC_ONE - a) * ws->hold[k] + a * traj;
}

static int fl_healthy(const fl_workspace *ws)
{
    int ok = 1;
    (void)ws;
#if FC_ALT_OBS
    ok &= alt_observer_healthy(&ws->obs_alt) != 0;
#endif
#if FC_POS_OBS
    ok &= pos_observer_healthy(&ws->obs_pos) != 0;
#endif
#if FC_ATT_OBS
    ok &= att_observer_healthy(&ws->obs_att) != 0;
#endif
    return ok;
}

/* FlightStack._govern: health and the estimated position into the governor's state machine. */
static void fl_govern(fl_workspace *ws, double t, const fl_measurements *m,
                      const fl_reference *ref)
{
    mpcgen_real pos[3];
    int k, healthy = fl_healthy(ws);
    for (k = 0; k < 3; ++k) {
        pos[k] = m->position[k];
    }
#if FC_ALT_OBS
    pos[2] = ws->obs_alt.x[0];
#endif
#if FC_POS_OBS
    pos[0] = ws->obs_pos.x[0];
    pos[1] = ws->obs_pos.x[2];
#endif
    if (!healthy && ws->mode != FL_HOLD) {
        for (k = 0; k < 3; ++k) {
            ws->hold[k] = ws->mode == FL_REJOIN ? fl_blend(ws, t, ref->position_now[k], k) : pos[k];
        }
        ws->mode = FL_HOLD;
        ws->holds += 1;
    } else if (healthy && ws->mode == FL_HOLD) {
        ws->mode = FL_REJOIN;
        ws->t_rejoin = t;
    } else if (ws->mode == FL_REJOIN && t >= ws->t_rejoin + FC_REJOIN_TIME) {
        ws->mode = FL_TRACK;
    }
}

static mpcgen_real fl_weight(const fl_workspace *ws, double t)
{
    if (ws->mode == FL_TRACK) {
        return FC_ONE;
    }
    if (ws->mode == FL_HOLD) {
        return FC_ZERO;
    }
    return fl_blend_share(ws, t);
}

/* ---- input feed-forward (firmware_sim.flight.feedforward) ------------------------------- */

/* ud = u_ref + weight (B^+ (xdot_ref - A x_ref - c) - u_ref) from p, v, a at t + Ts. */
static void fl_feedforward(const mpcgen_real *A, const mpcgen_real *Bp, const mpcgen_real *c,
                           const int *axis, const int *rate, int n, int nu,
                           const mpcgen_real *u_ref, mpcgen_real weight,
                           const mpcgen_real *pva, mpcgen_real *ud)
{
    mpcgen_real e[FC_FF_MAX];
    int i, j;
    for (i = 0; i < nu; ++i) {
        ud[i] = u_ref[i];
    }
    if (weight == FC_ZERO) {
        return;
    }
    for (i = 0; i < n; ++i) { /* rate states: x_ref = v, xdot_ref = a; positions: p, v */
        mpcgen_real acc = pva[(rate[i] + 1) * 3 + axis[i]] - c[i];
        for (j = 0; j < n; ++j) {
            acc -= A[i * n + j] * pva[rate[j] * 3 + axis[j]];
        }
        e[i] = acc;
    }
    for (i = 0; i < nu; ++i) {
        mpcgen_real acc = FC_ZERO;
        for (j = 0; j < n; ++j) {
            acc += Bp[i * n + j] * e[j];
        }
        ud[i] = u_ref[i] + weight * (acc - u_ref[i]);
    }
}

/* ---- the MPC loops (FlightStack._alt, _xy, _att) ---------------------------------------- */

/* The feed-forward's share at t: the governor's weight, 0 without feed-forward (u_ref). */
static mpcgen_real fl_ff_weight(const fl_workspace *ws, double t, const fl_reference *ref)
{
    return FC_FEEDFORWARD && ref->derivatives ? fl_weight(ws, t) : FC_ZERO;
}

/* A skipped solve (ws->skip, after a real one): the last plan's next move, as the fault
 * campaign's SkippingLaw gives it. Returns 1 when skipped. */
static int fl_skip(fl_workspace *ws, int j, const mpcgen_real *z, int nu, int N, mpcgen_real *u)
{
    int i, k;
    if (ws->skip[j] <= 0) {
        ws->moves_skipped[j] = 0;
        return 0;
    }
    ws->skip[j] -= 1;
    if (!ws->solved[j]) {
        return 0;
    }
    ws->moves_skipped[j] += 1;
    k = ws->moves_skipped[j] < N - 1 ? ws->moves_skipped[j] : N - 1;
    for (i = 0; i < nu; ++i) {
        u[i] = z[k * nu + i];
    }
    return 1;
}

static double fl_horizon_time(double t, double Ts, int i)
{
    return FC_PREVIEW ? t + Ts * (double)(i + 1) : t;
}

#if FC_LATENCY
/* The MPC's state from observer j moved by the learnt latency's fraction of a frame that the
 * observer's whole-frame delay misses: position += (fit - delay) h velocity, the fraction
 * within one frame (FlightStack._estimate). */
static void fl_latency_shift(const fl_workspace *ws, int j, const int *pairs, int n, double h,
                             mpcgen_real *x)
{
    mpcgen_real dt;
    int i;
    if (!ws->lat_on || !ws->lat_has_fit) {
        return;
    }
    dt = fl_clip(ws->lat_fit - (mpcgen_real)ws->acc_delay[j], -FC_ONE, FC_ONE) * (mpcgen_real)h;
    for (i = 0; i < n; ++i) {
        x[pairs[2 * i]] = x[pairs[2 * i]] + dt * x[pairs[2 * i + 1]];
    }
}
#endif

static int fl_run_alt(fl_workspace *ws, double t, const fl_measurements *m,
                      const fl_reference *ref, mpcgen_real *u)
{
    mpcgen_real x[ALT_NX], w[ALT_N], ud[ALT_NU], target[ALT_NU];
    int i;
    fl_govern(ws, t, m, ref);
    fl_feedforward(fc_alt_A, fc_alt_Bp, fc_alt_c, fc_alt_axis, fc_alt_rate, FC_ALT_NXM, ALT_NU,
                   alt_u_ref, fl_ff_weight(ws, t, ref), ref->altitude_ahead, target);
#if FC_ALT_OBS
    alt_observer_mpc_input(&ws->obs_alt, target, x, ud);
#if FC_LATENCY
    fl_latency_shift(ws, FL_OBS_ALT, fc_alt_shift, FC_ALT_SHIFT_N, FC_ALT_OBS_H, x);
#endif
#else
    x[0] = m->position[2];
    x[1] = m->velocity[2];
    for (i = 0; i < ALT_NU; ++i) {
        ud[i] = target[i];
    }
#endif
    for (i = 0; i < ALT_N; ++i) {
        w[i] = fl_blend(ws, fl_horizon_time(t, (double)ALT_TS, i), ref->altitude_z[i], 2);
    }
    if (fl_skip(ws, 0, ws->alt.z, ALT_NU, ALT_N, u)) {
        return FL_SKIPPED;
    }
    ws->solved[0] = 1;
    return alt_solve(&ws->alt, x, w, ud, u);
}

static int fl_run_pos(fl_workspace *ws, double t, const fl_measurements *m,
                      const fl_reference *ref, mpcgen_real *u)
{
    mpcgen_real x[POS_NX], w[POS_N * 2], ud[POS_NU], target[POS_NU];
    int i;
    fl_govern(ws, t, m, ref);
    fl_feedforward(fc_pos_A, fc_pos_Bp, fc_pos_c, fc_pos_axis, fc_pos_rate, FC_POS_NXM, POS_NU,
                   pos_u_ref, fl_ff_weight(ws, t, ref), ref->xy_ahead, target);
#if FC_POS_OBS
    pos_observer_mpc_input(&ws->obs_pos, target, x, ud);
#if FC_LATENCY
    fl_latency_shift(ws, FL_OBS_POS, fc_pos_shift, FC_POS_SHIFT_N, FC_POS_OBS_H, x);
#endif
#else
    x[0] = m->position[0];
    x[1] = m->velocity[0];
    x[2] = m->position[1];
    x[3] = m->velocity[1];
    for (i = 0; i < POS_NU; ++i) {
        ud[i] = target[i];
    }
#endif
    for (i = 0; i < POS_N; ++i) {
        double ti = fl_horizon_time(t, (double)POS_TS, i);
        w[2 * i] = fl_blend(ws, ti, ref->xy_position[2 * i], 0);
        w[2 * i + 1] = fl_blend(ws, ti, ref->xy_position[2 * i + 1], 1);
    }
    if (fl_skip(ws, 1, ws->pos.z, POS_NU, POS_N, u)) {
        return FL_SKIPPED;
    }
    ws->solved[1] = 1;
    return pos_solve(&ws->pos, x, w, ud, u);
}

/* The attitude horizon's references (FlightStack.attitude_references): the x-y plan
 * resampled at the attitude rate ("planned") or its current command held, in the body frame. */
static void fl_att_references(const fl_workspace *ws, double t, mpcgen_real *w)
{
    mpcgen_real yaw = fl_yaw(ws), c = FC_COS(yaw), s = FC_SIN(yaw);
#if FC_INVERSION
    mpcgen_real fz = fl_specific_thrust(ws);
#endif
    int i, j;
    for (i = 0; i < ATT_N; ++i) {
        const mpcgen_real *mv = ws->ang;
        mpcgen_real th, ph;
        if (FC_PLANNED) {
            double ti = t + (double)ATT_TS * (double)(i + 1);
            long k = (long)FC_FLOOR_D((ti - ws->plan_t) / (double)POS_TS + 1e-9);
            k = k < 0 ? 0 : (k > POS_N - 1 ? POS_N - 1 : k);
            mv = &ws->plan[k * POS_NU];
        }
        th = mv[FC_POS_THETA];
        ph = mv[FC_POS_PHI];
        for (j = 0; j < ATT_NY; ++j) {
            w[i * ATT_NY + j] = FC_ZERO; /* psi's reference stays 0 */
        }
        if (FC_TO_BODY) {
#if FC_INVERSION /* the moves as accelerations, the thrust pointed along them (frames.tilt_command) */
            mpcgen_real ax = FC_G * th, ay = -FC_G * ph;
            mpcgen_real fx = c * ax + s * ay, fy = -s * ax + c * ay;
            w[i * ATT_NY + fc_into[FC_POS_THETA]] = FC_ATAN2(fx, fz);
            w[i * ATT_NY + fc_into[FC_POS_PHI]] = FC_ATAN2(-fy, FC_SQRT(fx * fx + fz * fz));
#else
            w[i * ATT_NY + fc_into[FC_POS_THETA]] = c * th - s * ph;
            w[i * ATT_NY + fc_into[FC_POS_PHI]] = s * th + c * ph;
#endif
        } else {
            w[i * ATT_NY + fc_into[FC_POS_THETA]] = th;
            w[i * ATT_NY + fc_into[FC_POS_PHI]] = ph;
        }
    }
}

static int fl_run_att(fl_workspace *ws, double t, const fl_measurements *m, mpcgen_real *u)
{
    mpcgen_real x[ATT_NX], w[ATT_N * ATT_NY], ud[ATT_NU];
    int i;
    x[0] = m->attitude[0];
    x[1] = m->rates[0];
    x[2] = m->attitude[1];
    x[3] = m->rates[1];
    x[4] = FC_REMAINDER(fl_yaw(ws), FC_TWO_PI);
    x[5] = m->rates[2];
    if (FC_LAG) { /* the delivered torques, from the commands through the motors' lag */
        for (i = 0; i < 3; ++i) {
            ws->tau_act[i] = ws->tau[i] + (ws->tau_act[i] - ws->tau[i]) * FC_LAG_DECAY;
            if (6 + i < ATT_NX) {
                x[6 + i] = ws->tau_act[i];
            }
        }
    }
    fl_att_references(ws, t, w);
#if FC_ATT_OBS
    att_observer_mpc_input(&ws->obs_att, att_u_ref, x, ud);
    x[4] = FC_REMAINDER(x[4], FC_TWO_PI);
#else
    for (i = 0; i < ATT_NU; ++i) {
        ud[i] = att_u_ref[i];
    }
#endif
    if (fl_skip(ws, 2, ws->att.z, ATT_NU, ATT_N, u)) {
        return FL_SKIPPED;
    }
    ws->solved[2] = 1;
    return att_solve(&ws->att, x, w, ud, u);
}

/* ---- scheduling (firmware_sim.flight.stepping.Stepper) ---------------------------------- */

static const long fl_period[FL_NLOOPS] = {
    FC_ALT_OBS_PERIOD, FC_POS_OBS_PERIOD, FC_ATT_OBS_PERIOD,
    FC_ALT_PERIOD, FC_POS_PERIOD, FC_ATT_PERIOD
};
static const int fl_present[FL_NLOOPS] = {FC_ALT_OBS, FC_POS_OBS, FC_ATT_OBS, 1, 1, 1};
static const double fl_budget_us[3] = {FC_ALT_BUDGET_US, FC_POS_BUDGET_US, FC_ATT_BUDGET_US};

/* A command made applied: MPC loop j (0 altitude, 1 x-y, 2 attitude). */
static void fl_apply(fl_workspace *ws, int j, const mpcgen_real *u, const mpcgen_real *plan,
                     double t)
{
    int i;
    if (j == 0) {
        ws->U1 = u[0];
    } else if (j == 1) {
        for (i = 0; i < POS_NU; ++i) {
            ws->ang[i] = u[i];
        }
        if (FC_PLANNED) {
            for (i = 0; i < POS_N * POS_NU; ++i) {
                ws->plan[i] = plan[i];
            }
            ws->plan_t = t;
        }
    } else {
        for (i = 0; i < 3; ++i) {
            ws->tau[i] = u[i];
        }
    }
}

/* The ticks a solve's command is late by on the target (0: on time; -1: dropped). */
static int fl_late(fl_workspace *ws, int loop, int iterations)
{
    double target_us = FC_SOLVE_BASE_US + FC_ITERATION_US * (double)iterations;
    long delay;
    if (target_us <= fl_budget_us[loop - FL_ALT]) {
        return 0;
    }
    ws->misses[loop] += 1;
    if (ws->policy == 2) { /* "count" */
        return 0;
    }
    if (ws->policy == 1) { /* "hold" */
        return -1;
    }
    delay = (long)FC_CEIL_D(target_us * 1e-6 / FL_DT - 1e-9);
    delay = delay < 1 ? 1 : delay;
    return delay >= fl_period[loop] ? -1 : (int)delay;
}

/* The tilt compensation's roll and pitch: the IMU's, FC_TILT_LEAD s ahead by the gyro's Euler
 * rates (the thrust it asks for arrives a motor time constant later; FlightStack._lead_tilt). */
static void fl_lead_tilt(fl_workspace *ws, const fl_measurements *m)
{
    mpcgen_real phi = m->attitude[0], theta = m->attitude[1];
    mpcgen_real p = m->rates[0], q = m->rates[1], r = m->rates[2];
    ws->tilt[0] = phi;
    ws->tilt[1] = theta;
    if (FC_TILT_LEAD > FC_ZERO && fl_finite(p) && fl_finite(q) && fl_finite(r)) {
        ws->tilt[0] = phi + FC_TILT_LEAD * (p + (q * FC_SIN(phi) + r * FC_COS(phi)) * FC_TAN(theta));
        ws->tilt[1] = theta + FC_TILT_LEAD * (q * FC_COS(phi) - r * FC_SIN(phi));
    }
}

static void fl_command(fl_workspace *ws, const fl_measurements *m, fl_output *out)
{
    mpcgen_real U1 = ws->U1, comp = FC_ONE;
    int i, j;
    if (FC_TILT && fl_finite(ws->tilt[0]) && fl_finite(ws->tilt[1])) {
        mpcgen_real c = FC_COS(ws->tilt[0]) * FC_COS(ws->tilt[1]);
        U1 = fl_clip(U1 / (c > FC_HALF ? c : FC_HALF), ws->alt.u_min[0], ws->alt.u_max[0]);
    }
    out->U[0] = U1;
    for (i = 0; i < 3; ++i) {
        out->U[i + 1] = ws->tau[i];
    }
    if (FC_BATTERY && m->voltage > FC_ZERO) {
        comp = FC_POW((mpcgen_real)FC_V_NOM / m->voltage, (mpcgen_real)FC_BATTERY_EXPONENT);
    }
    for (i = 0; i < 4; ++i) {
        mpcgen_real acc = FC_ZERO;
        for (j = 0; j < 4; ++j) {
            acc += fl_pwm_map[i * 4 + j] * out->U[j];
        }
        out->thrust[i] = acc * (mpcgen_real)FC_THRUST_PER_PWM;
        out->pwm[i] = fl_clip(acc * comp, FC_ZERO, FC_ONE);
    }
}

void fl_reset(fl_workspace *ws, const fl_measurements *m, long first_tick)
{
    int i, j, k;
    mpcgen_real x0[FC_NXM_MAX];
    alt_init(&ws->alt);
    pos_init(&ws->pos);
    att_init(&ws->att);
    for (i = 0; i < FL_NLOOPS; ++i) {
        ws->release[i] = first_tick;
        ws->misses[i] = ws->dropped[i] = ws->status[i] = 0;
        ws->out.status[i] = 0;
    }
    ws->last_tick = first_tick;
    ws->policy = FC_POLICY;
    ws->U1 = fl_clip(alt_u_ref[0], ws->alt.u_min[0], ws->alt.u_max[0]);
    fl_lead_tilt(ws, m);
    for (i = 0; i < POS_NU; ++i) {
        ws->ang[i] = FC_ZERO;
    }
    for (i = 0; i < POS_N * POS_NU; ++i) {
        ws->plan[i] = ws->pend_plan[i] = FC_ZERO;
    }
    ws->plan_t = ws->pend_t = 0.0;
    for (i = 0; i < 3; ++i) {
        ws->tau[i] = ws->tau_act[i] = FC_ZERO;
        ws->pend_tick[i] = -1;
        ws->pend_order[i] = 0;
        ws->skip[i] = ws->moves_skipped[i] = ws->solved[i] = 0;
        for (j = 0; j < FC_NU_MAX; ++j) {
            ws->pend_u[i][j] = FC_ZERO;
        }
        ws->frame_seen[i] = m->frame;
        ws->acc_head[i] = 0;
        ws->delay_due[i] = -1;
        ws->acc_delay[i] = fc_obs_delay[i];
        for (k = 0; k < FL_HISTORY; ++k) {
            ws->acc[i][k][0] = ws->acc[i][k][1] = ws->acc[i][k][2] = FC_ZERO;
        }
    }
    ws->mode = FL_TRACK;
    ws->holds = 0;
    ws->hold[0] = ws->hold[1] = ws->hold[2] = FC_ZERO;
    ws->t_rejoin = 0.0;
    for (k = 0; k < FL_HISTORY; ++k) {
        ws->rate[k] = FC_ZERO;
    }
    ws->rate_head = 0;
    ws->rate_n = FC_POS_OBS ? fc_obs_delay[FL_OBS_POS] : 0;
    ws->last_yaw = m->yaw;
    /* the observers start at the measured state (FlightStack._model_state) */
#if FC_ALT_OBS
    x0[0] = m->position[2];
    x0[1] = m->velocity[2];
    alt_observer_init(&ws->obs_alt, x0);
    alt_observer_set_delay(&ws->obs_alt, fc_obs_delay[FL_OBS_ALT]);
#endif
#if FC_POS_OBS
    x0[0] = m->position[0];
    x0[1] = m->velocity[0];
    x0[2] = m->position[1];
    x0[3] = m->velocity[1];
    pos_observer_init(&ws->obs_pos, x0);
    pos_observer_set_delay(&ws->obs_pos, fc_obs_delay[FL_OBS_POS]);
#endif
#if FC_ATT_OBS
    for (i = 0; i < FC_NXM_MAX; ++i) {
        x0[i] = FC_ZERO;
    }
    x0[0] = m->attitude[0];
    x0[1] = m->rates[0];
    x0[2] = m->attitude[1];
    x0[3] = m->rates[1];
    x0[4] = m->yaw;
    x0[5] = m->rates[2];
    att_observer_init(&ws->obs_att, x0);
    att_observer_set_delay(&ws->obs_att, fc_obs_delay[FL_OBS_ATT]);
#endif
    (void)x0;
    /* latency estimator */
    ws->lat_on = FC_LATENCY;
    ws->lat_lag = fc_obs_delay[FL_OBS_POS];
    ws->lat_power = FC_ZERO;
    for (k = 0; k < FL_LATENCY_LAGS; ++k) {
        ws->lat_S[k] = FC_ZERO;
    }
    fl_lat_restart(ws);
    ws->lat_frames = ws->lat_gap = ws->lat_has_a = 0;
    ws->lat_fit = FC_ZERO;
    ws->lat_has_fit = 0;
    ws->lat_a_prev[0] = ws->lat_a_prev[1] = FC_ZERO;
    ws->lat_m_prev[0] = ws->lat_m_prev[1] = FC_ZERO;
    ws->out.ran = 0;
    ws->out.mode = FL_TRACK;
    ws->out.healthy = fl_healthy(ws);
    ws->out.latency = ws->lat_lag;
    fl_command(ws, m, &ws->out);
}

int fl_due(const fl_workspace *ws, long tick)
{
    int i, bits = 0;
    for (i = 0; i < FL_NLOOPS; ++i) {
        if (fl_present[i] && tick >= ws->release[i]) {
            bits |= FL_BIT(i);
        }
    }
    return bits;
}

long fl_next_tick(const fl_workspace *ws)
{
    long k = -1;
    int i;
    for (i = 0; i < FL_NLOOPS; ++i) {
        if (fl_present[i] && (k < 0 || ws->release[i] < k)) {
            k = ws->release[i];
        }
    }
    for (i = 0; i < 3; ++i) {
        if (ws->pend_tick[i] >= 0 && ws->pend_tick[i] < k) {
            k = ws->pend_tick[i];
        }
    }
    return k;
}

/* The late commands due at tick, in the order they were made. */
static void fl_apply_pending(fl_workspace *ws, long tick)
{
    for (;;) {
        int i, best = -1;
        for (i = 0; i < 3; ++i) {
            if (ws->pend_tick[i] >= 0 && ws->pend_tick[i] <= tick
                && (best < 0 || ws->pend_tick[i] < ws->pend_tick[best]
                    || (ws->pend_tick[i] == ws->pend_tick[best]
                        && ws->pend_order[i] < ws->pend_order[best]))) {
                best = i;
            }
        }
        if (best < 0) {
            return;
        }
        fl_apply(ws, best, ws->pend_u[best], ws->pend_plan, ws->pend_t);
        ws->pend_tick[best] = -1;
    }
}

int fl_step(fl_workspace *ws, long tick, const fl_measurements *m, const fl_reference *ref,
            fl_output *out)
{
    double t = (double)tick * FL_DT;
    mpcgen_real shifted[POS_N * POS_NU];
    int i, order = 0, result = FL_OK, running;
    if (tick < ws->last_tick) {
        if (out != 0) {
            *out = ws->out;
        }
        return FL_BAD_TICK;
    }
    ws->last_tick = tick;
    fl_apply_pending(ws, tick);
    running = fl_due(ws, tick);
    ws->out.ran = running;
    if (running) {
        fl_lead_tilt(ws, m);
        if (fl_finite(m->yaw)) { /* the latest finite mocap yaw */
            ws->last_yaw = m->yaw;
        }
    }
    for (i = 0; i < FL_NLOOPS; ++i) {
        mpcgen_real u[FC_NU_MAX];
        int status = 0, late;
        if (!(running & FL_BIT(i))) {
            continue;
        }
        if (tick - ws->release[i] >= fl_period[i]) {
            result = FL_OVERRUN;
        }
        ws->release[i] = (tick / fl_period[i] + 1) * fl_period[i];
        switch (i) {
#if FC_ALT_OBS
        case FL_OBS_ALT: status = fl_observe_alt(ws, m); break;
#endif
#if FC_POS_OBS
        case FL_OBS_POS: status = fl_observe_pos(ws, m); break;
#endif
#if FC_ATT_OBS
        case FL_OBS_ATT: status = fl_observe_att(ws, m); break;
#endif
        case FL_ALT: status = fl_run_alt(ws, t, m, ref, u); break;
        case FL_POS: status = fl_run_pos(ws, t, m, ref, u); break;
        case FL_ATT: status = fl_run_att(ws, t, m, u); break;
        default: break;
        }
        ws->status[i] = ws->out.status[i] = status;
        if (i >= FL_ALT) {
            int j = i - FL_ALT, iters = j == 0 ? ws->alt.iterations
                                      : (j == 1 ? ws->pos.iterations : ws->att.iterations);
            const mpcgen_real *plan = j == 1 ? ws->pos.z : ws->plan;
            if (j == 1 && status == FL_SKIPPED) { /* the plan the skipped solve follows */
                int c, r;
                for (r = 0; r < POS_N; ++r) {
                    int from = r + ws->moves_skipped[1] < POS_N - 1 ? r + ws->moves_skipped[1] : POS_N - 1;
                    for (c = 0; c < POS_NU; ++c) {
                        shifted[r * POS_NU + c] = ws->pos.z[from * POS_NU + c];
                    }
                }
                plan = shifted;
            }
            late = fl_late(ws, i, iters);
            if (late == 0) {
                fl_apply(ws, j, u, plan, t);
            } else if (late > 0) {
                int c;
                ws->pend_tick[j] = tick + late;
                ws->pend_order[j] = order;
                for (c = 0; c < FC_NU_MAX; ++c) {
                    ws->pend_u[j][c] = u[c];
                }
                if (j == 1 && FC_PLANNED) {
                    for (c = 0; c < POS_N * POS_NU; ++c) {
                        ws->pend_plan[c] = plan[c];
                    }
                    ws->pend_t = t;
                }
            } else {
                ws->dropped[i] += 1;
            }
        }
        ++order;
    }
    ws->out.mode = ws->mode;
    ws->out.healthy = fl_healthy(ws);
    ws->out.latency = ws->lat_on ? ws->lat_lag : fc_obs_delay[FL_OBS_POS];
    fl_command(ws, m, &ws->out);
    if (out != 0) {
        *out = ws->out;
    }
    return result;
}
