"""What suits XLA's CPU backend alone (gridjax.pool.compiler, workers.default_workers)
applies only there: on another backend a pool's pieces take XLA's defaults, a pool runs on
thousands of lanes and a sweep in one worker."""

import copy
import os
import pickle

import jax
import jax.numpy as jnp
import pytest

from gridjax import workers
from gridjax.pool import compiler


def test_on_the_cpu_the_cpu_settings_apply():
    assert jax.default_backend() == "cpu"
    assert compiler.on_backend(compiler.COMPILER_OPTIONS) == compiler.COMPILER_OPTIONS
    assert compiler.default_lanes(128) == 128
    assert workers.default_workers() == len(os.sched_getaffinity(0))


@pytest.fixture
def on_a_gpu(monkeypatch):
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")


def test_on_another_backend_xla_defaults_thousands_of_lanes_and_one_worker(on_a_gpu):
    assert compiler.on_backend(compiler.COMPILER_OPTIONS) == {}
    assert compiler.default_lanes(128) == compiler.ACCELERATOR_LANES >= 1000
    assert workers.default_workers() == 1


def test_a_piece_is_jitted_when_first_used_with_its_backends_options(monkeypatch):
    made, jit = [], jax.jit
    monkeypatch.setattr(jax, "jit", lambda f, **kwargs: made.append(kwargs) or jit(f, **kwargs))
    piece = compiler.BackendJit(lambda x, n: x * n, compiler.ONCE_OPTIONS,
                                static_argnames=("n",))
    assert made == []  # nothing at import: the backend is not started
    assert int(piece(jnp.int32(3), n=2)) == 6
    assert int(piece.lower(jnp.int32(4), n=2).compile()(jnp.int32(4))) == 8
    assert made == [dict(compiler_options=compiler.ONCE_OPTIONS, static_argnames=("n",))]
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    elsewhere = compiler.BackendJit(lambda x: x, compiler.COMPILER_OPTIONS)
    elsewhere.trace(jnp.int32(1))
    assert made[-1] == dict(compiler_options={})


def test_a_piece_copies_and_pickles_before_and_after_it_is_made():
    piece = compiler.BackendJit(abs, compiler.COMPILER_OPTIONS)
    for copied in (copy.copy(piece), pickle.loads(pickle.dumps(piece))):
        assert int(copied(jnp.int32(-2))) == 2
    assert int(piece(jnp.int32(-1))) == 1
    assert int(pickle.loads(pickle.dumps(piece))(jnp.int32(-3))) == 3
    assert piece._cache_size() == 1  # the jitted function's own attributes, private too
