/*
 * The golden-vector driver of mpcgen's C: the agreement checks as a standalone program. It is
 * the one driver of the cross builds (mpcgen/targets: aarch64 under qemu, in "print" mode) and
 * of tests/test_sanitizers.py (a build with -fsanitize=address,undefined, and valgrind
 * memcheck).
 *
 * Built with every *.c of one generated directory and a header "driver_controllers.h" that
 * the test writes, e.g.
 *     #include "altitude.h"
 *     #include "xy.h"
 *     #define DRIVER_CONTROLLERS(X) X(altitude, ALTITUDE) X(xy, XY)
 * It uses only the public API of the controllers' headers: the sizes, NAME_workspace with its
 * documented fields z, max_iter, warm_start, and the four entry points.
 *
 * usage: driver RECORDS TOL [nows|print]
 *
 * print: print every call's outputs, one line per record, "name op status iterations u[NU]"
 * and, for Q and S, "z[NZ]" (%.17g; iterations 0 for E), and exit 0 unless the file is
 * malformed: the caller compares them (mpcgen.targets.golden).
 * nows: do not compare the workspace byte for byte on "bad" records (under valgrind: the
 * driver allocates workspaces uninitialised so that memcheck sees any read of scratch
 * before it is written, and the comparison would read the bytes nobody ever wrote).
 *
 * RECORDS holds whitespace-separated records
 *     name op cap warm init expect  x[NX] w[N*NY] ud[NU]  ref...
 * op      E (NAME_explicit), Q (NAME_qp) or S (NAME_solve)
 * cap     ws->max_iter for this call (-1: as it is; init resets it to NAME_MAX_ITER)
 * warm    ws->warm_start for this call
 * init    1: NAME_init before the call (the workspace otherwise persists: warm starts)
 * expect  ok   status 0 or 1 (E: 0 when u is within the bounds, NAME_OUT_OF_BOUNDS when
 *              not); ref is u (E: NU values) or the plan (Q, S: NZ values), which must
 *              agree to TOL relative to 1 + max|ref|
 *         bad  status NAME_BAD_INPUT; ref is the safe output (NU values, exact); the
 *              workspace is byte for byte unchanged
 *         num  status NAME_NUMERICAL_ERROR; ref is the safe output (NU values, exact)
 *         cap  status NAME_MAX_ITER_REACHED; ref is the plan (NZ values), to TOL
 *         run  status >= 0 and a finite output; no ref
 * Numbers are read with strtod (so nan, inf, -inf and hexadecimal floats are accepted) and
 * stored in mpcgen_real; the test writes values the real type represents.
 *
 * Every buffer handed to the controller is allocated with exactly its documented size, so
 * that an access one element beyond it is a heap-buffer-overflow for AddressSanitizer and
 * an invalid read or write for memcheck.
 *
 * Prints "records R mismatches M worst W" and exits 0 when M is 0, 1 otherwise, 2 on a
 * malformed file.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "driver_controllers.h"

typedef int (*explicit_fn)(const mpcgen_real *, const mpcgen_real *, const mpcgen_real *,
                           mpcgen_real *);
typedef int (*ws_fn)(void *, const mpcgen_real *, const mpcgen_real *, const mpcgen_real *,
                     mpcgen_real *);

typedef struct {
    const char *name;
    int nx, nw, nu, nz;
    int bad_input, numerical_error, max_iter_reached, out_of_bounds;
    const mpcgen_real *u_min, *u_max;
    size_t ws_size;
    void (*init)(void *);
    explicit_fn explicit_;
    ws_fn qp, solve;
    mpcgen_real *(*z)(void *);
    int *(*max_iter)(void *);
    int *(*warm_start)(void *);
    int *(*iterations)(void *);
} controller;

#define DRIVER_WRAP(p, P)                                                                   \
    static void p##_init_v(void *ws) { p##_init((p##_workspace *)ws); }                     \
    static int p##_qp_v(void *ws, const mpcgen_real *x, const mpcgen_real *w,              \
                        const mpcgen_real *ud, mpcgen_real *u)                              \
    {                                                                                       \
        return p##_qp((p##_workspace *)ws, x, w, ud, u);                                    \
    }                                                                                       \
    static int p##_solve_v(void *ws, const mpcgen_real *x, const mpcgen_real *w,           \
                           const mpcgen_real *ud, mpcgen_real *u)                           \
    {                                                                                       \
        return p##_solve((p##_workspace *)ws, x, w, ud, u);                                 \
    }                                                                                       \
    static mpcgen_real *p##_z_v(void *ws) { return ((p##_workspace *)ws)->z; }              \
    static int *p##_max_iter_v(void *ws) { return &((p##_workspace *)ws)->max_iter; }       \
    static int *p##_warm_v(void *ws) { return &((p##_workspace *)ws)->warm_start; }       \
    static int *p##_iterations_v(void *ws) { return &((p##_workspace *)ws)->iterations; }
DRIVER_CONTROLLERS(DRIVER_WRAP)

#define DRIVER_ENTRY(p, P)                                                                  \
    {#p, P##_NX, P##_N * P##_NY, P##_NU, P##_NZ, P##_BAD_INPUT, P##_NUMERICAL_ERROR,        \
     P##_MAX_ITER_REACHED, P##_OUT_OF_BOUNDS, p##_u_min, p##_u_max, sizeof(p##_workspace),    \
     p##_init_v, p##_explicit, p##_qp_v,                                                      \
     p##_solve_v, p##_z_v, p##_max_iter_v, p##_warm_v, p##_iterations_v},
static const controller table[] = {DRIVER_CONTROLLERS(DRIVER_ENTRY)};
#define N_CONTROLLERS ((int)(sizeof table / sizeof table[0]))

static void *workspaces[N_CONTROLLERS];

static int read_token(FILE *f, char *tok, size_t size)
{
    char fmt[16];
    sprintf(fmt, "%%%ds", (int)size - 1);
    return fscanf(f, fmt, tok) == 1;
}

static int read_reals(FILE *f, mpcgen_real *out, int n)
{
    char tok[128], *end;
    int i;
    for (i = 0; i < n; ++i) {
        if (!read_token(f, tok, sizeof tok)) {
            return 0;
        }
        out[i] = (mpcgen_real)strtod(tok, &end);
        if (*end != '\0') {
            return 0;
        }
    }
    return 1;
}

static mpcgen_real *alloc_reals(int n)
{
    /* exactly n elements (at least one byte for n = 0, which the sizes never are) */
    mpcgen_real *p = malloc(n > 0 ? (size_t)n * sizeof *p : 1);
    if (p == NULL) {
        fprintf(stderr, "out of memory\n");
        exit(2);
    }
    return p;
}

