"""The installed package's version, or 0.0.0 when run from a checkout not installed."""

from importlib.metadata import PackageNotFoundError, version

__all__ = ["__version__"]

try:
    __version__ = version("gridjax")
except PackageNotFoundError:
    __version__ = "0.0.0"
