/*
 * firmware_main.c: the flight software of the shipped config.toml ("qdrone2") on a board.
 *
 * An example, not generated. Everything that decides a command is the generated flight
 * software, qdrone2_flight.c (the code the SIL flies and tests/test_flight_c.py checks against
 * its Python reference): the loops' schedule, the observers, the latency estimate, the
 * reference governor, the feed-forward, tilt compensation and the PWM chain. This file is
 * only the shim around it:
 *
 *     every base tick (QDRONE2_FLIGHT_DT = 1/600 s):
 *         sensors in  -> qdrone2_flight_measurements  (board_read_sensors)
 *         trajectory  -> qdrone2_flight_reference     (reference_fill, where the loops due read it)
 *         qdrone2_flight_step
 *         out.pwm     -> the four ESCs                (board_write_pwm)
 *
 * All memory is static, no allocation, no clock in the control path. Everything the firmware
 * needs from the board is in the section marked "USER: REPLACE". The stand-ins there simulate
 * a quadrotor on the host so that this file runs as it is:
 *
 *     mpcgen build config.toml --no-compile
 *     cc -std=c99 -O2 -I generated/qdrone2 templates/firmware_main.c generated/qdrone2/[a-z]*.c -lm
 *     ./a.out            (flies the helix; one summary line; exit status 0 when it tracked)
 *
 * The same file compiles for a microcontroller with a float build (mpcgen build --precision
 * float): only the board section changes.
 */
#include <math.h>

#include "qdrone2_flight.h"

#define TICK_HZ 600L /* 1 / QDRONE2_FLIGHT_DT: the hardware tick (a timer interrupt) */

/* ---- Board interface: implemented in the USER section at the end of this file ------------- */
static void board_init(void);
static int board_wait_tick(long *tick);              /* 0: stop (host simulation ends) */
static void board_read_sensors(qdrone2_flight_measurements *m);
static void board_write_pwm(const mpcgen_real pwm[4]); /* duty cycles in [0, 1] */
static int board_finish(const qdrone2_flight_workspace *ws, int failures); /* main's exit status */

/* ---- The mission: the paper's helix (66), position, velocity, acceleration at time t ------ */
static void helix(double t, mpcgen_real p[3], mpcgen_real v[3], mpcgen_real a[3])
{
    p[0] = (mpcgen_real)sin(0.5 * t);
    p[1] = (mpcgen_real)cos(0.5 * t);
    p[2] = (mpcgen_real)(1.0 + 0.5 * sin(0.05 * t));
    v[0] = (mpcgen_real)(0.5 * cos(0.5 * t));
    v[1] = (mpcgen_real)(-0.5 * sin(0.5 * t));
    v[2] = (mpcgen_real)(0.025 * cos(0.05 * t));
    a[0] = (mpcgen_real)(-0.25 * sin(0.5 * t));
    a[1] = (mpcgen_real)(-0.25 * cos(0.5 * t));
    a[2] = (mpcgen_real)(-0.00125 * sin(0.05 * t));
}

/* The trajectory where the MPC loops due at tick read it (qdrone2_flight.h: the horizons
 * of the altitude and x-y MPCs, p, v, a one sample ahead, and the position now). */
static void reference_fill(long tick, int due, qdrone2_flight_reference *ref)
{
    const double t = (double)tick * QDRONE2_FLIGHT_DT;
    mpcgen_real p[3], v[3], a[3];
    int i, k;
    helix(t, ref->position_now, v, a);
    ref->derivatives = 1;
    if (due & (1 << QDRONE2_FLIGHT_ALT)) {
        for (i = 0; i < ALTITUDE_N; ++i) {
            helix(t + (double)ALTITUDE_TS * (double)(i + 1), p, v, a);
            ref->altitude_z[i] = p[2];
        }
        helix(t + (double)ALTITUDE_TS, p, v, a);
        for (k = 0; k < 3; ++k) {
            ref->altitude_ahead[k] = p[k];
            ref->altitude_ahead[3 + k] = v[k];
            ref->altitude_ahead[6 + k] = a[k];
        }
    }
    if (due & (1 << QDRONE2_FLIGHT_POS)) {
        for (i = 0; i < XY_N; ++i) {
            helix(t + (double)XY_TS * (double)(i + 1), p, v, a);
            ref->xy_position[2 * i] = p[0];
            ref->xy_position[2 * i + 1] = p[1];
        }
        helix(t + (double)XY_TS, p, v, a);
        for (k = 0; k < 3; ++k) {
            ref->xy_ahead[k] = p[k];
            ref->xy_ahead[3 + k] = v[k];
            ref->xy_ahead[6 + k] = a[k];
        }
    }
}

static qdrone2_flight_workspace flight; /* the flight software's memory */

