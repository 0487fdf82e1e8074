/*
 * The flight software's latency estimator (firmware_sim.flight.latency.LatencyEstimator): the
 * motion capture's latency learnt from the accelerometer. Copied verbatim into NAME_flight.c
 * between templates/flight.c's helpers and its observer feeds, under the same names.
 */

static void fl_lat_restart(fl_workspace *ws)
{
    int k, c;
    for (c = 0; c < 2; ++c) {
        ws->lat_v[c] = FC_ZERO;
        ws->lat_hm[0][c] = ws->lat_hm[1][c] = FC_ZERO;
        ws->lat_hi[0][c] = ws->lat_hi[1][c] = FC_ZERO;
    }
    for (k = 0; k < FL_LATENCY_LAGS; ++k) {
        ws->lat_i[k][0] = ws->lat_i[k][1] = FC_ZERO;
    }
    ws->lat_has_m = 0;
    ws->lat_hold = 0;
}

#if FC_ALT_OBS || FC_POS_OBS /* the estimator runs in the position observers' steps */
/* Two first-order high-passes in series fed with the input's increment. */
static void fl_hp2(mpcgen_real st[2][2], const mpcgen_real *inc, mpcgen_real *out)
{
    int c;
    for (c = 0; c < 2; ++c) {
        mpcgen_real s1 = FC_LAT_POLE * (st[0][c] + inc[c]);
        st[1][c] = FC_LAT_POLE * (st[1][c] + s1 - st[0][c]);
        st[0][c] = s1;
        out[c] = st[1][c];
    }
}

/* One frame period: the inertial chain always, the frames' chain on a fresh frame. */
static void fl_lat_inertial(fl_workspace *ws, const mpcgen_real *accel)
{
    mpcgen_real a[2], a_prev[2], v_new[2], dP[2], i_now[2];
    int k, c;
    a[0] = accel[0];
    a[1] = accel[1];
    if (!(fl_finite(a[0]) && fl_finite(a[1]))) {
        a[0] = ws->lat_has_a ? ws->lat_a_prev[0] : FC_ZERO;
        a[1] = ws->lat_has_a ? ws->lat_a_prev[1] : FC_ZERO;
    }
    for (c = 0; c < 2; ++c) {
        a_prev[c] = ws->lat_has_a ? ws->lat_a_prev[c] : a[c];
        ws->lat_a_prev[c] = a[c];
    }
    ws->lat_has_a = 1;
    for (c = 0; c < 2; ++c) {
        v_new[c] = ws->lat_v[c] + FC_HALF_H * (a_prev[c] + a[c]);
        dP[c] = FC_HALF_H * (ws->lat_v[c] + v_new[c]);
        ws->lat_v[c] = v_new[c];
    }
    fl_hp2(ws->lat_hi, dP, i_now);
    for (k = FL_LATENCY_LAGS - 1; k > 0; --k) {
        ws->lat_i[k][0] = ws->lat_i[k - 1][0];
        ws->lat_i[k][1] = ws->lat_i[k - 1][1];
    }
    ws->lat_i[0][0] = i_now[0];
    ws->lat_i[0][1] = i_now[1];
}

