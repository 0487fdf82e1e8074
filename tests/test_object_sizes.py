"""One grouping of an object's sections for the benchmarks and the targets
(:func:`mpcgen.build.section_sizes`), checked against binutils' Berkeley ``size``."""

from __future__ import annotations

import shutil
import subprocess

import pytest

from mpcgen.bench.sizes import section_sizes as bench_sizes
from mpcgen.build import section_sizes

pytestmark = pytest.mark.skipif(not (shutil.which("gcc") and shutil.which("size")), reason="needs gcc and size")

# A constant table of pointers (.data.rel.ro in a position-independent build), constant
# numbers (.rodata), initialised and zeroed variables (.data, .bss) and code (.text).
SOURCE = r"""
static const char *const names[] = {"alpha", "beta", "gamma", "delta"};
const char *const *name_table = names;
const double gains[64] = {1.0, 2.0, 3.0};
double state[8] = {1.0};
double scratch[128];
double first_gain(int i) { return gains[i] + state[0] + scratch[i] + (double)names[i % 4][0]; }
"""


@pytest.fixture(scope="module")
def pic_object(tmp_path_factory):
    d = tmp_path_factory.mktemp("sizes")
    (d / "t.c").write_text(SOURCE)
    subprocess.run(["gcc", "-O1", "-fPIC", "-fno-common", "-fno-asynchronous-unwind-tables", "-c", str(d / "t.c"),
                    "-o", str(d / "t.o")], check=True)
    return d / "t.o"


def _berkeley(obj) -> dict[str, int]:
    """text, data, bss of ``size -B`` (text there includes the read-only data; the object has
    no .eh_frame, which it would count as text too)."""
    out = subprocess.run(["size", "-B", "-d", str(obj)], capture_output=True, text=True, check=True).stdout
    text, data, bss = (int(v) for v in out.splitlines()[1].split()[:3])
    return {"text": text, "data": data, "bss": bss}


def test_a_pointer_table_is_data_as_berkeley_size_counts_it(pic_object):
    """Given a -fPIC object with a constant pointer table, when its sections are grouped,
    then text + rodata, data and bss are Berkeley size's text, data and bss: .data.rel.ro
    (written by the loader) is data, not read-only data."""
    sysv = subprocess.run(["size", "-A", "-d", str(pic_object)], capture_output=True, text=True).stdout
    assert ".data.rel.ro" in sysv  # the case in question is present
    s, b = section_sizes(pic_object), _berkeley(pic_object)
    assert s.text + s.rodata == b["text"]
    assert (s.data, s.bss) == (b["data"], b["bss"])
    assert s.rodata >= 64 * 8 and s.bss >= 128 * 8 and s.data >= 8 * 8 + 4 * 8


def test_the_benchmark_reads_the_same_grouping(pic_object):
    s = section_sizes(pic_object)
    assert bench_sizes(pic_object) == {"text": s.text, "rodata": s.rodata, "data": s.data, "bss": s.bss}
