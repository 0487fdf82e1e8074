/*
 * Unit driver of the solver template (tests/test_solver_template.py): templates/solver.c,
 * compiled on its own against tests/c/solver_config.h, called on problems the test makes up.
 *
 *     cc -include tests/c/solver_config.h templates/solver.c tests/c/solver_unit.c -lm
 *
 * Reads commands from stdin, whitespace-separated numbers (strtod), and prints one line each:
 *
 * qp packed N nu  M[nz*nz]  bounds[4 nu]  zunc[nz]  warm active[nz]  max_iter
 *     cfg_block_qp on one block (nz = N nu; M given full and row-major, packed here when
 *     packed = 1): prints "status iters z[nz] active[nz]"
 * unc N nu nx ny has_f4 nx_all ny_all  umap[nu] xmap[nx] ymap[ny]  grad[...]  M[nz*nz]  p[np]
 *     cfg_block_unconstrained (M packed), np = nx_all + N ny_all + the largest umap + 1:
 *     prints "zunc[nz]"
 * blocks qp nblocks nu_all max_iter  then per block: N nu umap[nu] M[nz*nz] bounds[4 nu]
 *     zunc[nz]
 *     cfg_blocks_solve (speed-route blocks, plans given): prints "status iters z[N nu_all]"
 *
 * Exits 2 on a malformed input.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define MAXZ 64
#define MAXB 4

static double next(void)
{
    char tok[64];
    char *end;
    double v;
    if (scanf("%63s", tok) != 1) {
        fprintf(stderr, "solver_unit: unexpected end of input\n");
        exit(2);
    }
    v = strtod(tok, &end);
    if (*end != '\0') {
        fprintf(stderr, "solver_unit: not a number: %s\n", tok);
        exit(2);
    }
    return v;
}

static int next_int(int lo, int hi)
{
    const double v = next();
    if (!(v >= lo && v <= hi) || v != (int)v) {
        fprintf(stderr, "solver_unit: integer %g outside [%d, %d]\n", v, lo, hi);
        exit(2);
    }
    return (int)v;
}

/* M read full and row-major into out, or packed by rows (its lower triangle) */
static void read_m(int nz, int packed, double *out)
{
    int i, j, k = 0;
    for (i = 0; i < nz; ++i) {
        for (j = 0; j < nz; ++j) {
            const double v = next();
            if (!packed) {
                out[i * nz + j] = v;
            } else if (j <= i) {
                out[k++] = v;
            }
        }
    }
}

/* Memory of the block solver for up to MAXB blocks of up to MAXZ variables; each command
 * starts from a fresh one (no factor kept from another command's problem). */
static int list[MAXB * MAXZ], nact[MAXB];
static signed char prev[MAXB * MAXZ];
static double mult[MAXZ], L[MAXB * MAXZ * (MAXZ + 1) / 2], tmp[MAXZ], dvec[MAXZ], zdir[MAXZ];

static cfg_scratch scratch(double *zunc, const double *bounds)
{
    cfg_scratch s;
    memset(nact, 0, sizeof nact);
    memset(prev, 0, sizeof prev);
    s.list = list;
    s.nact = nact;
    s.prev = prev;
    s.mult = mult;
    s.L = L;
    s.tmp = tmp;
    s.dvec = dvec;
    s.zdir = zdir;
    s.zunc = zunc;
    s.bounds = bounds;
    return s;
}

static void cmd_qp(void)
{
    static double M[MAXZ * MAXZ], bounds[4 * MAXZ], zunc[MAXZ], z[MAXZ];
    static int map[MAXZ];
    signed char active[MAXZ];
    cfg_block b;
    cfg_scratch s;
    int i, warm, max_iter, iters = -1, status;
    memset(&b, 0, sizeof b);
    b.packed = next_int(0, 1);
    b.N = next_int(1, MAXZ);
    b.nu = next_int(1, MAXZ);
    b.nz = b.N * b.nu;
    if (b.nz > MAXZ) {
        exit(2);
    }
    for (i = 0; i < b.nu; ++i) {
        map[i] = i;
    }
    b.map = map;
    read_m(b.nz, b.packed, M);
    b.M = M;
    b.H = 0;
    b.has_model = 0;
    for (i = 0; i < 4 * b.nu; ++i) {
        bounds[i] = next();
    }
    for (i = 0; i < b.nz; ++i) {
        zunc[i] = next();
    }
    warm = next_int(0, 1);
    for (i = 0; i < b.nz; ++i) {
        active[i] = (signed char)next_int(-1, 1);
    }
    max_iter = next_int(0, 100000);
    s = scratch(zunc, bounds);
    status = cfg_block_qp(&b, active, z, max_iter, warm, &iters, &s);
    printf("%d %d", status, iters);
    for (i = 0; i < b.nz; ++i) {
        printf(" %.17g", z[i]);
    }
    for (i = 0; i < b.nz; ++i) {
        printf(" %d", active[i]);
    }
    printf("\n");
}

/* seq PACKED N NU M BOUNDS T, then T solves, each EDIT (1: ACTIVE[nz] follows, written into
 * the warm start as a caller may) and ZUNC[nz]: one block's solves in order, warm started,
 * with one memory throughout (the factor kept from solve to solve). */
