"""NumPy (float64) reference of the thesis's agents and episode loop, written line by line
from Appendix A: A.2.1 InitEnvironment, A.2.4 InitAgent, A.2.5 StartTrial, A.2.6 FindMax,
A.2.7 EGreedy / FGreedy / HGreedy, A.2.10 StepAgent, A.2.12 DecodeState, A.2.15 GetGoal and
the A.3.1-A.3.3 scripts; plus the penalty-value agent of Section 4.1, which Appendix A never
lists (kind 'PV', see ``init_agent``).

Conventions
-----------
* Only 1-based indices became 0-based: rows 0..H-1, columns 0..W-1; actions North, East,
  South, West are 0..3 (the listing's 1..4). The listing's "action 0" / "direction 0" (no
  action, feature patch centred on the agent) is -1 here. HQ executes
  ``P.Low.Action + P.Low.Direction - 1``, which is ``low_action + direction`` in 0-based
  terms: 4..6 are "no move" exactly as the listing's 5..7 (``reference.step_env`` treats any
  action outside 0..3 as no move, with the step penalty, as DecodeAction does).
* Positions are tuples ``(x, y)`` (row, column). Agents and environments are dicts mirroring
  the listing's structs (keys lower-case: ``P.V`` -> ``agent['V']``, ``P.Low.Direction`` ->
  ``agent['low']['direction']``). The listing passes structs by value and returns them
  (``P = StepAgent(P, ...)``); here the functions update the dicts in place *and* return them.
* Every ``rand(1)`` of the listing is one call of the ``rand`` argument (a callable returning
  a float in [0, 1)), made in the listing's order:
    - EGreedy / FGreedy / HGreedy: always one draw (Prob); a second draw (the random action)
      only when Prob < Epsilon.
    - InitEnvironment 'D': Start.X, Start.Y, Goal.X, Goal.Y, then RandomMap's draws.
    - StartTrial: for 'D' first EpisodeCount += 1 and, every DynPeriod episodes, RandomMap's
      draws; then one draw ``choose`` among the start cells (or, with none, the empty cells)
      in the column-major order of Matlab's ``find``; then the agent's first action
      (HQ: high-level EGreedy, then low-level EGreedy; PV draws nothing).
    - StepAgent: QL/FQ one EGreedy/FGreedy; FB one HGreedy; HQ the high-level EGreedy first
      (only when the reduced state changed), then the low-level HGreedy.
    - StepEnv and the PV agent never draw.
* Matlab's ``max``/``min`` return the first index on ties: ``np.argmax``/``np.argmin`` do too.
  Arithmetic is written in the listing's order of operations, in float64.

Quirks of the listing kept exactly as printed (DESIGN.md section 1)
------------------------------------------------------------------
1. Traces (``e``, ``Fe``) are never reset, not even between episodes.
2. HQ executes ``low_action + direction`` with no wrap-around (4..6 = no move).
3. HGreedy's random branch uses ``size(V,3)`` of the 2-D table ``F``, which is 1, so its random
   action is always 0. The same holds for EGreedy on ``P.Low.F`` in StartTrial (HQ), whose
   greedy branch reads ``V(X, 1, :)``, a scalar, so *both* branches give 0: the first move of
   every HQ episode is North (``P.Action = P.Low.Action``, not turned by the direction).
4. ``LowRewardMod`` is computed after ``P.High`` was stepped, so it compares the new block
   with itself and is 0; the low-level reward is ``5*Reward + (Direction == Low.Action) +
   LowRewardMod``, with ``Reward`` already replaced by GoalRew when the new block holds the goal.
5. A capped episode counts max_steps + 1 steps; HQ episodes end at the goal's block (A.3.3),
   the others at the goal cell (A.3.1, A.3.2).
Also kept: the tie rule "AStar := ANew when their values are equal"; FQ chooses its first
action *before* forgetting (``V = V .* f`` then ``f = Mu``); the agent chooses (and draws for)
an action at the goal too, which is then discarded by the next StartTrial.

Where the listing is ambiguous or does not run, and what this file does
-----------------------------------------------------------------------
* DecodeFeature is never listed: ``reference.feature_number(area)`` (column-major bits,
  0-based) is the feature index (the listing's index minus one).
* FB on its own (never used in the thesis's experiments, no A.3 script):
  - StartTrial calls ``EGreedy(P.F, P.State, ...)`` with ``P.State`` a patch (a matrix), so
    its greedy branch would fail in Matlab (``State.X`` of a non-struct). By default
    (``fb_first_action='listing'``) this file does what StartTrial's HQ branch does for the
    same FB table: ``TempState.X = DecodeFeature(State), TempState.Y = 1`` and EGreedy, which
    always gives action 0 (quirk 3). ``fb_first_action='hgreedy'`` uses HGreedy over
    ``F(feature, :)`` instead (what StepAgent's FB branch does).
  - StepAgent's FB branch needs the decoded patch as NewState, whereas the A.3 scripts pass
    the position: ``step_agent`` on an FB agent takes the position and decodes it with
    DecodeState (centred patch, Direction -1), as StepAgent's HQ branch does for P.Low, and
    the episode loop tests the goal on the environment's position (``P.State`` is a patch).
* GetGoal with several goal cells would return vectors: ``get_goal`` takes the first in
  column-major order and ``run_trial`` refuses a static map without exactly one goal.
* ``run_trial`` also returns ``optimal_dist``: OptimalDist of the map right after
  InitEnvironment, as the scripts compute ``OptLength`` (for a map without a start cell the
  listing's result is -1 after MaxDist passes; that value is returned without the passes).
* A dynamic trial whose random start equals its random goal: RandomMap overwrites the start
  with the goal, OptimalDist can never succeed and the listing loops for ever; this file
  raises ValueError instead (after the four draws).

The penalty-value agent 'PV' (Section 4.1, Eqs. 4.1-4.3; not in the listing)
---------------------------------------------------------------------------
Choices made where Section 4.1 is silent or ambiguous:
* Parameters (alpha, gamma, mu): no trace, no epsilon; it never calls ``rand`` (only
  StartTrial's start-cell draw consumes the stream).
* p is the reward ``step_env`` returns, unchanged: build the environment with penalty-signed
  parameters as for FQ. The text's V_MIN = p derivation reads the move into the goal as
  costing p with the goal's value 0 (it is initialised to distance 0, never left, so never
  updated, and mu*0 = 0): (obstacle, step, goal) = (5, 1, 1) is that reading. With FQ's
  (5, 1, -1000) the cells next to the goal go negative, below the goal's 0, and the agent
  oscillates beside the goal until they climb back (all allowed, just not what 4.1 meant).
* Initial V: an (H, W) array given as params2; ``run_trial`` defaults to ``bfs_distance`` on
  the map right after InitEnvironment (obstacles and unreachable cells: H*W), or
  ``'manhattan'`` for ``manhattan_distance``.
* Eq. 4.1 once per step, for the state s that was left, with s' the cell actually reached (s
  itself after a collision), the step into the goal included.
* Eq. 4.2: O(S') = 1 when the move would hit an obstacle or leave the grid, and then S' is the
  current cell (V(S') = V(s)); the agent reads the true current map; argmin with the first
  index on ties in the order N, E, S, W; the first action of an episode is chosen the same way
  in StartTrial.
* Eq. 4.3 (V <- mu V, every cell) after every episode, capped or not, the last one included
  (``end_episode``), so the returned V has been decayed n_episodes times.
* Episodes end at the goal cell, counted as in A.3.1.

This file is an oracle for the tests: keep it a transcription, not an implementation.
"""

