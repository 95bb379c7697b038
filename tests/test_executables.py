"""Compiled pieces shared between processes: one process claims a piece, the others wait
for it and load it, or compile it themselves if the claimer gave up."""

import os
import subprocess
import sys
import threading
import time

import jax
import jax.numpy as jnp
import numpy as np

from gridjax.pool import executables

DOUBLE = jax.jit(lambda x: 2 * x)


def test_a_piece_is_claimed_once_and_loaded_once_saved(tmp_path):
    shared = executables.SharedExecutables(tmp_path / "program")
    piece = ("segment", 1)
    assert shared.claim(piece) and not shared.claim(piece)
    assert not shared.has(piece)
    compiled = DOUBLE.lower(jnp.zeros(3)).compile()
    saving = threading.Timer(0.2, shared.save, (piece, compiled, 1.5))
    started = time.monotonic()
    saving.start()
    loaded, seconds = shared.load(piece)  # waits for the claimer
    assert time.monotonic() - started >= 0.2 and shared.has(piece) and seconds == 1.5
    np.testing.assert_array_equal(loaded(jnp.arange(3.0)), [0.0, 2.0, 4.0])
    assert list(tmp_path.glob("program/*.partial")) == []


def test_a_piece_whose_claimer_gave_up_or_never_came_is_not_waited_for(tmp_path):
    shared = executables.SharedExecutables(tmp_path)
    assert shared.claim(("begin", 0))
    shared.give_up(("begin", 0))
    started = time.monotonic()
    assert shared.load(("begin", 0)) is None
    assert shared.claim(("result", 0))
    assert shared.load(("result", 0), wait_s=0.05) is None
    assert time.monotonic() - started < 5


def test_a_piece_whose_claimer_ended_is_not_waited_for(tmp_path):
    """A process killed while compiling a piece it claimed (a Ray task, run again) leaves
    a claim naming it: the others compile the piece rather than wait."""
    ended = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                           capture_output=True, text=True, check=True)
    shared = executables.SharedExecutables(tmp_path)
    assert shared.claim(("segment", 0))
    assert (tmp_path / "segment-0.claim").read_text() == str(os.getpid())
    (tmp_path / "segment-0.claim").write_text(ended.stdout.strip())
    started = time.monotonic()
    assert shared.load(("segment", 0), wait_s=60) is None
    assert time.monotonic() - started < 5


def test_an_executable_from_the_persistent_cache_is_not_shared():
    """Serialized again, an executable JAX's persistent cache gave loads in another process
    without its kernels: one compiled anew may be shared, one the cache gave may not."""
    least = jax.config.jax_persistent_cache_min_compile_time_secs
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
    try:
        triple = lambda: jax.jit(lambda x: 3 * x + jnp.float32(0.25)).lower(jnp.zeros(5))
        compiled, sharable = executables.compile_to_share(triple())
        assert sharable  # compiled, and written to the session's cache
        again, sharable = executables.compile_to_share(triple())  # another jit: the cache's
        assert not sharable
        for _ in range(2):  # with the cache off, and none written for the next one to find
            assert executables.compile_to_share(triple(), fresh=True)[1]
    finally:
        jax.config.update("jax_persistent_cache_min_compile_time_secs", least)
    np.testing.assert_array_equal(again(jnp.ones(5)), compiled(jnp.ones(5)))


def test_executables_are_kept_under_the_persistent_cache_for_what_made_them(tmp_path,
                                                                           monkeypatch):
    """Kept only where JAX's persistent cache is on, in a folder named by what an executable
    is valid for: other ``XLA_FLAGS``, another folder."""
    cache = jax.config.jax_compilation_cache_dir
    try:
        jax.config.update("jax_compilation_cache_dir", None)
        assert executables.kept_directory() is None
        jax.config.update("jax_compilation_cache_dir", str(tmp_path))
        kept = executables.kept_directory()
        assert kept.parent == tmp_path / executables.KEPT_FOLDER
        executables._validity.cache_clear()
        monkeypatch.setenv("XLA_FLAGS", os.environ.get("XLA_FLAGS", "") + " --xla_dump_to=x")
        other = executables.kept_directory()
        assert other.parent == kept.parent and other != kept
        monkeypatch.undo()
        executables._validity.cache_clear()
        assert executables.kept_directory() == kept
        partitionable = jax.config.jax_threefry_partitionable
        try:  # a JAX setting that changes the random bits a program draws
            jax.config.update("jax_threefry_partitionable", not partitionable)
            executables._validity.cache_clear()
            assert executables.kept_directory() not in (kept, other)
        finally:
            jax.config.update("jax_threefry_partitionable", partitionable)
    finally:
        jax.config.update("jax_compilation_cache_dir", cache)
        monkeypatch.undo()
        executables._validity.cache_clear()


def test_a_kept_executable_loads_in_a_later_run_and_a_damaged_one_is_dropped(tmp_path):
    piece = ("segment", 0)
    first = executables.SharedExecutables(tmp_path / "run 1", kept=tmp_path / "kept")
    assert first.kept_piece(piece) is None
    first.save(piece, DOUBLE.lower(jnp.zeros(3)).compile(), 2.5)
    later = executables.SharedExecutables(tmp_path / "run 2", kept=tmp_path / "kept")
    assert later.has(piece)
    assert later.claim(piece)  # and then loads it: the run's others need not wait for it
    loaded, seconds = later.kept_piece(piece)
    assert seconds == 2.5 and later.load(piece, wait_s=0) is not None
    np.testing.assert_array_equal(loaded(jnp.arange(3.0)), [0.0, 2.0, 4.0])
    (tmp_path / "kept" / "segment-0.exe").write_bytes(b"not an executable")
    assert later.kept_piece(piece) is None and not (tmp_path / "kept" / "segment-0.exe").exists()
    assert list(tmp_path.glob("*/*.partial")) == []
