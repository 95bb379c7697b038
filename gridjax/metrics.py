"""The thesis's performance measures (§6.1, Table 6.1) and the statistics it lacks.

From ``steps[trial, episode]``:
- average time to completion: mean steps per episode over all trials and episodes;
- best performance: the least value of the learning curve (steps per episode averaged over
  trials), and the episode (1-based) that first reaches it: "episodes to reach best";
- the same per trial (each trial's least steps and the episode that first reaches it),
  averaged over trials;
- 95 % confidence intervals over trials (normal approximation, trials independent) and
  the share of episodes that hit the step cap.
"""

from __future__ import annotations

import numpy as np

__all__ = ["confidence_interval", "summarise", "Z_95"]

Z_95 = 1.959963984540054


def confidence_interval(samples, axis: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The 95 % confidence interval of the mean over ``axis`` (normal approximation,
    samples independent): ``(low, high)``, NaN with a single sample."""
    samples = np.asarray(samples, dtype=float)
    n = samples.shape[axis]
    mean = samples.mean(axis=axis)
    half = Z_95 * samples.std(axis=axis, ddof=1) / np.sqrt(n) if n > 1 else np.nan
    return mean - half, mean + half


def _interval(per_trial: np.ndarray) -> tuple[float, float]:
    low, high = confidence_interval(per_trial)
    return float(low), float(high)


def summarise(steps, optimal, cap: int | None = None) -> dict:
    """Table 6.1's measures for one point. ``steps``: int[trials, episodes]; ``optimal``:
    int[trials], each trial's optimal distance; ``cap``: the step count of a capped episode
    (max_steps, or max_steps + 1 as the listing counts), for the capped share."""
    steps = np.asarray(steps, dtype=float)
    if steps.ndim != 2 or steps.shape[0] < 1 or steps.shape[1] < 1:
        raise ValueError(f"steps: expected [trials, episodes] with at least one of each, got "
                         f"shape {steps.shape}")
    curve = steps.mean(axis=0)
    per_trial_mean = steps.mean(axis=1)
    per_trial_best = steps.min(axis=1)
    per_trial_episode = steps.argmin(axis=1) + 1.0
    optimal = np.asarray(optimal, dtype=float)
    summary = {
        "trials": steps.shape[0],
        "episodes": steps.shape[1],
        "average_time": float(steps.mean()),
        "average_time_ci": _interval(per_trial_mean),
        "best_performance": float(curve.min()),
        "episodes_to_best": int(curve.argmin() + 1),
        "trial_best_performance": float(per_trial_best.mean()),
        "trial_best_performance_ci": _interval(per_trial_best),
        "trial_episodes_to_best": float(per_trial_episode.mean()),
        "trial_episodes_to_best_ci": _interval(per_trial_episode),
        "optimal_distance": float(optimal.mean()),
    }
    if cap is not None:
        summary["capped_share"] = float((steps >= cap).mean())
    return summary
