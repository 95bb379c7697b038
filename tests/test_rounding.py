"""The listing's rounding: each product rounded before it is added (A.2.10), where XLA would
fuse a multiply-add and round once. These programs are compiled at LLVM level 1 (the
suite's own level, 0, never contracts, so it would hide what is tested here)."""

from fractions import Fraction

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import reference
import reference_agents
from gridjax import agents
from gridjax.agents import traces
from gridjax.env import EnvParams
from gridjax.pool import run_trial

CONTRACTING = {"xla_backend_optimization_level": 1}


def fused(a: float, b: float, c: float) -> float:
    """``a·b + c`` rounded once, as a fused multiply-add computes it."""
    return float(Fraction(a) * Fraction(b) + Fraction(c))


def a_tie_that_fusing_breaks():
    """(scale, weight, value): ``value + scale·weight`` rounded twice (NumPy, the listing)
    is below the same rounded once."""
    rng = np.random.default_rng(0)
    while True:
        scale, weight, value = rng.uniform(1, 10), rng.uniform(0.2, 1), rng.uniform(10, 100)
        if fused(scale, weight, value) > value + scale * weight:
            return scale, weight, value


def greedy_after_update(rounded: bool):
    """Q(λ)'s update ``Q += (α·δ)·e`` on a dense trace whose weight of Q[1, 1] is ``weight``,
    then the greedy action of state 1, whose Q[1, 0] holds the twice-rounded result: a tie,
    which goes to action 0, unless the update rounded once."""
    scale, weight, value = a_tie_that_fusing_breaks()
    q = jnp.zeros(8).at[4].set(value + scale * weight).at[5].set(value)
    trace = traces.DenseTrace(jnp.zeros(8).at[5].set(weight))

    def greedy(q, trace, scale):
        q, _ = traces.update(q, trace, 0, scale, rounded=rounded)
        return jnp.argmax(q[4:8])

    return int(jax.jit(greedy, compiler_options=CONTRACTING)(q, trace, scale))


def test_a_fused_multiply_add_breaks_the_tie_and_the_rounded_product_keeps_it():
    with jax.enable_x64(True):
        if greedy_after_update(rounded=False) == 0:
            pytest.skip("this backend does not fuse multiply-adds: nothing to stop")
        assert greedy_after_update(rounded=True) == 0


def test_rounding_is_an_option_the_thesis_variant_takes_in_float64():
    learner = lambda **kw: agents.make("qlambda", **kw).learner(4, 4).table
    assert learner().rounding == "listing_in_float64"
    assert learner(rounding="fused").rounding == "fused"
    assert agents.make("qlambda", "described").learner(4, 4).table.rounding == "fused"
    with pytest.raises(ValueError, match="rounding: 'twice' is not one of"):
        agents.make("qlambda", rounding="twice")


LONG_FIRST_EPISODE_SEED = 34
"""A 32×32 map of the listing's generator whose first episode is capped (5000 steps): FQ's
5th episode there takes 3,194 steps with fused multiply-adds, 3,268 in the listing."""


@pytest.mark.parametrize("rounding, same", [("auto", True), ("fused", False)])
def test_forgetting_q_follows_the_listing_after_a_capped_episode_only_when_rounding_twice(
        rounding, same):
    grid = reference.random_map(32, 32, 0.2, np.random.default_rng(
        LONG_FIRST_EPISODE_SEED).random).astype(np.int8)
    params = dict(alpha=0.7, lam=0.5, gamma=0.9, mu=0.95)
    rewards = (5.0, 1.0, -1000.0)
    with jax.enable_x64(True):
        listing = reference_agents.run_trial("FQ", grid, rewards, (0.7, 0.5, 0.9, 0.0, 0.95),
                                             5, 5000, np.random.default_rng(0).random)
        agent = agents.make("forgetting", epsilon=0.0, trace="dense", rounding=rounding,
                            **params)
        trial = jax.jit(run_trial, static_argnums=4, compiler_options=CONTRACTING)
        ours = trial(jax.random.key(0), grid, agent, EnvParams(
            obstacle_penalty=rewards[0], step_penalty=rewards[1], goal_reward=rewards[2]), 5)
    assert listing["steps"][0] == 5001
    assert np.array_equal(np.asarray(ours.steps), listing["steps"]) == same
