"""One line describing the machine a benchmark ran on, stored beside its numbers."""

import os
import platform


def machine() -> str:
    import torch

    device = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "no GPU"
    return (f"{platform.machine()}, {os.cpu_count()} cores, {device}, Python {platform.python_version()}, "
            f"torch {torch.__version__}")
