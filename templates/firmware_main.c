/*
 * firmware_main.c: the cascaded MPC of the shipped config.toml ("qdrone2") as firmware.
 *
 * An example, not generated: it shows how the three generated controllers are wired on a
 * flight computer. One hardware tick counter drives everything; each controller runs at its
 * own rate (ALTITUDE_TS, XY_TS, ATTITUDE_TS from the generated headers):
 *
 *     altitude 10 Hz   state [z, zdot]                      -> U1 (N)
 *     xy       20 Hz   state [x, xdot, y, ydot]             -> [theta_d, phi_d] (rad)
 *     attitude 40 Hz   state [phi, p, theta, q, psi, r,     -> U2, U3, U4 (N m)
 *                             U2_act, U3_act, U4_act]       (quadrotor.attitude_lag)
 *
 * Cascade ([[cascade]] of config.toml, into = [1, 0]): input j of the x-y MPC is the
 * reference of output xy_into_attitude[j] of the attitude MPC, i.e. theta_d -> theta, phi_d -> phi;
 * over the attitude horizon the references follow the x-y MPC's plan (xy_ws.z, held at the
 * x-y rate), as the SIL harness does with sim.attitude_reference = "planned" (the shipped
 * config flies "held": the current x-y command over the whole horizon). Loops that fall due
 * in the same tick run outer to inner, so the attitude MPC sees a fresh x-y plan.
 *
 * The controller path (controllers_step and below it) makes no operating system call: no
 * allocation, no I/O, no clock; all memory is static. Everything the firmware needs from the
 * board is in the section marked "USER: REPLACE". The stand-ins there simulate a quadrotor
 * on the host so that this file runs as it is:
 *
 *     mpcgen build config.toml --no-compile
 *     cc -std=c99 -O2 -I generated/qdrone2 templates/firmware_main.c generated/qdrone2/[a-z]*.c -lm
 *     ./a.out            (prints one summary line; exit status 0 when every solve succeeded)
 *
 * (compile every .c file of the generated directory, whatever their names.) The same file
 * compiles for a microcontroller with a float build (mpcgen build --precision float): only
 * the board section changes.
 */
#include <stdint.h>

#include "altitude.h"
#include "xy.h"
#include "attitude.h"

/* ---- Configuration (values of config.toml) ------------------------------------------------ */

#define TICK_HZ 1000u /* the hardware tick: a 1 kHz timer interrupt */
/* From the generated headers, so nothing of config.toml is repeated here: the altitude MPC's
 * desired input altitude_u_ref (u_ref, the hover thrust m g) and the cascade map
 * xy_into_attitude ([[cascade]] from = "xy", to = "attitude", into = [1, 0]). */

/* Loop periods in ticks (Ts * TICK_HZ; config.toml's rates are whole multiples of a tick). */
static const uint32_t ALT_PERIOD = (uint32_t)((double)ALTITUDE_TS * TICK_HZ + 0.5);
static const uint32_t XY_PERIOD = (uint32_t)((double)XY_TS * TICK_HZ + 0.5);
static const uint32_t ATT_PERIOD = (uint32_t)((double)ATTITUDE_TS * TICK_HZ + 0.5);

/* What the board measures: position and velocity (inertial, m and m/s), Euler angles (rad,
 * yaw wrapped to [-pi, pi]) and body rates (rad/s). */
struct sensors {
    double pos[3], vel[3], att[3], rates[3];
};

/* ---- Board interface: implemented in the USER section at the end of this file ------------- */
static void board_init(void);
static int board_wait_tick(uint32_t *tick);          /* 0: stop (host simulation ends) */
static uint32_t board_ticks(void);                   /* the tick counter now */
static void board_read_sensors(struct sensors *s);
static void board_write_actuators(const double U[4]); /* U1 (N), U2..U4 (N m) -> motors */
static int board_finish(int failures);               /* main's exit status */

/* The mission: the position reference at a tick (here: hover at 1 m, then a step). */
static void reference_position(uint32_t tick, double p[3])
{
    if (tick < 1u * TICK_HZ) {
        p[0] = 0.0; p[1] = 0.0; p[2] = 1.0;
    } else {
        p[0] = 0.5; p[1] = -0.5; p[2] = 1.5;
    }
}

/* ---- The controller path ----------------------------------------------------------------- */

static altitude_workspace alt_ws;
static xy_workspace xy_ws;
static attitude_workspace att_ws;

