"""Every bad invocation of every subcommand is one line ``mpcgen: error: ...`` and exit 2.

A table of bad paths (an output under a file, an output that is a file, a build directory
that is a file), bad numbers, unknown flags and choices, run in-process through
``mpcgen.cli.main`` (argparse's own errors exit through SystemExit) and, for a sample,
through a real ``python -m mpcgen`` process. Each must exit 2 with exactly one stderr line
starting ``mpcgen: error:``, naming the subcommand where argparse reports it, and no
traceback. The campaign's error paths (an unreachable or foreign scheduler, a damaged
``campaign.json`` or ``flights.csv``) and a sim that cannot fly a config are here too.
"""

from __future__ import annotations

import http.server
import socket
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from mpcgen.cli import main

ROOT = Path(__file__).resolve().parent.parent
CONFIG = str(ROOT / "config.toml")
MATRIX_ONLY = """
[controllers.c]
Ts = 0.1
N = 3
Q = [1.0]
R = [1.0]
u_min = [-1.0]
u_max = [1.0]
[controllers.c.model]
A = [[-1.0]]
B = [[1.0]]
C = [[1.0]]
"""


def run(argv) -> tuple[int, str]:
    """(exit status, stderr) of ``mpcgen ARGV`` run in this process."""
    import contextlib
    import io

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            rc = main(argv)
        except SystemExit as e:
            rc = e.code
    return rc, err.getvalue()


def assert_one_line_error(rc, err, *words):
    assert "Traceback" not in err, err
    assert rc == 2, (rc, err)
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("note:")]
    assert len(lines) == 1, err
    assert lines[0].startswith("mpcgen: error: "), err
    for w in words:
        assert w in lines[0], (w, lines[0])


@pytest.fixture()
def paths(tmp_path):
    f = tmp_path / "afile"
    f.write_text("not a directory\n")
    (tmp_path / "matrix.toml").write_text(MATRIX_ONLY)
    return {"FILE": str(f), "FILE/x": str(f / "x"), "DIR": str(tmp_path),
            "MATRIX": str(tmp_path / "matrix.toml"), "OUT": str(tmp_path / "out")}


