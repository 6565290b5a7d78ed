import sim  # noqa: F401  (first: sim sets MUJOCO_GL before anything imports MuJoCo)

from pathlib import Path  # noqa: E402

import pytest  # noqa: E402


@pytest.fixture(scope="session")
def episode_dir(tmp_path_factory) -> Path:
    """Two real grasp episodes collected in the simulator (seeds 0 and 1)."""
    from collect.episode_file import write_episode
    from collect.policies import grasp_episode
    from sim import PandaHeapEnv

    out = tmp_path_factory.mktemp("episodes")
    env = PandaHeapEnv()
    for seed in range(2):
        write_episode(out / f"episode_{seed:06d}.hdf5", grasp_episode(env, seed))
    return out


@pytest.fixture(scope="session")
def tiny_checkpoint(tmp_path_factory) -> Path:
    """An untrained ``tiny`` VP-GO saved the way train-vpgo saves it (weights and config)."""
    from dataclasses import asdict

    import torch

    from vpgo.checkpoint import save_checkpoint
    from vpgo.model import CONFIGS, VPGO

    torch.manual_seed(0)
    model = VPGO(CONFIGS["tiny"])
    path = tmp_path_factory.mktemp("tiny") / "tiny.pt"
    return save_checkpoint(path, {"model": model.state_dict(), "model_config": asdict(model.cfg), "step": 0})
