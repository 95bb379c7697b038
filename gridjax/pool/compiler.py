"""How XLA's CPU compiler builds a pool: the options of each compiled piece, and the
``XLA_FLAGS`` entry that lets a pool's loop run as one kernel."""

from __future__ import annotations

import os

__all__ = ["COMPILER_OPTIONS", "ONCE_OPTIONS", "SMALL_LOOPS_FLAG", "with_small_loops"]

COMPILER_OPTIONS = {"xla_cpu_use_fusion_emitters": False,
                    "xla_cpu_experimental_ynn_fusion_type": ""} | (
    {} if "xla_backend_optimization_level" in os.environ.get("XLA_FLAGS", "")
    else {"xla_backend_optimization_level": 1})
"""XLA options a pool's loops are compiled with: XLA's older loop emitters, which run
a pool's many small per-lane fusions faster and compile faster; no YNNPACK fusions, which
XLA otherwise makes of a wide batch's trace reads and which keep its loop from being
emitted as one kernel (:data:`SMALL_LOOPS_FLAG`); LLVM's optimisation level 1 (unless
``XLA_FLAGS`` sets one), which compiles faster and runs no slower. RESULTS.md item 45."""

ONCE_OPTIONS = COMPILER_OPTIONS | (
    {"xla_backend_optimization_level": 0} if "xla_backend_optimization_level" in
    COMPILER_OPTIONS else {})
"""XLA options for the pieces of a pool that run once or once in many segments (its
start, its hand-out and its result): LLVM's optimisation level 0, whose quicker compile
outweighs the slower run of a piece that runs so rarely. RESULTS.md item 46."""

SMALL_LOOPS_FLAG = ("--xla_backend_extra_options="
                    "xla_cpu_small_while_loop_byte_threshold=1000000000000")
"""The ``XLA_FLAGS`` entry that lets XLA's CPU compiler emit a loop as one kernel (its small
while-loop hoisting, by default only for loops that move under 1 kB), where XLA otherwise
runs each operation of each iteration as a separate task: a narrow batch then steps in a
fraction of the time, which is what a trial stuck for all its episodes waits on. XLA reads
``XLA_FLAGS`` once, when JAX starts its backend; sweep workers set it (see
:func:`with_small_loops`). A loop holding a host callback or a library fusion (XLA's
YNNPACK fusions, off in :data:`COMPILER_OPTIONS`) stays as it is. RESULTS.md item 47."""


def with_small_loops(xla_flags: str) -> str:
    """``xla_flags`` with :data:`SMALL_LOOPS_FLAG`, unless it sets backend options itself."""
    if "xla_backend_extra_options" in xla_flags:
        return xla_flags
    return f"{xla_flags} {SMALL_LOOPS_FLAG}".strip()

