/* ${banner} */
#ifndef ${P}_STEP_H
#define ${P}_STEP_H

/*
 * ${p}_step: one control step of controller "${p}" with its observer, wired as the SIL wires it,
 * so that no caller wires the observer update, the MPC's input and the solve by hand:
 *
 *   1. the observer update with the measurement y (${nm} values: ${measured}), read when
 *      fresh is nonzero, and the inputs u_applied actually applied over the period that just
 *      ended; a rejected measurement (status < 0) is predicted through;
 *   2. the MPC's state [x; d] and input target ud = u_ref + T d from the estimate
 *      (${p}_observer_mpc_input);
 *   3. ${p}_solve with the references w (${p}.h: w[i*NY + j], output j at step k+1+i).
 *
 * Call it once per controller period (${ts} s). The observer runs at ${rate} s: where that is
 * not the controller's period, call ${p}_observer_update at the observer's rate and
 * ${p}_observer_mpc_input and ${p}_solve at the controller's instead.
 */

#include "${p}.h"
#include "${p}_observer.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Returns ${p}_solve's status (u: ${P}_NU inputs, the safe output on a status < 0); the
 * observer update's status goes to *observer_status when it is not NULL. */
int ${p}_step(${p}_workspace *ws, ${p}_observer *obs, const mpcgen_real *y, int fresh,
              const mpcgen_real *u_applied, const mpcgen_real *w, const mpcgen_real *u_ref,
              mpcgen_real *u, int *observer_status);

#ifdef __cplusplus
}
#endif

#endif /* ${P}_STEP_H */
