"""The gridworld as a Gymnasium environment (the ``gymnasium`` extra), registered as
``gridjax/GridWorld-v0``:

    import gymnasium, gridjax.gymnasium
    env = gymnasium.make("gridjax/GridWorld-v0", height=8, width=8, density=0.2)
    envs = gymnasium.make_vec("gridjax/GridWorld-v0", num_envs=64, height=8, width=8)

:class:`GridWorldEnv` wraps :class:`gridjax.GridWorld` (its compiled functions are shared by
every environment of the same kind), :class:`GridWorldVectorEnv` a batch of them, stepped as
one vmapped call. Observations, actions and rewards are the JAX environment's, as NumPy.

A *trial* is a sequence of episodes on one map (A.3). ``reset`` starts a new trial, on a
fresh random map (or the ``grid`` given), when it gets a seed, on the first call, or with
``options={"new_map": True}``; otherwise it starts the trial's next episode on the same map
(a dynamic one redrawn every ``dynamic_period`` episodes), so that an agent can learn the map
as the thesis's agents do. Options: ``new_map`` (bool), ``density`` (in [0, 1]) and ``grid``
(a map); the last two start a new trial with that density or on that map.
"""

from __future__ import annotations

import functools

import gymnasium
import jax
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from gridjax import maps, render
from gridjax.env import EnvParams, GridWorld, may_be_dynamic

__all__ = ["ENV_ID", "GridWorldEnv", "GridWorldVectorEnv", "RENDER_MODES", "RESET_OPTIONS"]

ENV_ID = "gridjax/GridWorld-v0"
RESET_OPTIONS = ("new_map", "density", "grid")
RENDER_MODES = ("human", "rgb_array")


@functools.lru_cache(maxsize=None)
def _compiled(height: int, width: int, generator: str, dynamic: bool, observation: str,
              patch_size: int):
    """The jitted functions of one kind of gridworld, unbatched and vmapped."""
    env = GridWorld(height, width, generator=generator, dynamic=dynamic,
                    observation=observation, patch_size=patch_size)

    def new_trial(key, params, grid):
        return env.reset(key, params, grid)

    def new_random_trial(key, params):
        return env.reset(key, params)

    def next_episode(key, state, params):
        state = env.start_episode(key, state, params)
        return env.observe(state), state

    one = dict(new_trial=new_trial, new_random_trial=new_random_trial,
               next_episode=next_episode, step=env.step_env)
    batch = dict(new_trial=jax.vmap(new_trial, in_axes=(0, None, 0)),
                 new_random_trial=jax.vmap(new_random_trial, in_axes=(0, None)),
                 next_episode=jax.vmap(next_episode, in_axes=(0, 0, None)),
                 step=jax.vmap(env.step, in_axes=(0, 0, 0, None)))
    jitted = lambda functions: {name: jax.jit(f) for name, f in functions.items()}
    return env, jitted(one), jitted(batch)


@functools.lru_cache(maxsize=None)
def _frames(scale: int):
    """The jitted picture of a state (:func:`gridjax.render.map_rgb`), and of a batch."""
    frame = lambda state: render.map_rgb(state.grid, state.position, scale=scale)
    return jax.jit(frame), jax.jit(jax.vmap(frame))


def _gymnasium_space(space) -> gymnasium.spaces.Space:
    if hasattr(space, "n"):
        return gymnasium.spaces.Discrete(space.n)
    return gymnasium.spaces.Box(space.low, space.high, space.shape, np.dtype(space.dtype))


def _numpy(tree):
    return jax.tree_util.tree_map(lambda x: np.array(x), tree)


