"""The hash PRNG of the lanes' per-step keys: uniform, independent across fold-ins and
splits, deterministic, and usable by every jax.random function the agents call."""

import jax
import jax.numpy as jnp
import numpy as np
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
