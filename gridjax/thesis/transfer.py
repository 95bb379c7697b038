"""The knowledge-transfer experiment of §5.3: train two hierarchical agents on different
maps, exchange their low-level value functions, and evaluate them at once, without
training.

Per pair of maps (a, b), both drawn at random with the same size and density, one
hierarchical agent ('HQ', A.3.3's parameters: α 0.7, λ 0.5, γ 0.9, ε 0.05 on both levels,
R = 5, F = 3) is trained on a and one on b for ``train_episodes`` episodes. Then each agent
is evaluated on its own map for ``eval_episodes`` episodes under four conditions
(:data:`CONDITIONS`):

- ``own``: its own two tables;
- ``swapped``: its own high-level table with the *other* agent's low-level table (the
  transfer: the low level sees only the obstacle patch ahead, so what it learnt is not
  tied to a map);
- ``untrained_low``: its own high-level table with a fresh (zero) low-level table;
- ``untrained``: a fresh agent, both tables zero: the agent at the beginning of training,
  the thesis's point of comparison.

"Exchange the value functions" is taken literally: only the low level's Q table
(``low.q``, float[512·4]) changes hands. The rest of the learner's state (its trace, its
current feature and action) is episode bookkeeping: the feature and action are set anew at
each episode start, and the trace does not matter when nothing is learnt.

Evaluation learns nothing (by default): both levels run with α = 0. The update is
``Q += (α·δ)·e`` (A.2.10), and with α = 0 that adds ±0 to each entry, which leaves every
value bit for bit as it was (δ is finite: the tables are). Exploration during evaluation:
by default as the agent ran in training (ε-greedy, ε as in training), which is how the
thesis's evaluation would run its agents; ``greedy=True`` sets ε = 0 on both levels. A
greedy agent can loop for ever (a high level that never leaves a block never changes its
direction); such an episode is cut off at ``max_steps`` like any other, counted with the
cap's step count (max_steps, or max_steps + 1 as the listing counts in the thesis variant)
and reported as capped. A generated map holds one start cell (A.2.2), so every episode of a
map starts there: with ``greedy`` all evaluation episodes of one map and condition are the
same, and one suffices.

``learn=True`` is another reading of "without allowing any training time": the agents run
as in training, α included, and each evaluation episode starts from the exchanged tables
(what is learnt in one is not carried to the next, and each starts with an empty trace),
so it measures the first episode after the exchange. Frozen agents (the default) fare much
worse than at the end of their training: a trained HQ agent leaves the loops it falls into
by lowering their values as it goes, which α = 0 forbids.

Randomness: each (pair, agent, evaluation episode) has one key, shared by the four
conditions, so they are compared on common random numbers. Each evaluation episode is a
trial of one episode from the given tables (episodes are independent given the tables,
since nothing is learnt), a job of a :mod:`gridjax.pool` (:func:`evaluate_pairs`); its
result depends only on its key, map and tables.

Statistics: the unit is the pair (its two maps and agents are drawn together). Per pair and
condition, the mean steps per evaluation episode over both agents and all episodes; then
the mean over pairs with a 95 % confidence interval (:func:`metrics.confidence_interval`),
and the paired differences (swapped − own, …) with theirs. The verdict follows §5.3's
criterion with the thresholds of :func:`verdict`.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import time
import types
from pathlib import Path
from typing import Callable, NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np

from gridjax import agents, maps, metrics, pool, results
from gridjax.agents import Agent, traces
from gridjax.agents.hierarchical import HQState
from gridjax.env import EnvParams, GridWorld
from gridjax.validation import check_range

__all__ = ["agent_state", "COMPLETE_MARGIN", "condition_tables", "CONDITION_TEXT", "CONDITIONS",
           "DEFAULT_EXPERIMENTS", "DEFAULT_LANES", "DEFAULT_PAIRS", "DIFFERENCES", "draw_pairs",
           "eval_jobs", "eval_keys", "evaluate_pairs", "OWN", "pair_keys",
           "RESULTS_DIR", "run", "run_default", "Settings", "SMALL_DROP", "summarise", "swap_low",
           "SWAPPED", "train", "Training", "UNTRAINED", "UNTRAINED_LOW", "verdict"]

CONDITIONS = ("own", "swapped", "untrained_low", "untrained")
OWN, SWAPPED, UNTRAINED_LOW, UNTRAINED = range(len(CONDITIONS))
CONDITION_TEXT = {
    "own": "own tables (no swap)",
    "swapped": "own high level, the other agent's low level",
    "untrained_low": "own high level, zero low level",
    "untrained": "fresh agent, both levels zero",
}
DIFFERENCES = (("swapped", "own"), ("swapped", "untrained"), ("untrained_low", "own"),
               ("swapped", "untrained_low"))
"""The paired differences reported, (a, b) for a − b."""
COMPLETE_MARGIN = 0.05
SMALL_DROP = 0.25
"""The verdict's thresholds, as shares of the own condition's mean (see :func:`verdict`)."""
DEFAULT_PAIRS = {("described", "goal_block"): 32, ("thesis", "goal_block"): 16,
                 ("described", "goal_cell"): 16, ("thesis", "goal_cell"): 8,
                 ("reported", "goal_block"): 32, ("reported", "goal_cell"): 16}
"""Pairs per experiment by default, (variant, termination): each runs in one to three
minutes on two cores at the thesis's size. Fewer where episodes often run to the
5000-step cap: the thesis variant's HQ is stuck in most of them, and ending at the goal
cell, which the high level cannot see inside the goal's block, is harder for both."""
DEFAULT_LANES = pool.DEFAULT_LANES
RESULTS_DIR = Path("reproduction/results/transfer")