BAD = [
    # check
    (["check"], ["check:", "config"]),
    (["check", "{DIR}/nope.toml"], ["nope.toml", "readable"]),
    (["check", "{DIR}"], ["readable"]),
    (["check", CONFIG, "--bogus"], ["check: unrecognized arguments: --bogus"]),
    (["check", CONFIG, "--samples", "0"], ["check:", "--samples"]),
    (["check", CONFIG, "--samples", "-5"], ["check:", "--samples"]),
    (["check", CONFIG, "--samples", "many"], ["check:", "--samples"]),
    # build
    (["build", CONFIG, "--out", "{FILE/x}", "--no-compile"], ["--out", "is a file"]),
    (["build", CONFIG, "--out", "{FILE}", "--no-compile"], ["--out", "is a file"]),
    (["build", CONFIG, "--out", "{OUT}", "--build-dir", "{FILE}"], ["--build-dir", "is a file"]),
    (["build", CONFIG, "--out", "{OUT}", "--build-dir", "{FILE/x}"], ["--build-dir", "is a file"]),
    (["build", CONFIG, "--precision", "half"], ["build:", "--precision"]),
    (["build", CONFIG, "--bogus"], ["build: unrecognized arguments: --bogus"]),
    (["build", "{DIR}/nope.toml"], ["nope.toml"]),
    # sim
    (["sim", CONFIG, "--out", "{FILE/x}"], ["--out", "is a file"]),
    (["sim", CONFIG, "--out", "{FILE}"], ["--out", "is a file"]),
    (["sim", CONFIG, "--out", "{OUT}", "--build-dir", "{FILE}"], ["--build-dir", "is a file"]),
    (["sim", CONFIG, "--seed", "-1"], ["sim:", "--seed"]),
    (["sim", CONFIG, "--scenario", "loop"], ["--scenario", "loop"]),
    (["sim", CONFIG, "--bogus"], ["sim: unrecognized arguments: --bogus"]),
    (["sim", "{MATRIX}", "--out", "{FILE}"], ["--out", "is a file"]),
    # bench
    (["bench", CONFIG, "--instances", "0"], ["bench:", "--instances"]),
    (["bench", CONFIG, "--reps", "-5"], ["bench:", "--reps"]),
    (["bench", CONFIG, "--seed", "-1"], ["bench:", "--seed"]),
    (["bench", CONFIG, "--out", "{FILE/x}"], ["--out", "is a file"]),
    (["bench", CONFIG, "--out", "{OUT}", "--build-dir", "{FILE}"], ["--build-dir", "is a file"]),
    (["bench", CONFIG, "--peers", "quadprog"], ["--peers", "quadprog"]),
    (["bench", CONFIG, "--bogus"], ["bench: unrecognized arguments: --bogus"]),
    # campaign
    (["campaign", CONFIG, "--out", "{OUT}"], ["--flights"]),
    (["campaign", CONFIG, "--flights", "0"], ["campaign:", "--flights"]),
    (["campaign", CONFIG, "--flights", "-5"], ["campaign:", "--flights"]),
    (["campaign", CONFIG, "--flights", "2", "--seed", "-1"], ["campaign:", "--seed"]),
    (["campaign", CONFIG, "--flights", "2", "--duration", "inf"], ["--duration", "inf"]),
    (["campaign", CONFIG, "--flights", "2", "--duration", "1e-9"], ["--duration", "1e-09"]),
    (["campaign", CONFIG, "--flights", "2", "--duration", "nan"], ["--duration", "nan"]),
    (["campaign", CONFIG, "--flights", "2", "--scheduler", "not-an-address"], ["--scheduler"]),
    (["campaign", CONFIG, "--flights", "2", "--out", "{FILE}"], ["--out", "is a file"]),
    (["campaign", CONFIG, "--flights", "2", "--out", "{FILE/x}"], ["--out", "is a file"]),
    (["campaign", CONFIG, "--flights", "2", "--workers", "-1"], ["--workers"]),
    (["campaign", CONFIG, "--only", "x"], ["campaign:", "--only"]),
    (["campaign", CONFIG, "--flights", "2", "--bogus"], ["campaign: unrecognized arguments"]),
    (["campaign", "{MATRIX}", "--flights", "2"], ["vehicle"]),
    # the top level
    ([], ["COMMAND"]),
    (["fly", CONFIG], ["invalid choice: 'fly'"]),
]


@pytest.mark.parametrize(("argv", "words"), BAD, ids=[" ".join(a[:1] + a[2:])[:60] or "none"
                                                     for a, _ in BAD])
def test_bad_invocation_is_one_line_exit_2(paths, argv, words):
    argv = [a.format(**paths) for a in argv]
    rc, err = run(argv)
    assert_one_line_error(rc, err, *words)


@pytest.mark.parametrize("argv", [
    ["check", CONFIG, "--bogus"], ["build", CONFIG, "--out", "{FILE/x}"],
    ["sim", CONFIG, "--out", "{FILE}"], ["campaign", CONFIG, "--flights", "1", "--seed", "-1"],
])
@pytest.mark.slow
def test_bad_invocation_from_a_real_process(paths, argv):
    argv = [a.format(**paths) for a in argv]
    r = subprocess.run([sys.executable, "-m", "mpcgen", *argv], capture_output=True, text=True,
                       cwd=paths["DIR"], timeout=120,
                       env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert_one_line_error(r.returncode, r.stderr)


def test_sim_that_cannot_fly_the_config_is_one_line(tmp_path):
    """physics_dt = 4 ms is a valid step, but not a divisor of the loops' periods."""
    text = Path(CONFIG).read_text().replace("[sim]\n", "[sim]\nphysics_dt = 0.004\n", 1)
    (tmp_path / "c.toml").write_text(text)
    rc, err = run(["sim", str(tmp_path / "c.toml"), "--out", str(tmp_path / "o"),
                   "--scenario", "helix", "--controller", "piv_stock", "--quiet"])
    assert_one_line_error(rc, err, "sim.piv_rate", "physics steps")


# ---- campaign error paths ----------------------------------------------------------------


@pytest.fixture()
def fast_scheduler_timeout(monkeypatch):
    from firmware_sim.campaign import executors

    monkeypatch.setattr(executors, "SCHEDULER_TIMEOUT_S", 5)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _campaign(tmp_path, *extra):
    return run(["campaign", CONFIG, "--flights", "1", "--duration", "1", "--controller",
                "piv_stock", "--quiet", "--out", str(tmp_path / "c"), *extra])


@pytest.mark.slow
def test_campaign_with_a_closed_scheduler_port(tmp_path, fast_scheduler_timeout):
    rc, err = _campaign(tmp_path, "--scheduler", f"tcp://127.0.0.1:{_free_port()}")
    assert_one_line_error(rc, err, "--scheduler", "no Dask scheduler answered")


@pytest.mark.slow
def test_campaign_with_an_http_server_on_the_scheduler_port(tmp_path, fast_scheduler_timeout):
    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *args):  # the scheduler's bytes are a bad HTTP request: no log
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Quiet)
    server.daemon_threads = True
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        rc, err = _campaign(tmp_path, "--scheduler", f"tcp://127.0.0.1:{server.server_port}")
    finally:
        server.shutdown()
    assert_one_line_error(rc, err, "--scheduler", "no Dask scheduler answered")


