"""gridjax as a gymnax-style backend: spaces, observation modes, a vmapped scan rollout."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gridjax import maps, spaces
from gridjax.env import EnvParams, GridWorld

MAP = maps.parse("""
    S . . # .
    . # . . .
    . # G . #
    . . . . .
""")


def test_discrete_space_samples_and_contains():
    space = spaces.Discrete(4)
    draws = jax.jit(jax.vmap(space.sample))(jax.random.split(jax.random.key(0), 4000))
    assert draws.dtype == jnp.int32 and draws.shape == (4000,)
    assert sorted(np.unique(np.asarray(draws))) == [0, 1, 2, 3]
    assert jax.vmap(space.contains)(draws).all()
    assert [bool(space.contains(x)) for x in (0, 3, 4, -1, 1.5)] == [True, True, False,
                                                                      False, False]
    assert not space.contains(jnp.zeros(2, jnp.int32))
    with pytest.raises(ValueError, match=r"n: 0 is not an integer >= 1"):
        spaces.Discrete(0)


def test_box_space_samples_within_its_bounds():
    ints = spaces.Box(0, [3, 4], (2,), jnp.int32)
    draws = np.asarray(jax.vmap(ints.sample)(jax.random.split(jax.random.key(1), 2000)))
    assert draws.dtype == np.int32
    assert draws[:, 0].min() == 0 and draws[:, 0].max() == 3 and draws[:, 1].max() == 4
    floats = spaces.Box(0, 1, (3, 3), jnp.float32)
    x = jax.jit(floats.sample)(jax.random.key(2))
    assert x.shape == (3, 3) and x.dtype == jnp.float32 and bool(floats.contains(x))
    assert not floats.contains(x + 1) and not floats.contains(jnp.zeros((2, 2)))
    assert bool(jax.jit(ints.contains)(jnp.array([3, 4]))) and not ints.contains(jnp.array([4, 0]))
    with pytest.raises(ValueError, match="low, high"):
        spaces.Box(1, 0, (2,))


ENVS = {mode: GridWorld(4, 5, dynamic=False, observation=mode) for mode in
        ("position", "patch", "onehot")}
OBSERVE = {mode: jax.jit(env.observe) for mode, env in ENVS.items()}


def test_observation_modes_on_a_given_map():
    key, params = jax.random.key(0), EnvParams(max_steps=30)
    obs, state = jax.jit(ENVS["position"].reset)(key, params, MAP)
    assert obs.dtype == jnp.int32 and tuple(np.asarray(obs)) == (0, 0)  # the one start cell
    east = state.replace(position=jnp.array([0, 1]))
    patch = OBSERVE["patch"](state)
    # Rows -1..1, columns -1..1 around (0, 0): the border and the obstacle at (1, 1).
    np.testing.assert_array_equal(patch, [[1, 1, 1], [1, 0, 0], [1, 0, 1]])
    np.testing.assert_array_equal(OBSERVE["patch"](east), [[1, 1, 1], [0, 0, 0], [0, 1, 0]])
    assert patch.dtype == jnp.float32
    onehot = OBSERVE["onehot"](state)
    assert onehot.shape == (4, 5, 3) and onehot.dtype == jnp.float32
    np.testing.assert_array_equal(onehot[..., 0], MAP == maps.OBSTACLE)
    assert np.argwhere(np.asarray(onehot[..., 1])).tolist() == [[2, 2]]
    assert np.argwhere(np.asarray(onehot[..., 2])).tolist() == [[0, 0]]
    # A step East in the one-hot gridworld: the observation follows the agent, and the
    # final observation is the same one since the episode goes on.
    obs, _, reward, *_, info = jax.jit(ENVS["onehot"].step)(key, state, 1, params)
    assert np.argwhere(np.asarray(obs[..., 2])).tolist() == [[0, 1]] and float(reward) == -1
    np.testing.assert_array_equal(info["final_observation"], obs)
    # Vmapped over cells: the patch at the bottom-right corner (3, 4) sees the obstacle at
    # (2, 4) above it and the border below and to the right.
    cells = jnp.array([[0, 0], [3, 4]])
    patches = jax.vmap(ENVS["patch"].observe)(jax.vmap(lambda p: state.replace(position=p))(
        cells))
    np.testing.assert_array_equal(patches[0], patch)
    np.testing.assert_array_equal(patches[1], [[0, 1, 1], [0, 0, 1], [1, 1, 1]])
    for mode, env in ENVS.items():
        assert bool(env.observation_space(params).contains(OBSERVE[mode](state)))
        assert not env.observation_space(params).contains(OBSERVE[mode](state) + 5)
        assert env.num_actions == 4 and env.action_space(params).n == 4


def test_bad_observation_modes_are_named():
    with pytest.raises(ValueError, match=r"observation: 'pixels' is not one of \('position', "
                                         r"'patch', 'onehot'\)"):
        GridWorld(8, 8, observation="pixels")
    with pytest.raises(ValueError, match="patch_size: 4 is not an odd integer >= 1"):
        GridWorld(8, 8, observation="patch", patch_size=4)


def test_a_gymnax_style_rollout_of_a_thousand_environments_jitted_and_vmapped():
    """The loop a gymnax user writes: vmapped reset, then a scan of vmapped steps with
    actions sampled from the action space; params default when left out."""
    env = GridWorld(8, 8, dynamic=False, observation="onehot")
    env_params = env.default_params.replace(max_steps=10)
    n_envs, n_steps = 1000, 40

    @jax.jit
    @chex.assert_max_traces(n=1)
    def rollout(key, env_params):
        k_reset, k_run = jax.random.split(key)
        obs, state = jax.vmap(env.reset, in_axes=(0, None))(
            jax.random.split(k_reset, n_envs), env_params)

        def body(carry, key):
            obs, state = carry
            k_act, k_step = jax.random.split(key)
            action = jax.vmap(env.action_space(env_params).sample)(
                jax.random.split(k_act, n_envs))
            next_obs, state, reward, terminated, truncated, info = jax.vmap(
                env.step, in_axes=(0, 0, 0, None))(jax.random.split(k_step, n_envs), state,
                                                   action, env_params)
            return (next_obs, state), (obs, next_obs, info["final_observation"], reward,
                                       terminated, truncated, state.position)

        return jax.lax.scan(body, (obs, state), jax.random.split(k_run, n_steps))

    (_, state), (obs, next_obs, final, reward, terminated, truncated, position) = rollout(
        jax.random.key(0), env_params)
    assert obs.shape == (n_steps, n_envs, 8, 8, 3) and reward.shape == (n_steps, n_envs)
    space = env.observation_space(env_params)
    assert jax.vmap(jax.vmap(space.contains))(next_obs).all()
    agent = np.asarray(next_obs[..., 2])
    assert (agent.sum(axis=(2, 3)) == 1).all()
    rows, cols = np.asarray(position[..., 0]), np.asarray(position[..., 1])
    steps, lanes = np.indices(rows.shape)
    assert (agent[steps, lanes, rows, cols] == 1).all()  # the observation shows the state
    assert (np.asarray(next_obs[..., 0]) * agent).sum() == 0  # never on an obstacle
    # Terminated exactly when the step reached the goal, with the goal reward.
    on_goal = (np.asarray(final[..., 1]) * np.asarray(final[..., 2])).sum(axis=(2, 3)) == 1
    np.testing.assert_array_equal(on_goal, terminated)
    np.testing.assert_array_equal(np.asarray(reward) == 1000.0, terminated)
    # max_steps 10: every lane ends at least 3 episodes in 40 steps, and auto-resets.
    ended = np.asarray(terminated | truncated)
    assert (ended.sum(axis=0) >= 3).all() and (np.asarray(state.episode) >= 4).all()
    done = ended[:-1]
    assert (np.asarray(obs[1:])[done] == np.asarray(next_obs[:-1])[done]).all()
    rollout(jax.random.key(1), env_params.replace(step_penalty=-2.0))  # no second trace
