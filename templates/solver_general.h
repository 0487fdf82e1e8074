/*
 * Types and prototypes of the general-inequality QP (templates/solver_general.c), after
 * templates/solver.h; the generated CONFIG_solver.h carries this file only when some
 * controller of the config has constraints beyond input bounds (or a rate weight). Its
 * configuration adds CFG_GPIVOT_TOL to the solver's.
 */

#ifdef __cplusplus
extern "C" {
#endif

#define CFG_INFEASIBLE (-3) /* no point meets every hard row */

/*
 * The general-inequality QP of one controller (cfg_general_qp, in CONFIG_solver.c):
 * min 1/2 z'Hz + f'z subject to lo <= G z <= hi over z = [moves; slacks], from the
 * unconstrained optimum s->zunc = -M f (M = inv(H)).
 */
typedef struct {
    int nz;                  /* variables: the nm moves, then the slacks */
    int nm;                  /* moves */
    int m;                   /* rows */
    const mpcgen_real *G;    /* the rows over the moves: row r's entries span[3r] .. span[3r+1]-1
                                at G + span[3r+2], row after row (the rest are zeros) */
    const mpcgen_real *W;    /* [m * nm] row r is (M G_r') over the moves */
    const int *nxt;          /* [m] the row of the same constraint one step later (>= r) */
    const int *slack;        /* [m] the slack of a soft row (its entry coef[r]), -1: none */
    const mpcgen_real *coef; /* [m] */
    const mpcgen_real *hs;   /* [nz - nm] M's slack diagonal, 1 / (2 rho) */
    const int *span;         /* [3 m] first and one past the last nonzero move entry of row r,
                                and where they start in G */
    /* G z from the predicted states (nx = 0: over the rows' spans of G instead): row r is
       cx_r x_{xstep[r]} + U_r z (+ its slack), x_i the state after moves 0..i-1 from x = 0 */
    int nx;                /* the model's states */
    int nu;                /* its inputs (nm / nu moves) */
    const mpcgen_real *A;  /* [nx * nx] x_{i+1} = A x_i + B u_i, row-major */
    const mpcgen_real *B;  /* [nx * nu] */
    const int *xstep;      /* [m] the state row r reads, -1: none */
    const mpcgen_real *cx; /* [m * nx] its coefficients */
    const mpcgen_real *U; /* row r's direct entries uspan[3r] .. uspan[3r+1]-1 at U + uspan[3r+2] */
    const int *uspan;     /* [3 m] */
    const mpcgen_real *rscale; /* [m] 1 / sqrt(S_rr): the scan compares violations in M's metric */
} cfg_general;

/* The optimum into z[nz] (s: list, mult, L, tmp, dvec, zdir of nz entries, zunc), sides
 * lo, hi [m] (+-Inf: absent) and the same widened by the tolerance, lot, hit; active[m]
 * (0, +1 at hi, -1 at lo) is the warm start when warm != 0 and receives the active set;
 * xs [(nm / nu + 1) nx] scratch for the predicted states (unused when g->nx = 0).
 * Returns a CFG_ status: CFG_INFEASIBLE when no z meets every row. */
int cfg_general_qp(const cfg_general *g, const mpcgen_real *lo, const mpcgen_real *hi,
                   const mpcgen_real *lot, const mpcgen_real *hit, signed char *active,
                   mpcgen_real *z, int max_iter, int warm, int *iters, const cfg_scratch *s,
                   mpcgen_real *xs);

#ifdef __cplusplus
}
#endif
