"""Rewrite old module paths and names to the subpackage layout, idempotently.

Run over a tree after merging branches written against the flat layout::

    python tools/relayout_imports.py [ROOT]          # rewrite in place, list the files changed
    python tools/relayout_imports.py --check [ROOT]  # exit 1 if anything would change

What it rewrites, in the ``.py`` files and the docs (``*.md``, ``Makefile``, ``*.toml``) of
ROOT (``generated/``, ``build/``, ``out/`` and dot-directories left alone):

- dotted module paths (``mpcgen.config_readers`` -> ``mpcgen.config.readers``) and file paths
  (``mpcgen/config_readers.py`` -> ``mpcgen/config/readers.py``), in code, strings and prose;
- relative imports inside ``mpcgen/`` and ``firmware_sim/``: made absolute, resolved against
  the module's old location when the file is a moved module (a merged file keeps the
  relative imports it had before the move) and against its own location otherwise;
- names that moved to another module or lost their underscore (``_check_keys`` ->
  ``check_keys``): in ``from M import name`` lines, in ``M.name`` attributes and, for a
  renamed name, in the defining module and in every module that imports it;
- then, when ruff is on the path, ``ruff check --fix --select I`` sorts the changed imports.

Running it twice changes nothing the second time (tests/test_layering.py checks this on a
copy of the pre-layout sources).
"""

from __future__ import annotations

import argparse
import ast
import re
import shutil
import subprocess
import sys
from pathlib import Path

PACKAGES = ("mpcgen", "firmware_sim")

# old dotted module -> new dotted module
MODULES = {
    "mpcgen.config_readers": "mpcgen.config.readers",
    "mpcgen.config_controller": "mpcgen.config.controller",
    "mpcgen.config_constraints": "mpcgen.config.constraints",
    "mpcgen.config_observer": "mpcgen.config.observer",
    "mpcgen.config_region": "mpcgen.config.region",
    "mpcgen.limits": "mpcgen.config.limits",
    "mpcgen.c_names": "mpcgen.template_names",
    "mpcgen.c_text": "mpcgen.codegen.text",
    "mpcgen.codegen_header": "mpcgen.codegen.header",
    "mpcgen.codegen_box": "mpcgen.codegen.box",
    "mpcgen.codegen_constraints": "mpcgen.codegen.general",
    "mpcgen.codegen_solver": "mpcgen.codegen.solver",
    "mpcgen.codegen_flight": "mpcgen.codegen.flight",
    "mpcgen.codegen_step": "mpcgen.codegen.step",
    "mpcgen.observer_codegen": "mpcgen.codegen.observer",
    "mpcgen.codegen_pwa": "mpcgen.codegen.pwa",
    "mpcgen.analysis": "mpcgen.analysis.report",
    "mpcgen.cascade": "mpcgen.analysis.cascade",
    "mpcgen.cascade_observers": "mpcgen.analysis.observed_cascade",
    "mpcgen.certify": "mpcgen.analysis.work_bound",
    "mpcgen.certify_box": "mpcgen.partition.certificate",
    "mpcgen.analysis.box_certificate": "mpcgen.partition.certificate",
    "mpcgen.certify_partition": "mpcgen.partition.regions",
    "mpcgen.analysis.box_partition": "mpcgen.partition.regions",
    "mpcgen.costs": "mpcgen.analysis.costs",
    "firmware_sim.plant": "firmware_sim.world.plant",
    "firmware_sim.sensors": "firmware_sim.world.sensors",
    "firmware_sim.disturbances": "firmware_sim.world.disturbances",
    "firmware_sim.plant_c": "firmware_sim.world.plant_c",
    "firmware_sim.piv": "firmware_sim.flight.piv",
    "firmware_sim.piv_ideal": "firmware_sim.flight.piv_ideal",
    "firmware_sim.px4": "firmware_sim.flight.px4",
    "firmware_sim.se3": "firmware_sim.flight.se3",
    "firmware_sim.fault_campaign": "firmware_sim.faults.campaign",
}

# Modules whose files moved but whose dotted name is still a module (a package now): a
# ``mpcgen/codegen.py`` in prose is ``mpcgen/codegen/__init__.py``.
FILES = {"mpcgen/codegen.py": "mpcgen/codegen/__init__.py", "mpcgen/config.py": "mpcgen/config/types.py"}

