"""Test session set-up.

- XLA's quickest compiles: at these tests' sizes a program spends its time compiling, not
  running (this must be set before JAX starts its backend).
- One XLA compilation cache for the session, so a program compiled under one test's jit
  wrapper is not compiled again under another's.
"""

import os
import tempfile

os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "")
                           + " --xla_backend_optimization_level=0").strip()

import jax  # noqa: E402

jax.config.update("jax_compilation_cache_dir", tempfile.mkdtemp(prefix="gridjax-xla-"))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
