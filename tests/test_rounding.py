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
from gridjax.agents.tabular import QParams, TabularQ
from gridjax.env import EnvParams
from gridjax.pool import run_trial

CONTRACTING = {"xla_backend_optimization_level": 1}


def fused(a: float, b: float, c: float) -> float:
    """``a·b + c`` rounded once, as a fused multiply-add computes it."""
    return float(Fraction(a) * Fraction(b) + Fraction(c))


def a_tie_that_fusing_breaks(low=(1, 0.2, 10), high=(10, 1, 100)):
    """(a, b, c) drawn uniformly between ``low`` and ``high``: ``c + a·b`` rounded twice
    (NumPy, the listing) is below the same rounded once."""
    rng = np.random.default_rng(0)
    while True:
        a, b, c = rng.uniform(low, high)
        if fused(a, b, c) > c + a * b:
            return a, b, c


def dense(weight: float):
    """A dense trace over two states whose weight of Q[1, 1] is ``weight``."""
    return traces.DenseTrace(jnp.zeros(8).at[5].set(weight))


def sparse(weight: float, value: float):
    """A sparse trace of four slots holding Q[1, 1] (value ``value``) in its second slot
    with ``weight``; the head slot, where the update's entry goes, empty."""
    return traces.SparseTrace(jnp.array([8, 5, 8, 8], jnp.int32),
                              jnp.zeros(4).at[1].set(weight), jnp.zeros(4).at[1].set(value),
                              jnp.int32(0))


def greedy_after_update(layout: str, rounded: bool):
    """Q(λ)'s update ``Q += (α·δ)·e`` of entry Q[0, 0], with Q[1, 1] in the trace, then the
    greedy action of state 1, whose Q[1, 0] holds the twice-rounded result for Q[1, 1]: a
    tie, which goes to action 0, unless the update rounded once."""
    scale, weight, value = a_tie_that_fusing_breaks()
    q = jnp.zeros(8).at[4].set(value + scale * weight).at[5].set(value)
    trace = dense(weight) if layout == "dense" else sparse(weight, value)

    def greedy(q, trace, scale):
        q, trace = traces.update(q, trace, 0, scale, rounded=rounded)
        return jnp.argmax(traces.read(q, trace, jnp.arange(4, 8)))

    return int(jax.jit(greedy, compiler_options=CONTRACTING)(q, trace, scale))


def greedy_after_learning(rounding: str):
    """One step of the tabular learner (α 1, so Q[0, 1] becomes δ = r + γ·Q[1, 0]) from
    (0, 1) to state 1, then the greedy action of state 0, whose Q[0, 0] holds δ rounded
    twice: a tie unless δ's multiply-add rounded once."""
    gamma, best, reward = a_tie_that_fusing_breaks(low=(0.1, 10, -10), high=(0.9, 100, 10))
    learner = TabularQ(2, trace="dense", rounding=rounding)
    table = learner.init().replace(action=jnp.int32(1))
    table = table.replace(q=table.q.at[0].set(reward + gamma * best).at[4].set(best))

    def greedy(table, gamma):
        params = QParams(alpha=1.0, lam=0.5, gamma=gamma, epsilon=0.0)
        table = learner.learn(jax.random.key(0), table, params, 1, reward)
        return jnp.argmax(learner.values(table)[0])

    return int(jax.jit(greedy, compiler_options=CONTRACTING)(table, gamma))


def fuses() -> bool:
    """Whether this backend fuses a multiply-add at :data:`CONTRACTING`'s level."""
    return greedy_after_update("dense", rounded=False) != 0


@pytest.mark.parametrize("layout", ["dense", "sparse"])
def test_a_fused_multiply_add_breaks_the_tie_and_the_rounded_product_keeps_it(layout):
    with jax.enable_x64(True):
        if not fuses():
            pytest.skip("this backend does not fuse multiply-adds: nothing to stop")
        assert greedy_after_update(layout, rounded=False) == 1
        assert greedy_after_update(layout, rounded=True) == 0


def test_the_temporal_difference_rounds_its_discounted_value_before_adding_the_reward():
    with jax.enable_x64(True):
        if not fuses():
            pytest.skip("this backend does not fuse multiply-adds: nothing to stop")
        assert greedy_after_learning("fused") == 1
        assert greedy_after_learning("listing") == 0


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
        if not same and not fuses():
            pytest.skip("this backend does not fuse multiply-adds: nothing to stop")
        listing = reference_agents.run_trial("FQ", grid, rewards, (0.7, 0.5, 0.9, 0.0, 0.95),
                                             5, 5000, np.random.default_rng(0).random)
        agent = agents.make("forgetting", epsilon=0.0, trace="dense", rounding=rounding,
                            **params)
        trial = jax.jit(run_trial, static_argnums=4, compiler_options=CONTRACTING)
        ours = trial(jax.random.key(0), grid, agent, EnvParams(
            obstacle_penalty=rewards[0], step_penalty=rewards[1], goal_reward=rewards[2]), 5)
    assert listing["steps"][0] == 5001
    assert np.array_equal(np.asarray(ours.steps), listing["steps"]) == same
