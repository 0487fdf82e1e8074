"""The C style is the repository's ``.clang-format``: the templates it covers are formatted
by it (``clang-format --dry-run --Werror``). The headers with ``${...}`` fields are not C
until rendered, so they are not among them."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
# The templates formatted by .clang-format (the rest follow as they are next edited).
FORMATTED = ("observer.c", "solver_general.c", "solver_general.h", "controller_general.c", "step.c")
CLANG_FORMAT = shutil.which("clang-format")

pytestmark = pytest.mark.skipif(CLANG_FORMAT is None, reason="clang-format is not installed (make system-deps)")


@pytest.mark.parametrize("name", FORMATTED)
def test_the_template_is_formatted_by_the_repository_style(name):
    r = subprocess.run([CLANG_FORMAT, "--style=file", "--dry-run", "--Werror", str(ROOT / "templates" / name)],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr[:2000]


def test_the_check_fails_on_a_misformatted_file(tmp_path):
    """The check can fail: a template with one line spoilt is reported."""
    (tmp_path / ".clang-format").write_text((ROOT / ".clang-format").read_text())
    bad = tmp_path / "bad.c"
    bad.write_text((ROOT / "templates" / "step.c").read_text().replace("    ", "  ", 1) + "int  f( void ){return 0;}\n")
    r = subprocess.run([CLANG_FORMAT, "--style=file", "--dry-run", "--Werror", str(bad)], capture_output=True,
                       text=True, cwd=tmp_path)
    assert r.returncode != 0