# ------------------------------------------------------------------------------ settings

@dataclasses.dataclass(frozen=True)
class Settings:
    """One transfer experiment. The defaults are the thesis's (§6.1: 32×32 maps, density
    0.2, 300 episodes; A.3.3's agent; 5000 steps per episode), with the described variant
    and a pair count that runs in a few minutes on two cores."""
    pairs: int = 32
    train_episodes: int = 300
    eval_episodes: int = 20
    size: int = 32
    density: float = 0.2
    variant: str = "described"
    termination: str = "goal_block"
    greedy: bool = False
    learn: bool = False
    seed: int = 0
    max_steps: int = 5000

    def __post_init__(self):
        for name in ("pairs", "train_episodes", "eval_episodes", "max_steps"):
            check_range(name, getattr(self, name), 1, integer=True)
        check_range("size", self.size, 2, integer=True)
        check_range("seed", self.seed, 0, 2 ** 31 - 1, integer=True)
        check_range("density", self.density, 0, 1, high_open=True)
        if self.variant not in agents.VARIANTS:
            raise ValueError(f"variant: {self.variant!r} is not one of {agents.VARIANTS}")
        if self.termination not in agents.TERMINATIONS:
            raise ValueError(f"termination: {self.termination!r} is not one of "
                             f"{agents.TERMINATIONS}")
        for name in ("greedy", "learn"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name}: {getattr(self, name)!r} is not a bool")

    @property
    def name(self) -> str:
        """The experiment's directory name: ``<variant>-<termination>[-greedy][-learn]``."""
        return (f"{self.variant}-{self.termination}" + ("-greedy" if self.greedy else "")
                + ("-learn" if self.learn else ""))

    def agent(self) -> Agent:
        """The trained agent: A.3.3's HQ (both levels α 0.7, λ 0.5, γ 0.9, ε 0.05)."""
        return agents.make("hierarchical", self.variant, termination=self.termination)

    def eval_agent(self) -> Agent:
        """The evaluated agent: the same with α = 0 on both levels (unless ``learn``), and
        ε = 0 if ``greedy``."""
        trained = self.agent().params
        level = lambda p: dict(alpha=p.alpha if self.learn else 0.0, lam=p.lam, gamma=p.gamma,
                               epsilon=0.0 if self.greedy else p.epsilon)
        return agents.make("hierarchical", self.variant, termination=self.termination,
                           high=level(trained.high), low=level(trained.low))

    def env_params(self) -> EnvParams:
        """The thesis's rewards (−5, −1, +1000), a static map, the step cap."""
        return EnvParams(max_steps=self.max_steps, density=self.density)

    @property
    def cap(self) -> int:
        """The step count of a capped episode (A.3's count in the thesis variant)."""
        return self.max_steps + (1 if self.agent().cap_counts_extra_step else 0)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


