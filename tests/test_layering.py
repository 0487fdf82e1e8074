"""The layering of the packages, read from their imports (an ``ast`` walk, no import runs).

- the config stage (``mpcgen.config``) reaches nothing of code generation or analysis;
- code generation reaches nothing of analysis;
- no module imports another module's ``_private`` name;
- no import cycles between modules;
- a project import inside a function is either a PEP 562 lazy attribute of a package
  (``__getattr__``) or marked ``# optional: DEPENDENCY ...`` and then the module it imports
  does import that dependency at its top (so the mark is true);
- tools/relayout_imports.py rewrites an old-layout tree and, run again, changes nothing.
"""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("mpcgen", "firmware_sim")
SCANNED = PACKAGES + ("tools",)
OPTIONAL = re.compile(r"#\s*optional:\s*([\w.]+)")


def _module_name(path: Path) -> tuple[str, bool]:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    ispkg = parts[-1] == "__init__"
    return ".".join(parts[:-1] if ispkg else parts), ispkg


def _sources() -> dict[str, Path]:
    out = {}
    for top in SCANNED:
        for p in sorted((ROOT / top).rglob("*.py")):
            if "__pycache__" not in p.parts:
                out[_module_name(p)[0]] = p
    return out


SOURCES = _sources()
MODULES = set(SOURCES)


def _type_checking(node: ast.AST) -> bool:
    return isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test)


class Import:
    """One imported project name: the module it comes from, the name, where it is."""

    def __init__(self, src: str, target: str, name: str | None, line: int, function: str | None,
                 comment: str):
        self.src, self.target, self.name, self.line = src, target, name, line
        self.function, self.comment = function, comment

    def __repr__(self):
        where = f" in {self.function}()" if self.function else ""
        return f"{SOURCES[self.src].relative_to(ROOT)}:{self.line}{where}: {self.target}" + (
            f" {self.name}" if self.name else "")


def _resolve(mod: str, ispkg: bool, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    base = mod.split(".") if ispkg else mod.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _owner(dotted: str) -> str | None:
    """The project module a dotted name lives in (its longest module prefix)."""
    parts = dotted.split(".")
    for k in range(len(parts), 0, -1):
        if ".".join(parts[:k]) in MODULES:
            return ".".join(parts[:k])
    return None


def _imports(mod: str) -> list[Import]:
    path = SOURCES[mod]
    src = path.read_text()
    lines = src.splitlines()
    tree = ast.parse(src)
    ispkg = path.name == "__init__.py"
    out = []

    def visit(node, function, guarded):
        for child in ast.iter_child_nodes(node):
            fn = child.name if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)) else function
            g = guarded or _type_checking(child)
            if isinstance(child, (ast.Import, ast.ImportFrom)) and not g:
                comment = lines[child.end_lineno - 1]
                if isinstance(child, ast.Import):
                    pairs = [(a.name, None) for a in child.names]
                else:
                    base = _resolve(mod, ispkg, child)
                    pairs = [(f"{base}.{a.name}", None) if f"{base}.{a.name}" in MODULES else (base, a.name)
                             for a in child.names]
                for target, name in pairs:
                    owner = _owner(target)
                    if target.split(".")[0] in SCANNED and owner:
                        out.append(Import(mod, owner, name, child.lineno, function, comment))
            visit(child, fn, g)

    visit(tree, None, False)
    return out


IMPORTS = {m: _imports(m) for m in SOURCES}


def _graph(top_level_only: bool) -> dict[str, set[str]]:
    g = {m: set() for m in MODULES}
    for m, imps in IMPORTS.items():
        for i in imps:
            if i.target != m and not (top_level_only and i.function):
                g[m].add(i.target)
    return g


def _reach(start: str, graph) -> set[str]:
    seen, todo = set(), [start]
    while todo:
        for n in graph[todo.pop()]:
            if n not in seen:
                seen.add(n)
                todo.append(n)
    return seen


def _stage(prefix: str) -> list[str]:
    return [m for m in MODULES if m == prefix or m.startswith(prefix + ".")]


@pytest.mark.parametrize("stage, forbidden", [("mpcgen.config", ("mpcgen.codegen", "mpcgen.analysis")),
                                              ("mpcgen.partition", ("mpcgen.codegen", "mpcgen.analysis")),
                                              ("mpcgen.codegen", ("mpcgen.analysis",))])
def test_a_stage_reaches_no_later_stage(stage, forbidden):
    """Given the import graph (function-level imports included), when following it from
    every module of a stage, then no module of a later stage is reached."""
    graph = _graph(top_level_only=False)
    bad = {m: sorted(n for n in _reach(m, graph) if n.startswith(forbidden)) for m in _stage(stage)}
    assert not {m: v for m, v in bad.items() if v}


