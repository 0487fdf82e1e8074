"""Cortex-M4 (microcontroller with a single-precision FPU): a compile-only build of the float C
with ``arm-none-eabi-gcc -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard -Os
-fstack-usage``; per controller the sections of its object, its workspace and the worst stack
use of each entry point along the deepest call chain (see :mod:`mpcgen.targets`)."""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path

from mpcgen.build import ObjectSizes, section_sizes as object_sizes
from mpcgen.config.types import Config
from mpcgen.targets.toolchain import (
    CORTEX_M4_CFLAGS,
    CORTEX_M4_TOOLS,
    ENTRY_POINTS,
    TargetError,
    c_sources,
    generate_quiet,
    require_tools,
    run,
)


@dataclass
class ControllerSize:
    """One controller's sizes, workspace and worst stack use on the Cortex-M4."""

    name: str
    sizes: ObjectSizes
    workspace: int  # sizeof(NAME_workspace), bytes
    stack: dict[str, int]  # entry point -> worst stack bytes along the deepest call chain
    chains: dict[str, list[tuple[str, int | None]]]  # entry -> [(function, frame)], None: library
    external: list[str]  # library functions called (not counted in the stack)


@dataclass
class CortexM4Report:
    """The Cortex-M4 build of a config: per controller, and the shared objects."""

    config: str
    compiler: str
    flags: tuple[str, ...]
    controllers: dict[str, ControllerSize]
    other_objects: dict[str, ObjectSizes] = field(default_factory=dict)  # shared files
    diagnostics: str = ""  # compiler warnings (empty when warning-free)


def section_sizes(obj: Path, size_tool: str = "arm-none-eabi-size") -> ObjectSizes:
    """Sizes of an object's sections, grouped (:func:`mpcgen.build.section_sizes`)."""
    return object_sizes(obj, size_tool, error=TargetError)


def parse_su(text: str) -> dict[str, tuple[int, str]]:
    """``file:line:col:function  bytes  qualifier`` lines of a .su file ->
    {"file:line:col:function": (bytes, qualifier)} (clones of one function share a location)."""
    out = {}
    for line in text.splitlines():
        m = re.match(r"^(.*):(\d+):(\d+):(\S+)\s+(\d+)\s+(\S+)", line)
        if m:
            out[f"{m.group(1)}:{m.group(2)}:{m.group(3)}:{m.group(4)}"] = (int(m.group(5)), m.group(6))
    return out


def parse_callgraph(text: str) -> tuple[dict[str, dict], list[tuple[str, str]]]:
    """Nodes and edges of a ``-fcallgraph-info`` (.ci, VCG) file. A node is
    {"name", "loc" (file:line:col or None), "bytes" (or None for an external)}."""
    nodes, edges = {}, []
    for m in re.finditer(r'node:\s*\{\s*title:\s*"([^"]*)"\s*label:\s*"([^"]*)"', text):
        label = m.group(2).split("\\n")
        loc = label[1] if len(label) > 1 and re.match(r".*:\d+:\d+$", label[1]) else None
        b = re.match(r"(\d+) bytes", label[2]) if len(label) > 2 else None
        nodes[m.group(1)] = {"name": label[0], "loc": loc, "bytes": int(b.group(1)) if b else None}
    for m in re.finditer(r'edge:\s*\{\s*sourcename:\s*"([^"]*)"\s*targetname:\s*"([^"]*)"', text):
        edges.append((m.group(1), m.group(2)))
    return nodes, edges


def worst_stack(entry: str, frames: dict[str, int], calls: dict[str, set]) -> tuple[int, list[str]]:
    """Frames summed along the deepest call chain from ``entry``; nodes without a frame
    (library functions) count 0. Raises on recursion."""
    memo: dict[str, tuple[int, list[str]]] = {}

    def visit(f: str, path: tuple) -> tuple[int, list[str]]:
        if f in path:
            raise TargetError(f"recursion through {f}: {' -> '.join(path + (f,))}")
        if f not in memo:
            best = (0, [])
            for c in sorted(calls.get(f, ())):
                r = visit(c, path + (f,))
                if r[0] > best[0] or not best[1]:
                    best = r
            memo[f] = (frames.get(f, 0) + best[0], [f] + best[1])
        return memo[f]

    return visit(entry, ())