# ------------------------------------------------------------------------- pure pieces

def swap_low(a: HQState, b: HQState) -> tuple[HQState, HQState]:
    """Step 2 of §5.3: a's high level with b's low-level values, and b's with a's, for
    states at a trial's end (their tables whole). Only ``low.q`` moves (each trace takes
    the values of its entries from the new table); swapping twice gives back ``(a, b)``."""
    swapped = lambda state, q: state.replace(
        low=state.low.replace(q=q, trace=traces.reload(q, state.low.trace)))
    return swapped(a, b.low.q), swapped(b, a.low.q)


def condition_tables(high_q, low_q, other_low_q, condition):
    """The tables one agent is evaluated with under ``condition`` (an index into
    :data:`CONDITIONS`, may be traced): ``(high_q, low_q)``, float[high states·4] and
    float[features·4]. Pure; vmap it over agents and conditions."""
    chex.assert_rank([high_q, low_q, other_low_q], 1)
    chex.assert_equal_shape([low_q, other_low_q])
    condition = jnp.asarray(condition)
    high = jnp.where(condition == UNTRAINED, jnp.zeros_like(high_q), high_q)
    low = jnp.where(condition == SWAPPED, other_low_q,
                    jnp.where(condition >= UNTRAINED_LOW, jnp.zeros_like(low_q), low_q))
    return high, low


def agent_state(learner, high_q, low_q) -> HQState:
    """A hierarchical learner's state holding the given tables, the rest fresh (what an
    episode start sets anew, and an empty trace)."""
    # InitAgent reads only the agent's cell, which each episode start sets anew
    fresh = learner.init(types.SimpleNamespace(position=jnp.zeros(2, jnp.int32)))
    return fresh.replace(high=fresh.high.replace(q=high_q), low=fresh.low.replace(q=low_q))


# ------------------------------------------------------------------------------- driver

def _root(settings: Settings, stream: int):
    return jax.random.fold_in(jax.random.key(settings.seed), stream)


def pair_keys(settings: Settings, stream: int):
    """Keys [pairs, 2]: one per (pair, side) of ``stream`` (0 maps, 1 training)."""
    root = _root(settings, stream)
    return jax.vmap(lambda p: jax.vmap(lambda s: jax.random.fold_in(
        jax.random.fold_in(root, p), s))(jnp.arange(2)))(jnp.arange(settings.pairs))


def eval_keys(settings: Settings):
    """Keys [pairs, 2, eval_episodes], shared by the conditions."""
    root = _root(settings, 2)
    episodes = jnp.arange(settings.eval_episodes)
    return jax.vmap(lambda p: jax.vmap(lambda s: jax.vmap(lambda e: jax.random.fold_in(
        jax.random.fold_in(jax.random.fold_in(root, p), s), e))(episodes))(jnp.arange(2)))(
        jnp.arange(settings.pairs))


@functools.partial(jax.jit, static_argnames=("height", "width"))
def _draw(keys, density, height: int, width: int):
    env = GridWorld(height, width, dynamic=False)
    params = EnvParams(density=density)
    sample = jax.vmap(lambda k: env.draw_map(k, params))(keys)
    return sample, jax.vmap(maps.optimal_distance)(sample.grid)


def draw_pairs(settings: Settings):
    """The pairs' maps (thesis RandomMap, A.2.2): ``(grids int8[P, 2, H, W],
    optimal int32[P, 2])``; a density that leaves no path is an error naming it."""
    keys = pair_keys(settings, 0).reshape(-1)
    sample, optimal = _draw(keys, jnp.float32(settings.density), settings.size,
                            settings.size)
    maps.check_found(np.asarray(sample.found), settings.density, settings.size,
                     settings.size, maps.DEFAULT_MAX_ATTEMPTS)
    shape = (settings.pairs, 2)
    return (np.asarray(sample.grid).reshape(shape + sample.grid.shape[1:]),
            np.asarray(optimal).reshape(shape))