import math

import numpy as np

from reference import (
    decode_action,
    feature_number,
    get_area,
    optimal_dist,
    random_map,
    reduce_state,
    step_env,
)

KINDS = ("QL", "FQ", "FB", "HQ", "PV")


# ---------------------------------------------------------------------------------------
# Matlab helpers
# ---------------------------------------------------------------------------------------


def matlab_find(mask):
    """``[I, J] = find(mask)``: row and column indices of the true cells, column-major."""
    idx = np.flatnonzero(np.asarray(mask).flatten(order="F"))
    n_rows = np.asarray(mask).shape[0]
    return idx % n_rows, idx // n_rows


def find_max(a):
    """A.2.6 FindMax: ``Val = max(max(A)); [I, J] = find(A == Val)``."""
    a = np.asarray(a)
    val = a.max()
    i, j = matlab_find(a == val)
    return i, j, val


def _size3(v):
    """Matlab ``size(V, 3)``: 1 for a 2-D array."""
    return v.shape[2] if v.ndim >= 3 else 1


def _v_xy(v, state):
    """Matlab ``V(State.X, State.Y, :)``; on a 2-D table that is the scalar ``V(X, Y)``."""
    x, y = state
    if v.ndim >= 3:
        return v[x, y, :]
    return np.atleast_1d(v[x, y])


# ---------------------------------------------------------------------------------------
# A.2.7 EGreedy, FGreedy, HGreedy
# ---------------------------------------------------------------------------------------