# (module, name) -> (module, name), keyed by the NEW module path: a name that moved to another
# module or was made public. ``everywhere``: also in tests/docs; otherwise only inside the
# packages (the old module still re-exports the name, as a public face).
_CONFIG_TYPES = ("Law", "NAMED_MODELS", "MODEL_FAMILIES", "Vehicle", "Target", "SimSettings", "Analysis",
                 "TIMINGS", "SIM_CHOICES", "MatrixModel", "DISTURBANCE_MODELS", "ObserverSpec", "Constraint",
                 "ControllerSpec", "CascadeLink", "Config")
_CONFIG_LOADER = ("parse", "load", "read_config_bytes", "MAX_CONFIG_BYTES")
_PRECISION = ("Precision", "PRECISION", "PRECISIONS", "PrecisionWarning", "float_ok", "FLOAT_KAPPA_LIMIT",
              "DOUBLE_KAPPA_WARN", "FLOAT_MAX", "precision_warning")
_ARGS = ("UsageError", "out_dir", "seed_arg", "count_arg", "MAX_FLIGHTS", "MAX_SEEDS", "max_workers")
_PUBLIC = {  # module: private names other modules import, made public
    "mpcgen.partition.regions": ("_max_last",),
    "mpcgen.config.readers": ("_check_keys", "_dataclass_table", "_integer", "_matrix", "_positive",
                              "_vector", "_weight", "_finite_number"),
    "mpcgen.config.types": ("_C_IDENT", "_C_KEYWORDS"),
    "mpcgen.analysis.cascade": ("_RENAME",),
    "mpcgen.bench.acados_peers": ("_blasfeo_target", "_dist_version"),
    "mpcgen.bench.sizes": ("_sum_sizes",),
    "mpcgen.bench.public_peers": ("_vec",),
    "firmware_sim.campaign.params": ("_num",),
}
NAMES: dict[tuple[str, str], tuple[str, str, bool]] = {}
for _m, _names in _PUBLIC.items():
    for _n in _names:
        NAMES[(_m, _n)] = (_m, _n.lstrip("_"), True)
for _n in _CONFIG_TYPES:
    NAMES[("mpcgen.config", _n)] = ("mpcgen.config.types", _n, False)
for _n in ("_C_IDENT", "_C_KEYWORDS"):
    NAMES[("mpcgen.config", _n)] = ("mpcgen.config.types", _n.lstrip("_"), True)
for _n in _CONFIG_LOADER:
    NAMES[("mpcgen.config", _n)] = ("mpcgen.config.loader", _n, False)
NAMES[("mpcgen.config", "ConfigError")] = ("mpcgen.config.readers", "ConfigError", False)
NAMES[("mpcgen.config.types", "ConfigError")] = ("mpcgen.config.readers", "ConfigError", True)
for _n in _CONFIG_LOADER:
    NAMES[("mpcgen.config.types", _n)] = ("mpcgen.config.loader", _n, True)
for _n in _PRECISION:
    NAMES[("mpcgen.codegen", _n)] = ("mpcgen.precision", _n, True)
    NAMES[("mpcgen.codegen.text", _n)] = ("mpcgen.precision", _n, True)
NAMES[("mpcgen.codegen", "_float_range")] = ("mpcgen.precision", "check_float_range", True)
NAMES[("mpcgen.codegen", "TEMPLATES")] = ("mpcgen.template_names", "TEMPLATES", True)
NAMES[("mpcgen.codegen.text", "TEMPLATES")] = ("mpcgen.template_names", "TEMPLATES", True)
NAMES[("firmware_sim.world.sensors", "_ticks")] = ("firmware_sim.flight.stepping", "ticks", True)
for _n in ("analyse", "strict_failures", "format_report", "CascadeReport"):
    NAMES[("mpcgen.analysis.cascade", _n)] = ("mpcgen.analysis.cascade_check", _n, True)
