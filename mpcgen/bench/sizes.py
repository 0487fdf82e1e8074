"""Code size: text, read-only data, data and bss of every generated object at -Os and -O2, in
double and float, the workspace bytes, and the same figures for OSQP's generated code and
the DAQP library."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from mpcgen.bench.drivers import generate_sources
from mpcgen.bench.peers import build_daqp_lib, osqp_codegen, osqp_includes, osqp_sources
from mpcgen.bench.toolchain import BenchError, cc, compile_many, run
from mpcgen.build import section_sizes as object_sizes
from mpcgen.config.types import Config

_SIZE_KEYS = ("text", "rodata", "data", "bss")


def section_sizes(obj: Path) -> dict[str, int]:
    """text / rodata / data / bss bytes of a host object, as :func:`mpcgen.build.section_sizes`
    groups them (.data.rel.ro is data), by name."""
    return dataclasses.asdict(object_sizes(obj, error=BenchError))


def sum_sizes(items) -> dict[str, int]:
    """Section sizes summed over objects, with their text+rodata."""
    tot = dict.fromkeys(_SIZE_KEYS, 0)
    for s in items:
        for k in _SIZE_KEYS:
            tot[k] += s[k]
    tot["text_rodata"] = tot["text"] + tot["rodata"]
    return tot


OPTS = ("-Os", "-O2")


def code_sizes(cfg: Config, datas, build: Path, peers: dict, want_osqp: bool) -> dict:
    """Object sizes of the generated code (and OSQP's), per controller, at -Os and -O2, in
    double and float; workspace bytes."""
    cc_ = cc()
    jobs, plan = [], []
    srcs = {}
    for prec in ("double", "float"):
        src = build / f"src_{prec}"
        own, shared = generate_sources(cfg, src, prec)
        srcs[prec] = (src, own, shared)
        for opt in OPTS:
            od = build / "obj" / f"mpcgen_{prec}{opt}"
            od.mkdir(parents=True, exist_ok=True)
            for f in own + shared:
                o = od / (f[:-2] + ".o")
                jobs.append([cc_, opt, "-std=c99", f"-I{src}", "-c", src / f, "-o", o])
                plan.append(("mpcgen", prec, opt, f[:-2], o))
    osqp_err = None
    if want_osqp:
        try:
            for name, d in datas.items():
                for prec in ("double", "float"):
                    folder = osqp_codegen(d, build / "osqp" / f"{name}_{prec}",
                                          use_float=prec == "float")
                    for opt in OPTS:
                        od = build / "obj" / f"osqp_{name}_{prec}{opt}"
                        od.mkdir(parents=True, exist_ok=True)
                        for s in osqp_sources(folder, name):
                            o = od / (s.stem + ".o")
                            jobs.append([cc_, opt, "-std=c99", *osqp_includes(folder), "-c", s,
                                         "-o", o])
                            plan.append(("osqp", prec, opt, name, o,
                                         s.name == f"{name}_workspace.c"))
        except Exception as e:  # reported, not fatal
            osqp_err = f"{type(e).__name__}: {e}"
            plan = [p for p in plan if p[0] == "mpcgen"]
            jobs = jobs[: len(plan)]
    compile_many(jobs)
    out = {"mpcgen": {}, "osqp": {}, "flags": "-std=c99 (plus -Os or -O2), gcc"}
    for item in plan:
        kind, prec, opt, who, obj = item[:5]
        sz = section_sizes(obj)
        if kind == "mpcgen":
            d = out["mpcgen"].setdefault(f"{prec}{opt}", {"objects": {}})
            d["objects"][who] = dict(sz, text_rodata=sz["text"] + sz["rodata"])
        else:
            d = out["osqp"].setdefault(who, {}).setdefault(f"{prec}{opt}", {"objects": []})
            d["objects"].append(dict(sz, workspace_file=item[5]))
    for key, d in out["mpcgen"].items():
        objs = d["objects"]
        d["controllers"] = {n: objs[n] for n in cfg.controllers if n in objs}
        d["shared"] = {n: v for n, v in objs.items() if n not in cfg.controllers}
        d["total"] = sum_sizes(objs.values())
    for name, per in out["osqp"].items():
        for key, d in per.items():
            objs = d.pop("objects")
            d["total"] = sum_sizes(objs)
            ws = [o for o in objs if o["workspace_file"]]
            d["workspace_data_bss"] = sum(o["data"] + o["bss"] for o in ws)
    if osqp_err:
        out["osqp"] = {"available": False, "reason": osqp_err}
    # workspace bytes: sizeof(NAME_workspace), from a tiny C program per precision
    out["workspace_bytes"] = {}
    for prec, (src, own, shared) in srcs.items():
        prog = build / "obj" / f"sizeof_{prec}.c"
        prog.write_text("#include <stdio.h>\n" + "".join(f'#include "{n}.h"\n' for n in cfg.controllers)
                        + "int main(void)\n{\n"
                        + "".join(f'    printf("{n} %u\\n", (unsigned)sizeof({n}_workspace));\n'
                                  for n in cfg.controllers) + "    return 0;\n}\n")
        exe = prog.with_suffix("")
        run([cc_, "-std=c99", f"-I{src}", prog, "-o", exe])
        for line in run([exe]).stdout.split("\n"):
            if line.strip():
                n, b = line.split()
                out["workspace_bytes"].setdefault(n, {})[prec] = int(b)
    if "daqp" in peers and peers["daqp"].get("available"):
        try:
            root = Path(peers["daqp"]["info"]["root"])
            daqp = {}
            for opt in OPTS:
                lib = build_daqp_lib(root, Path(peers["daqp"]["info"]["lib"]).parent.parent
                                     / f"{root.name}{opt}", flags=(opt, "-std=c99"))
                objs = sorted(lib.parent.glob("*.o"))
                daqp[f"double{opt}"] = {"total": sum_sizes(section_sizes(o) for o in objs)}
            out["daqp"] = daqp
        except BenchError as e:
            out["daqp"] = {"available": False, "reason": str(e)}
    return out