def egreedy(v, state, e, rand):
    """A.2.7 EGreedy: epsilon-greedy over ``V(State.X, State.Y, :)``, maximising."""
    num_actions = _size3(v)  # NumActions = size(V,3)
    prob = rand()  # Prob = rand(1)
    if prob < e:  # Choose Random Action
        a = math.floor(num_actions * rand() + 1) - 1
    else:
        a = int(np.argmax(_v_xy(v, state)))  # [M, A] = max(V(State.X,State.Y,:))
    return a


def fgreedy(v, state, e, rand):
    """A.2.7 FGreedy: as EGreedy, minimising."""
    num_actions = _size3(v)
    prob = rand()
    if prob < e:
        a = math.floor(num_actions * rand() + 1) - 1
    else:
        a = int(np.argmin(_v_xy(v, state)))  # [M, A] = min(V(State.X,State.Y,:))
    return a


def hgreedy(v, state, e, rand):
    """A.2.7 HGreedy over a 2-D table: ``max(V(State.X, :))``. Its random branch keeps
    ``size(V,3)`` = 1, so it always returns action 0 (quirk 3)."""
    num_actions = _size3(v)  # = 1 for the 2-D table F
    prob = rand()
    if prob < e:
        a = math.floor(num_actions * rand() + 1) - 1
    else:
        a = int(np.argmax(v[state[0], :]))  # [M, A] = max(V(State.X, :))
    return a


# ---------------------------------------------------------------------------------------
# A.2.12 DecodeState, DecodeFeature (unlisted), A.2.15 GetGoal
# ---------------------------------------------------------------------------------------


def decode_feature(area):
    """DecodeFeature is not listed: column-major bits, 0-based (``reference.feature_number``)."""
    return feature_number(area)


def decode_state(new_state, env, agent):
    """A.2.12 DecodeState: the position for QL/FQ (and PV), the patch for FB."""
    if agent["type"] in ("QL", "FQ", "PV"):
        return new_state
    if agent["type"] == "FB":
        return get_area(env["map"], new_state, agent["direction"], agent["feature_size"])
    raise ValueError(f"decode_state: agent type {agent['type']!r} has no decoded state")


def get_goal(env):
    """A.2.15 GetGoal: ``find(GL == max(max(GL)))``; the first such cell (column-major)."""
    gl = env["map"] == 2
    gx, gy = matlab_find(gl == gl.max())
    return (int(gx[0]), int(gy[0]))


# ---------------------------------------------------------------------------------------
# A.2.1 InitEnvironment
# ---------------------------------------------------------------------------------------


def init_environment(env_type, m, parameters, rand=None):
    """A.2.1 InitEnvironment. ``env_type`` 'S' (parameters = (ObsPen, StepPen, GoalRew)) or
    'D' (parameters = (ObsPen, StepPen, GoalRew, DynPeriod, Density); ``m`` only gives the
    size, and ``rand`` draws the start and the goal, then RandomMap's map)."""
    m = np.asarray(m, dtype=np.int64)
    if env_type == "S":
        return {
            "type": "S",
            "size": (m.shape[0], m.shape[1]),
            "map": m.copy(),
            "obs_pen": float(parameters[0]),
            "step_pen": float(parameters[1]),
            "goal_rew": float(parameters[2]),
            "state": (0, 0),  # E.State.X = 1; E.State.Y = 1
        }
    if env_type == "D":
        size_x, size_y = m.shape[0], m.shape[1]
        env = {
            "type": "D",
            "size": (size_x, size_y),
            "obs_pen": float(parameters[0]),
            "step_pen": float(parameters[1]),
            "goal_rew": float(parameters[2]),
            "dyn_period": parameters[3],
            "density": float(parameters[4]),
        }
        start = (math.floor(rand() * size_x + 1) - 1, math.floor(rand() * size_y + 1) - 1)
        goal = (math.floor(rand() * size_x + 1) - 1, math.floor(rand() * size_y + 1) - 1)
        if start == goal:
            raise ValueError(
                f"dynamic environment: the random start {start} equals the random goal; "
                "RandomMap would overwrite the start with the goal and OptimalDist could "
                "never find a path, so the listing would loop for ever"
            )
        env["start"], env["goal"] = start, goal
        env["map"] = random_map(size_x, size_y, env["density"], rand, start, goal)
        env["state"] = (0, 0)
        env["episode_count"] = 0
        return env
    raise ValueError(f"init_environment: type must be 'S' or 'D', got {env_type!r}")


# ---------------------------------------------------------------------------------------
# A.2.4 InitAgent (+ the Section 4.1 penalty-value agent 'PV')
# ---------------------------------------------------------------------------------------


