"""The C API of the generated headers: a C++ program includes and links every controller of
every shipped config; the exported bounds, u_ref, Ts and cascade map equal the config's
values; the explicit law's status says whether its (unclipped) output is within the bounds,
on inputs chosen from the Python gains to land inside, on and beyond each bound; the cost
function is written in each header; the firmware example repeats nothing of the config."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from mpcgen.codegen import generate
from mpcgen.config import load
from mpcgen.laws import OUT_OF_BOUNDS, SOLVED, all_law_data, explicit_move

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ["config.toml"] + sorted(f"configs/{p.name}" for p in (ROOT / "configs").glob("*.toml"))


def _instances(d, rng):
    """(x, w, ud, target u, expected status): the explicit move u = K p + k0 steered to
    targets inside, just inside, just outside and far outside the bounds (p moved by the
    least-norm step K' (K K')^-1 (target - u) from a hover-like instance)."""
    s = d.spec
    K, k0 = d.K, d.k0
    lo, hi = s.u_min, s.u_max
    span = hi - lo
    eps = 1e-6 * (1 + np.maximum(np.abs(lo), np.abs(hi)))
    targets = [(lo + hi) / 2, hi - eps, lo + eps]
    for j in range(s.nu):
        for far in (eps[j], 0.5 * span[j], 100 * span[j]):
            for edge in (hi[j] + far, lo[j] - far):
                t = (lo + hi) / 2
                t[j] = edge
                targets.append(t)
    out = []
    for t in targets:
        x = rng.normal(size=s.nx) * 0.1
        w = np.tile(np.zeros(s.ny), s.N) + rng.normal(size=s.N * s.ny) * 0.1
        ud = s.u_ref.copy()
        p = np.concatenate([x, w, ud])
        p = p + K.T @ np.linalg.solve(K @ K.T, t - (K @ p + k0))
        x, w, ud = p[: s.nx], p[s.nx : s.nx + s.N * s.ny], p[s.nx + s.N * s.ny :]
        outside = bool(np.any(t < lo) or np.any(t > hi))
        out.append((x, w, ud, t, OUT_OF_BOUNDS if outside else SOLVED))
    return out


def _values(text: str, macro: str) -> list[float]:
    m = re.search(rf"#define {macro} \{{([^}}]*)\}}", text)
    assert m, f"{macro} is not defined"
    return [float(v) for v in m.group(1).split(",")]


def _arr(v) -> str:
    return ", ".join(f"{e:.17g}" for e in v)


def _cpp_program(cfg, cases) -> str:
    """A C++ main calling every controller's init, explicit and solve on the cases and
    printing the exported data and the results."""
    lines = ["#include <cstdio>"] + [f'#include "{n}.h"' for n in cfg.controllers] + [
        "static void put(const char *what, const mpcgen_real *v, int n)", "{",
        '    std::printf("%s", what);',
        '    for (int i = 0; i < n; ++i) std::printf(" %.17g", (double)v[i]);',
        '    std::printf("\\n");', "}", "int main()", "{"]
    for n in cfg.controllers:
        P = n.upper()
        lines += [f"    {{ /* {n} */",
                  f"        static {n}_workspace ws;",
                  f"        {n}_init(&ws);",
                  f'        put("{n} u_min", {n}_u_min, {P}_NU);',
                  f'        put("{n} u_max", {n}_u_max, {P}_NU);',
                  f'        put("{n} u_ref", {n}_u_ref, {P}_NU);',
                  f'        std::printf("{n} Ts %.17g\\n", (double){P}_TS);']
        for link in cfg.cascade:
            if link.source == n:
                lines += [f"        for (int j = 0; j < {P}_NU; ++j) "
                          f'std::printf("{n} into {link.target} %d\\n", {n}_into_{link.target}[j]);']
        for k, (x, w, ud, _t, _st) in enumerate(cases[n]):
            lines += [
                "        {",
                f"            const mpcgen_real x[{P}_NX] = {{{_arr(x)}}};",
                f"            const mpcgen_real w[{P}_N * {P}_NY] = {{{_arr(w)}}};",
                f"            const mpcgen_real ud[{P}_NU] = {{{_arr(ud)}}};",
                f"            mpcgen_real u[{P}_NU];",
                f"            int st = {n}_explicit(x, w, ud, u);",
                f'            std::printf("{n} explicit {k} %d", st);',
                f'            put("", u, {P}_NU);',
                f"            st = {n}_solve(&ws, x, w, ud, u);",
                f'            std::printf("{n} solve {k} %d", st);',
                f'            put("", u, {P}_NU);',
                "        }"]
        lines.append("    }")
    return "\n".join(lines + ["    return 0;", "}", ""])


@pytest.mark.parametrize("config", CONFIGS)
@pytest.mark.slow
def test_cpp_program_links_every_controller_and_reads_the_api(root, tmp_path, config):
    if shutil.which("g++") is None:
        pytest.skip("g++ not installed")
    cfg = load(root / config)
    gen = tmp_path / "gen"
    generate(cfg, gen)
    datas = all_law_data(cfg)
    rng = np.random.default_rng(7)
    cases = {n: _instances(d, rng) for n, d in datas.items()}
    cpp = tmp_path / "main.cpp"
    cpp.write_text(_cpp_program(cfg, cases))
    objs = []
    for c in sorted(gen.glob("*.c")):
        o = tmp_path / (c.stem + ".o")
        r = subprocess.run(["gcc", "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-c", str(c),
                            "-o", str(o)], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        objs.append(str(o))
    exe = tmp_path / "api"
    r = subprocess.run(["g++", "-std=c++11", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-I", str(gen),
                        str(cpp), *objs, "-o", str(exe)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    run = subprocess.run([str(exe)], capture_output=True, text=True, timeout=60, check=True)
    out: dict[tuple[str, ...], list[float]] = {}
    for ln in run.stdout.splitlines():
        f = ln.split()
        if f[1] in ("explicit", "solve"):
            out[(f[0], f[1], f[2])] = [float(v) for v in f[3:]]
        elif f[1] == "into":
            out.setdefault((f[0], "into", f[2]), []).append(int(f[3]))
        else:
            out[(f[0], f[1])] = [float(v) for v in f[2:]]
    for n, s in cfg.controllers.items():
        assert out[(n, "u_min")] == list(s.u_min) and out[(n, "u_max")] == list(s.u_max)
        assert out[(n, "u_ref")] == list(s.u_ref) and out[(n, "Ts")] == [s.Ts]
        for k, (x, w, ud, t, expect) in enumerate(cases[n]):
            st, *u = out[(n, "explicit", str(k))]
            ref = explicit_move(datas[n], x, w, ud)
            assert np.allclose(ref, t, rtol=1e-9, atol=1e-9 * (1 + np.abs(t).max())), "bad case"
            assert st == expect, f"{n} case {k}: u {u}, bounds {s.u_min}..{s.u_max}, status {st}"
            assert np.allclose(u, ref, rtol=1e-9, atol=1e-12), f"{n} case {k}: not the unclipped move"
            st_s, *u_s = out[(n, "solve", str(k))]
            # a controller with hard state or output constraints may find them infeasible
            # this far out: then the safe output, within the bounds too
            infeasible = re.search(rf"#define {n.upper()}_INFEASIBLE \((-\d+)\)", (gen / f"{n}.h").read_text())
            assert st_s >= 0 or (infeasible and st_s == int(infeasible.group(1))), (n, k, st_s)
            assert np.all(np.array(u_s) >= s.u_min) and np.all(np.array(u_s) <= s.u_max)
    for link in cfg.cascade:
        assert out[(link.source, "into", link.target)] == list(link.into)


@pytest.mark.parametrize("config", CONFIGS)
@pytest.mark.slow
def test_headers_state_the_problem_and_export_the_config(root, tmp_path, config):
    cfg = load(root / config)
    files = generate(cfg, tmp_path)
    for n, s in cfg.controllers.items():
        h = files[f"{n}.h"]
        P = n.upper()
        assert 'extern "C" {' in h and "#ifdef __cplusplus" in h
        assert "J = sum_{i=1..N} ||C x_i - w_i||_Q^2 + sum_{i=0..N-1} ||u_i - u^d||_R^2" in h
        q = ", ".join(f"{v:g}" for v in np.diag(s.Q))
        r = ", ".join(f"{v:g}" for v in np.diag(s.R))
        assert f"Q = diag({q}), R = diag({r})" in h
        assert _values(h, f"{P}_U_MIN") == list(s.u_min)
        assert _values(h, f"{P}_U_MAX") == list(s.u_max)
        assert _values(h, f"{P}_U_REF") == list(s.u_ref)
        assert float(re.search(rf"#define {P}_TS (\S+)", h).group(1)) == s.Ts
    assert 'extern "C" {' in files[f"{cfg.name}_solver.h"]


def test_firmware_example_flies_the_generated_stack_alone(root, shipped_cfg):
    """The firmware example is the board shim around the generated flight software: its
    control path calls no controller or observer itself and repeats nothing of config.toml."""
    src = (root / "templates/firmware_main.c").read_text()
    code = re.sub(r"/\*.*?\*/", "", src, flags=re.S)  # comments may quote config.toml
    control = code[: code.index("static void board_init(void)\n{")]
    assert "qdrone2_flight_step(" in control and "qdrone2_flight_reset(" in control
    for name in shipped_cfg.controllers:
        assert f"{name}_solve" not in code and f"{name}_observer" not in code
    hover = shipped_cfg.controllers["altitude"].u_ref[0]
    assert f"{hover:g}" not in code and "{1, 0}" not in code
