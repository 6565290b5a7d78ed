"""Probes, not product: do the fingers centre what they grasp, and would the carry path gain
from moving its source there? Run from the repository root:

    python docs/results/carry/centring_probe/probe.py regress DATA --split train --episodes 600
    python docs/results/carry/centring_probe/probe.py estimate DATA --split train --episodes 600
    python docs/results/carry/centring_probe/probe.py model DATA --split val --windows 48 --middle strip --radius 2.5

``regress``: on each episode's first successful grasp, the landing error of the carry path's
rigid move (where the object rests, less where it lay moved by the drop point less the grasp),
split along the fingers' closing axis and along the fingers, regressed on the grasp's offset
from the object's centre (simulator truth) along the same axes.
``estimate``: the object's middle across the fingers read from the episode's depth frame at the
last context frame (``strip``: the contiguous surface along the closing line through the grasp;
``patch``: the 3 cm patch the collection sets the yaw from), against the simulator's centre.
``model``: the shipped model's last predicted frame (``benchmarks.carry_capacity``) with the carry
path's source moved from the grasp point to that middle (``none``, ``truth``, ``patch``,
``strip``), and the carry window's radius set to ``--radius`` px, with no retraining.
"""

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[4]))

import benchmarks.carry_capacity as capacity  # noqa: E402
from collect.dataset import EpisodeDataset  # noqa: E402
from collect.episode_file import open_episode, read_camera  # noqa: E402
from collect.grasp_sampler import centring_offset  # noqa: E402
from sim.camera import pixel_points  # noqa: E402
from sim.scene import SceneConfig  # noqa: E402
from vpgo.carry import carry_points  # noqa: E402
from vpgo.checkpoint import load_checkpoint, model_from_checkpoint, resolve_checkpoint  # noqa: E402
from vpgo.evaluate import select_sequences  # noqa: E402

FLOOR = SceneConfig().floor_z


def middle_from_patch(points: np.ndarray, grasp: np.ndarray, closing: np.ndarray) -> float:
    """Where (m, along ``closing`` from ``grasp`` xy) the middle of the 3 cm patch the collection
    sets the yaw from is."""
    rel = points[:, :2] - grasp
    along = rel @ closing
    near = np.linalg.norm(rel, axis=1) < 0.03
    top = points[near, 2].max() if near.any() else FLOOR
    on = near & (points[:, 2] > top - 0.03) & (points[:, 2] > FLOOR + 0.012)
    return float((along[on].max() + along[on].min()) / 2) if on.sum() >= 3 else 0.0


def grasp_window(dataset: EpisodeDataset, index: int, context: int, horizon: int | None) -> dict | None:
    """What the probes need of one action window; None unless its grasp succeeded."""
    episode, start = dataset.windows[index]
    path = dataset.episodes[episode].path
    last = start + context - 1
    with open_episode(path) as f:
        if not f["misc/grasps/success"][0]:
            return None
        yaw = float(f["misc/grasps/yaw"][0])
        states = torch.from_numpy(f["env/state"][last:last + 1]).float()
        end = None if horizon is None else start + context - 1 + horizon
        actions = torch.from_numpy(f["policy/actions"][last:end]).float()
        objects = f["misc/object_positions"][last:]
        points = pixel_points(f["env/cam0_depth"][last], *read_camera(f, path, dataset.image_size)).reshape(-1, 3)
    point, grasp, _ = carry_points(states[:, :3], actions[None])
    carried = int(np.linalg.norm(objects - objects[0], axis=-1).max(0).argmax())
    return {"closing": np.array([np.cos(yaw), np.sin(yaw)]), "grasp": grasp[0].numpy(), "drop": point[0, -1].numpy(),
            "start": objects[0, carried], "rest": objects[-1, carried], "points": points}


def middle(window: dict, how: str) -> float:
    if how == "truth":
        return float((window["start"][:2] - window["grasp"][:2]) @ window["closing"])
    if how == "none":
        return 0.0
    if how == "patch":
        return middle_from_patch(window["points"], window["grasp"][:2], window["closing"])
    yaw = float(np.arctan2(window["closing"][1], window["closing"][0]))
    return float(centring_offset(window["points"], window["grasp"], yaw, FLOOR) @ window["closing"])