def init_agent(kind, size, params, params2=None):
    """A.2.4 InitAgent. ``size`` = (H, W).

    'QL': params = (alpha, lam, gamma, epsilon); V and e shaped (H, W, 4).
    'FQ': params = (alpha, lam, gamma, epsilon, mu); also the forgetting trace f (ones).
          (alpha, lam, gamma, epsilon, mu, rho, theta): gridjax's trace-based rule instead
          (§7.5), which forgets the pairs whose recency trace (decay rho) is below theta.
    'FB': params = (alpha, lam, gamma, epsilon, F); F and Fe shaped (2**(F*F), 4).
    'HQ': params = high (alpha, lam, gamma, epsilon, R), params2 = low (alpha, lam, gamma,
          epsilon, F); 'high' is a QL agent on (ceil(H/R), ceil(W/R)), 'low' an FB agent.
    'PV': params = (alpha, gamma, mu), params2 = the initial state values, shaped (H, W)
          (Section 4.1: the distance to the goal, see ``manhattan_distance`` and
          ``bfs_distance``). Not in the listing: see ``step_agent``.
    """
    size = (int(size[0]), int(size[1]))
    if kind == "QL":
        alpha, lam, gamma, epsilon = params[:4]
        return {
            "type": "QL",
            "size": size,
            "state": (0, 0),
            "old_state": (0, 0),
            "V": np.zeros((size[0], size[1], 4)),  # Initialize Value Function
            "e": np.zeros((size[0], size[1], 4)),  # Initialize Eligibility Trace
            "alpha": float(alpha),
            "lambda": float(lam),
            "gamma": float(gamma),
            "epsilon": float(epsilon),
            "action": -1,  # P.Action = 0 (no action)
            "old_action": -1,
            "reward": 0.0,
        }
    if kind == "FQ":
        alpha, lam, gamma, epsilon, mu = params[:5]
        recency = tuple(float(v) for v in params[5:7]) or None  # (rho, theta): §7.5's rule
        return {
            "type": "FQ",
            "recency": recency,
            "r": np.zeros((size[0], size[1], 4)),  # recency trace of the trace-based rule
            "size": size,
            "state": (0, 0),
            "old_state": (0, 0),
            "V": np.zeros((size[0], size[1], 4)),
            "e": np.zeros((size[0], size[1], 4)),
            "f": np.ones((size[0], size[1], 4)),  # Forgetting trace
            "alpha": float(alpha),
            "lambda": float(lam),
            "gamma": float(gamma),
            "epsilon": float(epsilon),
            "mu": float(mu),
            "action": -1,
            "old_action": -1,
            "reward": 0.0,
        }
    if kind == "FB":
        alpha, lam, gamma, epsilon, fsize = params[:5]
        fsize = int(fsize)
        num_states = 2 ** (fsize**2)  # Number of states
        return {
            "type": "FB",
            "size": size,
            "alpha": float(alpha),
            "lambda": float(lam),
            "gamma": float(gamma),
            "epsilon": float(epsilon),
            "feature_size": fsize,
            "state": np.zeros((fsize, fsize), dtype=np.int64),  # P.State = zeros(FeatureSize)
            "old_state": np.zeros((fsize, fsize), dtype=np.int64),
            "num_states": num_states,
            "F": np.zeros((num_states, 4)),  # Value function
            "Fe": np.zeros((num_states, 4)),  # Eligibility trace
            "action": -1,
            "old_action": -1,
            "reward": 0.0,
            "direction": -1,  # P.Direction = 0: centred on agent
        }
    if kind == "HQ":
        if params2 is None:
            raise ValueError("init_agent: 'HQ' needs params2 (the low-level agent's parameters)")
        reduction = int(params[4])
        rsize = (math.ceil(size[0] / reduction), math.ceil(size[1] / reduction))
        p = {
            "type": "HQ",
            "size": size,
            "state": (0, 0),
            "reduction": reduction,
            "high": init_agent("QL", rsize, params[:4]),  # HP = Parameters(1:4)
            "low": init_agent("FB", size, params2),
        }
        p["action"] = p["low"]["action"]  # Movement (output of low-level agent)
        p["low"]["direction"] = p["high"]["action"]  # Desired direction of travel
        p["old_action"] = p["action"]
        p["reward"] = 0.0
        p["high"]["reward"] = p["reward"]
        return p
    if kind == "PV":
        alpha, gamma, mu = params[:3]
        if params2 is None:
            raise ValueError("init_agent: 'PV' needs params2, the initial state values (H, W)")
        v0 = np.array(params2, dtype=np.float64)
        if v0.shape != size:
            raise ValueError(f"init_agent: 'PV' initial values must be shaped {size}, got {v0.shape}")
        return {
            "type": "PV",
            "size": size,
            "state": (0, 0),
            "old_state": (0, 0),
            "V": v0,
            "alpha": float(alpha),
            "gamma": float(gamma),
            "mu": float(mu),
            "action": -1,
        }
    raise ValueError(f"init_agent: kind must be one of {KINDS}, got {kind!r}")


