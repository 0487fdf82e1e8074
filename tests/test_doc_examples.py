"""Every Python and C example of the README and docs/ runs as shown.

Python examples run in a fresh interpreter in the repository (the folder their paths are
relative to). A C example with ``main`` is compiled against the shipped generated sources
and run; a fragment (``NAME`` standing for a controller) is compiled inside a function of a
program that declares the arrays it uses, with NAME read as the shipped ``xy`` controller, and
run (compiled only when it loops forever on the caller's own functions).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FENCE = re.compile(r"^```(python|c)\n(.*?)^```", re.S | re.M)
GENERATED = ROOT / "generated" / "qdrone2"


def examples(kind: str) -> list[tuple[str, str]]:
    out = []
    for doc in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        for k, (lang, body) in enumerate(FENCE.findall(doc.read_text())):
            if lang == kind:
                out.append((f"{doc.relative_to(ROOT)}#{k}", body))
    return out


def test_the_docs_have_examples_of_both_kinds():
    assert len(examples("python")) >= 4 and len(examples("c")) >= 4


@pytest.mark.slow
@pytest.mark.parametrize("where, code", examples("python"), ids=[w for w, _ in examples("python")])
def test_python_example_runs(where, code, tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""),
               MPLBACKEND="Agg")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True,
                       text=True, timeout=900)
    assert r.returncode == 0, f"{where}:\n{r.stderr[-3000:]}"


FRAGMENT = """#include <math.h>
#include <stdio.h>
#include "xy.h"
#include "xy_observer.h"

static void fragment(void)
{
    mpcgen_real x[XY_NX] = {0}, w[XY_N * XY_NY] = {0}, ud[XY_NU] = {0}, u[XY_NU] = {0};
    mpcgen_real y[16] = {0}, x0[16] = {0}, u_ref[XY_NU] = {0}, u_applied[XY_NU] = {0};
    int fresh = 1;
    (void)x; (void)w; (void)ud; (void)u; (void)y; (void)x0; (void)u_ref; (void)u_applied;
    (void)fresh;
%s
}

int main(void)
{
    fragment();
    return 0;
}
"""


@pytest.mark.parametrize("where, code", examples("c"), ids=[w for w, _ in examples("c")])
def test_c_example_compiles_and_runs(where, code, tmp_path):
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler")
    # a fragment that loops forever on the caller's hooks (wait_tick(), read_sensors(), ...)
    # is compiled, not run: its calls of mpcgen's API are type-checked
    loop = "for (;;)" in code
    if "int main" not in code:
        body = code.replace("P_", "XY_").replace("NAME", "xy")
        includes = "".join(ln + "\n" for ln in body.splitlines() if ln.startswith("#include"))
        body = "\n".join(ln for ln in body.splitlines() if not ln.startswith("#include"))
        code = includes + FRAGMENT % body
    src = tmp_path / "example.c"
    src.write_text(code)
    sources = [str(p) for p in sorted(GENERATED.glob("*.c"))]
    flags = ["-c", "-Wno-implicit-function-declaration"] if loop else []
    out = tmp_path / ("example.o" if loop else "a.out")
    r = subprocess.run([cc, "-std=c99", "-O1", "-w", *flags, "-I", str(GENERATED), str(src),
                        *([] if loop else [*sources, "-lm"]), "-o", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 0, f"{where} does not compile:\n{r.stderr[-3000:]}\n{code}"
    if loop:
        return
    run = subprocess.run([str(tmp_path / "a.out")], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, f"{where} exits {run.returncode}: {run.stdout}{run.stderr}"