def _workspace_sizes(src_dir: Path, work: Path, names, cc: str, nm: str, flags) -> dict[str, int]:
    probe = work / "workspace_sizes.c"
    probe.write_text("".join(f'#include "{n}.h"\n' for n in names)
                     + "".join(f"char {n}_workspace_bytes[sizeof({n}_workspace)];\n" for n in names))
    obj = work / "workspace_sizes.o"
    base = [f for f in flags if not f.startswith(("-fstack-usage", "-fcallgraph-info"))]
    run([cc, *base, "-I", src_dir, "-c", probe, "-o", obj])
    sizes = {}
    for line in run([nm, "-S", obj]).stdout.splitlines():
        tok = line.split()
        if len(tok) == 4 and tok[3].endswith("_workspace_bytes"):
            sizes[tok[3][: -len("_workspace_bytes")]] = int(tok[1], 16)
    return sizes


def cortex_m4_build(src_dir: Path, work_dir: Path, flags=CORTEX_M4_CFLAGS,
                    cc: str = "arm-none-eabi-gcc") -> CortexM4Report:
    """Compile every ``*.c`` of ``src_dir`` for the Cortex-M4 (objects, .su and .ci files in
    ``work_dir``) and measure it. Raises :class:`TargetError` when a tool is missing."""
    require_tools(CORTEX_M4_TOOLS if cc == "arm-none-eabi-gcc" else (cc,))
    src_dir, work = Path(src_dir).resolve(), Path(work_dir).resolve()
    work.mkdir(parents=True, exist_ok=True)
    for stale in list(work.glob("*.o")) + list(work.glob("*.su")) + list(work.glob("*.ci")):
        stale.unlink()
    manifest = json.loads((src_dir / "manifest.json").read_text())
    names = list(manifest["controllers"])
    size_tool, nm = cc.replace("gcc", "size"), cc.replace("gcc", "nm")
    diag = []
    objs = {}
    for c in c_sources(src_dir):
        obj = work / f"{c.stem}.o"
        r = run([cc, *flags, "-I", src_dir, "-c", c, "-o", obj], cwd=work)
        if r.stderr.strip():
            diag.append(r.stderr)
        objs[c.stem] = obj
    frames: dict[str, int] = {}
    calls: dict[str, set] = {}
    external: dict[str, str] = {}
    dynamic = []
    for stem, obj in objs.items():
        su = parse_su(obj.with_suffix(".su").read_text())
        nodes, edges = parse_callgraph(obj.with_suffix(".ci").read_text())
        for title, nd in nodes.items():
            key = f"{nd['loc']}:{nd['name']}"
            if nd["loc"] is not None and key in su:
                frames[title], qual = su[key]
                if qual != "static":
                    dynamic.append(f"{nd['name']} ({qual})")
            elif nd["bytes"] is not None:  # defined here, but no .su line: the graph's figure
                frames[title] = nd["bytes"]
            elif title not in frames:
                external[title] = nd["name"]
        for a, b in edges:
            calls.setdefault(a, set()).add(b)
    for t in list(external):  # defined in another object after all
        if t in frames:
            del external[t]
    ws = _workspace_sizes(src_dir, work, names, cc, nm, flags)
    report = CortexM4Report(manifest["config"], run([cc, "--version"]).stdout.splitlines()[0],
                            tuple(flags), {}, diagnostics="".join(diag))
    if dynamic:
        report.diagnostics += "frames not statically bounded: " + ", ".join(dynamic) + "\n"
    for n in names:
        stack, chains, ext = {}, {}, set()
        for e in ENTRY_POINTS:
            fn = f"{n}_{e}"
            if fn not in frames:
                raise TargetError(f"entry point {fn} not found in the .su files")
            stack[e], chain = worst_stack(fn, frames, calls)
            chains[e] = [(external.get(f, f.rsplit(":", 1)[-1]).replace("__builtin_", ""),
                          frames.get(f)) for f in chain]
            seen, todo = set(), [fn]
            while todo:
                f = todo.pop()
                if f in seen:
                    continue
                seen.add(f)
                if f in external:
                    ext.add(external[f].replace("__builtin_", ""))
                todo.extend(calls.get(f, ()))
        sizes = section_sizes(objs[n], size_tool) if n in objs else ObjectSizes()
        report.controllers[n] = ControllerSize(n, sizes, ws.get(n, 0), stack, chains, sorted(ext))
    for stem, obj in objs.items():
        if stem not in names:
            report.other_objects[f"{stem}.c"] = section_sizes(obj, size_tool)
    return report


