"""A non-editable install works on its own: ``pip install .`` of a copy of the sources into a
fresh virtual environment ships the C templates, and its ``mpcgen build``, run away from the
sources, writes and compiles the shipped config, whose controllers then solve as the source
tree's do. The environment gets its dependencies from the running interpreter's
site-packages (without its own mpcgen), so nothing is downloaded."""

from __future__ import annotations

import json
import os
import shutil
import site
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from helpers import sample_instance
from mpcgen.runtime import c_controllers

SOURCES = ("pyproject.toml", "README.md", "mpcgen", "firmware_sim", "templates")
OWN = ("mpcgen", "firmware_sim", "__editable__", "_mpcgen")

SOLVE = """
import json, sys
import numpy as np
import mpcgen, mpcgen.codegen
from mpcgen.build import load_extension
from mpcgen.runtime import CController
so, cases = sys.argv[1], json.loads(sys.argv[2])
ctl = {n: CController(load_extension(so), n) for n in cases}
out = {n: [ctl[n].solve(*map(np.array, c)) for c in cs] for n, cs in cases.items()}
print(json.dumps({"mpcgen": mpcgen.__file__, "templates": str(mpcgen.codegen.TEMPLATES),
                  "out": {n: [[u.tolist(), int(st)] for u, st in v] for n, v in out.items()}}))
"""


def _deps_dir(dest: Path) -> Path:
    """The running interpreter's site-packages as symlinks, without mpcgen itself."""
    dest.mkdir()
    for sp in site.getsitepackages():
        for entry in Path(sp).iterdir():
            if entry.name.startswith(OWN) or entry.suffix == ".pth" or (dest / entry.name).exists():
                continue
            (dest / entry.name).symlink_to(entry)
    return dest


@pytest.mark.slow
def test_non_editable_install_builds_and_runs_a_controller(root, tmp_path, shipped_cfg, shipped_module):
    src = tmp_path / "src"
    src.mkdir()
    for name in SOURCES:
        copy = shutil.copytree if (root / name).is_dir() else shutil.copy
        copy(root / name, src / name)
    for cache in src.rglob("__pycache__"):
        shutil.rmtree(cache)
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    py = venv / "bin" / "python"
    purelib = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
                             capture_output=True, text=True, check=True).stdout.strip()
    (Path(purelib) / "deps.pth").write_text(str(_deps_dir(tmp_path / "deps")) + "\n")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    r = subprocess.run([str(py), "-m", "pip", "install", "--no-deps", "--no-build-isolation",
                        "--no-index", "--quiet", "."], cwd=src, env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    installed = Path(purelib) / "mpcgen" / "templates"
    assert sorted(p.name for p in installed.iterdir()) == sorted(
        p.name for p in (root / "templates").iterdir() if p.suffix in (".c", ".h"))

    work = tmp_path / "work"  # no templates/ anywhere near
    work.mkdir()
    shutil.copy(root / "config.toml", work / "config.toml")
    r = subprocess.run([str(venv / "bin" / "mpcgen"), "build", "config.toml"], cwd=work, env=env,
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    files = json.loads((work / "generated/qdrone2/manifest.json").read_text())["files"]
    assert set(files) == {p.name for p in (root / "generated/qdrone2").iterdir()} - {"manifest.json"}
    for name in files:  # the same C as the source tree's
        assert (work / "generated/qdrone2" / name).read_text() == (root / "generated/qdrone2" / name).read_text()
    (so,) = (work / "build/qdrone2/double").glob("*.so")

    rng = np.random.default_rng(3)
    cases = {n: [[a.tolist() for a in sample_instance(rng, s, 1.0)] for _ in range(5)]
             for n, s in shipped_cfg.controllers.items()}
    r = subprocess.run([str(py), "-c", SOLVE, str(so), json.dumps(cases)], cwd=work, env=env,
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout)
    assert got["mpcgen"].startswith(purelib) and got["templates"] == str(installed)
    imp = subprocess.run([str(py), "-c", "import firmware_sim.flight.c_stack as m, "
                          "mpcgen.targets.pil as p; print(m.__file__); print(p.DRIVER.is_file())"],
                         cwd=work, env=env, capture_output=True, text=True)
    assert imp.returncode == 0, imp.stderr  # the flight packages and the PIL driver installed
    assert imp.stdout.split()[0].startswith(purelib) and imp.stdout.split()[1] == "True"
    ref = c_controllers(shipped_module, shipped_cfg)
    for n, cs in cases.items():
        ref[n].init()  # the same warm-started sequence
        for (u, st), c in zip(got["out"][n], cs):
            u_ref, st_ref = ref[n].solve(*map(np.array, c))
            assert st == st_ref and st >= 0 and np.array_equal(u, u_ref), (n, u, u_ref)
