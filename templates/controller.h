/* ${banner} */
#ifndef ${P}_H
#define ${P}_H

#include "${cfg}_solver.h"

/* Sizes of controller "${name}". */
#define ${P}_NX ${nx} /* states: ${states} */
#define ${P}_NU ${nu} /* inputs: ${inputs} */
#define ${P}_NY ${ny} /* outputs: ${outputs} */
#define ${P}_N ${N} /* horizon (moves) */
#define ${P}_NZ ${nz} /* decision variables N*NU */
#define ${P}_NP ${np} /* parameters NX + N*NY + NU */
#define ${P}_TS ${Ts} /* sample time, s */
#define ${P}_MAX_ITER ${max_iter} /* default QP iteration cap (ws->max_iter), all blocks together */
#define ${P}_NBLOCKS ${nblocks} /* independent blocks of the QP: ${blocks} */
#define ${P}_NZB ${nzb} /* variables of the largest block */

/* Status codes returned by every entry point. */
#define ${P}_SOLVED 0              /* optimal, no bound active */
#define ${P}_SOLVED_ACTIVE 1       /* optimal with bounds active (explicit law: clipped) */
#define ${P}_MAX_ITER_REACHED 2    /* iteration cap reached; output feasible, not optimal */
#define ${P}_BAD_INPUT (-1)        /* non-finite or |value| > ${guard}: safe output */
#define ${P}_NUMERICAL_ERROR (-2)  /* solver breakdown: safe output, workspace reset */

/* Caller-owned memory of one controller: the warm start and the solver's scratch. */
typedef struct {
    signed char active[${P}_NZ];    /* warm start: active bounds of the last solve, by block */
    mpcgen_real zb[${P}_NZ];        /* the last plan, by block (internal) */
    mpcgen_real z[${P}_NZ];         /* the last plan: move i of input j is z[i*NU + j] */
    int iterations;                 /* QP iterations of the last call, all blocks */
    int max_iter;                   /* iteration cap, ${P}_MAX_ITER after init */
    int warm_start;                 /* 1: start from the previous active set (default) */
    int list[${P}_NZB];             /* scratch of the block solver */
    mpcgen_real mult[${P}_NZB];
    mpcgen_real L[${P}_NZB * (${P}_NZB + 1) / 2];
    mpcgen_real tmp[${P}_NZB];
    mpcgen_real dvec[${P}_NZB];
    mpcgen_real zdir[${P}_NZB];
    mpcgen_real zunc[${P}_NZ];      /* the blocks' unconstrained plans */
} ${p}_workspace;

/* Set the warm start to "no bound active" and the cap to ${P}_MAX_ITER. */
void ${p}_init(${p}_workspace *ws);

/* x: NX states; w[i*NY + j]: reference of output j at step k+1+i (i < N); ud: NU desired
 * inputs; u: receives NU inputs. */

/* The unconstrained first move (the paper's law (52)-(53)), no clipping. */
int ${p}_explicit(const mpcgen_real *x, const mpcgen_real *w, const mpcgen_real *ud,
                  mpcgen_real *u);

/* The first move of the exact box-constrained optimum (u_min <= every move <= u_max). */
int ${p}_qp(${p}_workspace *ws, const mpcgen_real *x, const mpcgen_real *w,
            const mpcgen_real *ud, mpcgen_real *u);

/* The law chosen in the config (law = "${law}"). */
int ${p}_solve(${p}_workspace *ws, const mpcgen_real *x, const mpcgen_real *w,
               const mpcgen_real *ud, mpcgen_real *u);

#endif /* ${P}_H */
