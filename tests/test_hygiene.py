"""The tree checks itself: ruff (configured in pyproject.toml) finds nothing, every public
definition of mpcgen has a docstring and the doctests pass, no code, test or document
refers to an issue tracker, and every ``# noqa`` says why."""

from __future__ import annotations

import doctest
import importlib
import inspect
import pkgutil
import re
import subprocess
import sys

import pytest

import mpcgen

TEXT_SUFFIXES = {".py", ".md", ".c", ".h", ".toml", ".txt"}


def _tracked(root):
    """The repository's files (git's view when there is one, else a walk without caches)."""
    r = subprocess.run(["git", "-C", str(root), "ls-files", "--cached", "--others", "--exclude-standard"],
                       capture_output=True, text=True)
    if r.returncode == 0:
        files = [root / f for f in r.stdout.splitlines()]
    else:
        files = [p for p in root.rglob("*") if not any(part.startswith(".") or part in ("build", "out")
                                                       for part in p.relative_to(root).parts)]
    return [f for f in files if f.suffix in TEXT_SUFFIXES and f.is_file()]


def test_ruff_finds_nothing(root):
    r = subprocess.run([sys.executable, "-m", "ruff", "check", "--no-cache", "."], cwd=root,
                       capture_output=True, text=True)
    assert "No module named ruff" not in r.stderr, "ruff is missing: pip install -e '.[test]'"
    assert r.returncode == 0, r.stdout + r.stderr + "\n(`ruff check --fix .` fixes the [*] ones)"


def _modules():
    return [importlib.import_module(m.name) for m in pkgutil.walk_packages(mpcgen.__path__, "mpcgen.")]


def _public(mod):
    """(qualified name, object) of the module and its public functions, classes and methods."""
    yield mod.__name__, mod
    for name, obj in vars(mod).items():
        if name.startswith("_") or getattr(obj, "__module__", None) != mod.__name__:
            continue
        if inspect.isfunction(obj):
            yield f"{mod.__name__}.{name}", obj
        elif inspect.isclass(obj):
            yield f"{mod.__name__}.{name}", obj
            for an, a in vars(obj).items():
                if an.startswith("_"):
                    continue
                f = a.fget if isinstance(a, property) else getattr(a, "func", a)
                f = getattr(f, "__func__", f)
                if inspect.isfunction(f):
                    yield f"{mod.__name__}.{name}.{an}", f


def test_every_public_definition_of_mpcgen_has_a_docstring():
    defs = [(q, o) for m in _modules() for q, o in _public(m)]
    assert len(defs) > 150  # the walk reached the package
    missing = [q for q, o in defs if not (o.__doc__ or "").strip()]
    assert not missing, "no docstring: " + ", ".join(missing)


def test_doctests_pass():
    finder, runner = doctest.DocTestFinder(), doctest.DocTestRunner(optionflags=doctest.ELLIPSIS)
    examples = 0
    for mod in _modules():
        for t in finder.find(mod):
            examples += len(t.examples)
            runner.run(t)
    assert examples > 0
    assert runner.failures == 0, f"{runner.failures} doctest(s) failed (output above)"


# notes outside the repository (spelled in parts, so that this file does not match itself)
_OUTSIDE = ("paper" + "-notes", "shared" + "/design")
ISSUE = re.compile(r"\bissues?\s*#?\d+|\bissue\s+#\d+|#\d+\s+of the (issue|tracker)", re.I)


def test_nothing_refers_to_issues_or_notes_outside_the_repository(root):
    hits = []
    for f in _tracked(root):
        if f.is_relative_to(root / "generated"):
            continue
        for i, line in enumerate(f.read_text(errors="replace").splitlines(), 1):
            if ISSUE.search(line) or any(w in line for w in _OUTSIDE):
                hits.append(f"{f.relative_to(root)}:{i}: {line.strip()}")
    assert not hits, "\n".join(hits)


def test_every_noqa_gives_its_reason(root):
    bare = []
    for f in _tracked(root):
        if f.suffix != ".py" or f.name == "test_hygiene.py":
            continue
        for i, line in enumerate(f.read_text().splitlines(), 1):
            m = re.search(r"#\s*noqa\b(.*)", line)
            if m and not re.match(r":\s*[A-Z]+[0-9]+(,\s*[A-Z]+[0-9]+)*\s+-\s+\S", m.group(1)):
                bare.append(f"{f.relative_to(root)}:{i}: {line.strip()}")
    assert not bare, "a noqa needs its codes and a reason ('# noqa: E402 - why'):\n" + "\n".join(bare)


# The word is put together at run time, so that this file holds no reference of the kind it
# looks for (and needs no exemption from the scan above).
_WORD = "iss" + "ue"


@pytest.mark.parametrize("text, hit", [(f"see {_WORD} 6", True), (f"{_WORD} #12", True),
                                       (f"{_WORD.title()}s 3", True), (f"the {_WORD} is that", False),
                                       (f"t{_WORD} 5", False)])
def test_the_issue_pattern(text, hit):
    assert bool(ISSUE.search(text)) is hit