static double U[4];                         /* the command: U1, U2, U3, U4 */
static mpcgen_real xy_plan[XY_NZ];          /* the x-y MPC's last plan ... */
static uint32_t xy_plan_tick;               /* ... and the tick it was made at */

/* Per-loop statistics a firmware would expose on its telemetry. */
struct loop_stats {
    uint32_t solves, active, capped, bad; /* status 0/1, 1, 2, < 0 */
};
static struct loop_stats alt_stats, xy_stats, att_stats;
static uint32_t overruns;                   /* ticks whose loops ran past the next tick */

static void count(struct loop_stats *st, int status)
{
    st->solves++;
    if (status == 1) {
        st->active++;
    } else if (status == 2) {
        st->capped++;
    } else if (status < 0) {
        st->bad++;
    }
}

static void controllers_init(void)
{
    int i;
    altitude_init(&alt_ws);
    xy_init(&xy_ws);
    attitude_init(&att_ws);
    U[0] = (double)altitude_u_ref[0];
    U[1] = U[2] = U[3] = 0.0;
    for (i = 0; i < XY_NZ; ++i) {
        xy_plan[i] = (mpcgen_real)0.0;
    }
    xy_plan_tick = 0u;
}

static void run_altitude(const struct sensors *s, uint32_t tick)
{
    mpcgen_real x[ALTITUDE_NX], w[ALTITUDE_N * ALTITUDE_NY], ud[ALTITUDE_NU], u[ALTITUDE_NU];
    double p[3];
    int i;
    x[0] = (mpcgen_real)s->pos[2];
    x[1] = (mpcgen_real)s->vel[2];
    for (i = 2; i < ALTITUDE_NX; ++i) { /* disturbance estimates: none in this example */
        x[i] = (mpcgen_real)0.0;
    }
    for (i = 0; i < ALTITUDE_N; ++i) { /* references at the next N samples (preview) */
        reference_position(tick + (uint32_t)(i + 1) * ALT_PERIOD, p);
        w[i * ALTITUDE_NY] = (mpcgen_real)p[2];
    }
    ud[0] = altitude_u_ref[0];
    count(&alt_stats, altitude_solve(&alt_ws, x, w, ud, u));
    U[0] = (double)u[0]; /* a status < 0 comes with the safe output: apply it as it is */
}

static void run_xy(const struct sensors *s, uint32_t tick)
{
    mpcgen_real x[XY_NX], w[XY_N * XY_NY], ud[XY_NU], u[XY_NU];
    double p[3];
    int i, status;
    x[0] = (mpcgen_real)s->pos[0];
    x[1] = (mpcgen_real)s->vel[0];
    x[2] = (mpcgen_real)s->pos[1];
    x[3] = (mpcgen_real)s->vel[1];
    for (i = 4; i < XY_NX; ++i) {
        x[i] = (mpcgen_real)0.0;
    }
    for (i = 0; i < XY_N; ++i) {
        reference_position(tick + (uint32_t)(i + 1) * XY_PERIOD, p);
        w[i * XY_NY + 0] = (mpcgen_real)p[0];
        w[i * XY_NY + 1] = (mpcgen_real)p[1];
    }
    for (i = 0; i < XY_NU; ++i) {
        ud[i] = (mpcgen_real)0.0;
    }
    status = xy_solve(&xy_ws, x, w, ud, u);
    count(&xy_stats, status);
    for (i = 0; i < XY_NZ; ++i) { /* the plan; after a rejected input, hold the safe output */
        xy_plan[i] = status < 0 ? u[i % XY_NU] : xy_ws.z[i];
    }
    xy_plan_tick = tick;
}

