"""The README and docs/ hold no dead ends: every relative link resolves, and every command
they show exists with the options it is shown with (``mpcgen`` subcommands and their
options, ``python -m`` modules and theirs, make targets)."""

from __future__ import annotations

import argparse
import functools
import importlib.util
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from mpcgen.cli import make_parser

ROOT = Path(__file__).resolve().parent.parent
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")
FENCE = re.compile(r"^```[^\n]*\n(.*?)^```", re.S | re.M)
INLINE = re.compile(r"`([^`\n]+)`")
STARTS = ("mpcgen ", "python -m ", "make ")


def documents() -> list[Path]:
    return [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def broken_links(doc: Path, text: str) -> list[str]:
    """The relative links of ``text`` (a document at ``doc``) that point at nothing."""
    out = []
    for target in LINK.findall(text):
        if re.match(r"[a-z]+:", target) or target.startswith("#"):
            continue
        path = (doc.parent / target.split("#", 1)[0]).resolve()
        if not path.exists():
            out.append(target)
    return out


def commands(text: str) -> list[str]:
    """The command lines shown in ``text``: in code blocks (continuations joined, prompts and
    comments dropped) and in inline code."""
    lines = []
    for block in FENCE.findall(text):
        for ln in block.replace("\\\n", " ").splitlines():
            lines.append(ln.strip())
    lines += [m.strip() for m in INLINE.findall(FENCE.sub("", text))]
    out = []
    for ln in lines:
        ln = ln[2:] if ln.startswith("$ ") else ln
        ln = " ".join(re.split(r"\s+#\s", ln, maxsplit=1)[0].split())
        if ln.startswith("# "):  # a comment line
            continue
        for part in re.split(r"\s*(?:&&|;|\|\|)\s*", ln):
            if part.startswith(STARTS):
                out.append(part)
    return out


def _options(tokens: list[str]) -> list[str]:
    """The --options of a command as shown (also inside [--opt X|Y] and --opt=value)."""
    return sorted({m for t in tokens for m in re.findall(r"(?<![\w-])(--[a-z][\w-]*)", t)})


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            return dict(a.choices)
    return {}


@functools.cache
def _module_help(module: str) -> str:
    r = subprocess.run([sys.executable, "-m", module, "--help"], capture_output=True, text=True,
                       cwd=ROOT, timeout=120)
    return r.stdout if r.returncode == 0 else ""


@functools.cache
def _make_targets() -> frozenset[str]:
    text = (ROOT / "Makefile").read_text()
    return frozenset(re.findall(r"^([A-Za-z][\w-]*):", text, re.M))


def command_problem(cmd: str) -> str | None:
    """What is wrong with a shown command, or None."""
    try:
        tokens = shlex.split(cmd)
    except ValueError:
        tokens = cmd.split()
    if tokens[0] == "make":
        missing = [t for t in tokens[1:] if "=" not in t and t not in _make_targets()]
        return f"no make target {missing}" if missing else None
    if tokens[0] == "mpcgen":
        parser = make_parser()
        subs = _subparsers(parser)
        if len(tokens) < 2:
            return "no subcommand"
        if tokens[1].startswith("-"):
            known = set(parser._option_string_actions)
            bad = [o for o in _options(tokens[1:]) if o not in known]
            return f"unknown options {bad}" if bad else None
        sub = subs.get(tokens[1])
        if sub is None:
            return f"no subcommand {tokens[1]!r} (known: {sorted(subs)})"
        bad = [o for o in _options(tokens[2:]) if o not in sub._option_string_actions]
        return f"unknown options {bad} of mpcgen {tokens[1]}" if bad else None
    module = tokens[2]
    try:
        found = importlib.util.find_spec(module) is not None
    except ModuleNotFoundError:  # a missing parent package
        found = False
    if not found:
        return f"no module {module}"
    help_text = _module_help(module)
    if not help_text:
        return f"python -m {module} --help fails"
    bad = [o for o in _options(tokens[3:]) if o not in help_text]
    return f"unknown options {bad} of python -m {module}" if bad else None


@pytest.mark.parametrize("doc", documents(), ids=lambda p: p.name)
def test_relative_links_resolve(doc):
    assert not broken_links(doc, doc.read_text()), f"{doc.name}: broken links"


@pytest.mark.parametrize("doc", documents(), ids=lambda p: p.name)
def test_shown_commands_exist(doc):
    cmds = commands(doc.read_text())
    problems = [f"{c!r}: {p}" for c in cmds if (p := command_problem(c))]
    assert not problems, f"{doc.name}:\n" + "\n".join(problems)


def test_the_readme_shows_its_commands():
    cmds = commands((ROOT / "README.md").read_text())
    assert "make run" in cmds and "make test" in cmds
    assert any(c.startswith("mpcgen check") for c in cmds)
    assert sum(1 for c in cmds if c.startswith("mpcgen build")) >= 2
    assert len((ROOT / "README.md").read_text().splitlines()) <= 180


def test_the_checks_catch_what_they_are_for(tmp_path):
    doc = tmp_path / "x.md"
    text = ("see [a](missing.md), [b](x.md#top), [c](https://example.org)\n"
            "```sh\n$ mpcgen chek config.toml   # typo\nmpcgen build config.toml \\\n"
            "    --bogus 1\nmake nothing && python -m no.such.module\n```\n"
            "and `mpcgen sim CONFIG [--law c|python]` inline\n")
    doc.write_text(text)
    assert broken_links(doc, text) == ["missing.md"]
    cmds = commands(text)
    assert cmds == ["mpcgen chek config.toml", "mpcgen build config.toml --bogus 1", "make nothing",
                    "python -m no.such.module", "mpcgen sim CONFIG [--law c|python]"]
    assert [command_problem(c) is not None for c in cmds] == [True, True, True, True, False]
