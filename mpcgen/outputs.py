"""Write generated files only where mpcgen owns them.

An output directory's ``manifest.json`` (written by :func:`mpcgen.codegen.generate`) lists the
files mpcgen wrote there. A later build overwrites only those; any other file of the same
name, a ``manifest.json`` that is not mpcgen's, and any symlink (which could lead out of the
directory) are refused with an :class:`OutputError`. Each file is written under a temporary
name and renamed into place, so an interrupted build leaves whole files, and the manifest
is written first, so that what an interrupted build wrote stays owned. The files an earlier
build listed that this one does not write (another config built into the same directory)
are removed, so that the directory holds one build and a rebuild of either config works.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

MANIFEST = "manifest.json"


class OutputError(Exception):
    """An output file mpcgen may not write: printed as one line, exit 2."""


def owned_files(outdir: Path) -> set[str]:
    """Names of the files the manifest of ``outdir`` says mpcgen wrote (empty if none)."""
    path = outdir / MANIFEST
    if path.is_symlink():
        raise OutputError(f"{path} is a symlink: mpcgen writes no file through one")
    if not path.exists():
        return set()
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        files = data["files"]
        if not (isinstance(data, dict) and "mpcgen" in data and isinstance(files, dict)):
            raise ValueError("not mpcgen's")
    except (OSError, ValueError, KeyError, TypeError, UnicodeDecodeError):
        raise OutputError(f"{path} exists and is not a manifest mpcgen wrote: choose another "
                          "--out, or move it") from None
    return set(files) | {MANIFEST}


def write_files(outdir: Path, files: dict[str, str]) -> None:
    """Write ``files`` (name -> text, ``manifest.json`` among them) into ``outdir``."""
    outdir = Path(outdir)
    if outdir.exists() and not outdir.is_dir():
        raise OutputError(f"{outdir} is a file, not a directory")
    outdir.mkdir(parents=True, exist_ok=True)
    ours = owned_files(outdir)
    for name in files:
        target = outdir / name
        if target.is_symlink():
            raise OutputError(f"{target} is a symlink: mpcgen writes no file through one")
        if target.exists() and name not in ours:
            raise OutputError(f"{target} exists and mpcgen did not write it (it is not in "
                              f"{outdir / MANIFEST}): choose another --out, or move it")
    order = [MANIFEST] + sorted(n for n in files if n != MANIFEST)
    for name in order:
        tmp = outdir / f".{name}.{os.getpid()}.tmp"
        tmp.write_text(files[name])
        os.replace(tmp, outdir / name)
    for name in sorted(ours - set(files)):  # a previous build's files this one does not write
        stale = outdir / name
        if stale.is_file() and not stale.is_symlink():
            stale.unlink()