NAMES[("mpcgen.codegen.general", "general_terms")] = ("mpcgen.codegen.header", "general_terms", True)
NAMES[("mpcgen", "__version__")] = ("mpcgen.version", "__version__", True)
NAMES[("mpcgen.bench.public", "_accuracy")] = ("mpcgen.bench.public_problem", "accuracy", True)
NAMES[("mpcgen.bench.public", "tuned")] = ("mpcgen.bench.public_problem", "tuned", True)
NAMES[("mpcgen.bench.public", "ACCURACY")] = ("mpcgen.bench.public_problem", "ACCURACY", True)
for _n in _ARGS:
    NAMES[("mpcgen.cli", _n)] = ("mpcgen.args", _n, True)

SKIP_FILES = {"tools/relayout_imports.py", "tests/test_layering.py",  # they spell old paths on purpose
              "pyproject.toml"}  # its package list names mpcgen.analysis, a package now
SKIP_DIRS = {"generated", "build", "out", "node_modules", "__pycache__"}
DOC_SUFFIXES = {".md", ".toml", ".txt", ".cfg", ".c", ".h"}
_DOTTED = re.compile(r"(?<![\w.])((?:mpcgen|firmware_sim)(?:\.\w+)+)")
_SLASHED = re.compile(r"(?<![\w/])((?:mpcgen|firmware_sim)(?:/\w+)+\.py)\b")


