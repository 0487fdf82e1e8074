/*
 * One control step with the observer (see NAME_step.h). Copied verbatim into NAME_step.c after
 * the #defines that give this file's names the controller's: ctl_X is NAME_X, CTL_X NAME_X
 * in capitals. Its reference is the SIL's wiring (firmware_sim.flight.FlightStack._observe and
 * _estimate).
 */

int ctl_step(ctl_workspace *ws, ctl_observer *obs, const mpcgen_real *y, int fresh,
             const mpcgen_real *u_applied, const mpcgen_real *w, const mpcgen_real *u_ref,
             mpcgen_real *u, int *observer_status)
{
    mpcgen_real x[CTL_NX], ud[CTL_NU];
    int status = ctl_observer_update(obs, y, fresh, u_applied);
    if (status < 0) { /* a rejected measurement: predicted through */
        (void)ctl_observer_update(obs, y, 0, u_applied);
    }
    if (observer_status != 0) {
        *observer_status = status;
    }
    ctl_observer_mpc_input(obs, u_ref, x, ud);
    return ctl_solve(ws, x, w, ud, u);
}