static void run_attitude(const struct sensors *s, uint32_t tick)
{
    mpcgen_real x[ATTITUDE_NX], w[ATTITUDE_N * ATTITUDE_NY], ud[ATTITUDE_NU], u[ATTITUDE_NU];
    int i, j;
    x[0] = (mpcgen_real)s->att[0];
    x[1] = (mpcgen_real)s->rates[0];
    x[2] = (mpcgen_real)s->att[1];
    x[3] = (mpcgen_real)s->rates[1];
    x[4] = (mpcgen_real)s->att[2];
    x[5] = (mpcgen_real)s->rates[2];
    for (i = 6; i < ATTITUDE_NX; ++i) { /* delivered torques (quadrotor.attitude_lag) and */
        x[i] = (mpcgen_real)0.0;        /* disturbance estimates: this example has no observer */
    }
    for (i = 0; i < ATTITUDE_N; ++i) {
        /* move m of the x-y plan holds from xy_plan_tick + m XY_PERIOD on; last move held */
        uint32_t m = (tick + (uint32_t)(i + 1) * ATT_PERIOD - xy_plan_tick) / XY_PERIOD;
        if (m > (uint32_t)(XY_N - 1)) {
            m = (uint32_t)(XY_N - 1);
        }
        for (j = 0; j < ATTITUDE_NY; ++j) {
            w[i * ATTITUDE_NY + j] = (mpcgen_real)0.0; /* psi reference 0 */
        }
        for (j = 0; j < XY_NU; ++j) {
            w[i * ATTITUDE_NY + xy_into_attitude[j]] = xy_plan[m * XY_NU + (uint32_t)j];
        }
    }
    for (i = 0; i < ATTITUDE_NU; ++i) {
        ud[i] = (mpcgen_real)0.0;
    }
    count(&att_stats, attitude_solve(&att_ws, x, w, ud, u));
    U[1] = (double)u[0];
    U[2] = (double)u[1];
    U[3] = (double)u[2];
}

/* Run the loops due at this tick, outer to inner; returns 1 when any ran. */
static int controllers_step(const struct sensors *s, uint32_t tick)
{
    int ran = 0;
    if (tick % ALT_PERIOD == 0u) {
        run_altitude(s, tick);
        ran = 1;
    }
    if (tick % XY_PERIOD == 0u) {
        run_xy(s, tick);
        ran = 1;
    }
    if (tick % ATT_PERIOD == 0u) {
        run_attitude(s, tick);
        ran = 1;
    }
    return ran;
}

static int is_finite(double v)
{
    return v == v && v - v == 0.0; /* false for NaN and +-Inf */
}

int main(void)
{
    struct sensors s;
    uint32_t tick;
    int failures = 0, i;
    controllers_init();
    board_init();
    while (board_wait_tick(&tick)) {
        if (tick % ATT_PERIOD != 0u && tick % XY_PERIOD != 0u && tick % ALT_PERIOD != 0u) {
            continue; /* nothing due: a firmware sleeps until the next tick */
        }
        board_read_sensors(&s);
        if (controllers_step(&s, tick)) {
            board_write_actuators(U);
        }
        if (board_ticks() != tick) {
            overruns++; /* the loops took longer than one tick */
        }
        for (i = 0; i < 4; ++i) {
            failures |= !is_finite(U[i]);
        }
    }
    failures |= alt_stats.bad != 0u || xy_stats.bad != 0u || att_stats.bad != 0u;
    return board_finish(failures);
}

/* =============================================================================================
 * USER: REPLACE everything below with your board's code.
 *
 * On a microcontroller: board_init starts a TICK_HZ timer whose interrupt increments
 * g_ticks; board_wait_tick sleeps (__WFI) until g_ticks changes and never returns 0;
 * board_read_sensors reads the IMU, the position estimate and the battery; board_write_
 * actuators maps U1..U4 to motor commands (PWM = T_m U, config.toml's pwm_map) and writes them.
 *
 *     static volatile uint32_t g_ticks;
 *     void SysTick_Handler(void) { g_ticks++; }
 *     static int board_wait_tick(uint32_t *tick)
 *     {
 *         static uint32_t last;
 *         while (g_ticks == last) { __WFI(); }
 *         *tick = last = g_ticks;
 *         return 1;
 *     }
 *
 * The stand-ins below instead simulate the quadrotor on the host (a rigid body with the
 * config's mass, inertia and drag, no motor dynamics, Euler steps of one tick), read it
 * without noise, stop after SIM_SECONDS and print a summary.
 * ============================================================================================= */
#include <math.h>
#include <stdio.h>

#ifndef SIM_SECONDS
#define SIM_SECONDS 10u
#endif

static struct {
    uint32_t ticks;
    double pos[3], vel[3], att[3], rates[3];
    double U[4];
} plant;

static void board_init(void)
{
    int i;
    for (i = 0; i < 3; ++i) {
        plant.pos[i] = plant.vel[i] = plant.att[i] = plant.rates[i] = 0.0;
    }
    plant.pos[2] = 1.0; /* hovering at the first reference */
    plant.U[0] = (double)altitude_u_ref[0];
    plant.U[1] = plant.U[2] = plant.U[3] = 0.0;
    plant.ticks = 0u;
}

