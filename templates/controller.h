/* ${banner} */
/*
${about}
 */
#ifndef ${P}_H
#define ${P}_H

${real_type}

#ifdef __cplusplus
extern "C" {
#endif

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
#define ${P}_NL ${nl} /* entries of the blocks' packed factors: nz (nz + 1) / 2 each */

/* The configured inputs (u_min, u_max, u_ref of the config), as initialisers and as data:
 * ${p}_u_min[j] is ${P}_U_MIN's entry j. ${p}_init puts these bounds in force (${p}_set_u_bounds
 * changes them at run time); ${p}_explicit, which has no workspace, reports against them. */
#define ${P}_U_MIN ${u_min}
#define ${P}_U_MAX ${u_max}
#define ${P}_U_REF ${u_ref}
extern const mpcgen_real ${p}_u_min[${P}_NU];
extern const mpcgen_real ${p}_u_max[${P}_NU];
extern const mpcgen_real ${p}_u_ref[${P}_NU];
${cascade}
/* Status codes returned by the entry points. Every status >= 0 comes with a finite u;
 * status < 0 with the safe output (u_ref clipped to the bounds). */
#define ${P}_SOLVED 0              /* optimal, no bound active (explicit law: within the bounds) */
#define ${P}_SOLVED_ACTIVE 1       /* optimal with bounds active (explicit-law solve: clipped) */
#define ${P}_MAX_ITER_REACHED 2    /* iteration cap reached; output feasible, not optimal */
#define ${P}_OUT_OF_BOUNDS 3       /* ${p}_explicit only: u is returned unclipped and some
${sp}                                    entry lies outside [U_MIN, U_MAX]; clip before applying */
#define ${P}_QP_FALLBACK 4        /* law "pwa" only: the explicit law did not apply (run-time
${sp}                                    bounds, or no critical region holds the parameter);
${sp}                                    ${p}_qp solved it (optimal) */
#define ${P}_BAD_INPUT (-1)        /* non-finite or |value| > ${guard}: safe output */
#define ${P}_NUMERICAL_ERROR (-2)  /* solver breakdown: safe output, workspace reset (bounds kept) */

/* Caller-owned memory of one controller: sizeof(${p}_workspace) bytes, in static or automatic
 * storage (no heap). ${p}_init makes any content valid. Callers may read the fields up to
 * warm_start and set max_iter and warm_start; the internal_ fields are the solver's scratch,
 * laid out by ${p}.c and no part of the API. */
typedef struct {
    signed char active[${P}_NZ]; /* warm start: active bounds of the last solve, by block */
    mpcgen_real z[${P}_NZ]; /* the last plan: move i of input j is z[i*NU + j] */
    mpcgen_real u_min[${P}_NU]; /* the input bounds in force (${p}_set_u_bounds) */
    mpcgen_real u_max[${P}_NU];
    mpcgen_real u_safe[${P}_NU]; /* u_ref clipped to them: the safe output */
    int iterations; /* QP iterations of the last call, all blocks */
    int max_iter; /* iteration cap, ${P}_MAX_ITER after init */
    int warm_start; /* 1: start from the previous active set (default) */
    int internal_i[${P}_NZ + ${P}_NBLOCKS];
    signed char internal_c[${P}_NZ];
    mpcgen_real internal_r[${internal_reals}];
} ${p}_workspace;

/* Set the warm start to "no bound active", the cap to ${P}_MAX_ITER and the input bounds to
 * the config's. */
void ${p}_init(${p}_workspace *ws);

/* Input bounds from the next solve on: u_min[j] <= every move of input j <= u_max[j], both
 * finite. Returns ${P}_SOLVED, or ${P}_BAD_INPUT (NaN, infinite, or u_min[j] > u_max[j]:
 * nothing changed). The safe output becomes u_ref clipped to the new bounds. */
int ${p}_set_u_bounds(${p}_workspace *ws, const mpcgen_real *u_min, const mpcgen_real *u_max);

/* x: NX states; w[i*NY + j]: reference of output j at step k+1+i (i < N); ud: NU desired
 * inputs; u: receives NU inputs. */

/* The first move of the unconstrained optimum (the paper's law (52)-(53)), not clipped:
 * ${P}_SOLVED when it lies within the configured bounds (${P}_U_MIN, ${P}_U_MAX),
 * ${P}_OUT_OF_BOUNDS when not. */
int ${p}_explicit(const mpcgen_real *x, const mpcgen_real *w, const mpcgen_real *ud,
${sp}              mpcgen_real *u);

/* The first move of the exact box-constrained optimum (u_min <= every move <= u_max). */
int ${p}_qp(${p}_workspace *ws, const mpcgen_real *x, const mpcgen_real *w,
${sp}        const mpcgen_real *ud, mpcgen_real *u);

/* The law chosen in the config (law = "${law}"): "qp" is ${p}_qp; "explicit" is the
 * unconstrained first move clipped to the bounds (${P}_SOLVED_ACTIVE when clipped); "pwa" is
 * the explicit MPC of ${p}_pwa.h (ws->iterations 0), else ${p}_qp (${P}_QP_FALLBACK). All
 * leave the plan in ws->z. */
int ${p}_solve(${p}_workspace *ws, const mpcgen_real *x, const mpcgen_real *w,
${sp}           const mpcgen_real *ud, mpcgen_real *u);

#ifdef __cplusplus
}
#endif

#endif /* ${P}_H */