# ---------------------------------------------------------------------------------------
# A.2.5 StartTrial
# ---------------------------------------------------------------------------------------


def _choose_start(m, rand):
    """The start-cell choice shared by both branches of A.2.5."""
    sl = m == 3  # Start location
    num_sl = int(sl.sum())
    if num_sl >= 1:  # Multiple possible start locations, choose one at random
        xc, yc, _ = find_max(sl)
    else:  # No start location specified, choose one anywhere without an obstacle
        sl = m == 0
        xc, yc, _ = find_max(sl)
    choose = math.floor(xc.shape[0] * rand() + 1) - 1
    return (int(xc[choose]), int(yc[choose]))


def start_trial(agent, env, rand, fb_first_action="listing"):
    """A.2.5 StartTrial: place the agent on a start cell and choose its first action.

    Dynamic environments count episodes from 1 and regenerate the map (same start and goal)
    when ``EpisodeCount / DynPeriod`` is an integer, before the start cell is drawn.
    ``fb_first_action`` only matters for a stand-alone FB agent (see the module docstring).
    """
    if env["type"] == "S":  # Static Environment
        env["state"] = _choose_start(env["map"], rand)
    if env["type"] == "D":  # Dynamic Environment
        env["episode_count"] = env["episode_count"] + 1
        ec = env["episode_count"]
        dp = env["dyn_period"]
        if (ec / dp) == math.floor(ec / dp):  # Dynamic period has elapsed, change environment
            size_x, size_y = env["size"]
            env["map"] = random_map(size_x, size_y, env["density"], rand, env["start"], env["goal"])
        env["state"] = _choose_start(env["map"], rand)

    p = agent
    if p["type"] == "QL":
        p["state"] = env["state"]
        p["old_state"] = env["state"]
        p["action"] = egreedy(p["V"], p["state"], p["epsilon"], rand)
    if p["type"] == "FQ":
        p["state"] = env["state"]
        p["old_state"] = env["state"]
        p["action"] = fgreedy(p["V"], p["state"], p["epsilon"], rand)
        if p["recency"] is None:
            p["V"] = p["V"] * p["f"]  # Forgetting (after the first action was chosen)
            p["f"] = np.ones(p["V"].shape) * p["mu"]
        else:  # gridjax's trace-based rule: forget the pairs of recency below theta
            p["V"] = np.where(p["r"] < p["recency"][1], p["mu"] * p["V"], p["V"])
    if p["type"] == "FB":
        p["direction"] = -1  # P.Direction = 0
        p["state"] = decode_state(env["state"], env, p)
        p["old_state"] = p["state"]
        # Listing: EGreedy(P.F, P.State, P.Epsilon) with P.State a patch (fails in Matlab).
        temp_state = (decode_feature(p["state"]), 0)  # as the HQ branch: TempState.Y = 1
        if fb_first_action == "listing":
            p["action"] = egreedy(p["F"], temp_state, p["epsilon"], rand)  # always 0
        elif fb_first_action == "hgreedy":
            p["action"] = hgreedy(p["F"], temp_state, p["epsilon"], rand)
        else:
            raise ValueError(f"fb_first_action must be 'listing' or 'hgreedy', got {fb_first_action!r}")
    if p["type"] == "HQ":
        high, low = p["high"], p["low"]
        p["state"] = env["state"]
        p["old_state"] = env["state"]
        high["state"] = reduce_state(env["state"], p["reduction"])
        high["old_state"] = high["state"]
        high["action"] = egreedy(high["V"], high["state"], high["epsilon"], rand)
        low["direction"] = high["action"]
        low["state"] = decode_state(p["state"], env, low)
        temp_state = (decode_feature(low["state"]), 0)  # TempState.X/.Y (Y = 1)
        # EGreedy on the 2-D P.Low.F: size(V,3) = 1 and V(X,1,:) is a scalar -> always 0.
        low["action"] = egreedy(low["F"], temp_state, low["epsilon"], rand)
        p["action"] = low["action"]  # not turned by the direction: the first move is North
    if p["type"] == "PV":
        p["state"] = env["state"]
        p["old_state"] = env["state"]
        p["action"] = pv_action(p["V"], p["state"], env["map"])
    return agent, env


# ---------------------------------------------------------------------------------------
# A.2.10 StepAgent
# ---------------------------------------------------------------------------------------


