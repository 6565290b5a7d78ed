"""Atomic file writes (a partial file is never visible under its final name), paths as
results record them, and the software version files record."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from importlib.metadata import version
from pathlib import Path

PACKAGE = "vpgo-foresight"
SOFTWARE_VERSION = f"{PACKAGE} {version(PACKAGE)}"  # from the installed package's metadata


@contextmanager
def atomic_write(path: str | Path) -> Iterator[Path]:
    """Yield a hidden temporary path beside ``path``; rename it to ``path`` when the block succeeds.

    The temporary name is ``.{name}.{random}.tmp`` and is removed if the block fails.
    The file gets the usual permissions (0666 less the umask), not mkstemp's 0600.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


REPOSITORY = Path(__file__).resolve().parents[1]


def recorded_path(path: str | Path | None) -> str | None:
    """``path`` as results record it: relative to the repository when inside it, so committed
    results do not name the machine that made them."""
    if path is None:
        return None
    resolved = Path(path).resolve()
    return str(resolved.relative_to(REPOSITORY)) if resolved.is_relative_to(REPOSITORY) else str(path)


class PathArgumentError(ValueError):
    """A path given on the command line that names the wrong kind of thing; the message says
    which flag, which path and what was expected."""


def _nearest_existing(path: Path) -> Path:
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def _check_creatable(flag: str, path: Path, what: str) -> None:
    ancestor = _nearest_existing(path.absolute())
    if not ancestor.is_dir():
        raise PathArgumentError(f"{flag} {path}: {ancestor} is a file, so {what} cannot be made there")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise PathArgumentError(f"{flag} {path}: {ancestor} cannot be written; expected {what} in a writable place")


def output_folder(flag: str, path: str | Path) -> Path:
    """``path`` if it is a folder, or can become one (missing parents are made when it is written)."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise PathArgumentError(f"{flag} {path}: exists and is not a folder; expected a folder (new or existing)")
    _check_creatable(flag, path, "a folder")
    return path


def output_file(flag: str, path: str | Path) -> Path:
    """``path`` if a file can be written there (missing parents are made when it is written)."""
    path = Path(path)
    if path.is_dir():
        raise PathArgumentError(f"{flag} {path}: is a folder; expected a file path")
    _check_creatable(flag, path, "a file")
    return path


def _existing(flag: str, path: str | Path, folder: bool, expected: str) -> Path:
    path = Path(path)
    kind, other = ("folder", "file") if folder else ("file", "folder")
    if path.exists() and path.is_dir() != folder:
        raise PathArgumentError(f"{flag} {path}: is a {other}; expected {expected}")
    if not path.exists():
        raise PathArgumentError(f"{flag} {path}: no such {kind}; expected {expected}")
    return path


def input_file(flag: str, path: str | Path, what: str) -> Path:
    """``path`` if it is an existing file; ``what`` names the expected content."""
    return _existing(flag, path, False, what)


def input_folder(flag: str, path: str | Path, what: str) -> Path:
    """``path`` if it is an existing folder; ``what`` names the expected content."""
    return _existing(flag, path, True, f"a folder of {what}")


def input_path(flag: str, path: str | Path, what: str) -> Path:
    """``path`` if it exists, as a file or a folder of ``what``."""
    path = Path(path)
    if not path.exists():
        raise PathArgumentError(f"{flag} {path}: no such file or folder; expected {what} or a folder of them")
    return path
