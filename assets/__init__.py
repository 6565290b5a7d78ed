"""Data files shipped with the package (robot parameters)."""

from importlib.resources import files
from pathlib import Path


def path(name: str) -> Path:
    """Absolute path of the shipped asset ``name``."""
    return Path(str(files(__name__).joinpath(name)))
