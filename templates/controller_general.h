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
#define ${P}_NZ ${nz} /* moves N*NU */
#define ${P}_NM ${nm} /* the QP's free moves (${nm_what}) */
#define ${P}_NV ${nv} /* QP variables: the NM free moves, then ${nslack} slacks of the soft rows */
#define ${P}_NC ${nc} /* inequality rows of the QP (${rows}) */
#define ${P}_NP ${np} /* parameters NX + N*NY + NU */
#define ${P}_TS ${Ts} /* sample time, s */
#define ${P}_MAX_ITER ${max_iter} /* default QP iteration cap (ws->max_iter) */

/* The configured inputs (u_min, u_max, u_ref of the config), as initialisers and as data:
 * ${p}_u_min[j] is ${P}_U_MIN's entry j. They are the defaults of the input bounds in force
 * (${p}_set_u_bounds); the safe output is u_ref clipped to the bounds in force. */
#define ${P}_U_MIN ${u_min}
#define ${P}_U_MAX ${u_max}
#define ${P}_U_REF ${u_ref}
extern const mpcgen_real ${p}_u_min[${P}_NU];
extern const mpcgen_real ${p}_u_max[${P}_NU];
extern const mpcgen_real ${p}_u_ref[${P}_NU];
${cascade}

/* Status codes returned by every entry point. */
#define ${P}_SOLVED 0              /* optimal, no constraint active */
#define ${P}_SOLVED_ACTIVE 1       /* optimal with constraints active */
#define ${P}_MAX_ITER_REACHED 2    /* iteration cap reached; the plan may violate a row */
#define ${P}_OUT_OF_BOUNDS 3       /* ${p}_explicit only: u is returned unclipped and some
${sp}                                    entry lies outside [U_MIN, U_MAX]; clip before applying */
#define ${P}_BAD_INPUT (-1)        /* non-finite or |value| > ${guard}: safe output; a setter: rejected */
#define ${P}_NUMERICAL_ERROR (-2)  /* solver breakdown: safe output, workspace reset (bounds kept) */
#define ${P}_INFEASIBLE (-3)       /* no plan meets the hard constraints: the last solved plan
${sp}                                    shifted by one step (its next move, when it is within the
${sp}                                    input bounds in force), else the safe output; u_prev is
${sp}                                    the output, the warm start untouched */

/* Caller-owned memory of one controller: sizeof(${p}_workspace) bytes, in static or automatic
 * storage (no heap). ${p}_init makes any content valid. Callers may read the fields up to
 * warm_start and set max_iter and warm_start; the internal_ fields are the solver's scratch,
 * laid out by ${p}.c and no part of the API. */
typedef struct {
    signed char active[${P}_NC]; /* warm start: active rows of the last solve */
    mpcgen_real z[${P}_NZ]; /* the last plan: move i of input j is z[i*NU + j] */
    mpcgen_real u_prev[${P}_NU]; /* u_{-1}: the input applied before this solve */
    mpcgen_real u_min[${P}_NU]; /* the input bounds in force */
    mpcgen_real u_max[${P}_NU];
    mpcgen_real u_safe[${P}_NU]; /* u_ref clipped to them: the safe output */
    mpcgen_real lo0[${P}_NC]; /* the rows' sides in force, before the state's share */
    mpcgen_real hi0[${P}_NC];
    int iterations; /* QP iterations of the last call */
    int max_iter; /* iteration cap, ${P}_MAX_ITER after init */
    int warm_start; /* 1: start from the previous active set (default) */
    int plan_steps; /* moves of the last solved plan in z still ahead (0: none) */
    signed char internal_c[${P}_NC];
    int internal_i[${P}_NV];
    mpcgen_real internal_r[${internal_reals}];
} ${p}_workspace;

/* Set the warm start to "no row active", the cap to ${P}_MAX_ITER, the bounds to the
 * config's and u_prev to u_ref. */
void ${p}_init(${p}_workspace *ws);

/* x: NX states; w[i*NY + j]: reference of output j at step k+1+i (i < N); ud: NU desired
 * inputs; u: receives NU inputs. */

/* The first move of the unconstrained optimum (taking u_{-1} = u_ref clipped), not clipped:
 * ${P}_SOLVED when it lies within [U_MIN, U_MAX], ${P}_OUT_OF_BOUNDS when not. */
int ${p}_explicit(const mpcgen_real *x, const mpcgen_real *w, const mpcgen_real *ud,
${sp}              mpcgen_real *u);

/* The first move of the exact optimum of the QP above; stores it in ws->u_prev. */
int ${p}_qp(${p}_workspace *ws, const mpcgen_real *x, const mpcgen_real *w,
${sp}        const mpcgen_real *ud, mpcgen_real *u);

/* The law chosen in the config (the QP). */
int ${p}_solve(${p}_workspace *ws, const mpcgen_real *x, const mpcgen_real *w,
${sp}           const mpcgen_real *ud, mpcgen_real *u);

/* Setters, in force from the next solve. Each returns ${P}_SOLVED, or ${P}_BAD_INPUT and
 * changes nothing when a value is NaN or a minimum exceeds its maximum. */

/* Input bounds (finite): u_min[j] <= every move of input j <= u_max[j]; the safe output
 * becomes u_ref clipped to them. */
int ${p}_set_u_bounds(${p}_workspace *ws, const mpcgen_real *u_min, const mpcgen_real *u_max);
${setter_protos}
/* The previous input u_{-1} (when the input applied differs from the last output); finite,
 * |u| <= ${guard}. */
int ${p}_set_u_prev(${p}_workspace *ws, const mpcgen_real *u_prev);

#ifdef __cplusplus
}
#endif

#endif /* ${P}_H */
