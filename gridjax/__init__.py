"""gridjax: tabular reinforcement learning on gridworlds as pure, jit-compiled JAX functions."""

from importlib.metadata import PackageNotFoundError, version

from gridjax import agents, features, maps, metrics
from gridjax.env import EnvParams, EnvState, GridWorld
from gridjax.pool import run_trial, run_trials
from gridjax.trial import TrialResult

try:
    __version__ = version("gridjax")
except PackageNotFoundError:  # running from a checkout that was not installed
    __version__ = "0.0.0"

__all__ = ["EnvParams", "EnvState", "GridWorld", "TrialResult", "agents", "features", "maps",
           "metrics", "run_trial", "run_trials", "__version__"]