class Training(NamedTuple):
    """steps: int32[P, 2, train_episodes]; agent: the trained learners' states, leaves
    [P, 2, ...]; useful_steps: int."""
    steps: np.ndarray
    agent: object
    useful_steps: int


def train(settings: Settings, grids, on_progress: Callable | None = None,
          lanes: int = DEFAULT_LANES) -> Training:
    """Step 1 of §5.3: one agent trained on each map (a pool of 2·pairs trials).
    ``on_progress(trials_done, agent_steps)`` is called every few thousand steps."""
    agent = settings.agent()
    n = 2 * settings.pairs
    grids = jnp.asarray(np.asarray(grids).reshape((n,) + np.shape(grids)[2:]))
    broadcast = lambda tree: jax.tree_util.tree_map(
        lambda x: jnp.broadcast_to(x, (n,) + jnp.shape(x)), tree)
    jobs = pool.Jobs(pair_keys(settings, 1).reshape(-1), broadcast(agent.params),
                     broadcast(settings.env_params()), grids)
    with pool.reporting(on_progress or (lambda *_: None)):
        result = pool.run_pool(jobs, agent, settings.train_episodes, settings.size,
                               settings.size, dynamic=False, lanes=lanes, keep_final=True,
                               report=on_progress is not None)
        steps = np.asarray(result.steps)
    unflat = lambda x: np.asarray(x).reshape((settings.pairs, 2) + x.shape[1:])
    return Training(unflat(steps), jax.tree_util.tree_map(unflat, result.agent),
                    int(result.useful_steps))


def eval_jobs(settings: Settings, grids, high_q, low_q) -> pool.Jobs:
    """The pool's jobs for every pair, agent, condition and evaluation episode, in that
    order (job ``((p·2 + s)·C + c)·K + e``): each a trial of one episode on its agent's map,
    starting from the tables of its condition (:func:`condition_tables`), with the
    evaluated agent's parameters and one key per (pair, agent, episode) shared by the
    conditions. ``grids``: [P, 2, H, W]; ``high_q``: [P, 2, high states·4] and ``low_q``:
    [P, 2, features·4], the trained tables; agent (p, s)'s partner is (p, 1 − s)."""
    P, K, C = settings.pairs, settings.eval_episodes, len(CONDITIONS)
    n = P * 2 * C * K
    agent = settings.eval_agent()
    learner = agent.learner(settings.size, settings.size)
    high_q, low_q = jnp.asarray(high_q), jnp.asarray(low_q)
    per_agent = jax.vmap(condition_tables, in_axes=(None, None, None, 0))
    over_agents = jax.vmap(jax.vmap(per_agent, in_axes=(0, 0, 0, None)),
                           in_axes=(0, 0, 0, None))
    high, low = over_agents(high_q, low_q, low_q[:, ::-1], jnp.arange(C))  # [P, 2, C, ·]
    per_job = lambda x: jnp.broadcast_to(x[:, :, :, None], (P, 2, C, K) + x.shape[3:]
                                         ).reshape((n,) + x.shape[3:])  # x: [P, 2, C, ...]
    keys = jnp.broadcast_to(eval_keys(settings)[:, :, None], (P, 2, C, K)).reshape(n)
    grids = jnp.asarray(grids)
    grids = jnp.broadcast_to(grids[:, :, None, None], (P, 2, C, K) + grids.shape[2:])
    broadcast = lambda tree: jax.tree_util.tree_map(
        lambda x: jnp.broadcast_to(x, (n,) + jnp.shape(x)), tree)
    return pool.Jobs(keys, broadcast(agent.params), broadcast(settings.env_params()),
                     grids.reshape((n,) + grids.shape[4:]),
                     jax.vmap(functools.partial(agent_state, learner))(per_job(high),
                                                                       per_job(low)))