static int finite_all(const mpcgen_real *v, int n)
{
    int i;
    for (i = 0; i < n; ++i) {
        if (!isfinite(v[i])) {
            return 0;
        }
    }
    return 1;
}

static void print_reals(const mpcgen_real *v, int n)
{
    int i;
    for (i = 0; i < n; ++i) {
        printf(" %.17g", (double)v[i]);
    }
}

/* max |a - b| / (1 + max |b|) */
static double rel_err(const mpcgen_real *a, const mpcgen_real *b, int n)
{
    double num = 0.0, den = 0.0;
    int i;
    for (i = 0; i < n; ++i) {
        double d = fabs((double)a[i] - (double)b[i]);
        if (!(d <= num)) { /* NaN differences count as infinitely large */
            num = isnan(d) ? INFINITY : d;
        }
        if (fabs((double)b[i]) > den) {
            den = fabs((double)b[i]);
        }
    }
    return num / (1.0 + den);
}

int main(int argc, char **argv)
{
    FILE *f;
    double tol, worst = 0.0;
    long records = 0, mismatches = 0;
    char name[64], op[4], expect[8];
    int i, compare_ws, print;

    if (argc != 3 && !(argc == 4 && (strcmp(argv[3], "nows") == 0 || strcmp(argv[3], "print") == 0))) {
        fprintf(stderr, "usage: %s RECORDS TOL [nows|print]\n", argv[0]);
        return 2;
    }
    compare_ws = argc == 3;
    print = argc == 4 && strcmp(argv[3], "print") == 0;
    tol = strtod(argv[2], NULL);
    f = fopen(argv[1], "r");
    if (f == NULL) {
        perror(argv[1]);
        return 2;
    }
    while (read_token(f, name, sizeof name)) {
        const controller *c = NULL;
        int cap, warm, init, k, status = 0, nref = 0, bad = 0;
        mpcgen_real *x, *w, *ud, *u, *ref;
        unsigned char *saved = NULL;
        void *ws;
        double err = 0.0;

        for (k = 0; k < N_CONTROLLERS; ++k) {
            if (strcmp(table[k].name, name) == 0) {
                c = &table[k];
                break;
            }
        }
        if (c == NULL || fscanf(f, "%3s %d %d %d %7s", op, &cap, &warm, &init, expect) != 5) {
            fprintf(stderr, "record %ld: malformed (controller \"%s\")\n", records, name);
            return 2;
        }
        if (workspaces[k] == NULL) {
            workspaces[k] = malloc(c->ws_size);
            if (workspaces[k] == NULL) {
                return 2;
            }
            c->init(workspaces[k]);
        }
        ws = workspaces[k];
        x = alloc_reals(c->nx);
        w = alloc_reals(c->nw);
        ud = alloc_reals(c->nu);
        u = alloc_reals(c->nu);
        if (strcmp(expect, "ok") == 0) {
            nref = op[0] == 'E' ? c->nu : c->nz;
        } else if (strcmp(expect, "cap") == 0) {
            nref = c->nz;
        } else if (strcmp(expect, "bad") == 0 || strcmp(expect, "num") == 0) {
            nref = c->nu;
        }
        ref = alloc_reals(nref > 0 ? nref : 1);
        if (!read_reals(f, x, c->nx) || !read_reals(f, w, c->nw) || !read_reals(f, ud, c->nu) ||
            !read_reals(f, ref, nref)) {
            fprintf(stderr, "record %ld (%s): malformed numbers\n", records, name);
            return 2;
        }
        for (i = 0; i < c->nu; ++i) {
            u[i] = (mpcgen_real)-12345.0; /* a safe output that is not written shows */
        }
        if (init) {
            c->init(ws);
        }
        if (cap >= 0) {
            *c->max_iter(ws) = cap;
        }
        *c->warm_start(ws) = warm;
        if (compare_ws && strcmp(expect, "bad") == 0) {
            saved = malloc(c->ws_size);
            if (saved == NULL) {
                return 2;
            }
            memcpy(saved, ws, c->ws_size);
        }
        if (op[0] == 'E') {
            status = c->explicit_(x, w, ud, u);
        } else if (op[0] == 'Q') {
            status = c->qp(ws, x, w, ud, u);
        } else {
            status = c->solve(ws, x, w, ud, u);
        }

        if (print) {
            printf("%s %s %d %d", name, op, status, op[0] == 'E' ? 0 : *c->iterations(ws));
            print_reals(u, c->nu);
            if (op[0] != 'E') {
                print_reals(c->z(ws), c->nz);
            }
            printf("\n");
        }
        if (!finite_all(u, c->nu)) {
            bad = 1;
        }
        if (strcmp(expect, "ok") == 0 && op[0] == 'E') {
            int outside = 0; /* the explicit law's status says whether u is within the bounds */
            for (i = 0; i < c->nu; ++i) {
                outside |= u[i] < c->u_min[i] || u[i] > c->u_max[i];
            }
            bad |= status != (outside ? c->out_of_bounds : 0);
        }
        if (strcmp(expect, "ok") == 0) {
            bad |= op[0] != 'E' && !(status == 0 || status == 1);
            err = rel_err(op[0] == 'E' ? u : c->z(ws), ref, nref);
            bad |= !(err <= tol);
            if (err > worst) {
                worst = err;
            }
        } else if (strcmp(expect, "cap") == 0) {
            bad |= status != c->max_iter_reached;
            err = rel_err(c->z(ws), ref, nref);
            bad |= !(err <= tol);
        } else if (strcmp(expect, "bad") == 0 || strcmp(expect, "num") == 0) {
            bad |= status != (expect[0] == 'b' ? c->bad_input : c->numerical_error);
            for (i = 0; i < c->nu; ++i) {
                bad |= u[i] != ref[i];
            }
            if (saved != NULL) {
                bad |= memcmp(saved, ws, c->ws_size) != 0;
            }
        } else if (strcmp(expect, "run") == 0) {
            bad |= status < 0;
        } else {
            fprintf(stderr, "record %ld: unknown expectation \"%s\"\n", records, expect);
            return 2;
        }
        if (cap >= 0) { /* the cap applies to this call only: back to a fresh workspace */
            c->init(ws);
        }
        if (bad) {
            if (mismatches < 20) {
                fprintf(stderr, "record %ld: %s %s expect %s: status %d, error %.3g, u[0] %.17g\n",
                        records, name, op, expect, status, err, (double)u[0]);
            }
            ++mismatches;
        }
        ++records;
        free(saved);
        free(x);
        free(w);
        free(ud);
        free(u);
        free(ref);
    }
    fclose(f);
    for (i = 0; i < N_CONTROLLERS; ++i) {
        free(workspaces[i]);
    }
    if (print) {
        return 0;
    }
    printf("records %ld mismatches %ld worst %.3g\n", records, mismatches, worst);
    return mismatches == 0 ? 0 : 1;
}