static void cmd_seq(void)
{
    static double M[MAXZ * MAXZ], bounds[4 * MAXZ], zunc[MAXZ], z[MAXZ];
    static int map[MAXZ];
    signed char active[MAXZ];
    cfg_block b;
    cfg_scratch s;
    int i, t, T, iters = -1, status;
    memset(&b, 0, sizeof b);
    memset(active, 0, sizeof active);
    b.packed = next_int(0, 1);
    b.N = next_int(1, MAXZ);
    b.nu = next_int(1, MAXZ);
    b.nz = b.N * b.nu;
    if (b.nz > MAXZ) {
        exit(2);
    }
    for (i = 0; i < b.nu; ++i) {
        map[i] = i;
    }
    b.map = map;
    read_m(b.nz, b.packed, M);
    b.M = M;
    b.H = 0;
    b.has_model = 0;
    for (i = 0; i < 4 * b.nu; ++i) {
        bounds[i] = next();
    }
    T = next_int(1, 100000);
    s = scratch(zunc, bounds);
    for (t = 0; t < T; ++t) {
        if (next_int(0, 1)) {
            for (i = 0; i < b.nz; ++i) {
                active[i] = (signed char)next_int(-1, 1);
            }
        }
        for (i = 0; i < b.nz; ++i) {
            zunc[i] = next();
        }
        status = cfg_block_qp(&b, active, z, 1000, 1, &iters, &s);
        printf("%d %d", status, iters);
        for (i = 0; i < b.nz; ++i) {
            printf(" %.17g", z[i]);
        }
        for (i = 0; i < b.nz; ++i) {
            printf(" %d", active[i]);
        }
        printf("\n");
    }
}

static void cmd_unc(void)
{
    static double M[MAXZ * MAXZ], grad[8 * MAXZ * MAXZ], p[16 * MAXZ], zunc[MAXZ];
    static int map[3 * MAXZ];
    cfg_block b;
    cfg_scratch s;
    int i, n, nx_all, ny_all, np = 0;
    memset(&b, 0, sizeof b);
    b.N = next_int(1, MAXZ);
    b.nu = next_int(1, MAXZ);
    b.nx = next_int(0, MAXZ);
    b.ny = next_int(0, MAXZ);
    b.has_f4 = next_int(0, 1);
    b.packed = 1;
    b.nz = b.N * b.nu;
    nx_all = next_int(0, 4 * MAXZ);
    ny_all = next_int(0, MAXZ);
    if (b.nz > MAXZ || nx_all + b.N * ny_all + MAXZ > 16 * MAXZ) {
        exit(2);
    }
    for (i = 0; i < b.nu + b.nx + b.ny; ++i) {
        map[i] = next_int(0, 4 * MAXZ);
        if (i < b.nu && map[i] + 1 > np) {
            np = map[i] + 1;
        }
    }
    b.map = map;
    n = b.nz * b.nx + b.N * b.nu * b.ny + b.nu * b.nu + (b.has_f4 ? b.nz : 0);
    for (i = 0; i < n; ++i) {
        grad[i] = next();
    }
    b.grad = grad;
    read_m(b.nz, 1, M);
    b.M = M;
    b.H = 0;
    b.has_model = 0;
    np += nx_all + b.N * ny_all;
    for (i = 0; i < np; ++i) {
        p[i] = next();
    }
    s = scratch(zunc, 0);
    cfg_block_unconstrained(&b, p, nx_all, ny_all, &s);
    for (i = 0; i < b.nz; ++i) {
        printf(i ? " %.17g" : "%.17g", zunc[i]);
    }
    printf("\n");
}

static void cmd_blocks(void)
{
    static double M[MAXB][MAXZ * MAXZ], bounds[MAXB * 4 * MAXZ], zunc[MAXB * MAXZ];
    static double zb[MAXB * MAXZ], z[MAXB * MAXZ];
    static int map[MAXB][MAXZ], offset[MAXB];
    signed char active[MAXB * MAXZ];
    cfg_block blocks[MAXB];
    cfg_controller c;
    cfg_scratch s;
    int qp, k, i, max_iter, iters = -1, status, off = 0, boff = 0;
    memset(blocks, 0, sizeof blocks);
    memset(active, 0, sizeof active);
    qp = next_int(0, 1);
    c.nblocks = next_int(1, MAXB);
    c.nu = next_int(1, MAXZ);
    c.nx = 0;
    c.ny = 0;
    max_iter = next_int(0, 100000);
    for (k = 0; k < c.nblocks; ++k) {
        cfg_block *b = &blocks[k];
        b->N = next_int(1, MAXZ);
        b->nu = next_int(1, c.nu);
        b->nz = b->N * b->nu;
        if (b->nz > MAXZ) {
            exit(2);
        }
        for (i = 0; i < b->nu; ++i) {
            map[k][i] = next_int(0, c.nu - 1);
        }
        b->map = map[k];
        read_m(b->nz, 0, M[k]);
        b->M = M[k];
        for (i = 0; i < 4 * b->nu; ++i) {
            bounds[boff + i] = next();
        }
        boff += 4 * b->nu;
        offset[k] = off;
        for (i = 0; i < b->nz; ++i) {
            zunc[off + i] = next();
        }
        off += b->nz;
    }
    c.blocks = blocks;
    c.offset = offset;
    s = scratch(zunc, bounds);
    status = cfg_blocks_solve(&c, 0, qp, active, zb, z, max_iter, 0, &iters, &s);
    printf("%d %d", status, iters);
    for (i = 0; i < off; ++i) {
        printf(" %.17g", z[i]);
    }
    printf("\n");
}

int main(void)
{
    char cmd[16];
    while (scanf("%15s", cmd) == 1) {
        if (strcmp(cmd, "qp") == 0) {
            cmd_qp();
        } else if (strcmp(cmd, "seq") == 0) {
            cmd_seq();
        } else if (strcmp(cmd, "unc") == 0) {
            cmd_unc();
        } else if (strcmp(cmd, "blocks") == 0) {
            cmd_blocks();
        } else {
            fprintf(stderr, "solver_unit: unknown command %s\n", cmd);
            return 2;
        }
    }
    return 0;
}
