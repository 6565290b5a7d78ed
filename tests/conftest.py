import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports MuJoCo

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
