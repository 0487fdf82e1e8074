/*
 * Common part of the mpcgen benchmark drivers (mpcgen bench). Not part of the generated code.
 *
 * A driver defines, before including this file:
 *   BENCH_NIN              doubles per instance read from the input file
 *   BENCH_NOUT             doubles of solution written per instance
 *   void bench_setup(const char *problem_file)   one-time setup (may ignore the argument)
 *   void bench_reset(void)                        back to a cold start (start of a sequence)
 *   BENCH_NOINLINE void bench_solve(const double *in)   one solve: the timed region (and
 *                                                the counted one, unless the driver names
 *                                                a function inside it to callgrind)
 *   void bench_result(double *out, double *status, double *iterations)
 *
 * Usage:  driver time  PROBLEM INPUT N REPS OUTPUT
 *         driver count PROBLEM INPUT N
 *
 * "time" runs the sequence of N instances REPS times from a cold start, each solve timed
 * with clock_gettime(CLOCK_MONOTONIC) (the median cost of a back-to-back pair of clock
 * reads is subtracted), keeps per instance the least time over the repetitions, then times
 * the whole sequence without per-solve clock reads, REPS times, and keeps the least. OUTPUT
 * gets, as doubles: N x BENCH_NOUT solutions, N statuses, N iteration counts (all from the
 * first repetition), N per-solve times in ns, the whole-sequence time per solve in ns, and
 * the clock-pair overhead in ns.
 * "count" runs the sequence once, for callgrind (--toggle-collect on the solve function,
 * --dump-after on it, so that each solve gets its own profile dump).
 * "heap" (usage: driver heap PROBLEM INPUT N) sets up, resets, solves the sequence and prints
 * the bytes the solver took from the heap: a driver that counts them defines BENCH_HEAP and
 * keeps the count in bench_heap_bytes (0 otherwise).
 */
#ifndef BENCH_COMMON_H
#define BENCH_COMMON_H

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#if defined(__GNUC__)
#define BENCH_NOINLINE __attribute__((noinline, noipa))
#else
#define BENCH_NOINLINE
#endif

#define BENCH_CAT2(a, b) a##b
#define BENCH_CAT(a, b) BENCH_CAT2(a, b)
#define BENCH_STR2(a) #a
#define BENCH_STR(a) BENCH_STR2(a)

static double *bench_read(const char *path, long count)
{
    FILE *fp = fopen(path, "rb");
    double *buf = (double *)malloc(sizeof(double) * (size_t)(count > 0 ? count : 1));
    if (fp == NULL || buf == NULL || fread(buf, sizeof(double), (size_t)count, fp) != (size_t)count) {
        fprintf(stderr, "bench: cannot read %ld doubles from %s\n", count, path);
        exit(2);
    }
    fclose(fp);
    return buf;
}

static long long bench_now_ns(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (long long)t.tv_sec * 1000000000LL + (long long)t.tv_nsec;
}

static int bench_cmp_ll(const void *a, const void *b)
{
    long long x = *(const long long *)a, y = *(const long long *)b;
    return (x > y) - (x < y);
}

/* Median cost of two back-to-back clock reads, in ns. */
static double bench_clock_overhead(void)
{
    enum { K = 2001 };
    static long long d[K];
    int i;
    for (i = 0; i < K; ++i) {
        long long t0 = bench_now_ns();
        long long t1 = bench_now_ns();
        d[i] = t1 - t0;
    }
    qsort(d, K, sizeof d[0], bench_cmp_ll);
    return (double)d[K / 2];
}

static void bench_setup(const char *problem_file);
static void bench_reset(void);
/* External and never inlined or cloned, so that callgrind can find it by name. */
BENCH_NOINLINE void bench_solve(const double *in);
static void bench_result(double *out, double *status, double *iterations);

int main(int argc, char **argv)
{
    const char *mode, *problem, *input;
    long n, i;
    double *in;
    if (argc < 5) {
        fprintf(stderr, "usage: %s time|count PROBLEM INPUT N [REPS OUTPUT]\n", argv[0]);
        return 2;
    }
    mode = argv[1];
    problem = argv[2];
    input = argv[3];
    n = atol(argv[4]);
    in = bench_read(input, n * (long)BENCH_NIN);
    bench_setup(problem);
    if (strcmp(mode, "heap") == 0) {
        bench_reset();
        for (i = 0; i < n; ++i) {
            bench_solve(in + i * BENCH_NIN);
        }
#ifdef BENCH_HEAP
        printf("%ld\n", (long)bench_heap_bytes);
#else
        printf("0\n");
#endif
        return 0;
    }
    if (strcmp(mode, "count") == 0) {
        bench_reset();
        for (i = 0; i < n; ++i) {
            bench_solve(in + i * BENCH_NIN);
        }
        return 0;
    }
    if (strcmp(mode, "time") == 0 && argc >= 7) {
        long reps = atol(argv[5]), r;
        long nres = n * (BENCH_NOUT + 3) + 2;
        double *res = (double *)calloc((size_t)nres, sizeof(double));
        double *sol = res, *st = res + n * BENCH_NOUT, *it = st + n, *tm = it + n;
        double overhead = bench_clock_overhead(), seq = -1.0;
        FILE *fp;
        if (res == NULL) {
            return 2;
        }
        for (r = 0; r < reps; ++r) {
            bench_reset();
            for (i = 0; i < n; ++i) {
                long long t0 = bench_now_ns(), t1;
                double dt;
                bench_solve(in + i * BENCH_NIN);
                t1 = bench_now_ns();
                dt = (double)(t1 - t0) - overhead;
                if (dt < 0.0) {
                    dt = 0.0;
                }
                if (r == 0 || dt < tm[i]) {
                    tm[i] = dt;
                }
                if (r == 0) {
                    bench_result(sol + i * BENCH_NOUT, st + i, it + i);
                }
            }
        }
        for (r = 0; r < reps; ++r) {
            long long t0, t1;
            bench_reset();
            t0 = bench_now_ns();
            for (i = 0; i < n; ++i) {
                bench_solve(in + i * BENCH_NIN);
            }
            t1 = bench_now_ns();
            if (seq < 0.0 || (double)(t1 - t0) < seq) {
                seq = (double)(t1 - t0);
            }
        }
        tm[n] = seq / (double)n;
        tm[n + 1] = overhead;
        fp = fopen(argv[6], "wb");
        if (fp == NULL || fwrite(res, sizeof(double), (size_t)nres, fp) != (size_t)nres) {
            fprintf(stderr, "bench: cannot write %s\n", argv[6]);
            return 2;
        }
        fclose(fp);
        return 0;
    }
    fprintf(stderr, "bench: unknown mode %s\n", mode);
    return 2;
}

#endif /* BENCH_COMMON_H */
