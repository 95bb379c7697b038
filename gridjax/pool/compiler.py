"""How XLA's CPU compiler builds a pool: the options of each compiled piece, and the
``XLA_FLAGS`` entry that lets a pool's loop run as one kernel. They suit the CPU backend
alone: on another (a GPU) a pool's pieces are compiled with XLA's defaults
(:func:`on_backend`, :class:`BackendJit`) and run on lanes by the thousand
(:func:`default_lanes`)."""

from __future__ import annotations

import os

import jax

__all__ = ["ACCELERATOR_LANES", "BackendJit", "COMPILER_OPTIONS", "default_lanes",
           "on_backend", "ONCE_OPTIONS", "SMALL_LOOPS_FLAG", "with_small_loops"]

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



ACCELERATOR_LANES = 8192
"""Lanes a pool runs on by default on a backend other than the CPU's, where a step costs
about as much for thousands of lanes as for one."""


def on_backend(options: dict) -> dict:
    """``options`` where JAX runs on XLA's CPU backend; none (XLA's defaults) elsewhere."""
    return options if jax.default_backend() == "cpu" else {}


def default_lanes(cpu_lanes: int) -> int:
    """A pool's lanes unless told: ``cpu_lanes`` on the CPU, :data:`ACCELERATOR_LANES`
    elsewhere."""
    return cpu_lanes if jax.default_backend() == "cpu" else ACCELERATOR_LANES


class BackendJit:
    """``jax.jit(f, **kwargs)`` compiled with :func:`on_backend` of ``options``, made when
    first used: JAX's backend is known then, where finding it at import would start it
    before a sweep worker sets ``XLA_FLAGS``. Calls and attributes (``lower``, ``trace``)
    are the jitted function's."""

    def __init__(self, f, options: dict, **kwargs):
        self._made, self._making = None, (f, options, kwargs)

    def _jitted(self):
        if self._made is None:
            f, options, kwargs = self._making
            self._made = jax.jit(f, compiler_options=on_backend(options), **kwargs)
        return self._made

    def __call__(self, *args, **kwargs):
        return self._jitted()(*args, **kwargs)

    def __getattr__(self, name):
        if name in ("_made", "_making"):  # not set yet (as when copied or unpickled)
            raise AttributeError(name)
        return getattr(self._jitted(), name)

    def __getstate__(self):  # pickled unmade: a jitted function does not pickle
        return {"_made": None, "_making": self._making}