def _step_fb(p, new_area, reward, rand):
    """A.2.10, the FB branch, with NewState the decoded patch."""
    feature_no = decode_feature(new_area)  # FeatureNumber = DecodeFeature(NewState)
    old_fn = decode_feature(p["state"])  # OldFN = DecodeFeature(P.State)
    t_state = (feature_no, 0)  # TState.X = FeatureNumber; TState.Y = 1
    a_new = hgreedy(p["F"], t_state, p["epsilon"], rand)  # Epsilon-Greedy Action
    a_star = int(np.argmax(p["F"][feature_no, :]))  # Pure Greedy Action
    if p["F"][feature_no, a_star] == p["F"][feature_no, a_new]:
        a_star = a_new
    delta = reward + (p["gamma"] * p["F"][feature_no, a_star]) - p["F"][old_fn, p["action"]]
    p["Fe"][old_fn, p["action"]] = p["Fe"][old_fn, p["action"]] + 1
    p["F"] = p["F"] + p["alpha"] * delta * p["Fe"]
    if a_new == a_star:
        p["Fe"] = p["gamma"] * p["lambda"] * p["Fe"]
    else:
        p["Fe"] = np.zeros(p["F"].shape)
    p["old_state"] = p["state"]
    p["state"] = new_area
    p["action"] = a_new
    return p


def step_agent(agent, new_state, reward, env, rand):
    """A.2.10 StepAgent: learn from the step to ``new_state`` (a position) with ``reward``
    and choose the next action (``agent['action']``, the action the loop executes next).

    PV (Section 4.1, not listed; see the module docstring). p = ``reward`` exactly as
    ``step_env`` returns it, so the environment is built with penalty-signed parameters (e.g.
    obstacle +5, step +1, goal +1 for the text's reading, or FQ's goal -1000). Eq. 4.1 updates
    the state that was left:
    V(s) <- (1 - alpha) V(s) + alpha (p + gamma V(s')), with s' the cell actually reached
    (s itself after a collision); then the next action is ``pv_action`` (Eq. 4.2).
    """
    p = agent
    if p["type"] == "QL":
        ns = new_state
        a_new = egreedy(p["V"], ns, p["epsilon"], rand)  # Epsilon-Greedy Action
        a_star = int(np.argmax(p["V"][ns[0], ns[1], :]))  # Pure Greedy Action
        if p["V"][ns[0], ns[1], a_star] == p["V"][ns[0], ns[1], a_new]:
            a_star = a_new
        s, a = p["state"], p["action"]
        delta = reward + (p["gamma"] * p["V"][ns[0], ns[1], a_star]) - p["V"][s[0], s[1], a]
        p["e"][s[0], s[1], a] = p["e"][s[0], s[1], a] + 1
        p["V"] = p["V"] + p["alpha"] * delta * p["e"]
        if a_new == a_star:  # If action was greedy, update eligibility trace
            p["e"] = p["gamma"] * p["lambda"] * p["e"]
        else:  # otherwise clear it
            p["e"] = np.zeros(p["V"].shape)
        p["old_state"] = p["state"]
        p["state"] = new_state
        p["action"] = a_new
    if p["type"] == "FQ":
        ns = new_state
        a_new = fgreedy(p["V"], ns, p["epsilon"], rand)
        a_star = int(np.argmin(p["V"][ns[0], ns[1], :]))
        if p["V"][ns[0], ns[1], a_star] == p["V"][ns[0], ns[1], a_new]:
            a_star = a_new
        s, a = p["state"], p["action"]
        delta = reward + (p["gamma"] * p["V"][ns[0], ns[1], a_star]) - p["V"][s[0], s[1], a]
        p["e"][s[0], s[1], a] = p["e"][s[0], s[1], a] + 1
        p["f"][s[0], s[1], a] = 1
        if p["recency"] is not None:  # a replacing trace: decay every pair, then set (s, a)
            p["r"] = p["recency"][0] * p["r"]
            p["r"][s[0], s[1], a] = 1
        p["V"] = p["V"] + p["alpha"] * delta * p["e"]
        if a_new == a_star:
            p["e"] = p["gamma"] * p["lambda"] * p["e"]
        else:
            p["e"] = np.zeros(p["V"].shape)
        p["old_state"] = p["state"]
        p["state"] = new_state
        p["action"] = a_new
    if p["type"] == "FB":
        # The listing's FB branch expects the decoded patch; decode the position here,
        # as StepAgent's HQ branch does for P.Low (NewLow = DecodeState(NewState, E, P.Low)).
        _step_fb(p, decode_state(new_state, env, p), reward, rand)
    if p["type"] == "HQ":
        high, low = p["high"], p["low"]
        new_high = reduce_state(new_state, p["reduction"])
        # Learning for the high level only if the high-level state has changed
        if new_high[0] != high["state"][0] or new_high[1] != high["state"][1]:
            g = get_goal(env)
            red_goal = reduce_state(g, p["reduction"])
            if new_high[0] == red_goal[0] and new_high[1] == red_goal[1]:
                reward = env["goal_rew"]
            step_agent(high, new_high, reward, env, rand)
            low["direction"] = high["action"]
            # P.High.State is already NewHigh here, so this is 0 (quirk 4)
            low_reward_mod = float(np.max(high["V"][new_high[0], new_high[1], :])) - float(
                np.max(high["V"][high["state"][0], high["state"][1], :])
            )
        else:
            low_reward_mod = 0
        low_reward = 5 * reward + int(low["direction"] == low["action"]) + low_reward_mod
        new_low = decode_state(new_state, env, low)
        _step_fb(low, new_low, low_reward, rand)
        p["old_state"] = p["state"]
        p["state"] = new_state
        p["action"] = low["action"] + low["direction"]  # P.Low.Action + P.Low.Direction - 1
    if p["type"] == "PV":
        s, s2 = p["state"], new_state
        p["V"][s[0], s[1]] = (1 - p["alpha"]) * p["V"][s[0], s[1]] + p["alpha"] * (
            reward + p["gamma"] * p["V"][s2[0], s2[1]]
        )  # Eq. 4.1, p = reward
        p["old_state"] = p["state"]
        p["state"] = new_state
        p["action"] = pv_action(p["V"], new_state, env["map"])
    return agent