def _modules(root: Path) -> set[str]:
    """The dotted modules of the tree at ``root`` (its current layout)."""
    out = set()
    for pkg in PACKAGES:
        for p in (root / pkg).rglob("*.py"):
            parts = list(p.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out.add(".".join(parts))
    return out


def _statements(node: ast.AST):
    """The statements of ``node``, nested ones included (imports are statements: no need to
    walk the expressions)."""
    for field in ("body", "orelse", "finalbody", "handlers", "cases"):
        for child in getattr(node, field, None) or ():
            if isinstance(child, ast.AST):
                yield child
                yield from _statements(child)


class Relayout:
    """The rewriting of one tree: its current modules, and the maps above."""

    def __init__(self, root: Path):
        self.root = root
        self.modules = _modules(root) | set(MODULES.values()) | {"mpcgen.args", "mpcgen.precision",
                                                                 "mpcgen.config.loader",
                                                                 "mpcgen.analysis.cascade_check", "mpcgen.version"}
        self.old_of = {new: old for old, new in MODULES.items()}
        self.old_of.update({"mpcgen.config.types": "mpcgen.config", "mpcgen.codegen": "mpcgen.codegen"})
        self.renamed = {}  # new module -> {old name: new name} for names made public in place
        for (m, n), (m2, n2, _) in NAMES.items():
            if m == m2:
                self.renamed.setdefault(m, {})[n] = n2

    # -- dotted and slashed paths -------------------------------------------------------
    def dotted(self, token: str) -> str:
        """``token`` (a dotted name starting with a package) with its module path mapped."""
        parts = token.split(".")
        old_k = max((k for k in range(1, len(parts) + 1) if ".".join(parts[:k]) in MODULES), default=0)
        new_k = max((k for k in range(1, len(parts) + 1) if ".".join(parts[:k]) in self.modules), default=0)
        if not old_k or new_k > old_k:
            mod, rest = self._module_of(parts)
        else:
            mod, rest = MODULES[".".join(parts[:old_k])], parts[old_k:]
        if rest and (mod, rest[0]) in NAMES and NAMES[(mod, rest[0])][0] == mod:
            rest = [NAMES[(mod, rest[0])][1]] + rest[1:]
        return ".".join([mod] + rest)

    def _module_of(self, parts):
        k = max((k for k in range(1, len(parts) + 1) if ".".join(parts[:k]) in self.modules), default=1)
        return ".".join(parts[:k]), parts[k:]

    def slashed(self, path: str) -> str:
        if path in FILES:
            return FILES[path]
        mod = path[: -len(".py")].replace("/", ".")
        if mod in MODULES:
            new = MODULES[mod]
            return new.replace(".", "/") + ("/__init__.py" if (self.root / new.replace(".", "/")).is_dir()
                                            else ".py")
        return path

    def text(self, s: str) -> str:
        s = _SLASHED.sub(lambda m: self.slashed(m.group(1)), s)
        return _DOTTED.sub(lambda m: self.dotted(m.group(1)), s)

    # -- imports of a Python file ---------------------------------------------------------
    def module_name(self, path: Path) -> tuple[str | None, bool]:
        rel = path.relative_to(self.root)
        if rel.parts[0] not in PACKAGES:
            return None, False
        parts = list(rel.with_suffix("").parts)
        ispkg = parts[-1] == "__init__"
        return ".".join(parts[:-1] if ispkg else parts), ispkg

    def _resolve(self, mod: str, ispkg: bool, level: int, name: str | None) -> str:
        base = mod.split(".") if ispkg else mod.split(".")[:-1]
        base = base[: len(base) - (level - 1)]
        return ".".join(base + ([name] if name else []))

    def absolute(self, path: Path, node: ast.ImportFrom) -> str:
        """The absolute module a relative import names, from the file's old place if it moved."""
        mod, ispkg = self.module_name(path)
        old = self.old_of.get(mod)
        if old is not None:
            old_ispkg = False
            target = self._resolve(old, old_ispkg, node.level, node.module)
            known = self.modules | set(MODULES)
            probe = target if node.module else f"{target}.{node.names[0].name}"
            if target in known or probe in known or not node.module:
                return target
        return self._resolve(mod, ispkg, node.level, node.module)

    def rewrite_python(self, path: Path, src: str) -> str:
        try:
            tree = ast.parse(src)
        except SyntaxError:
            return src
        lines = src.splitlines(keepends=True)
        in_pkg = path.relative_to(self.root).parts[0] in PACKAGES
        edits = []  # (first line, last line, replacement text)
        renames: dict[str, str] = {}
        for node in _statements(tree):
            if not isinstance(node, ast.ImportFrom):
                continue
            if node.level:
                if not in_pkg:
                    continue
                base = self.absolute(path, node)
            else:
                base = node.module or ""
            if base.split(".")[0] not in PACKAGES:
                continue
            groups: dict[str, list[str]] = {}
            for a in node.names:
                full = self.text(f"{base}.{a.name}") if a.name != "*" else None
                if full and full in self.modules and (self.text(base), a.name) not in NAMES:
                    parent, leaf = full.rsplit(".", 1)  # a submodule: from parent import leaf [as x]
                    alias = a.asname or (a.name if a.name != leaf else None)
                    groups.setdefault(parent, []).append(leaf + (f" as {alias}" if alias else ""))
                    continue
                mod = self.text(base)
                name, asname = a.name, a.asname
                move = NAMES.get((mod, name))
                if move and (move[2] or in_pkg):
                    mod2, name2 = move[0], move[1]
                    if name2 != name and asname is None:
                        renames[name] = name2
                    mod, name = mod2, name2
                groups.setdefault(mod, []).append(name + (f" as {asname}" if asname else ""))
            indent = " " * node.col_offset
            new = "\n".join(f"{indent}from {m} import {', '.join(ns)}" for m, ns in groups.items())
            first, last = node.lineno - 1, node.end_lineno - 1
            old_text = "".join(lines[first:last + 1])
            tail = lines[last][node.end_col_offset:].rstrip("\n")
            head = lines[first][: node.col_offset]
            if head.strip():  # an import after a ';' on one line: leave it
                continue
            replacement = new + tail + "\n"
            if replacement.strip() != old_text.strip() and _normal(replacement) != _normal(old_text):
                edits.append((first, last, replacement))
        for first, last, replacement in sorted(edits, reverse=True):
            lines[first:last + 1] = [replacement]
        out = "".join(lines)
        mod, _ = self.module_name(path)
        own = dict(self.renamed.get(mod, {})) if mod else {}
        for old, new in {**own, **renames}.items():
            out = re.sub(rf"(?<![\w.]){re.escape(old)}\b", new, out)
        return out

    def rewritten(self, path: Path) -> str:
        """The text of ``path`` in the new layout."""
        out = self.text(path.read_text())
        return self.rewrite_python(path, out) if path.suffix == ".py" else out


# -- hoisting function-level project imports ----------------------------------------------
OPTIONAL_MARK = "# optional:"  # a function-level import that stays: it loads an optional dependency


def _function_imports(tree: ast.AST):
    """The project imports inside functions of ``tree``, with their enclosing block."""
    out = []
    for fn in ast.walk(tree):
        if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)) or fn.name == "__getattr__":
            continue  # a package's lazy attributes (PEP 562) stay lazy
        for parent in ast.walk(fn):
            for field in ("body", "orelse", "finalbody"):
                block = getattr(parent, field, None)
                if not isinstance(block, list):
                    continue
                for node in block:
                    if isinstance(node, ast.ImportFrom) and not node.level and node.module:
                        mods = [node.module]
                    elif isinstance(node, ast.Import):
                        mods = [a.name for a in node.names]
                    else:
                        continue
                    if all(m.split(".")[0] in PACKAGES for m in mods):
                        out.append((node, block))
    return out


