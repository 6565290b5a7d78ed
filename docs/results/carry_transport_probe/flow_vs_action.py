"""How much of a moving object's motion a linear function of the action explains: over 300
training windows of whole actions, the mean flow of the pixels moving a pixel or more per step,
fitted by least squares from the action (and the robot state).

    python docs/results/carry_transport_probe/flow_vs_action.py DATA
"""

import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from collect.dataset import EpisodeDataset  # noqa: E402


def main(data: str) -> None:
    windows = EpisodeDataset([data], "train", 2, 43, (48, 64), object_flow=True, starts="action")
    inputs, flows = [], []
    for index in np.random.default_rng(0).choice(len(windows), 300, replace=False):
        item = windows[int(index)]
        flow = item["object_flow"].nan_to_num()  # (T - 1, 2, H, W), pixels
        for step, moving in enumerate(flow.norm(dim=1) > 1.0):
            if moving.sum() >= 5:
                flows.append(flow[step][:, moving].mean(1).numpy())
                inputs.append(np.r_[item["actions"][step].numpy(), item["states"][step].numpy()])
    inputs, flows = np.array(inputs), np.array(flows)
    print(f"{len(flows)} steps with a moving object; mean flow {np.linalg.norm(flows, axis=1).mean():.2f} px")
    for name, columns in (("action", slice(0, 5)), ("action and state", slice(None))):
        design = np.c_[inputs[:, columns], np.ones(len(inputs))]
        residual = flows - design @ np.linalg.lstsq(design, flows, rcond=None)[0]
        r2 = 1 - (residual ** 2).sum() / ((flows - flows.mean(0)) ** 2).sum()
        print(f"{name}: residual {np.linalg.norm(residual, axis=1).mean():.2f} px, R² {r2:.2f}")


if __name__ == "__main__":
    main(sys.argv[1])
