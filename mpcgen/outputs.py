"""Write generated files only where mpcgen owns them.

An output directory's ``manifest.json`` (written by :func:`mpcgen.codegen.generate`) lists the
files mpcgen wrote there. A later build overwrites only those; any other file of the same
name, a ``manifest.json`` that is not mpcgen's, and any symlink (which could lead out of the
directory) are refused with an :class:`OutputError`. Each file is written under a temporary
name and renamed into place, so an interrupted build leaves whole files, and the manifest
is written first, so that what an interrupted build wrote stays owned. Several configs may
be built into one directory (to link them into one binary): the manifest of the last build
lists the others' files under ``other_files``, so they stay owned and a rebuild of any of
them works; the files of the same config that a build no longer writes are removed.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

MANIFEST = "manifest.json"


class OutputError(Exception):
    """An output file mpcgen may not write: printed as one line, exit 2."""


def _manifest(outdir: Path) -> dict | None:
    """The manifest mpcgen wrote in ``outdir`` (None if there is none)."""
    path = outdir / MANIFEST
    if path.is_symlink():
        raise OutputError(f"{path} is a symlink: mpcgen writes no file through one")
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        files = data["files"]
        if not (isinstance(data, dict) and "mpcgen" in data and isinstance(files, dict)
                and isinstance(data.get("other_files", {}), dict)):
            raise ValueError("not mpcgen's")
    except (OSError, ValueError, KeyError, TypeError, UnicodeDecodeError):
        raise OutputError(f"{path} exists and is not a manifest mpcgen wrote: choose another "
                          "--out, or move it") from None
    return data


def owned_files(outdir: Path) -> set[str]:
    """Names of the files the manifest of ``outdir`` says mpcgen wrote (empty if none): its
    config's and those of the other configs built into the same directory."""
    data = _manifest(outdir)
    if data is None:
        return set()
    return set(data["files"]) | set(data.get("other_files", {})) | {MANIFEST}


def _others(outdir: Path, old: dict | None, new: dict, names) -> dict[str, str]:
    """The files of other configs built into ``outdir`` that stay there (name -> config)."""
    if old is None:
        return {}
    others = dict(old.get("other_files", {}))
    if old.get("config") != new.get("config"):
        others.update({n: old.get("config") for n in old["files"]})
    return {n: c for n, c in sorted(others.items())
            if n not in names and n != MANIFEST and c != new.get("config") and (outdir / n).is_file()}


def write_files(outdir: Path, files: dict[str, str]) -> None:
    """Write ``files`` (name -> text, ``manifest.json`` among them) into ``outdir``."""
    outdir = Path(outdir)
    if outdir.exists() and not outdir.is_dir():
        raise OutputError(f"{outdir} is a file, not a directory")
    outdir.mkdir(parents=True, exist_ok=True)
    ours = owned_files(outdir)
    new = json.loads(files[MANIFEST])
    others = _others(outdir, _manifest(outdir), new, files)
    if others:  # another config's build here: its files stay, owned, listed in this manifest
        new["other_files"] = others
        files = dict(files, **{MANIFEST: json.dumps(new, indent=2, sort_keys=True) + "\n"})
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
    for name in sorted(ours - set(files) - set(others)):  # this config's files it no longer writes
        stale = outdir / name
        if stale.is_file() and not stale.is_symlink():
            stale.unlink()