def test_campaign_with_a_torn_campaign_json(tmp_path):
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "campaign.json").write_text('{"identity": {"seed": 0, "sce')
    rc, err = _campaign(tmp_path, "--workers", "0")
    assert_one_line_error(rc, err, "campaign.json is damaged")


def test_campaign_with_a_damaged_flights_csv(tmp_path):
    rc, _ = _campaign(tmp_path, "--workers", "0")
    assert rc == 0
    table = tmp_path / "c" / "flights.csv"
    lines = table.read_text().splitlines()
    cells = lines[1].split(",")
    cells[0] = "one"  # the flight index
    table.write_text("\n".join([lines[0], ",".join(cells)] + lines[2:]) + "\n")
    rc, err = _campaign(tmp_path, "--workers", "0")
    assert_one_line_error(rc, err, "flights.csv: line 2: flight = 'one' is not a number")


def test_campaign_prints_where_its_deadline_policy_differs_from_sim(tmp_path):
    rc, err = _campaign(tmp_path, "--workers", "0")
    assert rc == 0
    assert "note: deadline policy count" in err and "sim.deadline_policy = late" in err, err


# ---- config paths that are not config files ---------------------------------------------------


def test_config_paths_that_would_block_or_never_end(tmp_path):
    import os

    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    deep = tmp_path / "deep.toml"
    deep.write_text("x = " + "[" * 5000 + "]" * 5000 + "\n")
    huge = tmp_path / "huge.toml"
    with open(huge, "wb") as f:
        f.truncate(20_000_000)  # sparse: 20 MB of zero bytes
    for path, words in ((fifo, ["not a regular file"]), ("/dev/zero", ["not a regular file"]),
                        (deep, ["nesting too deep"]), (huge, ["more than 10000000 bytes"])):
        for cmd in (["check"], ["build"], ["sim"], ["campaign", "--flights", "1"]):
            rc, err = run([cmd[0], str(path), *cmd[1:]])
            assert_one_line_error(rc, err, *words)


# ------------------------------------------------------------------------------------------
# The C toolchain: a missing or broken compiler, a missing cross compiler, a full disk


def _script(tmp_path, name, body):
    """An executable shell script ``name`` in tmp_path/bin (a stand-in compiler)."""
    d = tmp_path / "bin"
    d.mkdir(exist_ok=True)
    f = d / name
    f.write_text("#!/bin/sh\n" + body + "\n")
    f.chmod(0o755)
    return f


# every subcommand that compiles, with a fresh build directory (a cached extension is reused
# without a compiler); campaign, faults, sim and bench check the compiler before their work
COMPILING = [
    ["build", CONFIG, "--out", "{OUT}", "--build-dir", "{DIR}/b"],
    ["check", CONFIG, "--samples", "1"],
    ["sim", CONFIG, "--scenario", "helix", "--controller", "mpc", "--out", "{OUT}", "--build-dir", "{DIR}/b",
     "--quiet"],
    ["bench", CONFIG, "--out", "{OUT}", "--build-dir", "{DIR}/b"],
    ["faults", CONFIG, "--seeds", "1", "--out", "{OUT}", "--build-dir", "{DIR}/b"],
    ["campaign", CONFIG, "--flights", "1", "--out", "{OUT}", "--quiet"],
]


