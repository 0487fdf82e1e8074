"""Outputs are written only where the tool owns them, and survive interruptions.

- ``tools/campaign_scaling.py --out DIR`` removes only the ``rep0..`` directories of an earlier
  measurement, never a user's ``DIR/repository`` or a ``DIR/rep0`` it did not write;
- the build cache: a shared object left empty or truncated by an interrupted build is never
  reused, a complete one is, and builds of one module into one directory are serialised;
- ``build --out DIR`` overwrites only the files its manifest says it wrote, and never writes
  through a symlink.
"""

from __future__ import annotations

import fcntl
import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from firmware_sim import campaign as cp
from helpers import tool
from mpcgen.build import build_extension, load_extension
from mpcgen.codegen import generate
from mpcgen.config import parse

ROOT = Path(__file__).resolve().parent.parent
CONFIG = str(ROOT / "config.toml")

SMALL = {
    "name": "small",
    "controllers": {"c": {
        "Ts": 0.1, "N": 3, "Q": [1.0], "R": [0.1], "u_min": [-1.0], "u_max": [1.0],
        "model": {"A": [[0.0, 1.0], [0.0, 0.0]], "B": [[0.0], [1.0]], "C": [[1.0, 0.0]]},
    }},
}


# ---- tools/campaign_scaling.py ----------------------------------------------------------------------


def test_scaling_keeps_what_it_did_not_write(tmp_path):
    out = tmp_path / "home"
    (out / "repository").mkdir(parents=True)
    (out / "repository" / "keep.txt").write_text("mine")
    (out / "reports").mkdir()
    (out / "reports" / "r.md").write_text("mine too")
    (out / "rep0").mkdir()
    (out / "rep0" / "notes.txt").write_text("a user's rep0")
    spec = cp.make_spec(CONFIG, duration=1.0, seed=1)
    with pytest.raises(cp.CampaignError, match="rep0 is not an earlier scaling run"):
        tool("campaign_scaling").measure_scaling(spec, out, 1, ("piv_stock",), workers=2, repeat=2, patience=0)
    assert (out / "repository" / "keep.txt").read_text() == "mine"
    assert (out / "reports" / "r.md").read_text() == "mine too"
    assert (out / "rep0" / "notes.txt").read_text() == "a user's rep0"


def test_scaling_removes_its_own_earlier_runs_only(tmp_path):
    out = tmp_path / "sc"
    for r in range(2):
        for run in ("plain-1", "dask-2", "plain-2-0"):
            d = out / f"rep{r}" / run
            d.mkdir(parents=True)
            (d / cp.RESULTS).write_text("flight\n")
            (d / cp.META).write_text("{}")
    (out / "rep7").mkdir()  # not among rep0..rep1 of this measurement: kept
    (out / "repository").mkdir()
    tool("campaign_scaling")._remove_scaling_runs(out, 2)
    assert sorted(p.name for p in out.iterdir()) == ["rep7", "repository"]
    (out / "rep0" / "dask-1").mkdir(parents=True)
    (out / "rep0" / "dask-1" / "plot.png").write_text("")  # a file a run does not write
    with pytest.raises(cp.CampaignError):
        tool("campaign_scaling")._remove_scaling_runs(out, 1)
    assert (out / "rep0" / "dask-1" / "plot.png").exists()


# ---- build cache -----------------------------------------------------------------------------


@pytest.fixture()
def small_src(tmp_path):
    src = tmp_path / "src"
    generate(parse(SMALL, name="small"), src)
    return src


