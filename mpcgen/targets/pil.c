/*
 * pil.c: the generated flight software of a config, driven over a pipe (processor in the loop).
 *
 * Built for the target's ISA (aarch64, run under qemu-aarch64) with the config's generated
 * C. It reads one command a line from stdin and answers each with one line on stdout, every
 * real number in %.17g (exact for double, the precision the driver is built in):
 *
 *     R m...           reset from the measurements m
 *     S tick m... r... one step at tick with measurements m and the reference r
 *     Q                quit
 *
 * Replay (`pil replay FILE`): the same commands as fixed-size binary records of doubles
 * (kind 0 R / 1 S, tick, m with frame as a double, r), no answers: the instruction counter's
 * input, so that parsing text costs no traced instructions.
 * m is position[3] yaw frame velocity[3] attitude[2] rates[3] specific_force[3] voltage;
 * r is position_now[3] altitude_z[ALT_N] xy_position[2 POS_N] altitude_ahead[9]
 * xy_ahead[9] derivatives. The answer: the step's result, U[4] thrust[4] pwm[4] status[6]
 * ran mode healthy latency, then release[6] pend_tick[3] misses[6] dropped[6] iterations[3]
 * holds.
 *
 * pil_mark() is called between commands: the instruction counter (mpcgen.targets.pil)
 * counts each step's instructions between two of its executions.
 */
#include <stdio.h>
#include <stdlib.h>

#include PIL_FLIGHT_HEADER

#ifndef PIL_ALT_N
#error "PIL_ALT_N and PIL_POS_N give the MPCs' horizons"
#endif

static PIL(flight_workspace) ws;

/* An empty call the instruction counter sees in the trace: the boundary of a step. */
__attribute__((noinline)) void pil_mark(void)
{
    __asm__ volatile("" ::: "memory");
}

static int read_reals(mpcgen_real *v, int n)
{
    int i;
    for (i = 0; i < n; ++i) {
        double d;
        if (scanf("%lf", &d) != 1) {
            return 0;
        }
        v[i] = (mpcgen_real)d;
    }
    return 1;
}

static int read_measurements(PIL(flight_measurements) *m)
{
    long frame;
    if (!read_reals(m->position, 3) || !read_reals(&m->yaw, 1) || scanf("%ld", &frame) != 1
        || !read_reals(m->velocity, 3) || !read_reals(m->attitude, 2)
        || !read_reals(m->rates, 3) || !read_reals(m->specific_force, 3)
        || !read_reals(&m->voltage, 1)) {
        return 0;
    }
    m->frame = frame;
    return 1;
}

static int read_reference(PIL(flight_reference) *r)
{
    return read_reals(r->position_now, 3) && read_reals(r->altitude_z, PIL_ALT_N)
           && read_reals(r->xy_position, 2 * PIL_POS_N) && read_reals(r->altitude_ahead, 9)
           && read_reals(r->xy_ahead, 9) && scanf("%d", &r->derivatives) == 1;
}

static void put_reals(const mpcgen_real *v, int n)
{
    int i;
    for (i = 0; i < n; ++i) {
        printf(" %.17g", (double)v[i]);
    }
}

static void answer(int result, const PIL(flight_output) *o)
{
    int i;
    printf("%d", result);
    put_reals(o->U, 4);
    put_reals(o->thrust, 4);
    put_reals(o->pwm, 4);
    for (i = 0; i < 6; ++i) {
        printf(" %d", o->status[i]);
    }
    printf(" %d %d %d %d |", o->ran, o->mode, o->healthy, o->latency);
    for (i = 0; i < 6; ++i) {
        printf(" %ld", ws.release[i]);
    }
    for (i = 0; i < 3; ++i) {
        printf(" %ld", ws.pend_tick[i]);
    }
    for (i = 0; i < 6; ++i) {
        printf(" %d", ws.misses[i]);
    }
    for (i = 0; i < 6; ++i) {
        printf(" %d", ws.dropped[i]);
    }
    printf(" %d %d %d %d\n", ws.alt.iterations, ws.pos.iterations, ws.att.iterations, ws.holds);
    fflush(stdout);
}

#define PIL_NM 18
#define PIL_NR (3 + PIL_ALT_N + 2 * PIL_POS_N + 9 + 9 + 1)

static void unpack(const double *rec, PIL(flight_measurements) *m, PIL(flight_reference) *r)
{
    const double *v = rec + 2;
    int i;
    for (i = 0; i < 3; ++i) {
        m->position[i] = (mpcgen_real)v[i];
        m->velocity[i] = (mpcgen_real)v[5 + i];
        m->rates[i] = (mpcgen_real)v[10 + i];
        m->specific_force[i] = (mpcgen_real)v[13 + i];
    }
    m->yaw = (mpcgen_real)v[3];
    m->frame = (long)v[4];
    m->attitude[0] = (mpcgen_real)v[8];
    m->attitude[1] = (mpcgen_real)v[9];
    m->voltage = (mpcgen_real)v[16];
    v += PIL_NM - 1;
    for (i = 0; i < 3; ++i) {
        r->position_now[i] = (mpcgen_real)v[i];
    }
    for (i = 0; i < PIL_ALT_N; ++i) {
        r->altitude_z[i] = (mpcgen_real)v[3 + i];
    }
    for (i = 0; i < 2 * PIL_POS_N; ++i) {
        r->xy_position[i] = (mpcgen_real)v[3 + PIL_ALT_N + i];
    }
    for (i = 0; i < 9; ++i) {
        r->altitude_ahead[i] = (mpcgen_real)v[3 + PIL_ALT_N + 2 * PIL_POS_N + i];
        r->xy_ahead[i] = (mpcgen_real)v[12 + PIL_ALT_N + 2 * PIL_POS_N + i];
    }
    r->derivatives = (int)v[PIL_NR - 1];
}

static int replay(const char *path)
{
    static double rec[2 + PIL_NM - 1 + PIL_NR];
    PIL(flight_measurements) m;
    PIL(flight_reference) r;
    PIL(flight_output) o;
    FILE *f = fopen(path, "rb");
    if (f == NULL) {
        return 2;
    }
    while (fread(rec, sizeof rec, 1, f) == 1) {
        unpack(rec, &m, &r);
        if (rec[0] == 0.0) {
            PIL(flight_reset)(&ws, &m, 0);
            continue;
        }
        pil_mark();
        (void)PIL(flight_step)(&ws, (long)rec[1], &m, &r, &o);
        pil_mark();
    }
    fclose(f);
    return 0;
}

int main(int argc, char **argv)
{
    PIL(flight_measurements) m;
    PIL(flight_reference) r;
    PIL(flight_output) o;
    char cmd[4];
    if (argc == 3 && argv[1][0] == 'r') {
        return replay(argv[2]);
    }
    while (scanf("%3s", cmd) == 1) {
        pil_mark();
        if (cmd[0] == 'Q') {
            break;
        }
        if (cmd[0] == 'R') {
            if (!read_measurements(&m)) {
                return 2;
            }
            PIL(flight_reset)(&ws, &m, 0);
            answer(0, &ws.out);
        } else if (cmd[0] == 'S') {
            long tick;
            int result;
            if (scanf("%ld", &tick) != 1 || !read_measurements(&m) || !read_reference(&r)) {
                return 2;
            }
            pil_mark();
            result = PIL(flight_step)(&ws, tick, &m, &r, &o);
            pil_mark();
            answer(result, &o);
        } else {
            return 2;
        }
    }
    return 0;
}
