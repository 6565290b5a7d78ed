"""Which device and which precision a command runs on.

bf16 autocast is fast only where the hardware computes in bf16: CUDA GPUs that support it
and CPUs with AMX or AVX512-BF16. Elsewhere PyTorch emulates it: a 2-core AVX2 CPU planned
19x slower in bf16 than in fp32 (FACTS section 1), so ``auto`` chooses fp32 there.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import torch

PRECISIONS = ("auto", "fp32", "bf16", "fp16")
DTYPES = {"fp32": None, "bf16": torch.bfloat16, "fp16": torch.float16}


def resolve_device(name: str, local_rank: int = 0) -> torch.device:
    """``auto`` (CUDA when available, else CPU), ``cpu`` or ``cuda`` (this process's GPU)."""
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda":
        if not torch.cuda.is_available():
            raise ValueError("--device cuda: no CUDA device is available to this torch")
        return torch.device("cuda", local_rank)
    return torch.device("cpu")


@dataclass(frozen=True)
class Hardware:
    """What decides the precision: the CPU's vector units and bf16 support, and the GPU's."""

    cpu_capability: str  # torch.backends.cpu.get_cpu_capability(): AVX2, AVX512, ...
    amx: bool  # AMX tiles (bf16 matrix multiply)
    avx512_bf16: bool
    cuda_bf16: bool  # the CUDA device computes in bf16 (Ampere and later)

    @property
    def cpu_bf16(self) -> bool:
        return self.amx or self.avx512_bf16

    def describe(self) -> str:
        flags = [name for name, on in (("AMX", self.amx), ("AVX512-BF16", self.avx512_bf16)) if on]
        return f"{self.cpu_capability}{', ' + ', '.join(flags) if flags else ', no native bf16'}"


def detect_hardware() -> Hardware:
    return Hardware(cpu_capability=torch.backends.cpu.get_cpu_capability(), amx=torch.cpu._is_amx_tile_supported(),
                    avx512_bf16=torch.cpu._is_avx512_bf16_supported(),
                    cuda_bf16=torch.cuda.is_available() and torch.cuda.is_bf16_supported())


@dataclass(frozen=True)
class Precision:
    name: str  # fp32 | bf16 | fp16
    reason: str  # why, for logs and result files

    @property
    def dtype(self) -> torch.dtype | None:
        """The autocast dtype; None for fp32 (no autocast)."""
        return DTYPES[self.name]


def resolve_precision(requested: str, device: torch.device | str, hardware: Hardware | None = None) -> Precision:
    """``requested`` (``PRECISIONS``) on ``device``: ``auto`` is bf16 where the hardware computes
    in it, else fp32. An explicit bf16 on a CPU without native bf16 warns of the emulation."""
    if requested not in PRECISIONS:
        raise ValueError(f"--precision must be one of {PRECISIONS}, got {requested!r}")
    hardware = hardware or detect_hardware()
    on_cuda = torch.device(device).type == "cuda"
    native = hardware.cuda_bf16 if on_cuda else hardware.cpu_bf16
    where = "the GPU" if on_cuda else f"the CPU ({hardware.describe()})"
    if requested == "auto":
        name = "bf16" if native else "fp32"
        return Precision(name, f"auto: {where} {'computes' if native else 'does not compute'} in bf16")
    if requested == "bf16" and not native:
        warnings.warn(f"--precision bf16 on {where}: bf16 is emulated there, expect it 10-20x slower than fp32 "
                      "(use --precision auto)", stacklevel=2)
    return Precision(requested, "requested")