def _solve(so: Path) -> int:
    """Load the module in a fresh process (a poisoned object fails there) and solve once."""
    code = ("import sys; from mpcgen.build import load_extension; m = load_extension(sys.argv[1]); "
            "ws = m.ffi.new('c_workspace *'); m.lib.c_init(ws); x = m.ffi.new('double[2]', [1, 0]); "
            "w = m.ffi.new('double[3]'); ud = m.ffi.new('double[1]'); u = m.ffi.new('double[1]'); "
            "print(m.lib.c_solve(ws, x, w, ud, u))")
    r = subprocess.run([sys.executable, "-c", code, str(so)], capture_output=True, text=True,
                       cwd=ROOT, env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert r.returncode == 0, r.stderr
    return int(r.stdout)


@pytest.mark.parametrize("damage", ["empty", "truncated", "no stamp"])
@pytest.mark.slow
def test_a_damaged_cached_object_is_rebuilt(small_src, tmp_path, damage):
    build = tmp_path / "build"
    so = build_extension(small_src, build)
    good = so.read_bytes()
    if damage == "empty":  # what an interrupted link left (0 bytes under the final name)
        so.write_bytes(b"")
    elif damage == "truncated":
        so.write_bytes(good[: len(good) // 2])
    else:  # an object from a build killed between moving it and stamping it, or a stranger's
        next(build.glob("*.stamp")).unlink()
        so.write_bytes(good[:100])
    again = build_extension(small_src, build)
    assert again.stat().st_size >= len(good) // 2 + 1  # rebuilt (the bytes vary by build path)
    assert _solve(again) in (0, 1)


@pytest.mark.slow
def test_a_complete_cached_object_is_reused(small_src, tmp_path):
    build = tmp_path / "build"
    so = build_extension(small_src, build)
    mtime = so.stat().st_mtime_ns
    assert build_extension(small_src, build) == so and so.stat().st_mtime_ns == mtime
    # nothing but the object, its stamp and its lock is left in the build directory
    assert sorted(p.suffix for p in build.iterdir()) == [".lock", ".so", ".stamp"]


_CHILD = ("import sys; from mpcgen.build import build_extension; "
          "print(build_extension(sys.argv[1], sys.argv[2]))")


@pytest.mark.slow
def test_builds_into_one_directory_wait_for_each_other(small_src, tmp_path):
    """A build holding the module's lock makes a second build of it wait, then reuse it."""
    build = tmp_path / "build"
    build.mkdir()
    lock = build / f"{_modname(small_src)}.lock"
    env = {"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"}
    with open(lock, "a+b") as held:
        fcntl.flock(held, fcntl.LOCK_EX)
        child = subprocess.Popen([sys.executable, "-c", _CHILD, str(small_src), str(build)],
                                 stdout=subprocess.PIPE, text=True, env=env)
        time.sleep(4.0)  # ample for an unserialised build (about 1 s here) to finish
        assert child.poll() is None, "the second build did not wait for the lock"
        assert not list(build.glob("*.so"))
        fcntl.flock(held, fcntl.LOCK_UN)
    out, _ = child.communicate(timeout=120)
    assert child.returncode == 0 and Path(out.strip()).is_file()
    procs = [subprocess.Popen([sys.executable, "-c", _CHILD, str(small_src), str(build)],
                              stdout=subprocess.PIPE, text=True, env=env) for _ in range(4)]
    paths = {p.communicate(timeout=120)[0].strip() for p in procs}
    assert all(p.returncode == 0 for p in procs) and paths == {out.strip()}
    assert _solve(Path(out.strip())) in (0, 1)


def _modname(src: Path) -> str:
    """The module name build_extension gives these sources (the hash of their content)."""
    import hashlib

    from mpcgen.build import DEFAULT_CFLAGS

    manifest = json.loads((src / "manifest.json").read_text())
    files = sorted(manifest["files"])
    h = hashlib.sha256()
    for f in [f for f in files if f.endswith(".c")] + [f for f in files if f.endswith(".h")]:
        h.update(f.encode() + (src / f).read_bytes())
    h.update(" ".join(DEFAULT_CFLAGS).encode())
    return f"_mpcgen_{manifest['config']}_{h.hexdigest()[:12]}"


@pytest.mark.slow
def test_load_of_the_built_object(small_src, tmp_path):
    mod = load_extension(build_extension(small_src, tmp_path / "b"))
    assert mod.lib.C_NZ == 3


# ---- build --out -----------------------------------------------------------------------------


def _build(out: Path) -> int:
    from mpcgen.cli import main

    return main(["build", CONFIG, "--out", str(out), "--no-compile"])


def test_build_out_never_writes_through_a_symlink(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    precious = tmp_path / "precious.c"
    precious.write_text("my work\n")
    (out / "xy.c").symlink_to("../precious.c")
    assert _build(out) == 2
    err = capsys.readouterr().err
    assert err.startswith("mpcgen: error: ") and "symlink" in err and len(err.splitlines()) == 1
    assert precious.read_text() == "my work\n"


@pytest.mark.slow
def test_build_out_refuses_files_it_did_not_write(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "xy.h").write_text("a user's header\n")
    assert _build(out) == 2
    assert "did not write it" in capsys.readouterr().err
    assert (out / "xy.h").read_text() == "a user's header\n"
    assert not (out / "manifest.json").exists()  # nothing written before the refusal
    (out / "xy.h").unlink()
    (out / "manifest.json").write_text('{"name": "a manifest of something else"}')
    assert _build(out) == 2
    assert "not a manifest mpcgen wrote" in capsys.readouterr().err


@pytest.mark.slow
def test_build_out_overwrites_its_own_files(tmp_path):
    out = tmp_path / "out"
    assert _build(out) == 0
    first = {p.name: p.read_bytes() for p in out.iterdir()}
    (out / "xy.c").write_text("edited\n")  # a generated file edited by hand is still mpcgen's
    (out / "notes.txt").write_text("a user's file beside the generated ones\n")
    assert _build(out) == 0
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.name != "notes.txt"} == first
    assert (out / "notes.txt").exists()
    manifest = json.loads((out / "manifest.json").read_text())
    assert set(manifest["files"]) | {"manifest.json", "notes.txt"} == {p.name for p in out.iterdir()}
