"""What a benchmark records beside its numbers: the machine it ran on and the command that ran it."""

import os
import platform
import shlex
import sys
from pathlib import Path


def machine() -> str:
    import torch

    device = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "no GPU"
    return (f"{platform.machine()}, {os.cpu_count()} cores, {device}, Python {platform.python_version()}, "
            f"torch {torch.__version__}")


def invocation() -> str:
    """This run as a user types it: ``python -m benchmarks.NAME ARGS`` (or the script's path)."""
    spec = getattr(sys.modules["__main__"], "__spec__", None)
    target = ["-m", spec.name] if spec is not None else [Path(sys.argv[0]).as_posix()]
    return shlex.join(["python", *target, *sys.argv[1:]])
