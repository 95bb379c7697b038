"""gridjax: tabular reinforcement learning on gridworlds as pure, jit-compiled JAX functions."""

from gridjax import agents, features, maps, metrics
from gridjax.env import EnvParams, EnvState, GridWorld
from gridjax.pool import run_trial, run_trials
from gridjax.trial import TrialResult
from gridjax.version import __version__

__all__ = ["EnvParams", "EnvState", "GridWorld", "TrialResult", "agents", "features", "maps",
           "metrics", "run_trial", "run_trials", "__version__"]
