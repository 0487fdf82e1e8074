/*
 * Types and prototypes of the mpcgen block solver (templates/solver.c). Plain C, included
 * after its configuration: the real type mpcgen_real and the macros CFG_FABS, CFG_SQRT,
 * CFG_ZERO, CFG_ONE, CFG_PIVOT_TOL, CFG_DRIFT_MAX, CFG_SIZE_ROUTE, CFG_SPEED_ROUTE and
 * CFG_GRAD_SCALAR. The generated
 * CONFIG_solver.h is that configuration, #defines giving this file's cfg_ names the config's
 * prefix (cfg_block is CONFIG_block), then this file verbatim; tests/c/solver_config.h is a
 * configuration for testing the template on its own.
 */

#ifdef __cplusplus
extern "C" {
#endif

/* Internal status codes of a block solve (the controllers' NAME_SOLVED... have the same values). */
#define CFG_SOLVED 0
#define CFG_SOLVED_ACTIVE 1
#define CFG_MAX_ITER_REACHED 2
#define CFG_NUMERICAL_ERROR (-2)

/*
 * One independent block of a controller's condensed QP. The QP of a controller separates
 * into blocks when its inputs fall into groups that share no cost term (H is block
 * diagonal after grouping the moves by input): the x-y MPC's x and y axes, the attitude
 * MPC's roll, pitch and yaw. Each block is solved on its own, with its own small data.
 *
 * For block moves z (move m of block input a at z[m*nu + a]) the gradient of the cost is
 *     f = F1 x_b + sum_{i >= m} T[i-m] w_b(i) + R2 ud_b (per move) + F4
 *         [+ Dt w_b(m-1) for m >= 1] [+ WN[m] w_b(N-1)],
 * with T[d] = -2 B'(A')^d C'Q (a Toeplitz form of the paper's F2; w_b(i) the reference of
 * step i+1), Dt = -2 D'Q with feedthrough D, and WN the last reference's own gain (the
 * terminal cost's, and the feedthrough of the last move held at step N), and the unconstrained
 * optimum is z_unc = -M f with M = inv(H_b). That is the "size" route (optimize = "size"):
 * the default "speed" route stores the product G = -M [F1 F2 F3] instead and computes
 * z_unc = G p + g0 in one dense product over the parameters the block reads, in code
 * generated per controller (NAME.c), not here.
 */
typedef struct {
    int N;                     /* moves */
    int nu;                    /* inputs of the block */
    int nx;                    /* states its gradient reads (size route) */
    int ny;                    /* outputs its gradient reads (size route) */
    int nz;                    /* N * nu */
    int packed;                /* 0: M full, row-major (speed route); 1: packed (size route) */
    int has_f4;                /* 1: grad holds F4 (the model's affine term) */
    int has_d;                 /* 1: grad holds Dt (feedthrough D) */
    int has_wn;                /* 1: grad holds WN (terminal cost or feedthrough) */
    int has_model;             /* 1 (size route, one input and one output, no Dt or WN): grad
                                  holds the block's model A [nx * nx] row-major and C [nx] in
                                  place of F1, then T [N], R2 [1], F4 [nz] if has_f4 */
    const int *map;            /* umap [nu]: controller input of each block input; then (size
                                  route) xmap [nx]: controller states, ymap [ny]: outputs */
    const mpcgen_real *grad;   /* size route: F1 [nz * nx] row-major, T [N * nu * ny] (T[d][a][c]),
                                  R2 [nu * nu] (-2 R of the block inputs), F4 [nz] if has_f4,
                                  Dt [nu * ny] if has_d, WN [nz * ny] row-major if has_wn */
    const mpcgen_real *M;      /* [nz * nz] or [nz (nz + 1) / 2] inverse Hessian: M[i][j] at
                                  M[i * nz + j], or (j <= i) at M[i (i + 1) / 2 + j] */
    const mpcgen_real *H;      /* [nz * nz] the Hessian, full and row-major (speed route; 0 on
                                  the size route): the complement form of sets with few free */
} cfg_block;

/* Memory of the block solver: scratch sized by the caller for its largest block (nzb), and
 * per block the factor of its active set, kept from one solve to the next (the warm start). */
typedef struct {
    int *list;                 /* [nz] active indices in factor order ([nzb] per block, at the
                                  block's offset in cfg_blocks_solve), kept */
    int *nact;                 /* [nblocks] the size of each block's active set, kept */
    signed char *prev;         /* [nz] the active sets before the last ones, kept */
    mpcgen_real *mult;         /* [nzb] multipliers of the active bounds */
    mpcgen_real *L;            /* Cholesky factor of M[A,A], packed rows, kept: [nzb (nzb + 1) / 2]
                                  per block, one after the other */
    mpcgen_real *tmp;          /* [nzb] */
    mpcgen_real *dvec;         /* [nzb] */
    mpcgen_real *zdir;         /* [nzb] */
    mpcgen_real *zunc;         /* [nzb] unconstrained optimum ([nz]: all blocks in cfg_blocks_solve) */
    const mpcgen_real *bounds; /* [4 nu] the block's bounds in force: lb, ub, lbt, ubt (see
                                  cfg_set_bounds; in cfg_blocks_solve: [4 nu] per block, in
                                  block order) */
} cfg_scratch;

/* Unconstrained optimum of the block's moves into s->zunc (the size route; defined only when
 * some controller of the config is on it). p = [x; w; ud] of the controller
 * (w[i*ny_all + j]: output j at step k+1+i), nx_all its number of states. */
void cfg_block_unconstrained(const cfg_block *b, const mpcgen_real *p, int nx_all, int ny_all,
                             const cfg_scratch *s);

/* Box-constrained optimum of the block from s->zunc: the plan into z[nz] (active entries at
 * their bounds, the others within them to the tolerance, cfg_blocks_solve clips it; within
 * them when capped), the
 * active set into active[nz] (0, +1 upper, -1 lower; read as the warm start when warm != 0)
 * with its factor in s->list, s->L, *s->nact (and s->prev, the set before), all kept for the
 * next call. At most max_iter iterations; *iters receives the count. Returns a CFG_ status
 * (NaN or Inf in z is left to the caller's clip to find). */
int cfg_block_qp(const cfg_block *b, signed char *active, mpcgen_real *z, int max_iter, int warm,
                 int *iters, const cfg_scratch *s);

/* A controller as a set of blocks. */
typedef struct {
    int nblocks;
    int nu, nx, ny;            /* the controller's inputs, states and outputs */
    const cfg_block *blocks;   /* [nblocks] */
    const int *offset;         /* [nblocks] first variable of each block in zb, active, zunc */
} cfg_controller;

/* Solve (qp != 0: box-constrained QP; 0: the unconstrained plan clipped) every block of c
 * for p = [x; w; ud], from the blocks' unconstrained plans in s->zunc[nz] (block by block:
 * given by the caller on the speed route, computed here on the size route); plans by block
 * into zb[nz] (active sets in active[nz], the warm start
 * when warm != 0), the controller's plan into z[nz] (move m of input j at z[m*nu + j]), at
 * most max_iter QP iterations in all (their count into *iterations). Returns the worst CFG_
 * status of the blocks. */
int cfg_blocks_solve(const cfg_controller *c, const mpcgen_real *p, int qp, signed char *active,
                     mpcgen_real *zb, mpcgen_real *z, int max_iter, int warm, int *iterations,
                     const cfg_scratch *s);

/* The size route: the first moves of the blocks' unconstrained plans zunc[nz] (block by
 * block) into u[nu] (cfg_plan_first_moves), and the same from p = [x; w; ud], the plans formed
 * into zunc[nz] with scratch tmp[nzb] (cfg_first_moves: the explicit first move). */
void cfg_plan_first_moves(const cfg_controller *c, const mpcgen_real *zunc, mpcgen_real *u);
void cfg_first_moves(const cfg_controller *c, const mpcgen_real *p, mpcgen_real *zunc,
                     mpcgen_real *tmp, mpcgen_real *u);

/* The bounds in force of every block of c from the controller's input bounds u_min, u_max:
 * per block, in block order, [4 nu] entries lb, ub and the widened lbt = lb - TOL (1 + |lb|)
 * (below it a bound is violated) and ubt = ub + TOL (1 + |ub|), into bounds. */
void cfg_set_bounds(const cfg_controller *c, const mpcgen_real *u_min, const mpcgen_real *u_max,
                    mpcgen_real *bounds);

#ifdef __cplusplus
}
#endif