int main(void)
{
    qdrone2_flight_measurements m;
    qdrone2_flight_reference ref;
    qdrone2_flight_output out;
    long tick;
    int failures = 0, i;
    board_init();
    board_read_sensors(&m);
    qdrone2_flight_reset(&flight, &m, 0);
    while (board_wait_tick(&tick)) {
        int due = qdrone2_flight_due(&flight, tick);
        if (due == 0 && tick < qdrone2_flight_next_tick(&flight)) {
            continue; /* nothing due: a firmware sleeps until the next tick */
        }
        board_read_sensors(&m);
        reference_fill(tick, due, &ref);
        failures |= qdrone2_flight_step(&flight, tick, &m, &ref, &out) < 0;
        board_write_pwm(out.pwm);
        for (i = 0; i < 4; ++i) {
            failures |= !(out.pwm[i] >= 0 && out.pwm[i] <= 1); /* NaN fails too */
        }
    }
    return board_finish(&flight, failures);
}

/* =============================================================================================
 * USER: REPLACE everything below with your board's code.
 *
 * On a microcontroller: board_init starts a TICK_HZ timer whose interrupt increments g_ticks;
 * board_wait_tick sleeps (__WFI) until g_ticks changes and never returns 0;
 * board_read_sensors fills the measurements (motion-capture frame and its counter, IMU
 * attitude, gyro, accelerometer, battery voltage; NaN for what is missing);
 * board_write_pwm sets the four ESC duty cycles (M1 rear-right, M2 front-right, M3 rear-left,
 * M4 front-left).
 *
 *     static volatile long g_ticks;
 *     void SysTick_Handler(void) { g_ticks++; }
 *     static int board_wait_tick(long *tick)
 *     {
 *         static long last;
 *         while (g_ticks == last) { __WFI(); }
 *         *tick = last = g_ticks;
 *         return 1;
 *     }
 *
 * The stand-ins below instead simulate the quadrotor on the host: a rigid body with the
 * config's mass, inertia and drag, driven by the rotor thrusts the PWM gives (no motor
 * dynamics, a full battery at the PWM map's voltage), Euler steps of one tick, motion
 * capture at 120 Hz with 5 ms of latency, no noise; it stops after SIM_SECONDS and prints a
 * summary.
 * ============================================================================================= */
#include <stdio.h>

#ifndef SIM_SECONDS
#define SIM_SECONDS 20L
#endif
#define MOCAP_EVERY 5L  /* ticks: 120 Hz */
#define MOCAP_LATENCY 3 /* ticks: 5 ms */

static struct {
    long ticks, frame;
    double pos[3], vel[3], att[3], rates[3], acc[3];
    double lagged[MOCAP_LATENCY + 1][4]; /* recent positions and yaws, newest first */
    double U[4];
    double err2, worst;                  /* tracking error statistics */
    long samples;
} plant;

static void board_init(void)
{
    mpcgen_real p[3], v[3], a[3];
    int i, k;
    helix(0.0, p, v, a);
    for (i = 0; i < 3; ++i) {
        plant.pos[i] = (double)p[i]; /* hovering at the first reference */
        plant.vel[i] = plant.att[i] = plant.rates[i] = plant.acc[i] = 0.0;
    }
    for (k = 0; k <= MOCAP_LATENCY; ++k) {
        for (i = 0; i < 3; ++i) {
            plant.lagged[k][i] = plant.pos[i];
        }
        plant.lagged[k][3] = 0.0;
    }
    plant.U[0] = 1.504 * 9.81;
    plant.U[1] = plant.U[2] = plant.U[3] = 0.0;
    plant.ticks = plant.frame = plant.samples = 0;
    plant.err2 = plant.worst = 0.0;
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
    double eta_dot[3], rates_dot[3];
    int i;
    plant.acc[0] = T / m * (cps * sth * cph + sps * sph) - kdl[0] * plant.vel[0] / m;
    plant.acc[1] = T / m * (sps * sth * cph - cps * sph) - kdl[1] * plant.vel[1] / m;
    plant.acc[2] = T / m * (cth * cph) - g - kdl[2] * plant.vel[2] / m;
    eta_dot[0] = p + sph * sth / cth * q + cph * sth / cth * r;
    eta_dot[1] = cph * q - sph * r;
    eta_dot[2] = sph / cth * q + cph / cth * r;
    rates_dot[0] = plant.U[1] / J[0] + (J[1] - J[2]) / J[0] * q * r - kdr[0] / J[0] * p;
    rates_dot[1] = plant.U[2] / J[1] + (J[2] - J[0]) / J[1] * p * r - kdr[1] / J[1] * q;
    rates_dot[2] = plant.U[3] / J[2] + (J[0] - J[1]) / J[2] * p * q - kdr[2] / J[2] * r;
    for (i = 0; i < 3; ++i) {
        plant.vel[i] += dt * plant.acc[i];
        plant.pos[i] += dt * plant.vel[i];
        plant.rates[i] += dt * rates_dot[i];
        plant.att[i] += dt * eta_dot[i];
    }
}

