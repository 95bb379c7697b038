"""NumPy reference of the thesis's environment functions, written line by line from
Appendix A (A.2.2 RandomMap, A.2.3 OptimalDist, A.2.8 StepEnv, A.2.9 DecodeAction,
A.2.11 ReduceState, A.2.13 GetArea).

The only changes from the Matlab listing are 1-based to 0-based indices: rows and columns
run 0..H-1 and 0..W-1, the actions North, East, South, West are 0..3 (the listing's 1..4; any
other value, like the listing's 0 and 5..7, is "no move"), and a GetArea direction of -1 is
the listing's 0 (a patch centred on the agent). ``rand`` is any callable returning a uniform
float in [0, 1), so a test can drive it.

This file is the oracle for the tests: keep it a transcription, not an implementation.
"""

import math

import numpy as np


def random_map(size_x, size_y, density, rand, start=None, goal=None, stats=None):
    """A.2.2 RandomMap. ``stats`` (a dict), when given, receives ``attempts`` (maps drawn,
    rejected ones included) and ``blobs`` (blobs drawn for the accepted map)."""
    num_filled = size_x * size_y * density
    max_blob_size = math.ceil(num_filled / 16)
    attempts = 0
    done = 0
    while done == 0:
        attempts += 1
        blobs = 0
        m = np.zeros((size_x, size_y), dtype=np.int64)
        cfill = 0
        while cfill < num_filled:
            blob_x = math.floor(rand() * size_x + 1) - 1
            blob_y = math.floor(rand() * size_y + 1) - 1
            blob_size = math.floor(rand() * max_blob_size + 1)
            width = math.floor(math.sqrt(blob_size))
            blobs += 1
            for x in range(blob_x, blob_x + width + 1):
                for y in range(blob_y, blob_y + width + 1):
                    if x <= size_x - 1 and y <= size_y - 1:
                        if m[x, y] == 0:
                            cfill = cfill + 1
                            m[x, y] = 1
        if start is None:
            sx = math.floor(rand() * size_x + 1) - 1
            sy = math.floor(rand() * size_y + 1) - 1
            m[sx, sy] = 3
        else:
            m[start[0], start[1]] = 3
        if goal is None:
            sx = math.floor(rand() * size_x + 1) - 1
            sy = math.floor(rand() * size_y + 1) - 1
            m[sx, sy] = 2
        else:
            m[goal[0], goal[1]] = 2
        if optimal_dist(m) > -1:
            done = 1
    if stats is not None:
        stats["attempts"] = attempts
        stats["blobs"] = blobs
    return m


def optimal_dist(m):
    """A.2.3 OptimalDist: repeated in-place passes over the map from the start cells.
    (Nested lists rather than NumPy arrays only for speed: element access is the hot path.)"""
    m = np.asarray(m)
    sl = (m == 3).tolist()
    gl = (m == 2).tolist()
    ol = (m == 1).tolist()
    max_x, max_y = m.shape
    max_dist = max_x * max_y
    sm = [[max_dist + 1 - (max_dist + 1) * sl[x][y] for y in range(max_y)]
          for x in range(max_x)]
    done = 0
    f = [0, 0, 0, 0]
    passes = 0
    od = -1
    while done == 0:
        passes = passes + 1
        for x in range(max_x):
            for y in range(max_y):
                if ol[x][y] == 0 and sm[x][y] > max_dist:
                    f[0] = sm[x - 1][y] if x > 0 else max_dist + 1
                    f[1] = sm[x + 1][y] if x < max_x - 1 else max_dist + 1
                    f[2] = sm[x][y - 1] if y > 0 else max_dist + 1
                    f[3] = sm[x][y + 1] if y < max_y - 1 else max_dist + 1
                    sm[x][y] = min(f) + 1
                if sm[x][y] < max_dist and gl[x][y] == 1:
                    done = 1
                    od = sm[x][y]
                if passes > max_dist:
                    done = 1
                    od = -1
    return int(od)


def decode_action(action):
    """A.2.9 DecodeAction: (row change, column change); anything but 0..3 is no move."""
    i, j = 0, 0
    if action == 0:  # North
        i, j = -1, 0
    if action == 1:  # East
        i, j = 0, 1
    if action == 2:  # South
        i, j = 1, 0
    if action == 3:  # West
        i, j = 0, -1
    return i, j


def step_env(m, state, action, obs_pen, step_pen, goal_rew):
    """A.2.8 StepEnv: returns (new state, reward)."""
    i, j = decode_action(action)
    size_x, size_y = m.shape
    xp, yp = state
    xn = xp + i
    yn = yp + j
    if xn < 0 or yn < 0 or xn > size_x - 1 or yn > size_y - 1:
        reward = obs_pen
        xn, yn = xp, yp
    elif m[xn, yn] == 1:
        reward = obs_pen
        xn, yn = xp, yp
    elif m[xn, yn] == 2:
        reward = goal_rew
    else:
        reward = step_pen
    return (xn, yn), reward


def reduce_state(state, r):
    """A.2.11 ReduceState: ceil(X/R) in 1-based indices is floor(x/R) in 0-based ones."""
    return (math.ceil((state[0] + 1) / r) - 1, math.ceil((state[1] + 1) / r) - 1)


def get_area(m, state, direction, fsize):
    """A.2.13 GetArea. ``direction`` is -1 (centred) or an action 0..3."""
    fsize = 1 + 2 * math.floor(fsize / 2)
    i, j = decode_action(direction)
    xs, ys = m.shape
    temp = np.ones((xs + 2 * fsize, ys + 2 * fsize), dtype=np.int64)
    temp[fsize:fsize + xs, fsize:fsize + ys] = m
    temp = temp - (temp == 3) * 3
    temp = temp - (temp == 2) * 2
    x, y = state[0] + 1, state[1] + 1  # 1-based, so the bounds below read as printed
    if i == 0:
        xbl, xbh = x - fsize // 2 + fsize, x + fsize // 2 + fsize
    if i == 1:
        xbl, xbh = x + 1 + fsize, x + fsize + fsize
    if i == -1:
        xbl, xbh = x - fsize + fsize, x - 1 + fsize
    if j == 0:
        ybl, ybh = y - fsize // 2 + fsize, y + fsize // 2 + fsize
    if j == 1:
        ybl, ybh = y + 1 + fsize, y + fsize + fsize
    if j == -1:
        ybl, ybh = y - fsize + fsize, y - 1 + fsize
    a = temp[xbl - 1:xbh, ybl - 1:ybh]
    num_rots = (direction + 1) - 1
    for _ in range(num_rots):
        a = np.rot90(a)
    return a


def feature_number(area):
    """The feature index of a patch: its cells read column-major (Matlab's ``A(:)``) as the
    bits of a binary number, least significant first. The thesis never lists DecodeFeature;
    this is gridjax's documented choice, 0-based."""
    bits = np.asarray(area).flatten(order="F")
    return int(sum(int(b) << k for k, b in enumerate(bits)))
