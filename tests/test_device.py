import os
import subprocess
import sys

import pytest

from vpgo.device import Hardware, resolve_precision

AMX = Hardware("AVX512", amx=True, avx512_bf16=True, cuda_bf16=False)
AVX512_BF16 = Hardware("AVX512", amx=False, avx512_bf16=True, cuda_bf16=False)
AVX2 = Hardware("AVX2", amx=False, avx512_bf16=False, cuda_bf16=False)
AVX2_WITH_AMPERE = Hardware("AVX2", amx=False, avx512_bf16=False, cuda_bf16=True)
AVX2_WITH_OLD_GPU = Hardware("AVX2", amx=False, avx512_bf16=False, cuda_bf16=False)


@pytest.mark.parametrize("hardware, device, expected", [
    (AMX, "cpu", "bf16"), (AVX512_BF16, "cpu", "bf16"), (AVX2, "cpu", "fp32"),
    (AVX2_WITH_AMPERE, "cuda", "bf16"), (AVX2_WITH_AMPERE, "cpu", "fp32"), (AVX2_WITH_OLD_GPU, "cuda", "fp32"),
    (AMX, "cuda", "fp32"),  # the GPU decides on the GPU
])
def test_auto_precision_is_bf16_only_where_the_hardware_computes_in_it(hardware, device, expected):
    chosen = resolve_precision("auto", device, hardware)
    assert chosen.name == expected and chosen.reason.startswith("auto: ")
    assert ("does not compute" in chosen.reason) == (expected == "fp32")


def test_explicit_precisions_are_kept_and_emulated_bf16_warns():
    with pytest.warns(UserWarning, match="bf16 is emulated there, expect it 10-20x slower"):
        assert resolve_precision("bf16", "cpu", AVX2).name == "bf16"
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # native: no warning
        assert resolve_precision("bf16", "cpu", AMX).name == "bf16"
        assert resolve_precision("fp32", "cpu", AMX).name == "fp32"
    with pytest.raises(ValueError, match="--precision must be one of"):
        resolve_precision("int8", "cpu", AVX2)


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="no CPU affinity on this platform")
def test_worker_count_follows_the_affinity_mask_not_the_machine():
    # A child restricted to one CPU, as taskset, cgroups and Slurm restrict a job.
    code = ("import os; os.sched_setaffinity(0, {min(os.sched_getaffinity(0))}); "
            "from collect.runner import CollectConfig, usable_cpus; "
            "print(usable_cpus(), CollectConfig(n=1, out='.').workers)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.split() == ["1", "1"]