@pytest.mark.parametrize("how", ["CC", "PATH"])
@pytest.mark.parametrize("argv", COMPILING, ids=[a[0] for a in COMPILING])
def test_no_compiler_is_one_line_naming_it(paths, monkeypatch, argv, how):
    # Given CC naming no program, or a PATH without any compiler (and no CC), when a
    # subcommand that compiles runs, then one line names the compiler and how to get one
    if how == "CC":
        monkeypatch.setenv("CC", "nonexistent-cc")
    else:
        monkeypatch.delenv("CC", raising=False)
        monkeypatch.setenv("PATH", paths["DIR"])
    rc, err = run([a.format(**paths) for a in argv])
    assert_one_line_error(rc, err, "no C compiler", "apt-get install gcc")
    assert ("nonexistent-cc" if how == "CC" else "not on PATH") in err


def test_broken_compiler_is_one_line_with_its_error(paths, tmp_path, monkeypatch):
    cc = _script(tmp_path, "brokencc", 'echo "brokencc: error: licence expired" >&2; exit 1')
    monkeypatch.setenv("CC", str(cc))
    rc, err = run(["build", CONFIG, "--out", paths["OUT"], "--build-dir", str(tmp_path / "b")])
    assert_one_line_error(rc, err, "brokencc", "licence expired", "set CC")


def test_compiler_on_a_full_disk_is_one_line_saying_so(paths, tmp_path, monkeypatch):
    cc = _script(tmp_path, "fullcc", 'echo "fatal error: error writing to /tmp/ccX.s: No space left on device" >&2; '
                 "exit 1")
    monkeypatch.setenv("CC", str(cc))
    rc, err = run(["check", CONFIG, "--samples", "1"])
    assert_one_line_error(rc, err, "no space left", "free some space")


def test_full_disk_while_writing_the_sources_is_one_line(paths, monkeypatch):
    import errno
    import pathlib

    def full(self, *a, **k):
        raise OSError(errno.ENOSPC, "No space left on device", str(self))

    monkeypatch.setattr(pathlib.Path, "write_text", full)
    rc, err = run(["build", CONFIG, "--out", paths["OUT"], "--no-compile"])
    assert_one_line_error(rc, err, "No space left on device", "free some space")


@pytest.mark.slow
def test_report_without_the_cross_compiler_names_its_package(paths, monkeypatch):
    monkeypatch.setenv("PATH", paths["DIR"])  # no arm-none-eabi-gcc (nor anything else)
    rc, err = run(["build", CONFIG, "--out", paths["OUT"], "--no-compile", "--report",
                   "--build-dir", paths["DIR"] + "/b"])
    assert_one_line_error(rc, err, "arm-none-eabi-gcc", "apt-get install", "gcc-arm-none-eabi")


def test_aarch64_run_without_qemu_is_one_line_naming_its_package(tmp_path, monkeypatch):
    from mpcgen import targets
    from mpcgen.config import load

    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(targets.TargetError) as e:
        targets.aarch64_run(load(CONFIG), tmp_path / "w")
    msg = str(e.value)
    assert "\n" not in msg and "qemu-aarch64" in msg and "apt-get install" in msg and "qemu-user" in msg


# ------------------------------------------------------------------------------------------
# Float sources beside the double ones


def test_build_does_not_overwrite_the_other_precision(paths):
    # Given double sources in a directory, when a float build is sent there, then it is
    # refused in one line naming both and leaves the double sources as they were
    rc, _ = run(["build", CONFIG, "--out", paths["OUT"], "--no-compile"])
    assert rc == 0
    before = (Path(paths["OUT"]) / "xy.c").read_bytes()
    rc, err = run(["build", CONFIG, "--out", paths["OUT"], "--no-compile", "--precision", "float"])
    assert_one_line_error(rc, err, "double sources", "--out", "generated/qdrone2/float")
    assert (Path(paths["OUT"]) / "xy.c").read_bytes() == before
