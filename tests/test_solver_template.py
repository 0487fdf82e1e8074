"""The solver template on its own: ``templates/solver.c`` compiled against the small
configuration ``tests/c/solver_config.h`` (no code generation involved) and driven by
``tests/c/solver_unit.c`` on made-up problems, each checked against an independent
computation here:

- the box-constrained QP of one block (``cfg_block_qp``), M full and packed, cold and warm,
  against the optimum found by enumerating every active set (the KKT conditions);
- a sequence of one block's solves with one memory (the factor kept from solve to solve,
  warm starts overwritten between solves) against the optimum of each;
- the iteration cap: a feasible plan and ``CFG_MAX_ITER_REACHED``;
- the size route's unconstrained plan (``cfg_block_unconstrained``) against -M f with f
  formed from the block's F1, F2 (as a dense Toeplitz matrix), R2 and F4;
- several blocks (``cfg_blocks_solve``): each block's optimum scattered into the
  controller's plan, and the clipped plan of the explicit law.

The other templates compile on their own too, each against its test configuration.
"""

from __future__ import annotations

import itertools
import subprocess

import numpy as np
import pytest

STRICT = ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-Wvla", "-O2"]
TOL = 1e-10  # CFG_TOL of tests/c/solver_config.h


@pytest.fixture(scope="module")
def driver(root, tmp_path_factory):
    exe = tmp_path_factory.mktemp("solver_unit") / "solver_unit"
    r = subprocess.run(["gcc", *STRICT, "-include", str(root / "tests/c/solver_config.h"),
                        str(root / "templates/solver.c"), str(root / "tests/c/solver_unit.c"),
                        "-o", str(exe), "-lm"], capture_output=True, text=True)
    assert r.returncode == 0 and r.stderr == "", r.stderr
    return exe