def evaluate_pairs(settings: Settings, grids, high_q, low_q,
                   on_progress: Callable | None = None, lanes: int = DEFAULT_LANES):
    """Step 3 of §5.3 for every pair, agent and condition (see :func:`eval_jobs` for the
    arguments): ``(steps int32[P, 2, C, K], capped bool[P, 2, C, K], useful_steps,
    lane_steps)``, run as a pool of one-episode trials. ``on_progress(episodes_done,
    agent_steps)`` is called every few thousand steps.

    The pool runs each episode with a cap one step later: the steps up to the cap are the
    same (the cap enters only the truncation test), and an episode still going at the cap
    takes one step more. So an episode is capped exactly when it ran past ``settings.cap``,
    and counted as ``settings.cap`` steps; one that reaches the goal on the cap's own step
    is not capped. Only the extra steps are computed, never the episodes' final states."""
    shape = (settings.pairs, 2, len(CONDITIONS), settings.eval_episodes)
    agent = settings.eval_agent()
    jobs = eval_jobs(settings, grids, high_q, low_q)
    jobs = jobs._replace(env_params=jobs.env_params.replace(
        max_steps=jobs.env_params.max_steps + 1))
    with pool.reporting(on_progress or (lambda *_: None)):
        out = pool.run_pool(jobs, agent, 1, settings.size, settings.size, dynamic=False,
                            lanes=lanes, report=on_progress is not None)
        steps = np.asarray(out.steps).reshape(shape)
    capped = steps > settings.cap
    return (np.minimum(steps, settings.cap), capped,
            int(out.useful_steps) - int(capped.sum()), float(out.lane_steps))


# -------------------------------------------------------------------------- statistics

def _stat(samples) -> dict:
    samples = np.asarray(samples, float)
    low, high = metrics.confidence_interval(samples)
    return {"mean": float(samples.mean()), "ci": [float(low), float(high)],
            "n_pairs": int(samples.shape[0])}


def verdict(summary: dict) -> dict:
    """§5.3's criterion, from the paired differences (d = swapped − own, in steps per
    episode, with its 95 % CI [lo, hi]; ``own`` the own condition's mean):

    0. "no verdict": the trained agents are not better than untrained ones (the CI of
       untrained − own does not lie above 0), so there is no knowledge to transfer;
    1. "completely transferable": hi ≤ 25 % of own, and either lo ≤ 0 (no significant
       drop) or hi ≤ 5 % of own (the drop is below a 5 % margin);
    2. "unsuccessful (no knowledge transferred)": swapped is not better than untrained
       (the CI of untrained − swapped does not lie above 0), as §5.3 expects then;
    3. "inconclusive": lo ≤ 0 but hi > 25 % of own: the pairs cannot tell no drop from a
       large one;
    4. "mostly successful": the mean drop d is at most 25 % of own;
    5. "unsuccessful (large drop)": otherwise, §5.3's "large decrease".
    """
    own = summary["conditions"]["own"]["mean"]
    d = summary["differences"]["swapped-own"]
    lo, hi = d["ci"]
    gain_own = summary["gain_over_untrained"]["own"]["ci"][0]
    gain_swapped = summary["gain_over_untrained"]["swapped"]["ci"][0]
    thresholds = {"complete_margin": COMPLETE_MARGIN, "small_drop": SMALL_DROP}
    if not gain_own > 0:
        label, reason = "no verdict", ("the trained agents are not significantly better "
                                       "than untrained ones")
    elif hi <= SMALL_DROP * own and (lo <= 0 or hi <= COMPLETE_MARGIN * own):
        label = "completely transferable"
        reason = ("no significant drop" if lo <= 0 else
                  f"the drop is within {COMPLETE_MARGIN:.0%} of own")
    elif not gain_swapped > 0:
        label, reason = "unsuccessful (no knowledge transferred)", (
            "swapped is not significantly better than untrained")
    elif lo <= 0:
        label, reason = "inconclusive", (
            f"the CI of swapped − own includes 0 and drops of more than {SMALL_DROP:.0%} "
            f"of own; more pairs are needed")
    elif d["mean"] <= SMALL_DROP * own:
        label, reason = "mostly successful", (
            f"a drop of {d['mean'] / own:.0%} of own, at most {SMALL_DROP:.0%}")
    else:
        label, reason = "unsuccessful (large drop)", (
            f"a drop of {d['mean'] / own:.0%} of own, more than {SMALL_DROP:.0%}")
    return {"label": label, "reason": reason, "thresholds": thresholds}