/* The running means of every lag's misfit, and the lag in use moved on clear evidence. */
static void fl_lat_fit(fl_workspace *ws, const mpcgen_real *m_now)
{
    mpcgen_real e_max = FC_ZERO, p_max = FC_ZERO, smin, mm, fit;
    int k, best, warm = ws->lat_frames > FL_LATENCY_LAGS - 1 + FC_LAT_WARM;
    smin = ws->lat_S[0];
    for (k = 1; k < FL_LATENCY_LAGS; ++k) {
        smin = ws->lat_S[k] < smin ? ws->lat_S[k] : smin;
    }
    if (warm) { /* a sample beyond 25x the running means (a glitch) counts as 25x */
        e_max = FC_LAT_CLIP * smin;
        p_max = FC_LAT_CLIP * ws->lat_power + FC_TINY;
    }
    for (k = 0; k < FL_LATENCY_LAGS; ++k) {
        mpcgen_real d0 = m_now[0] - ws->lat_i[k][0], d1 = m_now[1] - ws->lat_i[k][1];
        mpcgen_real e = d0 * d0 + d1 * d1;
        if (warm && e > e_max) {
            e = e_max;
        }
        ws->lat_S[k] += FC_LAT_MIX * (e - ws->lat_S[k]);
    }
    mm = m_now[0] * m_now[0] + m_now[1] * m_now[1];
    if (warm && mm > p_max) {
        mm = p_max;
    }
    ws->lat_power += FC_LAT_MIX * (mm - ws->lat_power);
    if (!warm) {
        return;
    }
    best = 0;
    for (k = 1; k < FL_LATENCY_LAGS; ++k) {
        if (ws->lat_S[k] < ws->lat_S[best]) {
            best = k;
        }
    }
    fit = (mpcgen_real)best;
    if (best > 0 && best < FL_LATENCY_LAGS - 1) { /* parabola through the minimum and its neighbours */
        mpcgen_real s0 = ws->lat_S[best - 1], s1 = ws->lat_S[best], s2 = ws->lat_S[best + 1];
        mpcgen_real den = s0 - FC_TWO * s1 + s2;
        if (den > FC_ZERO) {
            fit = (mpcgen_real)best + FC_HALF * (s0 - s2) / den;
        }
    }
    ws->lat_fit = fit;
    ws->lat_has_fit = 1;
    /* move only when the lag fits clearly better than the one in use and explains most of
     * the frames' band-passed motion (in a noise-only hover it cannot) */
    if (FC_FABS(fit - (mpcgen_real)ws->lat_lag) >= FC_ONE
        && ws->lat_S[best] < FC_LAT_ACCEPT * ws->lat_S[ws->lat_lag]
        && ws->lat_S[best] < FC_LAT_EXPLAIN * ws->lat_power) {
        int lag = (int)FC_RINT(fit);
        ws->lat_lag = lag < 0 ? 0 : (lag > FL_LATENCY_LAGS - 1 ? FL_LATENCY_LAGS - 1 : lag);
    }
}

static int fl_lat_step(fl_workspace *ws, const mpcgen_real *accel, const mpcgen_real *pos,
                       int fresh)
{
    mpcgen_real inc[2], m_now[2];
    fl_lat_inertial(ws, accel);
    if (!fresh || !(fl_finite(pos[0]) && fl_finite(pos[1]))) {
        ws->lat_gap += ws->lat_has_m;
        return ws->lat_lag;
    }
    if (ws->lat_gap >= 3) { /* frames resume after a gap: restart both chains together */
        ws->lat_gap = 0;
        fl_lat_restart(ws);
        ws->lat_hold = FC_LAT_HOLD;
    }
    ws->lat_gap = 0;
    if (!ws->lat_has_m) {
        ws->lat_m_prev[0] = pos[0];
        ws->lat_m_prev[1] = pos[1];
        ws->lat_has_m = 1;
        return ws->lat_lag;
    }
    inc[0] = pos[0] - ws->lat_m_prev[0];
    inc[1] = pos[1] - ws->lat_m_prev[1];
    fl_hp2(ws->lat_hm, inc, m_now);
    ws->lat_m_prev[0] = pos[0];
    ws->lat_m_prev[1] = pos[1];
    ws->lat_frames += 1;
    if (ws->lat_hold > 0) {
        ws->lat_hold -= 1;
        return ws->lat_lag;
    }
    if (ws->lat_frames <= FL_LATENCY_LAGS - 1) { /* the inertial history is not full yet */
        return ws->lat_lag;
    }
    fl_lat_fit(ws, m_now);
    return ws->lat_lag;
}
#endif /* FC_ALT_OBS || FC_POS_OBS */