def run(driver, commands: list[str]) -> list[list[float]]:
    r = subprocess.run([str(driver)], input="\n".join(commands) + "\n", capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    return [[float(v) for v in ln.split()] for ln in r.stdout.splitlines()]


def nums(values) -> str:
    return " ".join(repr(float(v)) for v in np.ravel(values))


def spd(rng, n: int, cond: float = 1e3) -> np.ndarray:
    Q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    return (Q * np.geomspace(1.0, cond, n)) @ Q.T


def box_optimum(H, f, lb, ub, first=()):
    """min 1/2 z'Hz + f'z on lb <= z <= ub, by enumerating the active sets: the one point
    that is feasible with multipliers of the right sign (H positive definite). The sign
    patterns ``first`` are tried before the enumeration: a pattern that passes the KKT test
    is the optimum whatever the order, so a good guess only saves time."""
    n = len(f)
    for signs in itertools.chain(first, itertools.product((0, -1, 1), repeat=n)):
        s = np.array(signs)
        act = s != 0
        z = np.where(s > 0, ub, lb).astype(float)
        free = ~act
        if free.any():
            rhs = -(f[free] + H[np.ix_(free, act)] @ z[act])
            z[free] = np.linalg.solve(H[np.ix_(free, free)], rhs)
        g = H @ z + f  # gradient: >= 0 at a lower bound, <= 0 at an upper one
        ok = (np.all(z[free] >= lb[free] - 1e-12) and np.all(z[free] <= ub[free] + 1e-12)
              and np.all(g[s < 0] >= -1e-9) and np.all(g[s > 0] <= 1e-9))
        if ok:
            return z, s
    raise AssertionError("no KKT point: H not positive definite?")


def bounds_of(lb, ub):
    return np.concatenate([lb, ub, lb - TOL * (1 + np.abs(lb)), ub + TOL * (1 + np.abs(ub))])


def qp_command(packed, N, nu, M, lb, ub, zunc, warm=0, active=None, max_iter=1000):
    nz = N * nu
    active = np.zeros(nz, int) if active is None else active
    return (f"qp {packed} {N} {nu} {nums(M)} {nums(bounds_of(lb, ub))} {nums(zunc)} {warm} "
            + " ".join(str(int(a)) for a in active) + f" {max_iter}")


def random_block(rng, N, nu):
    nz = N * nu
    H = spd(rng, nz)
    lb, ub = -rng.uniform(0.2, 1.0, nu), rng.uniform(0.2, 1.0, nu)
    zunc = rng.normal(scale=2.0, size=nz)  # often beyond the box: several bounds active
    return H, np.linalg.inv(H), lb, ub, zunc


@pytest.mark.parametrize("packed", [0, 1], ids=["M-full", "M-packed"])
@pytest.mark.slow
def test_block_qp_finds_the_box_optimum(driver, packed):
    rng = np.random.default_rng(1)
    cases, want = [], []
    for N, nu in [(1, 1), (3, 1), (5, 1), (2, 2), (3, 2), (2, 3)]:
        for _ in range(12):
            H, M, lb, ub, zunc = random_block(rng, N, nu)
            cases.append(qp_command(packed, N, nu, M, lb, ub, zunc))
            want.append((N * nu, *box_optimum(H, -H @ zunc, np.tile(lb, N), np.tile(ub, N))))
    active_seen = 0
    for out, (nz, z_ref, s_ref) in zip(run(driver, cases), want):
        status, iters, z, active = int(out[0]), int(out[1]), np.array(out[2:2 + nz]), out[2 + nz:]
        assert status == (1 if np.any(s_ref) else 0)
        assert iters >= int(np.count_nonzero(s_ref)) if status else iters == 0
        assert np.max(np.abs(z - z_ref)) <= 1e-9 * (1 + np.max(np.abs(z_ref))), (z, z_ref)
        assert list(map(int, active)) == list(s_ref)
        active_seen += int(np.count_nonzero(s_ref))
    assert active_seen > 50  # the cases exercise the active set, not only the free optimum


@pytest.mark.parametrize("packed", [0, 1], ids=["M-full", "M-packed"])
@pytest.mark.slow
def test_block_qp_warm_start_reaches_the_same_optimum(driver, packed):
    """From a given warm start (a fresh memory: the set as given, or shifted by one move when
    that matches it better from the set before) the solve ends where a cold start does: from
    the optimum's own set shifted back by one move, and from a wrong set."""
    rng = np.random.default_rng(2)
    cases, want = [], []
    for N, nu in [(4, 1), (3, 2)]:
        for _ in range(10):
            H, M, lb, ub, zunc = random_block(rng, N, nu)
            z_ref, s_ref = box_optimum(H, -H @ zunc, np.tile(lb, N), np.tile(ub, N))
            prev = np.concatenate([s_ref[:nu], s_ref[:-nu]])  # shifts forward into s_ref
            wrong = rng.integers(-1, 2, N * nu)
            for warm_set in (prev, wrong):
                cases.append(qp_command(packed, N, nu, M, lb, ub, zunc, warm=1, active=warm_set))
                want.append((N * nu, z_ref))
    for out, (nz, z_ref) in zip(run(driver, cases), want):
        assert int(out[0]) in (0, 1)
        z = np.array(out[2:2 + nz])
        assert np.max(np.abs(z - z_ref)) <= 1e-9 * (1 + np.max(np.abs(z_ref)))


@pytest.mark.parametrize("packed", [0, 1], ids=["M-full", "M-packed"])
@pytest.mark.slow
def test_block_qp_sequence_with_its_kept_factor(driver, packed):
    """One block solved over a sequence with one memory, as a controller does: the factor of
    the last active set is kept and reused, the guess is the last set or it shifted by one
    move. Plans that move on by one move per solve (saturations that shift), plans that stay
    (saturations that persist) and warm starts overwritten between solves (the kept factor
    then belongs to another set): every solve is the optimum, and where the sets persist a
    repeated problem is solved again without an iteration (its set is the guess)."""
    rng = np.random.default_rng(4)
    for N, nu in [(8, 1), (4, 2)]:
        nz = N * nu
        H, M, lb, ub, _ = random_block(rng, N, nu)
        lbz, ubz = np.tile(lb, N), np.tile(ub, N)
        phase = rng.uniform(0, 2 * np.pi, nu)
        zuncs, edits = [], []
        for t in range(60):
            if t < 30:  # a plan moving on by one move per solve
                z = np.array([2.0 * np.sin(0.4 * (t + m) + phase[a]) for m in range(N)
                              for a in range(nu)])
            else:  # a persistent saturation, repeated, with small changes
                z = 1.5 * np.sign(np.sin(np.arange(nz) + t // 6)) + 0.01 * rng.normal(size=nz)
            if t % 6 == 5:
                zuncs.append(zuncs[-1])  # the same problem again
            else:
                zuncs.append(z)
            edits.append(rng.integers(-1, 2, nz) if t % 11 == 10 else None)
        cmd = f"seq {packed} {N} {nu} {nums(M)} {nums(bounds_of(lb, ub))} {len(zuncs)} " + " ".join(
            ("0 " if e is None else "1 " + " ".join(str(int(v)) for v in e) + " ") + nums(z)
            for z, e in zip(zuncs, edits))
        outs = run(driver, [cmd])
        assert len(outs) == len(zuncs)
        repeats, s_ref = 0, np.zeros(nz, int)
        for t, (out, zunc) in enumerate(zip(outs, zuncs)):
            guesses = (s_ref, np.concatenate([s_ref[nu:], s_ref[-nu:]]))  # the last set, shifted
            z_ref, s_ref = box_optimum(H, -H @ zunc, lbz, ubz, first=guesses)
            z = np.array(out[2:2 + nz])
            assert int(out[0]) == (1 if np.any(s_ref) else 0)
            assert np.max(np.abs(z - z_ref)) <= 1e-9 * (1 + np.max(np.abs(z_ref))), (t, z, z_ref)
            assert list(map(int, out[2 + nz:])) == list(s_ref), t
            if t > 30 and zunc is zuncs[t - 1] and edits[t] is None and edits[t - 1] is None:
                assert int(out[1]) == 0, f"solve {t}: the same problem again took {out[1]} iterations"
                repeats += 1
        assert repeats >= 3


def test_block_qp_cap_gives_a_feasible_plan(driver):
    rng = np.random.default_rng(3)
    cases, want = [], []
    while len(cases) < 10:
        H, M, lb, ub, zunc = random_block(rng, 6, 1)
        z_ref, s_ref = box_optimum(H, -H @ zunc, np.tile(lb, 6), np.tile(ub, 6))
        if np.count_nonzero(s_ref) >= 2:  # needs at least two iterations
            cases.append(qp_command(0, 6, 1, M, lb, ub, zunc, max_iter=1))
            want.append((lb[0], ub[0]))
    for out, (lo, hi) in zip(run(driver, cases), want):
        assert int(out[0]) == 2 and int(out[1]) == 1  # CFG_MAX_ITER_REACHED after one
        z = np.array(out[2:8])
        assert np.all(z >= lo) and np.all(z <= hi)


def test_unconstrained_plan_of_the_size_route(driver):
    """zunc = -M f, f = F1 x[xmap] + F2 w + R2 ud[umap] (per move) + F4, with F2 the dense
    form of the Toeplitz data: move m reaches the outputs of step i >= m through T[i - m]."""
    rng = np.random.default_rng(4)
    cases, want = [], []
    for N, nu, nx, ny, nx_all, ny_all, f4 in [(4, 1, 2, 1, 3, 2, 0), (3, 2, 3, 2, 4, 3, 1),
                                              (5, 1, 1, 1, 1, 1, 1), (2, 2, 2, 1, 2, 2, 0)]:
        nz = N * nu
        umap = rng.choice(3, nu, replace=False)
        xmap = rng.choice(nx_all, nx, replace=False)
        ymap = rng.choice(ny_all, ny, replace=False)
        F1, T, R2 = rng.normal(size=(nz, nx)), rng.normal(size=(N, nu, ny)), rng.normal(size=(nu, nu))
        F4 = rng.normal(size=nz) if f4 else np.zeros(nz)
        M = np.linalg.inv(spd(rng, nz))
        n_ud = int(umap.max()) + 1
        p = rng.normal(size=nx_all + N * ny_all + n_ud)
        x, w, ud = p[:nx_all], p[nx_all:nx_all + N * ny_all].reshape(N, ny_all), p[nx_all + N * ny_all:]
        F2 = np.zeros((nz, N * ny))
        for m, i in itertools.product(range(N), range(N)):
            if i >= m:
                F2[m * nu:(m + 1) * nu, i * ny:(i + 1) * ny] = T[i - m]
        f = F1 @ x[xmap] + F2 @ w[:, ymap].ravel() + np.tile(R2 @ ud[umap], N) + F4
        grad = np.concatenate([F1.ravel(), T.ravel(), R2.ravel()] + ([F4] if f4 else []))
        cases.append(f"unc {N} {nu} {nx} {ny} {f4} {nx_all} {ny_all} "
                     + " ".join(map(str, [*umap, *xmap, *ymap])) + f" {nums(grad)} {nums(M)} {nums(p)}")
        want.append(-M @ f)
    for out, ref in zip(run(driver, cases), want):
        assert np.max(np.abs(np.array(out) - ref)) <= 1e-12 * (1 + np.max(np.abs(ref)))


@pytest.mark.parametrize("qp", [1, 0], ids=["qp", "clipped"])
def test_blocks_solve_scatters_each_blocks_plan(driver, qp):
    """Two blocks of a three-input controller (inputs {2} and {0, 1}): the controller's plan
    holds move m of input j at z[m * 3 + j]; qp = 0 clips each block's unconstrained plan."""
    rng = np.random.default_rng(5)
    N, nu_all = 3, 3
    parts, z_ref = [], np.zeros(N * nu_all)
    for umap in ([2], [0, 1]):
        nu = len(umap)
        H, M, lb, ub, zunc = random_block(rng, N, nu)
        if qp:
            zb, _ = box_optimum(H, -H @ zunc, np.tile(lb, N), np.tile(ub, N))
        else:
            zb = np.clip(zunc, np.tile(lb, N), np.tile(ub, N))
        for m, (a, j) in itertools.product(range(N), enumerate(umap)):
            z_ref[m * nu_all + j] = zb[m * nu + a]
        parts.append(f"{N} {nu} " + " ".join(map(str, umap))
                     + f" {nums(M)} {nums(bounds_of(lb, ub))} {nums(zunc)}")
    out = run(driver, [f"blocks {qp} 2 {nu_all} 1000 " + " ".join(parts)])[0]
    assert int(out[0]) in (0, 1) and (int(out[1]) == 0 or qp)
    assert np.max(np.abs(np.array(out[2:]) - z_ref)) <= 1e-9 * (1 + np.max(np.abs(z_ref)))


@pytest.mark.parametrize("template, config", [
    (["solver.c"], "solver_config.h"),
    (["solver.c", "solver_general.c"], "solver_config.h"),
    (["controller.c"], "controller_config.h"),
    (["controller_general.c"], "controller_general_config.h"),
    (["observer.c"], "observer_config.h"),
])
def test_templates_compile_on_their_own(root, tmp_path, template, config):
    """Each C template against its test configuration, warning-free under strict flags.
    solver_general.c continues solver.c (it shares its static Cholesky helpers): the two are
    one translation unit, as in a generated CONFIG_solver.c."""
    src = tmp_path / "unit.c"
    src.write_text("".join((root / "templates" / t).read_text() for t in template))
    r = subprocess.run(["gcc", *STRICT, "-include", str(root / "tests/c" / config), "-c", str(src),
                        "-o", str(tmp_path / "unit.o")], capture_output=True, text=True)
    assert r.returncode == 0 and r.stderr == "", r.stderr