def end_episode(agent):
    """After each episode: Eq. 4.3 V <- mu V for PV; nothing for the listing's agents (FQ
    forgets in StartTrial)."""
    if agent["type"] == "PV":
        agent["V"] = agent["mu"] * agent["V"]
    return agent


# ---------------------------------------------------------------------------------------
# The Section 4.1 penalty-value agent: action rule and initial values
# ---------------------------------------------------------------------------------------


def pv_action(v, state, m):
    """Eq. 4.2: argmin over a = N, E, S, W of 100*O(S') + V(S'), first index on ties.
    O(S') = 1 when the move would leave the grid or enter an obstacle (map code 1), and then
    S' is the current cell (where the agent would stay); start and goal cells are free."""
    size_x, size_y = m.shape
    x, y = state
    pen = np.zeros(4)
    for a in range(4):
        i, j = decode_action(a)
        xn, yn = x + i, y + j
        if xn < 0 or yn < 0 or xn > size_x - 1 or yn > size_y - 1 or m[xn, yn] == 1:
            o = 1
            xn, yn = x, y
        else:
            o = 0
        pen[a] = 100 * o + v[xn, yn]
    return int(np.argmin(pen))


def manhattan_distance(shape, goal):
    """|x - gx| + |y - gy| for every cell, as float64 (obstacles ignored)."""
    xs, ys = np.indices(shape)
    return (np.abs(xs - goal[0]) + np.abs(ys - goal[1])).astype(np.float64)


def bfs_distance(m, goal=None):
    """Shortest path length in moves from every cell to the goal, through non-obstacle cells
    (codes 0, 2, 3). Obstacle cells and cells with no path get H*W (a "far" value; they are
    only ever entered when a dynamic map frees them). ``goal`` defaults to the map's goal."""
    m = np.asarray(m)
    size_x, size_y = m.shape
    if goal is None:
        gx, gy = matlab_find(m == 2)
        goal = (int(gx[0]), int(gy[0]))
    far = size_x * size_y
    d = np.full(m.shape, -1, dtype=np.int64)
    d[goal] = 0
    frontier = [goal]
    while frontier:
        nxt = []
        for x, y in frontier:
            for a in range(4):
                i, j = decode_action(a)
                xn, yn = x + i, y + j
                if 0 <= xn < size_x and 0 <= yn < size_y and m[xn, yn] != 1 and d[xn, yn] < 0:
                    d[xn, yn] = d[x, y] + 1
                    nxt.append((xn, yn))
        frontier = nxt
    d[d < 0] = far
    return d.astype(np.float64)


# ---------------------------------------------------------------------------------------
# A.3.1-A.3.3 the episode loop
# ---------------------------------------------------------------------------------------


