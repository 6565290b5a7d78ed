"""How much the gripper path could give if its held gate were right: rollouts from the prior's
mean on validation windows of whole actions, with each step's translation set to the gripper's
commanded image motion (``VPGO._gripper_motion``) where the segmentation says the gripper holds
what moves (``vpgo.train.gripper_holds``, the gate's training label) and zero elsewhere; beside
the simulator's displacement (``oracle_displacement.py``). Per window: held steps and the gated
path's L1 error on displaced frames (pixels) against no displacement's; then PSNR inside the
moved objects' masks. Needs a checkpoint trained with ``--gripper-path``.

    python docs/results/anchored_transport_probe/gated_path_oracle.py CHECKPOINT DATA [WINDOWS]
"""

import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")

import torch  # noqa: E402

from collect.dataset import EpisodeDataset  # noqa: E402
from vpgo.checkpoint import model_from_checkpoint  # noqa: E402
from vpgo.train import FLOWING, gripper_holds, mean_object_flow  # noqa: E402
from oracle_displacement import add_scores, print_scores, rollout_with, true_displacements  # noqa: E402  (this folder)


def gated_path(model, item: dict) -> tuple[torch.Tensor, torch.Tensor]:
    """(T - 1, 2) displacements back to the anchor along the held steps of the gripper's path, and
    the held label (T - 1,)."""
    motion = model._gripper_motion(item["states"][None], item["actions"][None], 2)[0]
    seen, mean_flow = mean_object_flow(item["object_flow"])
    held = (seen & (motion.norm(dim=1) > FLOWING) & gripper_holds(mean_flow, motion)).float()
    step = -held[:, None] * motion
    displacement = step.clone()  # frame 1's anchor is frame 0; later frames' the last context frame
    displacement[1:] = step[1:].cumsum(0)
    return displacement, held


def main(checkpoint: str, data: str, count: int = 16) -> None:
    model = model_from_checkpoint(checkpoint).eval()
    windows = EpisodeDataset([data], "val", 2, 43, model.cfg.image_size, object_flow=True, starts="action")
    scores: dict[str, list[torch.Tensor]] = {}
    print("| window | held steps | no displacement | gated path |\n|---|---|---|---|")
    with torch.no_grad():
        for index in range(min(count, len(windows))):
            item = windows[index]
            gated, held = gated_path(model, item)
            true = true_displacements(item)
            displaced = (item["object_displacement"][1:].nan_to_num().norm(dim=1) > 1.0).flatten(1).any(1)
            error = (gated[1:] - true[1:]).abs().sum(1)[displaced].mean()
            print(f"| {index} | {int(held.sum())} | {true[1:].abs().sum(1)[displaced].mean():.1f} | {error:.1f} |")
            for name, displacement in (("gated path", gated), ("true displacement", true)):
                add_scores(scores, name, rollout_with(model, item, displacement), item, whole=False)
    print_scores(scores)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], *map(int, sys.argv[3:4]))