def test_the_stages_are_packages():
    """The stages the layering test names exist (a rename would make the test vacuous)."""
    for stage in ("mpcgen.config", "mpcgen.codegen", "mpcgen.analysis", "mpcgen.partition", "firmware_sim.flight",
                  "firmware_sim.world"):
        assert len(_stage(stage)) >= 3, stage


def test_no_module_imports_another_modules_private_name():
    bad = [i for imps in IMPORTS.values() for i in imps
           if i.name and i.name.startswith("_") and not i.name.startswith("__") and i.target != i.src]
    assert not bad


def _cycles(graph) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def strong(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10 * len(graph)))
    for v in sorted(graph):
        if v not in index:
            strong(v)
    return out


def test_no_import_cycles():
    """Function-level imports count too: an import moved into a function still couples the
    two modules."""
    assert not _cycles(_graph(top_level_only=False))


def test_the_cycle_finder_finds_a_planted_cycle():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert _cycles(graph) == [["a", "b", "c"]]


def _top_level_third_party(mod: str) -> set[str]:
    tree = ast.parse(SOURCES[mod].read_text())
    out = set()
    for node in tree.body:
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
            out.add(node.module.split(".")[0])
    return out


def test_function_level_project_imports_state_an_optional_dependency():
    """Given each project import inside a function, then it is a lazy attribute of a package
    (``__getattr__``, PEP 562) or its ``# optional: DEP`` mark names a dependency that the
    imported module imports at its top."""
    bad = []
    for imps in IMPORTS.values():
        for i in imps:
            if not i.function or i.function == "__getattr__":
                continue
            m = OPTIONAL.search(i.comment)
            if not m or m.group(1).split(".")[0] not in _top_level_third_party(i.target):
                bad.append(i)
    assert not bad


OLD_LAYOUT = {  # flat-layout files at their new paths, as git's rename detection places a merged branch's
    "mpcgen/__init__.py": "",
    "mpcgen/config/types.py": "from .config_readers import ConfigError, _check_keys\n\n\ndef load():\n"
                              "    from . import limits  # limits.py builds on this module's types\n\n"
                              "    return _check_keys\n",
    "mpcgen/config/readers.py": "class ConfigError(ValueError):\n    pass\n\n\n"
                                "def _check_keys():\n    return 1\n",
    "mpcgen/config/limits.py": "from .config import Vehicle\n",
    "mpcgen/codegen/box.py": "from .c_text import PRECISION, banner\nfrom .config import Config, load\n",
    "tests/test_x.py": "from mpcgen.config_readers import _check_keys\n\n\n"
                       "def test_x(monkeypatch):\n    monkeypatch.setattr('mpcgen.codegen_box.banner', None)\n"
                       "    assert _check_keys()\n",
    "docs/x.md": "See mpcgen/codegen_box.py and `mpcgen.limits.MAX_DIM`.\n",
}


def test_the_relayout_tool_rewrites_an_old_tree_once(tmp_path):
    """Given files written against the flat layout, moved to their new paths (as git's
    rename detection moves a merged branch's files), when the tool runs, then their imports
    and prose name the new modules and the public names; a second run changes nothing."""
    for rel, text in OLD_LAYOUT.items():
        p = tmp_path / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    for pkg in ("mpcgen/config", "mpcgen/codegen"):
        (tmp_path / pkg / "__init__.py").write_text("")
    tool = [sys.executable, str(ROOT / "tools" / "relayout_imports.py"), "--no-ruff", str(tmp_path)]
    subprocess.run(tool, check=True, capture_output=True)
    types = (tmp_path / "mpcgen/config/types.py").read_text()
    assert "from mpcgen.config.readers import ConfigError, check_keys" in types
    assert "from mpcgen.config import limits" in types and "return check_keys" in types
    assert (tmp_path / "mpcgen/config/readers.py").read_text().count("def check_keys():") == 1
    box = (tmp_path / "mpcgen/codegen/box.py").read_text()
    assert "from mpcgen.precision import PRECISION" in box and "from mpcgen.codegen.text import banner" in box
    assert "from mpcgen.config.types import Config" in box and "from mpcgen.config.loader import load" in box
    test = (tmp_path / "tests/test_x.py").read_text()
    assert "from mpcgen.config.readers import check_keys" in test and "assert check_keys()" in test
    assert "'mpcgen.codegen.box.banner'" in test
    assert (tmp_path / "docs/x.md").read_text() == "See mpcgen/codegen/box.py and `mpcgen.config.limits.MAX_DIM`.\n"
    again = subprocess.run(tool[:-1] + ["--check", str(tmp_path)], capture_output=True, text=True)
    assert again.returncode == 0, again.stdout


def test_the_relayout_tool_has_nothing_left_to_do_here():
    """This tree is in the new layout already: the tool's check finds nothing to rewrite."""
    r = subprocess.run([sys.executable, str(ROOT / "tools" / "relayout_imports.py"), "--check", str(ROOT)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stdout