def first_grasps(args) -> list[dict]:
    dataset = EpisodeDataset(args.data, args.split, 2, 10, starts="action")
    first = {}
    for i, (episode, _) in enumerate(dataset.windows):
        first.setdefault(episode, i)
    windows = [grasp_window(dataset, i, 2, None) for i in list(first.values())[: args.episodes]]
    return [w for w in windows if w is not None]


def regress(args) -> dict:
    rows = []
    for w in first_grasps(args):
        error = (w["rest"] - (w["start"] + w["drop"] - w["grasp"]))[:2]
        offset = (w["start"] - w["grasp"])[:2]
        fingers = np.array([-w["closing"][1], w["closing"][0]])
        rows.append([error @ w["closing"], error @ fingers, offset @ w["closing"], offset @ fingers])
    r = np.array(rows)
    fit = {}
    for k, axis in enumerate(("closing", "fingers")):
        x = np.c_[r[:, 2 + k], np.ones(len(r))]
        slope, intercept = np.linalg.lstsq(x, r[:, k], rcond=None)[0]
        fit[axis] = {"slope": float(slope), "r2": float(1 - ((r[:, k] - x @ [slope, intercept]) ** 2).mean() / r[:, k].var()),
                     "offset_std_cm": float(r[:, 2 + k].std() * 100)}
    return {"grasps": len(r), "fit_of_landing_error_on_grasp_offset": fit,
            "median_landing_error_cm": float(np.median(np.hypot(r[:, 0], r[:, 1])) * 100),
            "median_landing_error_cm_if_centred_across_the_fingers":
                float(np.median(np.hypot(r[:, 0] + r[:, 2], r[:, 1])) * 100)}


def estimate(args) -> dict:
    out = {}
    windows = first_grasps(args)
    truth = np.array([middle(w, "truth") for w in windows])
    for how in ("patch", "strip"):
        guess = np.array([middle(w, how) for w in windows])
        out[how] = {"median_error_cm": float(np.median(np.abs(guess - truth)) * 100),
                    "correlation": float(np.corrcoef(guess, truth)[0, 1])}
    return {"grasps": len(windows), "median_truth_cm": float(np.median(np.abs(truth)) * 100),
            "none": {"median_error_cm": float(np.median(np.abs(truth)) * 100)}, **out}


def model(args) -> dict:
    path = resolve_checkpoint(None)
    train_config = load_checkpoint(path).get("train_config", {})
    context, horizon = train_config.get("context", 2), train_config.get("horizon", 43)
    net = model_from_checkpoint(path).eval()
    net.cfg = dataclasses.replace(net.cfg, carry_radius=args.radius)
    dataset = EpisodeDataset(args.data, args.split, context, horizon, net.cfg.image_size, object_masks=True,
                             starts="action")
    chosen = select_sequences(len(dataset), args.windows, 0).tolist()
    offsets = []
    for i in chosen:
        w = grasp_window(dataset, i, context, horizon)
        offsets.append(torch.zeros(2) if w is None else
                       torch.tensor(middle(w, args.middle) * w["closing"], dtype=torch.float32))

    def batches():
        for b in range(0, len(chosen), 8):
            items = [{**dataset[i], "centring": offset} for i, offset in zip(chosen[b:b + 8], offsets[b:b + 8])]
            yield {key: torch.stack([item[key] for item in items]) for key in items[0]}

    scores = capacity.last_frame_scores(net, batches(), context, 4.0)
    return {"windows": len(chosen), "middle": args.middle, "carry_radius": args.radius, "last_frame_psnr": scores}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("probe", choices=("regress", "estimate", "model"))
    parser.add_argument("data", nargs="+")
    parser.add_argument("--split", default="train", choices=("train", "val", "test"))
    parser.add_argument("--episodes", type=int, default=600)
    parser.add_argument("--windows", type=int, default=48)
    parser.add_argument("--middle", default="none", choices=("none", "truth", "patch", "strip"))
    parser.add_argument("--radius", type=float, default=2.5)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    result = {"regress": regress, "estimate": estimate, "model": model}[args.probe](args)
    result = {**result, "split": args.split, "command": "python " + " ".join(sys.argv)}
    print(json.dumps(result, indent=1))
    if args.json:
        args.json.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
