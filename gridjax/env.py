"""The thesis's gridworld (A.2.1 InitEnvironment, A.2.5 StartTrial, A.2.8 StepEnv) in
gymnax's shape: ``obs, state = env.reset(key, params)`` and
``obs, state, reward, terminated, truncated, info = env.step(key, state, action, params)``.

- Observation, chosen by the static ``observation`` argument:
  ``"position"`` (the default), the agent's cell, ``int32[2]`` (row, column): the thesis's
  agents derive their own features from it and from ``state.grid``;
  ``"patch"``, the ``patch_size`` × ``patch_size`` obstacle patch centred on the agent that
  the feature-based agent perceives (§4.2, :func:`gridjax.features.patch`), ``float32[F, F]``,
  1 for an obstacle or a cell outside the map;
  ``"onehot"``, the whole grid, ``float32[H, W, 3]``, channels obstacle, goal, agent.
  ``observation_space(params)`` and ``action_space(params)`` describe them
  (:mod:`gridjax.spaces`), as gymnax's environments do.
- Action: ``int32`` scalar, 0 North (row − 1), 1 East (column + 1), 2 South, 3 West. Any
  other value is "no move" (the listing's DecodeAction), which costs the step penalty.
- Reward: ``obstacle_penalty`` for a move into an obstacle or off the grid (the agent stays),
  ``goal_reward`` for a move onto the goal, ``step_penalty`` otherwise. Floats follow JAX's
  default dtype (float32, or float64 with ``jax_enable_x64``).
- An episode terminates when the agent is on the goal cell after a step (as the A.3 scripts
  test it) and is truncated after ``max_steps`` steps.

A *trial* is a sequence of episodes on one map. ``reset`` starts a trial; each episode starts
with :meth:`GridWorld.start_episode` (StartTrial): on a static map the agent is put on a start
cell drawn uniformly (or, with none, on a uniformly drawn empty cell); on a dynamic one
(``dynamic_period`` > 0) the obstacles are first redrawn, with the trial's start and goal,
before every ``dynamic_period``-th episode (counted from 1, so period 1 redraws before every
episode). ``step`` starts the next episode by itself when one ends (gymnax's auto-reset). Under
``vmap`` only the environments whose episode ended pay for it: their map redraws are made one
at a time and their episode starts a few at a time (:func:`_start_where_ended`), where a
plain batched start would draw a start cell, and on a dynamic map a new map, for every
environment at every step (benchmarks/RESULTS.md items 74, 88 and 93).
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
from jax.custom_batching import custom_vmap

from gridjax import features, maps, spaces
from gridjax.maps import MOVES, NUM_ACTIONS
from gridjax.validation import check_range, concrete

__all__ = ["EnvParams", "EnvState", "EPISODE_FIELDS", "GridWorld", "may_be_dynamic",
           "OBSERVATIONS", "RESTART_WIDTH"]


@chex.dataclass(frozen=True)
class EnvParams:
    """Environment parameters, every one a (traceable) number. Defaults are the thesis's
    for its maximising agents (A.3.1); its forgetting agent uses +5, +1, −1000 (A.3.2).

    ``dynamic_period`` 0 is a static map; ``density`` is used when a map is generated.
    Concrete values are checked on construction: ``max_steps`` ≥ 1, ``dynamic_period`` ≥ 0
    (both integers), ``density`` in [0, 1], rewards finite.
    """
    obstacle_penalty: float = -5.0
    step_penalty: float = -1.0
    goal_reward: float = 1000.0
    max_steps: int = 5000
    dynamic_period: int = 0
    density: float = 0.2

    def __post_init__(self):
        for name in ("obstacle_penalty", "step_penalty", "goal_reward"):
            check_range(name, getattr(self, name))
        check_range("max_steps", self.max_steps, 1, integer=True)
        check_range("dynamic_period", self.dynamic_period, 0, integer=True)
        check_range("density", self.density, 0, 1)


@chex.dataclass(frozen=True)
class EnvState:
    """The environment between steps.

    grid: int8[H, W], the current map (it changes in a dynamic trial).
    position: int32[2], the agent's cell.
    start, goal: int32[2], the trial's start cell (the one a dynamic map keeps) and goal.
    time: int32, steps taken in this episode.
    episode: int32, episodes started in this trial (1 during the first).
    map_failures: int32, map draws that found no map with a path within the attempt bound
        (the map before it is then kept); 0 unless the density is close to impossible.
    """
    grid: jax.Array
    position: jax.Array
    start: jax.Array
    goal: jax.Array
    time: jax.Array
    episode: jax.Array
    map_failures: jax.Array


def _choose_start(key, grid: jax.Array) -> jax.Array:
    """A start cell drawn uniformly, or with none an empty cell (StartTrial, A.2.5): the
    candidate of rank ⌊u·count⌋ in row-major order, found row first, then column (two
    short cumulative sums: one over the whole map cost a pool's episode starts more than
    the rest of them)."""
    starts = grid == maps.START
    candidates = jnp.where(starts.any(), starts, grid == maps.EMPTY).astype(jnp.int32)
    up_to_row = jnp.cumsum(candidates.sum(axis=1))
    pick = jnp.floor(jax.random.uniform(key) * up_to_row[-1]).astype(jnp.int32)
    row = jnp.argmax(up_to_row > pick)
    up_to_cell = up_to_row[row] - candidates[row].sum() + jnp.cumsum(candidates[row])
    return jnp.stack([row, jnp.argmax(up_to_cell > pick)]).astype(jnp.int32)


def _distinct_cells(key, height: int, width: int):
    """A goal drawn uniformly and a start drawn uniformly among the other cells."""
    k_goal, k_start = jax.random.split(key)
    goal = jax.random.randint(k_goal, (), 0, height * width)
    start = jax.random.randint(k_start, (), 0, height * width - 1)
    start = start + (start >= goal)
    as_cell = lambda flat: jnp.stack(jnp.divmod(flat, width)).astype(jnp.int32)
    return as_cell(start), as_cell(goal)


def may_be_dynamic(params: EnvParams) -> bool:
    """Whether ``params`` may ask for a dynamic trial: its ``dynamic_period`` is traced or
    above 0 somewhere. A gridworld built with ``dynamic=False`` needs this to be false."""
    period = concrete(params.dynamic_period)
    return period is None or bool((period > 0).any())


OBSERVATIONS = ("position", "patch", "onehot")
"""What an observation holds (see the module's docstring)."""

RESTART_WIDTH = 8
"""Episode starts a batched :meth:`GridWorld.step` makes at once, on the maps they keep or
were just redrawn (RESULTS.md items 74 and 88)."""


EPISODE_FIELDS = ("position", "time", "episode")
"""The fields of an :class:`EnvState` that an episode start on a map it keeps changes."""


def _redraw_where(env: GridWorld, key, state: EnvState, params: EnvParams, ended):
    """The map redraws of ``vmap`` of ``env.start_episode(key, state, params, ended)``
    alone, one lane at a time: a step has few lanes due, mostly one or none, and a draw of
    several lanes at once lasts as long as the slowest of them (RESULTS.md item 88). Each
    writes the lane's new map and nothing else, so that XLA updates the batch's maps in
    place (reading a lane's old map for a failed draw cost two copies of every lane's,
    RESULTS.md item 93). Arguments have a leading batch axis."""
    lanes = ended.shape[0]
    due = ended & jax.vmap(env.redraw_due)(state, params)

    def redraw_one(carry):
        grid, failures, left = carry
        lane = jnp.argmax(left)
        at = lambda tree: jax.tree_util.tree_map(lambda x: x[lane], tree)
        # the lane as carried: a closed-over old grid would be a loop input of its own
        sample = env.redrawn_map(at(key), at(state.replace(grid=grid, map_failures=failures)),
                                 at(params))
        grid = grid.at[jnp.where(sample.found, lane, lanes)].set(sample.grid, mode="drop")
        return grid, failures.at[lane].add(~sample.found), left.at[lane].set(False)

    grid, failures, _ = jax.lax.while_loop(lambda carry: carry[2].any(), redraw_one,
                                           (state.grid, state.map_failures, due))
    return state.replace(grid=grid, map_failures=failures)


def _restart_where(env: GridWorld, key, state: EnvState, params: EnvParams, ended):
    """``vmap`` of ``env.start_episode(key, state, params, ended, redrawn=True)``, with the
    ended lanes gathered :data:`RESTART_WIDTH` at a time and started alone, so a step of a
    thousand environments in which one episode ended starts one episode, not a thousand
    (places of a gathering that no ended lane fills start with ``active`` false). Only
    :data:`EPISODE_FIELDS` are carried and written. Arguments have a leading batch axis."""
    lanes = ended.shape[0]

    def restart_some(carry):
        written, left = carry
        picked = jnp.nonzero(left, size=min(RESTART_WIDTH, lanes), fill_value=lanes)[0]
        take = lambda tree: jax.tree_util.tree_map(
            lambda x: x[jnp.minimum(picked, lanes - 1)], tree)
        started = jax.vmap(lambda *args: env.start_episode(*args, redrawn=True))(
            take(key), take(state.replace(**written)), take(params), picked < lanes)
        return ({name: written[name].at[picked].set(started[name], mode="drop")
                 for name in EPISODE_FIELDS}, left.at[picked].set(False, mode="drop"))

    written = {name: state[name] for name in EPISODE_FIELDS}
    written, _ = jax.lax.while_loop(lambda carry: carry[1].any(), restart_some,
                                    (written, ended))
    return state.replace(**written)


def _start_where_ended(env: GridWorld, key, state: EnvState, params: EnvParams, ended):
    """``env.start_episode(key, state, params, active=ended)``, batched: the due map redraws
    one lane at a time (:func:`_redraw_where`), then every ended lane's start on the map it
    now has, :data:`RESTART_WIDTH` at a time (:func:`_restart_where`). ``custom_vmap`` sees
    flat lists of leaves: it pairs its arguments with flags, and an ``EnvParams`` of flags
    would fail its own checks."""
    # where no redraw can be due, no loop for them: XLA would run an empty one before the
    # step's own reads of the maps, and copy them for it
    redraws = env.dynamic and may_be_dynamic(params)
    state_leaves, state_tree = jax.tree_util.tree_flatten(state)
    params_leaves, params_tree = jax.tree_util.tree_flatten(params)
    # no derivative flows through an episode start (its state is integers), and none may
    # reach custom_vmap, which has no reverse-mode rule: so grad of a rollout still works
    params_leaves = [jax.lax.stop_gradient(jnp.asarray(leaf)) for leaf in params_leaves]
    state_leaves = [jax.lax.stop_gradient(leaf) for leaf in state_leaves]
    whole = lambda state_leaves, params_leaves: (state_tree.unflatten(state_leaves),
                                                 params_tree.unflatten(params_leaves))

    @custom_vmap
    def start_if_ended(key, state_leaves, params_leaves, ended):
        return jax.tree_util.tree_leaves(env.start_episode(
            key, *whole(state_leaves, params_leaves), active=ended))

    @start_if_ended.def_vmap
    def batched(axis_size, in_batched, *args):
        along = lambda x, batched: x if batched else jnp.broadcast_to(
            x, (axis_size,) + jnp.shape(x))
        key, state_leaves, params_leaves, ended = jax.tree_util.tree_map(
            along, args, tuple(in_batched))
        state, params = whole(state_leaves, params_leaves)
        if redraws:
            state = _redraw_where(env, key, state, params, ended)
        state = _restart_where(env, key, state, params, ended)
        state_leaves = jax.tree_util.tree_leaves(state)
        return state_leaves, [True] * len(state_leaves)

    return state_tree.unflatten(start_if_ended(key, state_leaves, params_leaves, ended))


class GridWorld:
    """A ``height`` × ``width`` gridworld; the sizes, the map generator (``"blob"``, the
    thesis's, or ``"iid"``), the attempt bound and the observation (one of
    ``OBSERVATIONS``, with ``patch_size``) are static, everything else is traced.

    A dynamic trial's start and goal are drawn distinct: in the listing a trial whose start
    equals its goal never finds a map and runs for ever, so its results hold no such trial.
    ``dynamic=False`` promises that ``dynamic_period`` is 0: episode starts then never redraw
    the map, and a compiled program holds no map generator for them.
    """

    num_actions = NUM_ACTIONS

    def __init__(self, height: int, width: int, generator: str = "blob",
                 max_attempts: int = maps.DEFAULT_MAX_ATTEMPTS, dynamic: bool = True,
                 observation: str = "position", patch_size: int = 3):
        if height < 2 or width < 2:
            raise ValueError(f"size: a gridworld must be at least 2x2, got {height}x{width}")
        if generator not in maps.GENERATORS:
            raise ValueError(f"generator: {generator!r} is not one of {maps.GENERATORS}")
        if observation not in OBSERVATIONS:
            raise ValueError(f"observation: {observation!r} is not one of {OBSERVATIONS}")
        if (isinstance(patch_size, bool) or not isinstance(patch_size, int) or patch_size < 1
                or patch_size % 2 == 0):
            raise ValueError(f"patch_size: {patch_size!r} is not an odd integer >= 1")
        self.height, self.width = height, width
        self.generator, self.max_attempts = generator, max_attempts
        self.dynamic = dynamic
        self.observation, self.patch_size = observation, patch_size

    @property
    def default_params(self) -> EnvParams:
        return EnvParams()

    def action_space(self, params: EnvParams | None = None) -> spaces.Discrete:
        """The four moves, 0 North, 1 East, 2 South, 3 West."""
        return spaces.Discrete(NUM_ACTIONS)

    def observation_space(self, params: EnvParams | None = None) -> spaces.Box:
        """The observations of this gridworld's ``observation`` mode."""
        if self.observation == "position":
            return spaces.Box(0, [self.height - 1, self.width - 1], (2,), jnp.int32)
        if self.observation == "patch":
            return spaces.Box(0, 1, (self.patch_size, self.patch_size), jnp.float32)
        return spaces.Box(0, 1, (self.height, self.width, 3), jnp.float32)

    def observe(self, state: EnvState) -> jax.Array:
        """The observation of ``state`` in this gridworld's ``observation`` mode."""
        if self.observation == "position":
            return state.position
        if self.observation == "patch":
            return features.patch(state.grid, state.position, features.CENTRED,
                                  self.patch_size).astype(jnp.float32)
        channel = lambda code: (state.grid == code).astype(jnp.float32)
        agent = jnp.zeros((self.height, self.width), jnp.float32).at[
            state.position[0], state.position[1]].set(1)  # not a compare with every cell (item 74)
        return jnp.stack([channel(maps.OBSTACLE), channel(maps.GOAL), agent], axis=-1)

    def _sample(self, key, params: EnvParams, start, goal, active) -> maps.MapSample:
        return maps.sample_map(key, self.height, self.width, params.density, start, goal,
                               generator=self.generator, max_attempts=self.max_attempts,
                               active=active)

    def draw_map(self, key, params: EnvParams, active=True) -> maps.MapSample:
        """A trial's first map (InitEnvironment, A.2.1): for a static trial one drawn as
        RandomMap(Size, Density) draws it, start and goal included; for a dynamic one with a
        start and goal drawn first, distinct (not with ``dynamic=False``). With ``active``
        false (traced) nothing is drawn (see :func:`maps.sample_map`)."""
        k_map, k_cells = jax.random.split(key)
        dynamic = jnp.asarray(params.dynamic_period) > 0
        active = jnp.asarray(active)
        static_map = self._sample(k_map, params, None, None, active & ~dynamic)
        if not self.dynamic:
            return static_map
        start, goal = _distinct_cells(k_cells, self.height, self.width)
        dynamic_map = self._sample(k_map, params, start, goal, active & dynamic)
        return jax.tree_util.tree_map(lambda d, s: jnp.where(dynamic, d, s), dynamic_map,
                                      static_map)

    def reset(self, key, params: EnvParams | None = None, grid=None):
        """Start a trial (InitEnvironment, A.2.1, then the first StartTrial) and return
        ``(obs, state)``: on ``grid`` when given (a dynamic trial keeps its goal and the
        start cell drawn here), else on a fresh map from :meth:`draw_map`. ``params``
        defaults to :attr:`default_params`."""
        params = self.default_params if params is None else params
        k_map, k_start, k_episode = jax.random.split(key, 3)
        if grid is None:
            sample = self.draw_map(k_map, params)
            maps.check_found(sample.found, params.density, self.height, self.width,
                             self.max_attempts)
            grid, failures = sample.grid, ~sample.found
        else:
            if isinstance(grid, str) or concrete(grid) is not None:
                grid = maps.parse(grid)
                maps.check_playable(grid)
            grid = jnp.asarray(grid, jnp.int8)
            if grid.shape != (self.height, self.width):
                raise ValueError(f"map: shape {grid.shape[0]}x{grid.shape[1]} does not fit "
                                 f"this {self.height}x{self.width} gridworld")
            failures = jnp.asarray(False)
        first = _choose_start(k_start, grid)
        state = EnvState(grid=grid, position=first, start=first,
                         goal=maps.goal_position(grid), time=jnp.int32(0),
                         episode=jnp.int32(0), map_failures=failures.astype(jnp.int32))
        state = self.start_episode(k_episode, state, params)
        return self.observe(state), state

    def redraw_due(self, state: EnvState, params: EnvParams) -> jax.Array:
        """Whether the next :meth:`start_episode` redraws the map: a dynamic trial whose
        ``dynamic_period`` has elapsed (bool; always false with ``dynamic=False``)."""
        if not self.dynamic:
            return jnp.asarray(False)
        episode, period = state.episode + 1, jnp.asarray(params.dynamic_period)
        return (period > 0) & (episode % jnp.maximum(period, 1) == 0)

    def redrawn_map(self, key, state: EnvState, params: EnvParams,
                    active=True) -> maps.MapSample:
        """The map :meth:`redraw` draws with ``key``, keeping ``state``'s start and goal
        (whether or not a redraw is due): it reads neither ``state.grid`` nor the episode."""
        k_map, _ = jax.random.split(key)
        return self._sample(k_map, params, state.start, state.goal, active)

    def redraw(self, key, state: EnvState, params: EnvParams, active=True) -> EnvState:
        """The map redraw of ``start_episode(key, state, params, active)`` alone, keeping
        start and goal; a map with no path found within the attempt bound keeps the old
        map and counts a failure. Nothing is drawn unless :meth:`redraw_due` and
        ``active``."""
        if not self.dynamic:  # no map generator in a static gridworld's programs
            return state
        due = jnp.asarray(active) & self.redraw_due(state, params)
        sample = self.redrawn_map(key, state, params, due)
        return state.replace(grid=jnp.where(due & sample.found, sample.grid, state.grid),
                             map_failures=state.map_failures + (due & ~sample.found))

    def start_episode(self, key, state: EnvState, params: EnvParams, active=True,
                      redrawn: bool = False) -> EnvState:
        """StartTrial (A.2.5): count the episode, redraw a dynamic map when its period has
        elapsed (:meth:`redraw`; ``redrawn``, static, says it has been done already, with
        this ``key``), and put the agent on a start cell. With ``active`` false (traced)
        the state comes back unchanged and no map is drawn, so under ``vmap`` only the
        lanes whose episode ended pay for a new map."""
        _, k_start = jax.random.split(key)
        drawn = state if redrawn else self.redraw(key, state, params, active)
        new = drawn.replace(position=_choose_start(k_start, drawn.grid), time=jnp.int32(0),
                            episode=state.episode + 1)
        if active is True:  # nothing to select: unchanged fields stay the same arrays
            return new
        return jax.tree_util.tree_map(lambda a, b: jnp.where(active, a, b), new, state)

    def step_env(self, state: EnvState, action, params: EnvParams):
        """StepEnv (A.2.8) without starting a new episode: returns
        ``(obs, state, reward, terminated, truncated)``."""
        action = jnp.asarray(action, jnp.int32)
        valid = (action >= 0) & (action < NUM_ACTIONS)
        move = jnp.where(valid, jnp.asarray(MOVES)[jnp.clip(action, 0, NUM_ACTIONS - 1)], 0)
        target = state.position + move
        inside = ((target >= 0) & (target < jnp.array([self.height, self.width]))).all()
        code = state.grid[jnp.clip(target[0], 0, self.height - 1),
                          jnp.clip(target[1], 0, self.width - 1)]
        blocked = ~inside | (code == maps.OBSTACLE)
        at_goal = ~blocked & (code == maps.GOAL)
        reward = jnp.where(blocked, params.obstacle_penalty,
                           jnp.where(at_goal, params.goal_reward, params.step_penalty))
        reward = jnp.asarray(reward, jnp.result_type(float))
        position = jnp.where(blocked, state.position, target)
        time = state.time + 1
        state = state.replace(position=position, time=time)
        terminated = state.grid[position[0], position[1]] == maps.GOAL
        truncated = ~terminated & (time >= params.max_steps)
        return self.observe(state), state, reward, terminated, truncated

    def step(self, key, state: EnvState, action, params: EnvParams | None = None):
        """One step, then, if the episode ended, the next episode's start (auto-reset).

        Returns ``(obs, state, reward, terminated, truncated, info)``; when the episode
        ended, ``obs`` and ``state`` are the new episode's and ``info["final_observation"]``
        is the observation the step reached (always that one, ended or not). ``params``
        defaults to :attr:`default_params`.
        """
        params = self.default_params if params is None else params
        final_obs, state, reward, terminated, truncated = self.step_env(state, action, params)
        state = _start_where_ended(self, key, state, params, terminated | truncated)
        return self.observe(state), state, reward, terminated, truncated, {
            "final_observation": final_obs}
