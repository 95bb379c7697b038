"""Test session set-up: one XLA compilation cache for the session, so a program compiled
under one test's jit wrapper is not compiled again under another's."""

import tempfile

import jax

jax.config.update("jax_compilation_cache_dir", tempfile.mkdtemp(prefix="gridjax-xla-"))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