def summarise(raw: dict, settings: Settings) -> dict:
    """The summary of a finished experiment from its raw arrays (``steps`` int[P, 2, C, K],
    ``capped`` bool[P, 2, C, K], ``train_steps`` int[P, 2, N], ``optimal`` int[P, 2])."""
    steps = np.asarray(raw["steps"], float)
    capped = np.asarray(raw["capped"], bool)
    per_pair = steps.mean(axis=(1, 3))                      # [P, C]
    conditions = {}
    for c, name in enumerate(CONDITIONS):
        conditions[name] = dict(_stat(per_pair[:, c]),
                                capped_share=float(capped[:, :, c].mean()),
                                episodes_per_pair=int(2 * steps.shape[3]))
    differences = {}
    for a, b in DIFFERENCES:
        diff = per_pair[:, CONDITIONS.index(a)] - per_pair[:, CONDITIONS.index(b)]
        entry = _stat(diff)
        base = conditions[b]["mean"]
        entry["relative"] = entry["mean"] / base if base else None
        differences[f"{a}-{b}"] = entry
    gain = {name: _stat(per_pair[:, UNTRAINED] - per_pair[:, CONDITIONS.index(name)])
            for name in ("own", "swapped", "untrained_low")}
    train_steps = np.asarray(raw["train_steps"], float)
    last = min(50, train_steps.shape[2])
    training = {
        "mean": _stat(train_steps.mean(axis=(1, 2))),
        "first_episode": _stat(train_steps[:, :, 0].mean(axis=1)),
        f"last_{last}_episodes": _stat(train_steps[:, :, -last:].mean(axis=(1, 2))),
        "capped_share": float((train_steps >= settings.cap).mean()),
    }
    summary = {"settings": settings.to_dict(), "n_pairs": int(steps.shape[0]),
               "cap": settings.cap, "conditions": conditions, "differences": differences,
               "gain_over_untrained": gain, "training": training,
               "optimal_distance": _stat(np.asarray(raw["optimal"], float).mean(axis=1))}
    summary["verdict"] = verdict(summary)
    return summary


# -------------------------------------------------------------------- results directory

def _claim(out: Path, settings: Settings) -> None:
    record = out / "config.json"
    if record.exists():
        held = json.loads(record.read_text())["settings"]
        wanted = settings.to_dict()
        if held != wanted:
            changed = sorted(k for k in held.keys() | wanted.keys()
                             if held.get(k) != wanted.get(k))
            raise ValueError(f"results: {out} holds a transfer experiment with other "
                             f"settings ({', '.join(changed)}); remove it or choose another "
                             f"--out")
        return
    if out.exists() and any(out.iterdir()):
        raise ValueError(f"results: {out} exists and is not a transfer results directory")
    agent = settings.agent()
    results.write_json(record, {
        "experiment": "knowledge transfer (thesis §5.3)", "settings": settings.to_dict(),
        "conditions": dict(CONDITION_TEXT), "agent": {
            "name": agent.name, "variant": agent.variant, "options": dict(agent.options),
            "trained": dataclasses.asdict(agent.params),
            "evaluated": dataclasses.asdict(settings.eval_agent().params)},
        "env": dataclasses.asdict(settings.env_params()), "cap": settings.cap})