def run_trial(
    kind,
    grid,
    env_params,
    agent_params,
    n_episodes,
    max_steps,
    rand,
    params2=None,
    dynamic=None,
    end_at_goal_block=None,
    fb_first_action="listing",
):
    """One trial as the A.3 scripts run it: InitEnvironment, InitAgent, then per episode
    StartTrial and the loop StepEnv -> StepAgent -> goal test -> NumSteps += 1 -> cap test
    (``NumSteps > MaxSteps``, so a capped episode counts max_steps + 1 steps).

    kind: 'QL', 'FQ', 'FB', 'HQ' or 'PV'. grid: the map (codes 0..3); for a dynamic trial only
    its shape is used. env_params = (obstacle_penalty, step_penalty, goal_reward).
    agent_params / params2: as ``init_agent``; for PV, params2 may also be None or 'bfs'
    (BFS distance to the goal on the map right after InitEnvironment) or 'manhattan'.
    dynamic: None (static, A.2.1 'S') or (period, density) (A.2.1 'D': start and goal drawn
    with ``rand``, the map regenerated every ``period`` episodes counted from 1).
    end_at_goal_block: None = the listing's rule (HQ: its reduced state equals the goal's,
    A.3.3; others: the goal cell); False = the goal cell; True = the block of HQ's R; an int
    R = the block of size R for any kind.

    Returns a dict: 'steps' (int array, one per episode), 'actions' (per episode, the list of
    executed actions, 0-based; HQ's may be 4..6), 'positions' (per episode, the start and
    every position after each step: len = steps + 1), 'starts', 'maps' (the map of each
    episode), 'optimal_dist' (OptLength of the scripts), 'agent' (the final agent dict:
    'V' (H, W, 4) for QL/FQ, 'F' (2**(F*F), 4) for FB, 'high'/'low' for HQ, 'V' (H, W) for
    PV) and 'env' (the final environment dict).
    """
    if kind not in KINDS:
        raise ValueError(f"run_trial: kind must be one of {KINDS}, got {kind!r}")
    grid = np.asarray(grid, dtype=np.int64)
    if dynamic is None:
        if int((grid == 2).sum()) != 1:
            raise ValueError("run_trial: a static map needs exactly one goal cell (code 2)")
        env = init_environment("S", grid, tuple(env_params))
    else:
        env = init_environment("D", grid, tuple(env_params) + tuple(dynamic), rand)
    # OptLength = OptimalDist(E); without a start cell the listing returns -1 (after MaxDist passes)
    opt_length = optimal_dist(env["map"]) if (env["map"] == 3).any() else -1

    if kind == "PV" and (params2 is None or isinstance(params2, str)):
        goal = get_goal(env)
        if params2 is None or params2 == "bfs":
            params2 = bfs_distance(env["map"], goal)
        elif params2 == "manhattan":
            params2 = manhattan_distance(env["map"].shape, goal)
        else:
            raise ValueError(f"run_trial: PV params2 must be an array, 'bfs' or 'manhattan', got {params2!r}")
    q = init_agent(kind, env["size"], agent_params, params2)

    if end_at_goal_block is None:
        block = q["reduction"] if kind == "HQ" else None
    elif end_at_goal_block is True:
        if kind != "HQ":
            raise ValueError("run_trial: end_at_goal_block=True needs an HQ agent; give an int R")
        block = q["reduction"]
    elif end_at_goal_block is False:
        block = None
    else:
        block = int(end_at_goal_block)

    num_steps = np.zeros(n_episodes, dtype=np.int64)
    all_actions, all_positions, starts, maps = [], [], [], []
    for episode in range(n_episodes):
        start_trial(q, env, rand, fb_first_action)
        starts.append(env["state"])
        maps.append(env["map"])
        a = q["action"]
        actions, positions = [], [env["state"]]
        end_episode_flag = 0
        while end_episode_flag == 0:
            new_state, reward = step_env(
                env["map"], env["state"], a, env["obs_pen"], env["step_pen"], env["goal_rew"]
            )
            env["state"] = new_state  # StepEnv sets E.State
            actions.append(a)
            positions.append(new_state)
            step_agent(q, new_state, reward, env, rand)
            a = q["action"]
            g = get_goal(env)
            # Q.State is the position for QL/FQ/HQ/PV; for FB it is a patch, use E.State
            here = env["state"] if kind == "FB" else q["state"]
            if block is None:
                if here[0] == g[0] and here[1] == g[1]:
                    end_episode_flag = 1
            else:
                red_goal = reduce_state(g, block)
                red_act = reduce_state(here, block)
                if red_act[0] == red_goal[0] and red_act[1] == red_goal[1]:
                    end_episode_flag = 1
            num_steps[episode] = num_steps[episode] + 1
            if num_steps[episode] > max_steps:
                end_episode_flag = 1
        end_episode(q)
        all_actions.append(actions)
        all_positions.append(positions)
    return {
        "steps": num_steps,
        "actions": all_actions,
        "positions": all_positions,
        "starts": starts,
        "maps": maps,
        "optimal_dist": int(opt_length),
        "agent": q,
        "env": env,
    }
