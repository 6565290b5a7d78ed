"""How much the anchored transport could give if its displacement were right: rollouts from the
prior's mean on validation windows of whole actions, as the model predicts them, with each
step's displacement replaced by the simulator's (the mean over the pixels of objects displaced a
pixel or more since the anchor; zero where none is), and replaced by the commanded gripper
path's (``geometric_displacement.py``), PSNR inside the moved objects' masks over the frames
where an object is displaced and at the last frame, against copy-last-frame.

    python docs/results/anchored_transport_probe/oracle_displacement.py CHECKPOINT DATA [WINDOWS]
"""

import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402

from collect.dataset import EpisodeDataset  # noqa: E402
from vpgo.checkpoint import model_from_checkpoint  # noqa: E402
from vpgo.metrics.frame import masked_psnr, psnr  # noqa: E402
from geometric_displacement import camera_of, held_displacement  # noqa: E402  (this folder)


def true_displacements(item: dict) -> torch.Tensor:
    """(T - 1, 2): each frame's mean displacement back to the anchor over displaced object pixels."""
    true = item["object_displacement"].nan_to_num()
    displaced = (true.norm(dim=1, keepdim=True) > 1.0).float()
    return (true * displaced).sum((2, 3)) / displaced.sum((2, 3)).clamp(min=1)


def commanded_displacements(item: dict, path) -> torch.Tensor:
    """(T - 1, 2): minus the commanded gripper path's image motion over holding steps since the anchor."""
    states, actions = item["states"].numpy(), item["actions"].numpy()
    commanded = np.concatenate([states[:2, :3], states[1, :3] + np.cumsum(actions[1:, :3], axis=0)])
    project = camera_of(path, tuple(item["images"].shape[-2:]))
    return torch.from_numpy(held_displacement(project(commanded), item["labels"].numpy(), 2)).float()


def rollout_with(model, item: dict, displacements: torch.Tensor) -> torch.Tensor:
    """The rollout with the transport's displacement set to ``displacements`` (T - 1, 2) at every step."""
    transport, original = model.decoder.transport, model.decoder.transport.forward
    wanted = iter(displacements[1:])  # predicted frames 2.. (frame 1 is context)

    def forward(state, action, features, generated, anchor, anchor_features, displacement, gripper_motion=None):
        target = next(wanted)[None].expand(len(state), 2)
        inputs = state, action, features, generated, anchor, anchor_features
        translation = original(*inputs, displacement, gripper_motion)[1]["translation"]
        return original(*inputs, target - translation, gripper_motion)

    transport.forward = forward
    try:
        return predict(model, item)
    finally:
        transport.forward = original


def predict(model, item: dict) -> torch.Tensor:
    """The rollout of ``item``'s window from the prior's mean."""
    return model.predict(item["images"][None, :2], item["actions"][None], states=item["states"][None, :2],
                         temperature=0)[0, 0]


def add_scores(scores: dict[str, list[torch.Tensor]], name: str, frames: torch.Tensor, item: dict,
               whole: bool = True) -> None:
    """Adds the rollout ``frames`` of ``item``'s window to ``scores``: PSNR inside the moved objects'
    masks over the frames where an object is displaced and at the last frame, and over the whole
    frame (with ``whole``)."""
    truth, mask = item["images"][2:], item["object_mask"][2:]
    displaced = (item["object_displacement"][1:].nan_to_num().norm(dim=1) > 1.0).flatten(1).any(1)
    obj = masked_psnr(frames, truth, mask)
    scores.setdefault(f"{name}: object, displaced frames", []).append(obj[displaced & obj.isfinite()])
    scores.setdefault(f"{name}: object, last frame", []).append(obj[-1:][obj[-1:].isfinite()])
    if whole:
        scores.setdefault(f"{name}: whole frame", []).append(psnr(frames, truth))


def print_scores(scores: dict[str, list[torch.Tensor]]) -> None:
    for name, values in scores.items():
        print(f"{name}: {torch.cat(values).mean():.2f} dB")


def main(checkpoint: str, data: str, count: int = 16) -> None:
    model = model_from_checkpoint(checkpoint).eval()
    windows = EpisodeDataset([data], "val", 2, 43, model.cfg.image_size, object_flow=True, starts="action")
    scores: dict[str, list[torch.Tensor]] = {}
    torch.manual_seed(0)
    with torch.no_grad():
        for index in range(min(count, len(windows))):
            item = windows[index]
            rollouts = {"copy last frame": item["images"][1:2].expand_as(item["images"][2:]),
                        "model": predict(model, item)}
            if model.cfg.transport:
                rollouts["model, true displacement"] = rollout_with(model, item, true_displacements(item))
                path = windows.episodes[windows.windows[index][0]].path
                rollouts["model, commanded path's displacement"] = rollout_with(
                    model, item, commanded_displacements(item, path))
            for name, frames in rollouts.items():
                add_scores(scores, name, frames, item)
    print_scores(scores)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], *map(int, sys.argv[3:4]))