static int board_wait_tick(long *tick)
{
    mpcgen_real p[3], v[3], a[3];
    double e2 = 0.0;
    int i, k;
    if (plant.ticks > 0) {
        plant_step(1.0 / (double)TICK_HZ); /* "time passes" until the next tick */
    }
    if (plant.ticks % MOCAP_EVERY == 0) { /* a motion-capture frame, MOCAP_LATENCY ticks old */
        for (k = MOCAP_LATENCY; k > 0; --k) {
            for (i = 0; i < 4; ++i) {
                plant.lagged[k][i] = plant.lagged[k - 1][i];
            }
        }
        plant.frame += 1;
    }
    for (i = 0; i < 3; ++i) {
        plant.lagged[0][i] = plant.pos[i];
    }
    plant.lagged[0][3] = atan2(sin(plant.att[2]), cos(plant.att[2]));
    helix((double)plant.ticks / (double)TICK_HZ, p, v, a);
    for (i = 0; i < 3; ++i) {
        e2 += (plant.pos[i] - (double)p[i]) * (plant.pos[i] - (double)p[i]);
    }
    if (plant.ticks >= 2 * TICK_HZ) { /* statistics after the first 2 s */
        plant.err2 += e2;
        plant.worst = sqrt(e2) > plant.worst ? sqrt(e2) : plant.worst;
        plant.samples += 1;
    }
    if (plant.ticks >= SIM_SECONDS * TICK_HZ) {
        return 0;
    }
    *tick = plant.ticks++;
    return 1;
}

static void board_read_sensors(qdrone2_flight_measurements *m)
{
    double cph = cos(plant.att[0]), sph = sin(plant.att[0]);
    double cth = cos(plant.att[1]), sth = sin(plant.att[1]);
    double cps = cos(plant.att[2]), sps = sin(plant.att[2]);
    double f[3]; /* specific force in the world frame: acceleration + g e3 */
    int i;
    f[0] = plant.acc[0];
    f[1] = plant.acc[1];
    f[2] = plant.acc[2] + 9.81;
    for (i = 0; i < 3; ++i) {
        m->position[i] = (mpcgen_real)plant.lagged[MOCAP_LATENCY][i];
        m->velocity[i] = (mpcgen_real)plant.vel[i];
        m->rates[i] = (mpcgen_real)plant.rates[i];
    }
    m->yaw = (mpcgen_real)plant.lagged[MOCAP_LATENCY][3];
    m->frame = plant.frame;
    m->attitude[0] = (mpcgen_real)plant.att[0];
    m->attitude[1] = (mpcgen_real)plant.att[1];
    /* the accelerometer: R^T f, R the body-to-world rotation (ZYX) */
    m->specific_force[0] = (mpcgen_real)(cps * cth * f[0] + sps * cth * f[1] - sth * f[2]);
    m->specific_force[1] = (mpcgen_real)((cps * sth * sph - sps * cph) * f[0]
                                         + (sps * sth * sph + cps * cph) * f[1] + cth * sph * f[2]);
    m->specific_force[2] = (mpcgen_real)((cps * sth * cph + sps * sph) * f[0]
                                         + (sps * sth * cph - cps * sph) * f[1] + cth * cph * f[2]);
    m->voltage = (mpcgen_real)12.9; /* the PWM map's voltage: no compensation needed */
}

/* The ESCs: rotor thrusts from the duty cycles, then U = (T_m^T T_m)^-1 T_m^T PWM, exact
 * for the X layout (T_m's columns are orthogonal). */
static void board_write_pwm(const mpcgen_real pwm[4])
{
    int i, j;
    for (j = 0; j < 4; ++j) {
        double num = 0.0, den = 0.0;
        for (i = 0; i < 4; ++i) {
            double c = (double)qdrone2_flight_pwm_map[i * 4 + j];
            num += c * (double)pwm[i];
            den += c * c;
        }
        plant.U[j] = num / den;
    }
}

static int board_finish(const qdrone2_flight_workspace *ws, int failures)
{
    double rmse = plant.samples > 0 ? sqrt(plant.err2 / (double)plant.samples) : 0.0;
    int i, bad = 0;
    for (i = 0; i < QDRONE2_FLIGHT_NLOOPS; ++i) {
        bad += ws->status[i] < 0;
    }
    printf("t %.3f s pos %.6f %.6f %.6f rmse %.6f worst %.6f mode %d holds %d latency %d "
           "misses %d %d %d bad %d\n",
           (double)plant.ticks / (double)TICK_HZ, plant.pos[0], plant.pos[1], plant.pos[2],
           rmse, plant.worst, ws->mode, ws->holds, ws->lat_lag, ws->misses[QDRONE2_FLIGHT_ALT],
           ws->misses[QDRONE2_FLIGHT_POS], ws->misses[QDRONE2_FLIGHT_ATT], bad);
    for (i = 0; i < 3; ++i) {
        failures |= !(plant.pos[i] == plant.pos[i]);
    }
    return failures || bad ? 1 : 0;
}