def cortex_m4_report(cfg: Config, work_dir: Path) -> CortexM4Report:
    """Generate the float build of ``cfg`` under ``work_dir/src`` and measure it."""
    src = generate_quiet(cfg, Path(work_dir) / "src", "float")
    return cortex_m4_build(src, Path(work_dir) / "obj")


def format_table(rep: CortexM4Report, markdown: bool = True) -> str:
    """The size and stack table (bytes)."""
    head = ["controller", "text", "rodata", "data", "bss", "workspace"] + \
        [f"stack {e}" for e in ENTRY_POINTS]
    rows = []
    for c in rep.controllers.values():
        s = c.sizes
        rows.append([c.name, s.text, s.rodata, s.data, s.bss, c.workspace]
                    + [c.stack[e] for e in ENTRY_POINTS])
    for f, s in rep.other_objects.items():
        rows.append([f"({f}, shared)", s.text, s.rodata, s.data, s.bss, "", "", "", "", ""])
    objs = [c.sizes for c in rep.controllers.values()] + list(rep.other_objects.values())
    rows.append(["total", *(sum(getattr(s, a) for s in objs) for a in ("text", "rodata", "data", "bss")),
                 sum(c.workspace for c in rep.controllers.values()), "", "", "", ""])
    rows = [[str(v) for v in r] for r in rows]
    ext = sorted({e for c in rep.controllers.values() for e in c.external})
    notes = [
        f"Cortex-M4 float build of config \"{rep.config}\", compile-only: {rep.compiler}, "
        f"`{' '.join(f for f in rep.flags if not f.startswith('-W') and f != '-std=c99')}`.",
        "Bytes. text, rodata, data, bss: sections of the controller's object; workspace: "
        "sizeof(NAME_workspace), RAM the caller provides; stack: the .su frames summed along "
        "the deepest call chain of each entry point NAME_init/_explicit/_qp/_solve "
        "(no recursion).",
    ]
    if ext:
        notes.append("Not counted in the stack: the library functions called, "
                     + ", ".join(f"`{e}`" for e in ext) + ".")
    notes.append("Deepest chains (frame bytes):")
    for c in rep.controllers.values():
        for e in ("explicit", "qp"):
            chain = " -> ".join(f"{f} ({b})" if b is not None else f"{f} (library)"
                                for f, b in c.chains[e])
            notes.append(f"{'- ' if markdown else '  '}{c.name}_{e}: {chain}")
    if markdown:
        lines = ["| " + " | ".join(head) + " |",
                 "|" + "|".join(["---"] + ["---:"] * (len(head) - 1)) + "|"]
        lines += ["| " + " | ".join(r) + " |" for r in rows]
        return "\n".join(lines) + "\n\n" + "\n".join(notes) + "\n"
    w = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(head)]
    fmt = lambda r: "  ".join(v.ljust(w[0]) if i == 0 else v.rjust(w[i]) for i, v in enumerate(r))
    return "\n".join([fmt(head)] + [fmt(r) for r in rows]) + "\n\n" + "\n".join(notes) + "\n"


