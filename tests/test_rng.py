"""The hash PRNG of the lanes' per-step keys: uniform, independent across fold-ins and
splits, deterministic, and usable by every jax.random function the agents call; and
threefry lowered unrolled on the CPU when asked, to the same numbers as JAX's own lowering."""

import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from gridjax import rng

KEY = rng.hash_key(jax.random.key(0))


def test_uniforms_are_uniform_and_steps_uncorrelated():
    draws = np.asarray(jax.random.uniform(KEY, (50_000,)))
    assert stats.kstest(draws, "uniform").pvalue > 1e-3
    per_step = np.asarray(jax.vmap(lambda t: jax.random.uniform(
        jax.random.fold_in(KEY, 2 * t), (2,)))(jnp.arange(20_000)))
    assert stats.kstest(per_step.ravel(), "uniform").pvalue > 1e-3
    for lag_a, lag_b in ((per_step[:-1, 0], per_step[1:, 0]), (per_step[:, 0], per_step[:, 1])):
        assert abs(np.corrcoef(lag_a, lag_b)[0, 1]) < 4 / np.sqrt(len(lag_a))


def test_split_keys_give_independent_streams():
    keys = jax.random.split(KEY, 4000)
    first = np.asarray(jax.vmap(lambda k: jax.random.uniform(k))(keys))
    assert stats.kstest(first, "uniform").pvalue > 1e-3
    assert len(np.unique(jax.random.key_data(keys), axis=0)) == 4000
    actions = np.asarray(jax.vmap(lambda k: jax.random.randint(k, (), 0, 4))(keys))
    assert stats.chisquare(np.bincount(actions, minlength=4)).pvalue > 1e-3


def test_the_same_key_gives_the_same_numbers_and_others_differ():
    a = jax.random.uniform(rng.hash_key(jax.random.key(5)), (8,))
    b = jax.random.uniform(rng.hash_key(jax.random.key(5)), (8,))
    c = jax.random.uniform(rng.hash_key(jax.random.key(6)), (8,))
    np.testing.assert_array_equal(a, b)
    assert not np.any(np.asarray(a) == np.asarray(c))
    with jax.enable_x64(True):
        wide = np.asarray(jax.random.uniform(rng.hash_key(jax.random.key(5)), (1000,),
                                             dtype=jnp.float64))
        assert wide.dtype == np.float64 and 0 <= wide.min() and wide.max() < 1


THREEFRY_DRAWS = """
import json, jax, gridjax
keys = jax.random.split(jax.random.key(7), 5)
draw = jax.jit(jax.vmap(lambda k: jax.random.uniform(k, (3,))))
rolled = "while" in draw.lower(keys).compile().as_text()
print(json.dumps({"rolled": rolled, "draws": draw(keys).tolist(),
                  "bits": jax.random.bits(jax.random.split(keys[0])[1], (4,)).tolist()}))
"""


@pytest.mark.parametrize("choice", ["unrolled", "rolled", None])
def test_threefry_lowered_unrolled_or_rolled_gives_the_same_numbers(choice):
    env = {name: value for name, value in os.environ.items() if name != rng.THREEFRY_VARIABLE}
    env.update({} if choice is None else {rng.THREEFRY_VARIABLE: choice})
    ran = subprocess.run([sys.executable, "-c", THREEFRY_DRAWS], env=env, capture_output=True,
                         text=True, timeout=120, check=True)
    figures = json.loads(ran.stdout.splitlines()[-1])
    assert figures["rolled"] == (choice != "unrolled")  # rolled unless asked
    keys = jax.random.split(jax.random.key(7), 5)
    here = np.asarray(jax.vmap(lambda k: jax.random.uniform(k, (3,)))(keys))
    np.testing.assert_array_equal(np.asarray(figures["draws"], np.float32), here)
    assert figures["bits"] == jax.random.bits(jax.random.split(keys[0])[1], (4,)).tolist()


def test_a_threefry_choice_other_than_rolled_or_unrolled_is_refused(monkeypatch):
    monkeypatch.setenv(rng.THREEFRY_VARIABLE, "fast")
    with pytest.raises(ValueError, match="GRIDJAX_THREEFRY: 'fast' is not one of"):
        rng.lower_threefry()


def test_threefry_lowering_can_be_rolled_back_and_unrolled_again():
    # a function lowered once keeps its lowering: each check lowers a new one
    draw = lambda: jax.jit(lambda k: jax.random.uniform(k, (3,)))
    rolled = lambda: "while" in draw().lower(jax.random.key(1)).compile().as_text()
    try:
        assert rng.lower_threefry(unrolled=False) is False and rolled()
        before = np.asarray(draw()(jax.random.key(1)))
        assert rng.lower_threefry(unrolled=True) is True and not rolled()
        np.testing.assert_array_equal(draw()(jax.random.key(1)), before)
    finally:
        rng.lower_threefry()  # as this process began: as GRIDJAX_THREEFRY says


def test_a_sweep_worker_lowers_threefry_rolled():
    code = ("import jax, gridjax.workers as workers; workers.become(None, {}, '', None); "
            "draw = jax.jit(lambda k: jax.random.uniform(k, (3,))); "
            "print('while' in draw.lower(jax.random.key(0)).compile().as_text())")
    ran = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True)
    assert ran.stdout.split()[-1] == "True"
