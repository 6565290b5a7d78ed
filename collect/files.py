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
