"""The scales the pipeline and the experiments run at, in one table, so that a scale
means the same data, model, training and evaluation everywhere.

``smoke``: minutes (the integration tests run it); ``cpu``: a few hours on 2 cores;
``paper``: the paper's 5000 episodes, config and 400k steps, on GPUs.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Scale:
    random_episodes: int
    grasp_episodes: int
    shards: int  # collection shards (array-job tasks on a cluster)
    config: str
    pretrain_steps: int  # a model trained from scratch: the pipeline's pre-training, the experiments' models
    finetune_steps: int
    batch_size: int
    processes: str  # torchrun --nproc_per_node ("gpu": all GPUs)
    precision: str
    eval_samples: int
    eval_sequences: int
    fvd_samples: int | None  # generated clips per sequence for FVD; None: all samples
    planner: list[str]

    def evaluation(self) -> list[str]:
        """The evaluate-vpgo flags of this scale."""
        fvd = ["--fvd-samples", str(self.fvd_samples)] if self.fvd_samples else []
        return ["--samples", str(self.eval_samples), "--sequences", str(self.eval_sequences), *fvd]


SCALES = {
    "smoke": Scale(6, 6, 2, "tiny", 4, 4, 2, "2", "fp32", 2, 3, 1,
                   ["--planner", "cem", "--samples", "8", "--iterations", "1", "--max-steps", "1"]),
    "cpu": Scale(500, 500, 1, "small", 2000, 2000, 16, "1", "auto", 20, 256, 2, ["--planner", "semantic"]),
    "paper": Scale(5000, 5000, 1, "paper", 400_000, 100_000, 16, "gpu", "auto", 100, 256, None,
                   ["--planner", "semantic", "--samples", "64", "--model-samples", "4", "--device", "cuda"]),
}
