"""Pose one controller as an acados OCP and generate its C solver (``mpcgen bench``).

Run by the peers' environment's Python (``comma-deps-acados``: acados_template and its own
casadi), never imported by mpcgen: ``python ocp_codegen.py PROBLEM.npz OUT_DIR QP_SOLVER``.
PROBLEM.npz holds the controller's discrete model (A, B, C, c), weights Q, R, bounds u_min,
u_max, desired input ud, horizon N and sample time Ts. The OCP is the same problem mpcgen
condenses:

    min  sum_{k=1..N} ||C x_k - w_k||_Q^2 + sum_{k=0..N-1} ||u_k - ud||_R^2
    s.t. x_{k+1} = A x_k + B u_k + c,  x_0 = x,  u_min <= u_k <= u_max,

as acados poses it: discrete dynamics, a linear least-squares cost y_k = [C x_k; u_k] with
W = blkdiag(Q, R) at stages 0..N-1 (the state part of stage 0 is weighted 0: x_0 is fixed)
and y_N = C x_N with W_N = Ts Q at the end (acados weights the stages by the time step Ts);
SQP-RTI with one iteration (exact for a linear model and a quadratic cost) and Gauss-Newton
Hessian, QP_SOLVER one of acados' HPIPM solvers (PARTIAL_CONDENSING_HPIPM,
FULL_CONDENSING_HPIPM). The code goes to OUT_DIR (c_generated_code) and is compiled by
mpcgen bench with its own flags.
"""

import os
import sys
from pathlib import Path

import acados
import numpy as np

# the wheel's layout (acados_template looks for a source tree otherwise)
os.environ.setdefault("ACADOS_SOURCE_DIR", acados.DIR)
os.environ.setdefault("ACADOS_PYTHON_INTERFACE_PATH", acados.TEMPLATE_DIR)
os.environ.setdefault("TERA_PATH", acados.TERA_PATH)

from acados.acados_template import AcadosModel, AcadosOcp, AcadosOcpSolver
from casadi import SX, mtimes

# acados' settings: HPIPM in its SPEED mode with every tolerance 1e-10 (the dense QP peer's),
# warm started from the previous solution, at most 100 interior-point iterations
QP_TOL, QP_ITER_MAX = 1e-10, 100


def main(problem: str, out: str, qp_solver: str) -> None:
    z = np.load(problem)
    A, B, C, c = (np.asarray(z[k], float) for k in ("A", "B", "C", "c"))
    Q, R = np.asarray(z["Q"], float), np.asarray(z["R"], float)
    N, Ts, name = int(z["N"]), float(z["Ts"]), str(z["name"])
    nx, nu, ny = A.shape[0], B.shape[1], C.shape[0]
    model = AcadosModel()
    model.name = f"{name}_{'pc' if qp_solver.startswith('PARTIAL') else 'fc'}"
    x, u = SX.sym("x", nx), SX.sym("u", nu)
    model.x, model.u = x, u
    model.disc_dyn_expr = mtimes(SX(A), x) + mtimes(SX(B), u) + SX(c)
    ocp = AcadosOcp()
    ocp.model = model
    ocp.dims.N = N
    ocp.cost.cost_type_0 = ocp.cost.cost_type = "LINEAR_LS"
    ocp.cost.cost_type_e = "LINEAR_LS"
    Vx = np.vstack([C, np.zeros((nu, nx))])
    Vu = np.vstack([np.zeros((ny, nu)), np.eye(nu)])
    W = np.block([[Q, np.zeros((ny, nu))], [np.zeros((nu, ny)), R]])
    W0 = W.copy()
    W0[:ny, :ny] = 0.0  # x_0 is fixed: its output term is a constant
    ocp.cost.Vx_0, ocp.cost.Vu_0, ocp.cost.W_0 = Vx, Vu, W0
    ocp.cost.Vx, ocp.cost.Vu, ocp.cost.W = Vx, Vu, W
    # acados scales the cost of stages 0..N-1 by the time step and not the terminal one:
    # W_e = Ts Q gives the same minimiser (the whole cost times Ts)
    ocp.cost.Vx_e, ocp.cost.W_e = C, Ts * Q
    ocp.cost.yref_0 = ocp.cost.yref = np.zeros(ny + nu)
    ocp.cost.yref_e = np.zeros(ny)
    ocp.constraints.idxbu = np.arange(nu)
    ocp.constraints.lbu = np.asarray(z["u_min"], float)
    ocp.constraints.ubu = np.asarray(z["u_max"], float)
    ocp.constraints.x0 = np.zeros(nx)
    so = ocp.solver_options
    so.integrator_type = "DISCRETE"
    so.nlp_solver_type = "SQP_RTI"
    so.hessian_approx = "GAUSS_NEWTON"
    so.qp_solver = qp_solver
    so.hpipm_mode = "SPEED"
    so.qp_solver_iter_max = QP_ITER_MAX
    so.qp_solver_warm_start = 1
    so.qp_solver_tol_stat = so.qp_solver_tol_eq = QP_TOL
    so.qp_solver_tol_ineq = so.qp_solver_tol_comp = QP_TOL
    so.tf = N * Ts
    so.print_level = 0
    ocp.code_export_directory = str(Path(out) / "c_generated_code")
    AcadosOcpSolver.generate(ocp, json_file=str(Path(out) / f"{model.name}.json"))
    print(model.name)


if __name__ == "__main__":
    main(*sys.argv[1:4])