def run(settings: Settings, out: Path, on_progress: Callable | None = None,
        lanes: int = DEFAULT_LANES) -> Path:
    """Run one experiment into ``out``: ``config.json``, ``train.npz`` (training's steps
    and trained tables, kept so a stopped run resumes at the evaluation), ``raw.npz``
    (per pair: evaluation steps and capped flags [P, 2, C, K], training steps, maps,
    optimal distances), ``summary.json`` and ``manifest.json`` (versions, seconds,
    agent-steps/s). A finished experiment is not run again. ``on_progress(stage, done,
    total, agent_steps)``, stage "training" (trials) or "evaluation" (episodes)."""
    out = Path(out)
    _claim(out, settings)
    if (out / "summary.json").exists() and (out / "manifest.json").exists():
        return out
    report = (lambda stage, total: (lambda done, steps: on_progress(stage, done, total,
                                                                    steps))
              if on_progress else (lambda stage, total: None))
    started = time.perf_counter()
    grids, optimal = draw_pairs(settings)
    maps_s = time.perf_counter() - started
    trained_path = out / "train.npz"
    if trained_path.exists():
        saved = results.load_arrays(trained_path)
        if not np.array_equal(saved["grids"], grids):
            raise ValueError(f"results: {trained_path} was trained on other maps; remove it")
        train_s, train_steps_taken = float(saved["seconds"]), int(saved["useful_steps"])
    else:
        began = time.perf_counter()
        trained = train(settings, grids, report("training", 2 * settings.pairs), lanes)
        train_s = time.perf_counter() - began
        train_steps_taken = trained.useful_steps
        saved = dict(train_steps=trained.steps, high_q=trained.agent.high.q,
                     low_q=trained.agent.low.q, grids=grids, optimal=optimal,
                     useful_steps=np.uint64(train_steps_taken), seconds=np.float64(train_s))
        results.save_arrays(trained_path, **saved)
    began = time.perf_counter()
    total = 2 * settings.pairs * len(CONDITIONS) * settings.eval_episodes
    steps, capped, eval_steps_taken, lane_steps = evaluate_pairs(
        settings, grids, saved["high_q"], saved["low_q"], report("evaluation", total), lanes)
    eval_s = time.perf_counter() - began
    raw = dict(steps=steps, capped=capped, train_steps=saved["train_steps"], grids=grids,
               optimal=optimal, conditions=np.array(CONDITIONS))
    results.save_arrays(out / "raw.npz", **raw)
    summary = summarise(raw, settings)
    results.write_json(out / "summary.json", summary)
    results.write_json(out / "manifest.json", dict(
        results.versions(), name=settings.name, maps_s=round(maps_s, 3),
        train_s=round(train_s, 3), eval_s=round(eval_s, 3),
        wall_s=round(time.perf_counter() - started, 3),
        train_agent_steps=train_steps_taken, eval_agent_steps=eval_steps_taken,
        train_steps_per_s=round(train_steps_taken / train_s, 1) if train_s else None,
        eval_steps_per_s=round(eval_steps_taken / eval_s, 1) if eval_s else None,
        eval_lane_utilisation=round(eval_steps_taken / lane_steps, 4) if lane_steps else None,
        note="seconds include compiling; a resumed run keeps training's seconds",
        finished=time.strftime("%Y-%m-%dT%H:%M:%S%z")))
    return out


DEFAULT_EXPERIMENTS = tuple(
    Settings(variant=variant, termination=termination, pairs=pairs)
    for (variant, termination), pairs in DEFAULT_PAIRS.items())
"""The default experiments: the described HQ and the thesis's (the listing's quirks
included) on the thesis's task, ending at the goal's block (A.3.3), then both on Q(λ)'s
task, ending at the goal cell; then the reported HQ (the reading nearest the thesis's
numbers) on both; evaluation ε-greedy without learning."""


def run_default(out_dir: Path = RESULTS_DIR, trials: int | None = None,
                on_progress: Callable | None = None) -> Path:
    """Run :data:`DEFAULT_EXPERIMENTS` into ``out_dir/<name>/`` (``trials``: pairs per
    experiment, overriding the defaults), skipping finished ones and resuming a stopped
    one after its training. Returns ``out_dir``."""
    out_dir = Path(out_dir)
    for settings in DEFAULT_EXPERIMENTS:
        if trials is not None:
            settings = dataclasses.replace(settings, pairs=trials)
        run(settings, out_dir / settings.name, on_progress)
    return out_dir