/* One tick of the rigid body (the nonlinear model of mpcgen/models.py). */
static void plant_step(double dt)
{
    const double m = 1.504, g = 9.81, J[3] = {0.0128, 0.0134, 0.0230};
    const double kdl[3] = {0.5, 0.5, 0.3}, kdr[3] = {0.005, 0.005, 0.01};
    double cph = cos(plant.att[0]), sph = sin(plant.att[0]);
    double cth = cos(plant.att[1]), sth = sin(plant.att[1]);
    double cps = cos(plant.att[2]), sps = sin(plant.att[2]);
    double p = plant.rates[0], q = plant.rates[1], r = plant.rates[2];
    double T = plant.U[0] < 0.0 ? 0.0 : plant.U[0];
    double acc[3], eta_dot[3], rates_dot[3];
    int i;
    acc[0] = T / m * (cps * sth * cph + sps * sph);
    acc[1] = T / m * (sps * sth * cph - cps * sph);
    acc[2] = T / m * (cth * cph) - g;
    eta_dot[0] = p + sph * sth / cth * q + cph * sth / cth * r;
    eta_dot[1] = cph * q - sph * r;
    eta_dot[2] = sph / cth * q + cph / cth * r;
    rates_dot[0] = plant.U[1] / J[0] + (J[1] - J[2]) / J[0] * q * r - kdr[0] / J[0] * p;
    rates_dot[1] = plant.U[2] / J[1] + (J[2] - J[0]) / J[1] * p * r - kdr[1] / J[1] * q;
    rates_dot[2] = plant.U[3] / J[2] + (J[0] - J[1]) / J[2] * p * q - kdr[2] / J[2] * r;
    for (i = 0; i < 3; ++i) {
        plant.vel[i] += dt * (acc[i] - kdl[i] * plant.vel[i] / m);
        plant.pos[i] += dt * plant.vel[i];
        plant.rates[i] += dt * rates_dot[i];
        plant.att[i] += dt * eta_dot[i];
    }
}

static int board_wait_tick(uint32_t *tick)
{
    if (plant.ticks > 0u) {
        plant_step(1.0 / TICK_HZ); /* "time passes" until the next tick */
    }
    if (plant.ticks >= SIM_SECONDS * TICK_HZ) {
        return 0;
    }
    *tick = plant.ticks++;
    return 1;
}

static uint32_t board_ticks(void)
{
    return plant.ticks - 1u; /* the simulation does not advance while the loops run */
}

static void board_read_sensors(struct sensors *s)
{
    int i;
    for (i = 0; i < 3; ++i) {
        s->pos[i] = plant.pos[i];
        s->vel[i] = plant.vel[i];
        s->att[i] = plant.att[i];
        s->rates[i] = plant.rates[i];
    }
    s->att[2] = atan2(sin(plant.att[2]), cos(plant.att[2])); /* yaw in [-pi, pi] */
}

static void board_write_actuators(const double u[4])
{
    int i;
    for (i = 0; i < 4; ++i) {
        plant.U[i] = u[i];
    }
}

static int board_finish(int failures)
{
    double ref[3];
    int i;
    reference_position(plant.ticks, ref);
    printf("t %.3f s pos %.6f %.6f %.6f ref %.3f %.3f %.3f att %.6f %.6f %.6f U %.6f %.6f %.6f %.6f",
           (double)plant.ticks / TICK_HZ, plant.pos[0], plant.pos[1], plant.pos[2],
           ref[0], ref[1], ref[2], plant.att[0], plant.att[1], plant.att[2],
           plant.U[0], plant.U[1], plant.U[2], plant.U[3]);
    printf(" solves %lu %lu %lu active %lu %lu %lu capped %lu %lu %lu bad %lu %lu %lu overruns %lu\n",
           (unsigned long)alt_stats.solves, (unsigned long)xy_stats.solves,
           (unsigned long)att_stats.solves, (unsigned long)alt_stats.active,
           (unsigned long)xy_stats.active, (unsigned long)att_stats.active,
           (unsigned long)alt_stats.capped, (unsigned long)xy_stats.capped,
           (unsigned long)att_stats.capped, (unsigned long)alt_stats.bad,
           (unsigned long)xy_stats.bad, (unsigned long)att_stats.bad, (unsigned long)overruns);
    for (i = 0; i < 3; ++i) {
        failures |= !is_finite(plant.pos[i]) || !is_finite(plant.att[i]);
    }
    return failures ? 1 : 0;
}
