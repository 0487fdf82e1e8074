/*
 * A configuration of the solver templates for compiling them on their own (tests/
 * test_solver_template.py): cc -include tests/c/solver_config.h -c templates/solver.c.
 * It is what a generated CONFIG_solver.h holds (the real type, the constants of the
 * precision, the routes), without the #defines that give the names a prefix: the names
 * stay cfg_X. Both routes are on (M full or packed per block, block.packed) and the general
 * path's declarations are in.
 */
#ifndef SOLVER_CONFIG_H
#define SOLVER_CONFIG_H

#include <math.h>

typedef double mpcgen_real;

#define CFG_FABS fabs
#define CFG_SQRT sqrt
#define CFG_ZERO 0.0
#define CFG_ONE 1.0
#define CFG_TOL 1e-10
#define CFG_CHECK_TOL 1e-10
#define CFG_PIVOT_TOL 1e-14
#define CFG_DRIFT_MAX 450.0
#define CFG_GPIVOT_TOL 1e-10
#define CFG_SIZE_ROUTE 1
#define CFG_SPEED_ROUTE 1
#define CFG_GRAD_SCALAR 0

#include "../../templates/solver.h"
#include "../../templates/solver_general.h"

#endif
