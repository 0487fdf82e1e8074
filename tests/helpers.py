"""Helpers shared by the C tests: random controllers as TOML, instance sampling."""

from __future__ import annotations

import tomllib

import numpy as np

from mpcgen.config import parse
from mpcgen.laws import explicit_plan, law_data


def _toml_matrix(M) -> str:
    return "[" + ", ".join("[" + ", ".join(repr(float(v)) for v in row) + "]" for row in np.atleast_2d(M)) + "]"


def _toml_vector(v) -> str:
    return "[" + ", ".join(repr(float(e)) for e in np.ravel(v)) + "]"


def random_controller_toml(rng, name: str, law: str = "qp", feedthrough: bool = False,
                           terminal: str | None = None) -> str:
    """A random, reasonably conditioned LTI controller given as matrices; with
    ``feedthrough`` a random D, with ``terminal`` ``"dare"`` or ``"matrix"`` (a random
    positive definite P) a terminal cost."""
    nx, nu, ny = int(rng.integers(1, 9)), int(rng.integers(1, 4)), int(rng.integers(1, 4))
    N = int(rng.integers(1, 31))
    A = rng.normal(size=(nx, nx))
    A = 0.6 * A / max(1.0, np.abs(np.linalg.eigvals(A)).max())  # keep growth over N moderate
    B = rng.normal(size=(nx, nu))
    C = rng.normal(size=(ny, nx))
    full = bool(rng.integers(0, 2))
    if full:
        Lq, Lr = rng.normal(size=(ny, ny)), rng.normal(size=(nu, nu))
        Q, R = Lq @ Lq.T + 0.1 * np.eye(ny), Lr @ Lr.T + 0.5 * np.eye(nu)
        Q, R = _toml_matrix(0.5 * (Q + Q.T)), _toml_matrix(0.5 * (R + R.T))
    else:
        Q, R = _toml_vector(rng.random(ny) * 10 + 0.1), _toml_vector(rng.random(nu) + 0.5)
    lines = [
        f"[controllers.{name}]",
        f"Ts = {0.05 + 0.1 * rng.random()!r}",
        f"N = {N}",
        f"Q = {Q}",
        f"R = {R}",
        "u_min = @UMIN@",
        "u_max = @UMAX@",
        f'law = "{law}"',
    ]
    if terminal == "dare":
        lines.append('terminal = "dare"')
    elif terminal == "matrix":
        Lp = rng.normal(size=(nx, nx))
        lines.append(f"terminal = {_toml_matrix(Lp @ Lp.T + 0.5 * np.eye(nx))}")
    lines += [
        f"[controllers.{name}.model]",
        f"A = {_toml_matrix(A)}",
        f"B = {_toml_matrix(B)}",
        f"C = {_toml_matrix(C)}",
    ]
    if feedthrough:
        lines.append(f"D = {_toml_matrix(rng.normal(size=(ny, nu)))}")
    if rng.integers(0, 2):
        lines.append(f"affine = {_toml_vector(rng.normal(size=nx) * 0.1)}")
    text = "\n".join(lines) + "\n"
    # Bounds where the unconstrained plans of unit-scale instances often cross them.
    probe = parse(tomllib.loads(text.replace("@UMIN@", _toml_vector(-1e3 * np.ones(nu)))
                                .replace("@UMAX@", _toml_vector(1e3 * np.ones(nu)))))
    d = law_data(probe.controllers[name], None)
    plans = np.array([explicit_plan(d, *sample_instance(rng, d.spec)) for _ in range(40)])
    mag = np.quantile(np.abs(plans.reshape(-1, nu)), 0.8, axis=0) + 1e-3
    u_max = mag * (0.5 + rng.random(nu))
    u_min = -mag * (0.5 + rng.random(nu))
    return text.replace("@UMIN@", _toml_vector(u_min)).replace("@UMAX@", _toml_vector(u_max))


def sample_instance(rng, spec, scale: float = 1.0):
    """A random state and reference sequence around the shipped controllers' operating point."""
    x = rng.normal(size=spec.nx) * scale
    w = rng.normal(size=spec.N * spec.ny) * scale
    if spec.model == "quadrotor.altitude":  # around a hover at 1 m, metres off to saturate
        x = 4 * x + np.r_[1.0, np.zeros(spec.nx - 1)]
        w = w + 1.0
    return x, w, spec.u_ref.copy()


def tool(name: str):
    """The module ``tools/NAME.py`` of the repository (tools/ joins ``sys.path``, so that the
    processes a tool spawns import it too)."""
    import importlib
    import sys
    from pathlib import Path

    tools = str(Path(__file__).resolve().parent.parent / "tools")
    if tools not in sys.path:
        sys.path.insert(0, tools)
    return importlib.import_module(name)


def count_analysis_work(monkeypatch) -> dict:
    """Count the work ``mpcgen check``'s cascade analysis does: every monodromy it forms adds
    the lifted model's own estimate (``LiftedCascade.work``, floating-point operations) to
    ``["ops"]`` and 1 to ``["monodromies"]``. The bounds of mpcgen.analysis.cascade (MAX_WORK for the
    spectral radius, MAX_MARGIN_WORK for the margin search) then bound the total."""
    from mpcgen.analysis.cascade import LiftedCascade
    from mpcgen.analysis.observed_cascade import ObservedCascade

    counts = {"ops": 0.0, "monodromies": 0}
    for cls in (LiftedCascade, ObservedCascade):
        original = cls.monodromy

        def counted(self, _original=original):
            counts["ops"] += self.work()
            counts["monodromies"] += 1
            return _original(self)

        monkeypatch.setattr(cls, "monodromy", counted)
    return counts


def analysis_work_bound() -> float:
    """The most work the bounds of mpcgen.analysis.cascade let one ``mpcgen check`` do: the spectral
    radius (MAX_WORK) and the margin search (MAX_MARGIN_WORK), each with its own monodromy."""
    from mpcgen.analysis.cascade import MAX_MARGIN_WORK, MAX_WORK

    return 2 * MAX_WORK + MAX_MARGIN_WORK
