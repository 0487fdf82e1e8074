"""``mpcgen build CONFIG --report`` (the Cortex-M4 table, printed and written as markdown under
the build directory) and ``python -m mpcgen.targets``: the table, the README section between
its markers, and the aarch64 run."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mpcgen.config.loader import load
from mpcgen.config.types import Config
from mpcgen.targets.cortex_m4 import cortex_m4_report, format_table
from mpcgen.targets.toolchain import TargetError, one_line


def report_command(cfg: Config, build_dir: Path) -> int:
    """``mpcgen build --report``: print the Cortex-M4 table and write it as markdown to
    ``build_dir/cortex-m4/report.md``. Returns an exit status."""
    work = Path(build_dir) / "cortex-m4"
    try:
        rep = cortex_m4_report(cfg, work)
    except TargetError as e:
        print(f"mpcgen: error: build --report: Cortex-M4: {one_line(e)}", file=sys.stderr)
        return 2
    if rep.diagnostics:
        print(f"mpcgen: warning: arm-none-eabi-gcc:\n{rep.diagnostics}", file=sys.stderr)
    print()
    print(format_table(rep, markdown=False), end="")
    md = work / "report.md"
    md.write_text(format_table(rep, markdown=True))
    print(f"wrote {md}")
    return 0


README_BEGIN = "<!-- mpcgen-cortex-m4-report:begin (python -m mpcgen.targets --readme docs/targets.md) -->"
README_END = "<!-- mpcgen-cortex-m4-report:end -->"


def update_readme(readme: Path, table_md: str) -> bool:
    """Replace the text between README_BEGIN and README_END (both kept) with ``table_md``.
    Returns False when the markers are missing."""
    text = Path(readme).read_text()
    i, j = text.find(README_BEGIN), text.find(README_END)
    if i < 0 or j < i:
        return False
    Path(readme).write_text(text[: i + len(README_BEGIN)] + "\n" + table_md + text[j:])
    return True


def main(argv=None) -> int:
    """``python -m mpcgen.targets``: print (or write into a Markdown page) the Cortex-M4 table."""
    p = argparse.ArgumentParser(prog="python -m mpcgen.targets",
                                description="Cortex-M4 size/stack table of a config; with "
                                "--readme PAGE, write it between the page's report markers (docs/targets.md).")
    p.add_argument("config", nargs="?", default="config.toml")
    p.add_argument("--build-dir", default=None, help="default build/<config name>")
    p.add_argument("--readme", help="Markdown page to update between its markers (docs/targets.md)")
    a = p.parse_args(argv)
    cfg = load(a.config)
    build = Path(a.build_dir) if a.build_dir else Path("build") / cfg.name
    rc = report_command(cfg, build)
    if rc == 0 and a.readme:
        table = (build / "cortex-m4" / "report.md").read_text()
        if not update_readme(Path(a.readme), table):
            print(f"mpcgen: error: {a.readme} has no line {README_BEGIN!r} ... {README_END!r}",
                  file=sys.stderr)
            return 1
        print(f"updated {a.readme}")
    return rc

