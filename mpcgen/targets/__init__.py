"""Cross builds of the generated C: an aarch64 run under emulation, a Cortex-M4 size report.

aarch64 (Jetson-class flight computer)
    The generated C of a config and the golden-vector driver (``driver.c``, the one C driver
    of the agreement checks, which tests/test_sanitizers.py builds too) are cross-compiled with
    Debian's ``aarch64-linux-gnu-gcc`` (``-static -O2``) and run under ``qemu-aarch64``. The
    driver reads golden instances made by the Python reference (:func:`golden_vectors`) from a
    text file, calls ``NAME_explicit`` and ``NAME_qp`` (a warm-started sequence, as in flight)
    and prints every output; :func:`agreement` compares them with the reference.

Cortex-M4 (microcontroller with a single-precision FPU)
    Compile-only with ``arm-none-eabi-gcc -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16
    -mfloat-abi=hard -Os -fstack-usage`` of the float build. :func:`cortex_m4_report` gives
    per controller the text, read-only data, data and bss of its object, the size of its
    workspace (caller-owned RAM), and the worst stack use of each entry point: the frames of
    the ``.su`` files summed along the deepest call chain of the call graph that the compiler
    emits with ``-fcallgraph-info=su`` (the solver has no recursion; a cycle is an error).
    Calls into the C library (``sqrtf``, and ``memset``/``memcpy`` that GCC emits for struct
    and array copies) have no ``.su`` entry: they are listed, not counted.

Every ``*.c`` of the generated directory is compiled (the file set is whatever
:func:`mpcgen.codegen.generate` wrote); headers are included by controller name.
``mpcgen build CONFIG --report`` prints the Cortex-M4 table and writes it as markdown under
the build directory (never into ``generated/``, which must regenerate byte for byte).

Modules: :mod:`.toolchain` (tools, flags, running them), :mod:`.golden` (the vectors, the driver,
the agreement), :mod:`.aarch64`, :mod:`.cortex_m4`, :mod:`.cli`.
"""

from mpcgen.targets.aarch64 import CrossRun, aarch64_run, host_outputs, platform_difference
from mpcgen.targets.cli import README_BEGIN, README_END, main, report_command, update_readme
from mpcgen.targets.cortex_m4 import (
    ControllerSize,
    CortexM4Report,
    ObjectSizes,
    cortex_m4_build,
    cortex_m4_report,
    format_table,
    parse_callgraph,
    parse_su,
    section_sizes,
    worst_stack,
)
from mpcgen.targets.golden import (
    DRIVER,
    Agreement,
    Golden,
    Outputs,
    agreement,
    build_driver,
    driver_header,
    golden_vectors,
    parse_outputs,
    rel_err,
    run_driver,
    write_inputs,
)
from mpcgen.targets.toolchain import (
    AARCH64_CFLAGS,
    AARCH64_TOOLS,
    CORTEX_M4_CFLAGS,
    CORTEX_M4_TOOLS,
    DEBIAN_PACKAGES,
    ENTRY_POINTS,
    WARNINGS,
    TargetError,
    c_sources,
    generate_quiet,
    missing_tools,
    one_line,
    require_tools,
)

__all__ = [
    "AARCH64_CFLAGS", "AARCH64_TOOLS", "CORTEX_M4_CFLAGS", "CORTEX_M4_TOOLS", "DEBIAN_PACKAGES",
    "DRIVER", "ENTRY_POINTS", "README_BEGIN", "README_END", "WARNINGS", "Agreement",
    "ControllerSize", "CortexM4Report", "CrossRun", "Golden", "ObjectSizes", "Outputs",
    "TargetError", "aarch64_run", "agreement", "build_driver", "c_sources", "cortex_m4_build",
    "cortex_m4_report", "driver_header", "format_table", "generate_quiet", "golden_vectors",
    "host_outputs", "main", "missing_tools", "one_line", "parse_callgraph", "parse_outputs", "parse_su",
    "platform_difference", "rel_err", "report_command", "require_tools", "run_driver", "section_sizes",
    "update_readme", "worst_stack", "write_inputs",
]