class _Trials:
    """What the single and the vector environment share: parameters, compiled functions,
    the checking of maps and of reset options, and the trial's key."""

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 8}

    def _setup(self, height, width, grid, observation, patch_size, generator, render_mode,
               render_scale, params):
        if grid is not None:
            grid = maps.parse(grid) if isinstance(grid, str) else np.asarray(grid)
            if height is None and width is None:
                height, width = grid.shape[-2:]
        height, width = height or 8, width or 8
        unknown = set(params) - set(EnvParams.__dataclass_fields__)
        if unknown:
            raise ValueError(f"{sorted(unknown)[0]}: not a parameter of the gridworld; they "
                             f"are {tuple(EnvParams.__dataclass_fields__)}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode: {render_mode!r} is not one of "
                             f"{tuple(self.metadata['render_modes'])} or None")
        if isinstance(render_scale, bool) or not isinstance(render_scale, int) or render_scale < 1:
            raise ValueError(f"render_scale: {render_scale!r} is not an integer >= 1")
        self.params = EnvParams(**params)
        self.render_mode = render_mode
        self.jax_env, self._one, self._batch = _compiled(
            height, width, generator, may_be_dynamic(self.params), observation, patch_size)
        self._frame, self._batch_frame = _frames(render_scale)
        self._grid = None if grid is None else self._check_grid(grid)
        self._key = None
        self._state = None

    def _check_grid(self, grid) -> np.ndarray:
        """A map for every trial, or for the vector environment one map per environment."""
        grid = maps.parse(grid) if isinstance(grid, str) else np.asarray(grid)
        batch = isinstance(self, VectorEnv)
        if grid.ndim != 2 and not (batch and grid.shape[:1] == (self.num_envs,)):
            expected = "[height, width]" + (f" or [{self.num_envs}, height, width]"
                                            if batch else "")
            raise ValueError(f"grid: expected a map of shape {expected}, got shape "
                             f"{grid.shape}")
        shape = (self.jax_env.height, self.jax_env.width)
        if grid.shape[-2:] != shape:
            raise ValueError(f"grid: shape {grid.shape[-2]}x{grid.shape[-1]} does not fit "
                             f"this {shape[0]}x{shape[1]} gridworld")
        maps.check_playable(grid)
        return grid.astype(np.int8)

    def _trial_options(self, options) -> bool:
        """Check ``options`` and apply them; whether they ask for a new trial."""
        options = {} if options is None else dict(options)
        unknown = set(options) - set(RESET_OPTIONS)
        if unknown:
            raise ValueError(f"options: unknown key {sorted(unknown)[0]!r}; the options are "
                             f"{RESET_OPTIONS}")
        new_map = options.get("new_map", False)
        if not isinstance(new_map, (bool, np.bool_)):
            raise ValueError(f"new_map: {new_map!r} is not a bool")
        params, grid = self.params, self._grid  # both checked before either is kept
        if "density" in options:
            params = params.replace(density=options["density"])  # checks [0, 1]
        if "grid" in options:
            grid = self._check_grid(options["grid"])
        self.params, self._grid = params, grid
        return bool(new_map) or "density" in options or "grid" in options

    def _starts_trial(self, seed, options) -> bool:
        """For ``reset``, after ``super().reset(seed=seed)``: apply ``options``, draw the
        key afresh from a seed; whether a new trial starts."""
        new_trial = self._trial_options(options) or seed is not None or self._state is None
        if self._key is None or seed is not None:
            self._key = jax.random.key(self.np_random.integers(2 ** 32))
        return new_trial

    def _next_key(self) -> jax.Array:
        self._key, key = jax.random.split(self._key)
        return key


class GridWorldEnv(_Trials, gymnasium.Env):
    """The thesis's gridworld as a ``gymnasium.Env``.

    height, width: the map's size (default 8 × 8, or the ``grid``'s); grid: a fixed map
    (text or codes) for every trial, else each trial draws one; observation, patch_size,
    generator: as for :class:`gridjax.GridWorld`; render_mode: ``"rgb_array"`` (frames of
    ``render_scale`` pixels per cell) or ``"human"`` (a matplotlib window); any other keyword
    is an :class:`gridjax.EnvParams` field (``density``, ``max_steps``, rewards,
    ``dynamic_period``). Observation and action spaces are the JAX environment's.
    ``info`` holds the ``episode`` number of the trial and the step ``time``.
    """

    def __init__(self, height: int | None = None, width: int | None = None, *, grid=None,
                 observation: str = "position", patch_size: int = 3, generator: str = "blob",
                 render_mode: str | None = None, render_scale: int = 16, **params):
        self._setup(height, width, grid, observation, patch_size, generator, render_mode,
                    render_scale, params)
        self.action_space = _gymnasium_space(self.jax_env.action_space(self.params))
        self.observation_space = _gymnasium_space(self.jax_env.observation_space(self.params))
        self._figure = None

    def _info(self) -> dict:
        return {"episode": int(self._state.episode), "time": int(self._state.time)}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        new_trial = self._starts_trial(seed, options)
        if new_trial:
            if self._grid is None:
                obs, self._state = self._one["new_random_trial"](self._next_key(), self.params)
            else:
                obs, self._state = self._one["new_trial"](self._next_key(), self.params,
                                                          jnp.asarray(self._grid))
        else:
            obs, self._state = self._one["next_episode"](self._next_key(), self._state,
                                                         self.params)
        if self.render_mode == "human":
            self.render()
        return np.array(obs), self._info()

    def step(self, action):
        if self._state is None:
            raise RuntimeError("step: call reset first")
        if not self.action_space.contains(action):
            raise ValueError(f"action: {action!r} is not one of 0 (North), 1 (East), "
                             f"2 (South), 3 (West)")
        obs, self._state, reward, terminated, truncated = self._one["step"](
            self._state, jnp.int32(action), self.params)
        if self.render_mode == "human":
            self.render()
        return (np.array(obs), float(reward), bool(terminated), bool(truncated), self._info())

    def render(self):
        """``"rgb_array"``: the map as ShowMap draws it (:func:`gridjax.render.map_rgb`),
        uint8[H·scale, W·scale, 3]; ``"human"``: the same in a matplotlib figure."""
        if self.render_mode is None or self._state is None:
            return None
        frame = np.array(self._frame(self._state))
        if self.render_mode == "rgb_array":
            return frame
        if self._figure is None:
            self._figure, ax = plt.subplots()
            ax.set_axis_off()
            self._image = ax.imshow(frame, interpolation="nearest")
        self._image.set_data(frame)
        self._figure.canvas.draw_idle()
        self._figure.canvas.flush_events()
        if plt.get_backend().lower() != "agg":
            plt.pause(1 / self.metadata["render_fps"])
        return None

    def close(self):
        if self._figure is not None:
            plt.close(self._figure)
            self._figure = None
        super().close()


