"""What a benchmark records beside its numbers: the machine it ran on and the command that ran it.

CPUs of one cloud kind differ (FACTS section 1): the same plan took 5-7 s with bf16 on a
CPU with AMX and 174 s on one with only AVX2, so the CPU model and its vector and bf16
units go with every figure.
"""

import platform
import shlex
import sys
from pathlib import Path


def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo on Linux, else what platform reports)."""
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        for line in cpuinfo.read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return platform.processor() or platform.machine()


def machine_record() -> dict:
    """The machine as a benchmark JSON records it."""
    import torch

    from collect.runner import usable_cpus
    from vpgo.device import detect_hardware

    hardware = detect_hardware()
    return {"cpu": cpu_model(), "arch": platform.machine(), "usable_cpus": usable_cpus(),
            "cpu_capability": hardware.cpu_capability, "amx": hardware.amx, "avx512_bf16": hardware.avx512_bf16,
            "gpu": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
            "torch_threads": torch.get_num_threads(), "python": platform.python_version(), "torch": torch.__version__}


def machine() -> str:
    """The machine in one line, for tables and summaries."""
    import torch

    from collect.runner import usable_cpus
    from vpgo.device import detect_hardware

    device = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "no GPU"
    return (f"{cpu_model()} ({platform.machine()}, {detect_hardware().describe()}), {usable_cpus()} usable cores, "
            f"{device}, Python {platform.python_version()}, torch {torch.__version__}")


def invocation() -> str:
    """This run as a user types it: ``python -m benchmarks.NAME ARGS`` (or the script's path)."""
    spec = getattr(sys.modules["__main__"], "__spec__", None)
    target = ["-m", spec.name] if spec is not None else [Path(sys.argv[0]).as_posix()]
    return shlex.join(["python", *target, *sys.argv[1:]])