def hoist(src: str) -> str:
    """``src`` with its function-level project imports moved to the module's imports, except
    those marked ``# optional: WHY`` (they load an optional dependency)."""
    tree = ast.parse(src)
    lines = src.splitlines(keepends=True)
    moved, drop, keep_pass = [], set(), []
    for node, block in _function_imports(tree):
        first, last = node.lineno - 1, node.end_lineno - 1
        if OPTIONAL_MARK in lines[last] or (first and lines[first - 1].strip().startswith(OPTIONAL_MARK)):
            continue
        moved.append(ast.unparse(node))
        drop.update(range(first, last + 1))
        if last + 1 < len(lines) and not lines[last + 1].strip():
            drop.add(last + 1)  # the blank line after the import
        if all(id(n) in {id(m) for m, _ in _function_imports(tree)} for n in block) and \
                all(n.lineno - 1 in drop for n in block):
            keep_pass.append((first, node.col_offset))
    if not moved:
        return src
    top = [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))]
    at = top[-1].end_lineno if top else (tree.body[0].end_lineno if ast.get_docstring(tree) else 0)
    out = []
    for i, line in enumerate(lines):
        if i in drop:
            for first, col in keep_pass:
                if i == first:
                    out.append(" " * col + "pass\n")
            continue
        out.append(line)
        if i == at - 1:
            out.extend(m + "\n" for m in dict.fromkeys(moved))
    if at == 0:
        out[:0] = [m + "\n" for m in dict.fromkeys(moved)]
    return "".join(out)


def _normal(s: str) -> str:
    """An import statement's text without layout (parentheses, line breaks, spaces)."""
    return re.sub(r"[\s()]+", " ", s.replace(",\n", ", ")).replace(" ,", ",").strip().rstrip(",")


def files(root: Path):
    """The files of ``root`` the rewriter reads: Python, docs, Makefile."""
    for p in sorted(root.rglob("*")):
        rel = p.relative_to(root)
        skipped = (part in SKIP_DIRS or part.startswith(".") or part.endswith(".egg-info")
                   for part in rel.parts[:-1])
        if any(skipped) or not p.is_file():
            continue
        if rel.as_posix() in SKIP_FILES:
            continue
        if p.suffix == ".py" or p.suffix in DOC_SUFFIXES or p.name == "Makefile":
            yield p


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("root", nargs="?", default=Path(__file__).resolve().parent.parent, type=Path)
    ap.add_argument("--check", action="store_true", help="report what would change, change nothing")
    ap.add_argument("--hoist", action="store_true",
                    help="also move function-level project imports to the top of their module "
                         f"(all but those marked {OPTIONAL_MARK!r})")
    ap.add_argument("--no-ruff", action="store_true", help="do not sort the changed imports with ruff")
    args = ap.parse_args(argv)
    root = args.root.resolve()
    r = Relayout(root)
    changed = []
    for p in files(root):
        out = r.rewritten(p)
        if out != p.read_text():
            changed.append(p)
            if not args.check:
                p.write_text(out)
    if args.hoist and not args.check:
        for p in files(root):
            if p.suffix == ".py" and p.relative_to(root).parts[0] in PACKAGES:
                src = p.read_text()
                out = hoist(src)
                if out != src:
                    p.write_text(out)
                    changed.append(p)
    py = [str(p) for p in changed if p.suffix == ".py"]
    ruff = shutil.which("ruff") or str(Path(sys.executable).parent / "ruff")
    if py and not args.check and not args.no_ruff and Path(ruff).exists():
        subprocess.run([ruff, "check", "--quiet", "--fix", "--select", "I,F401", *py], cwd=root, check=False)
    for p in changed:
        print(p.relative_to(root))
    return 1 if args.check and changed else 0


if __name__ == "__main__":
    sys.exit(main())