class GridWorldVectorEnv(_Trials, VectorEnv):
    """``num_envs`` gridworlds stepped as one vmapped JAX call, with the arguments of
    :class:`GridWorldEnv` (``grid``: one map for all, or one per environment, [N, H, W]).

    Auto-reset happens in the same step (``metadata["autoreset_mode"]`` is
    ``AutoresetMode.SAME_STEP``): an environment whose episode ended returns the first
    observation of its next episode, and ``info["final_obs"]`` (all environments, the ones
    that ended marked by ``info["_final_obs"]``) holds the observation the step reached.
    ``render()`` returns one frame per environment (``render_mode="rgb_array"``).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 8,
                "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, num_envs: int, height: int | None = None, width: int | None = None, *,
                 grid=None, observation: str = "position", patch_size: int = 3,
                 generator: str = "blob", render_mode: str | None = None,
                 render_scale: int = 16, **params):
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs: {num_envs!r} is not an integer >= 1")
        self.num_envs = num_envs
        self._setup(height, width, grid, observation, patch_size, generator, render_mode,
                    render_scale, params)
        self.single_action_space = _gymnasium_space(self.jax_env.action_space(self.params))
        self.single_observation_space = _gymnasium_space(
            self.jax_env.observation_space(self.params))
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.observation_space = batch_space(self.single_observation_space, num_envs)

    def _info(self) -> dict:
        return {"episode": np.array(self._state.episode), "time": np.array(self._state.time)}

    def _keys(self) -> jax.Array:
        return jax.random.split(self._next_key(), self.num_envs)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        new_trial = self._starts_trial(seed, options)
        if new_trial and self._grid is None:
            obs, self._state = self._batch["new_random_trial"](self._keys(), self.params)
        elif new_trial:
            grids = np.broadcast_to(self._grid, (self.num_envs,) + self._grid.shape[-2:])
            obs, self._state = self._batch["new_trial"](self._keys(), self.params,
                                                        jnp.asarray(grids))
        else:
            obs, self._state = self._batch["next_episode"](self._keys(), self._state,
                                                           self.params)
        return np.array(obs), self._info()

    def step(self, actions):
        if self._state is None:
            raise RuntimeError("step: call reset first")
        actions = np.asarray(actions)
        if actions.shape != (self.num_envs,) or not self.action_space.contains(
                actions.astype(self.action_space.dtype)):
            raise ValueError(f"actions: expected {self.num_envs} actions in 0..3, got "
                             f"{actions!r}")
        obs, self._state, reward, terminated, truncated, info = self._batch["step"](
            self._keys(), self._state, jnp.asarray(actions, jnp.int32), self.params)
        obs, reward, terminated, truncated, final_obs = _numpy(
            (obs, reward, terminated, truncated, info["final_observation"]))
        info = dict(self._info(), final_obs=final_obs, _final_obs=terminated | truncated)
        return obs, reward, terminated, truncated, info

    def render(self):
        if self.render_mode is None or self._state is None:
            return None
        return tuple(np.array(self._batch_frame(self._state)))


if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="gridjax.gymnasium:GridWorldEnv",
                       vector_entry_point="gridjax.gymnasium:GridWorldVectorEnv")
