"""How well can any model that sees 48x64 frames draw where a dropped object comes to rest?

    python -m benchmarks.landing_ceiling --out OUT [--first-seed 20000] [--tasks 24] [--repeats 8]
        [--jitter 0.002] [--checkpoint shipped|CKPT] [--json docs/results/carry/landing_ceiling/jitter_002m.json]

For each make-goal task (:func:`benchmarks.visual_mpc.goals`) the scripted grasp-and-move
runs ``--repeats`` times from the same scene: once as scripted, then with its grasp point
and target each moved ``--jitter`` m (:func:`planner.goals.perturbed_action`), well under
a pixel (the script prints the pixel's size on the box floor). A model given the frames
cannot tell these runs apart, so their spread of final frames is the spread of outcomes it
must predict. Each run's final frame is then scored, inside its own arrived mask (the
moved objects where they are now: ``arrived_psnr`` of ``evaluate-vpgo``), against the
predictions such a model could make from the other runs:

- ``sample``: another run's frame, averaged over the others: a model whose samples are
  draws of the true outcomes, the "average" of ``evaluate-vpgo``;
- ``best_sample``: the best of them, its best-of-N;
- ``mean_image`` / ``median_image``: their pixel mean / median, the one picture that an L2 /
  L1 loss converges to where the outcome is uncertain;
- ``copy``: the start frame (copy-last-frame);
- with ``--checkpoint``, ``model``: that model's last frame for the scripted action, from
  its prior's mean as the planner predicts (``temperature`` 0, fp32; the frame after the
  action's last movement, which the planner scores against the goal image).

Runs are read back from OUT/runs/ on resume.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from benchmarks.machine import invocation, machine_record
from benchmarks.visual_mpc import goals
from collect.dataset import MOVED
from collect.files import atomic_write, recorded_path
from collect.hierarchy import SemanticAction, elementary_movements
from planner.goals import object_positions, perturbed_action, run_semantic_action, start_episode
from planner.predictor import Imagination
from planner.run import load_planning_model
from planner.semantic import grasp_centrings, movement_batch
from sim.camera import project_points
from sim.env import PandaHeapEnv
from vpgo.device import resolve_precision
from vpgo.metrics.frame import masked_psnr

PREDICTIONS = ("sample", "best_sample", "mean_image", "median_image", "copy")


def pixel_size_cm(env: PandaHeapEnv) -> float:
    """Width (cm) on the box floor, at the box centre, of one pixel of the camera's image."""
    centre = np.array([*env.config.scene.box_center, env.config.scene.floor_z])
    uv = project_points(np.stack([centre, centre + [0.01, 0.0, 0.0], centre + [0.0, 0.01, 0.0]]),
                        env.camera_intrinsics(), *env.camera_pose())
    return float(1.0 / max(np.linalg.norm(uv[1] - uv[0]), np.linalg.norm(uv[2] - uv[0])))


def arrived_scores(frames: np.ndarray, arrived: np.ndarray, start: np.ndarray,
                   predicted: torch.Tensor | None = None) -> dict[str, float]:
    """Mean over runs of each prediction's PSNR (dB) inside the run's ``arrived`` mask.

    ``frames`` (K, H, W, 3) uint8, one final frame per run of one task; ``arrived`` (K, H, W)
    bool; ``start`` (H, W, 3) uint8; ``predicted`` (3, H, W) in [0, 1], a model's. Each run is
    predicted from the other K - 1 only. Runs with an empty mask are left out (NaN when all are)."""
    images = torch.from_numpy(frames).permute(0, 3, 1, 2).float() / 255
    masks, first = torch.from_numpy(arrived), torch.from_numpy(start).permute(2, 0, 1).float() / 255
    scores = {name: [] for name in (*PREDICTIONS, *(("model",) if predicted is not None else ()))}
    for j in range(len(images)):
        if not masks[j].any():
            continue
        others = torch.cat([images[:j], images[j + 1:]])
        per_sample = masked_psnr(others, images[j].expand_as(others), masks[j].expand(len(others), -1, -1))
        predictions = {"mean_image": others.mean(0), "median_image": others.median(0).values, "copy": first}
        if predicted is not None:
            predictions["model"] = predicted
        scores["sample"].append(float(per_sample.mean()))
        scores["best_sample"].append(float(per_sample.max()))
        for name, image in predictions.items():
            scores[name].append(float(masked_psnr(image, images[j], masks[j])))
    return {name: float(np.mean(values)) if values else float("nan") for name, values in scores.items()}


def run_repeat(env: PandaHeapEnv, goal: dict, repeat: int, jitter: float) -> dict:
    """The scripted action of ``goal``, moved ``jitter`` m unless ``repeat`` is 0: its start
    frame, final frame, final arrived mask and objects' displacements (m)."""
    action = SemanticAction.from_json(goal["action"])
    if repeat:
        action = perturbed_action(action, goal["seed"] * 1000 + repeat, jitter)
    start = start_episode(env, goal["seed"])[0][-1]
    before = object_positions(env)
    final = run_semantic_action(env, action)[-1]
    after = object_positions(env)
    moved = [k for k, spec in enumerate(env.objects)
             if np.linalg.norm(np.subtract(after[spec.name], before[spec.name])) > MOVED]
    arrived = np.isin(env.segmentation(), np.array(moved, int) + 1)
    return {"start": start, "final": final, "arrived": arrived,
            "moved_final": np.array(after[goal["moved_object"]])}


def model_prediction(env: PandaHeapEnv, imagination: Imagination, goal: dict) -> torch.Tensor:
    """The last frame (3, H, W) that ``imagination`` predicts for ``goal``'s scripted action."""
    frames, actions = start_episode(env, goal["seed"])
    action = SemanticAction.from_json(goal["action"])
    return imagination.rollouts(np.stack(frames), np.stack(actions), movement_batch([elementary_movements(env, action)]),
                                env.ee_state(), grasp_centrings(env, [action]))[0, 0, -1]


def task_result(env: PandaHeapEnv, out: Path, goal: dict, repeats: int, jitter: float,
                imagination: Imagination | None = None) -> dict:
    """One task's runs (read back from OUT/runs/SEED.npz when there) and their scores."""
    path = out / "runs" / f"{goal['seed']}.npz"
    if not path.is_file():
        runs = [run_repeat(env, goal, k, jitter) for k in range(repeats)]
        arrays = {key: np.stack([r[key] for r in runs]) for key in ("start", "final", "arrived", "moved_final")}
        with atomic_write(path) as tmp:
            with open(tmp, "wb") as f:
                np.savez_compressed(f, **arrays)
    with np.load(path) as f:
        arrays = {key: f[key] for key in f.files}
    rest = arrays["moved_final"][:, :2]
    spread = np.linalg.norm(rest[:, None] - rest[None], axis=-1)[np.triu_indices(len(rest), 1)]
    return {"seed": goal["seed"], "landing_spread_cm": float(np.median(spread) * 100),  # between runs, cm
            **arrived_scores(arrays["final"], arrays["arrived"], arrays["start"][0],
                             None if imagination is None else model_prediction(env, imagination, goal))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--first-seed", type=int, default=20000)
    parser.add_argument("--tasks", type=int, default=24)
    parser.add_argument("--repeats", type=int, default=8, help="runs per task, the first as scripted")
    parser.add_argument("--jitter", type=float, default=0.002, help="m the other runs' grasp and target move")
    parser.add_argument("--checkpoint", default=None, help="also score this model (\"shipped\": the shipped one)")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    if args.repeats < 3:
        parser.error(f"--repeats {args.repeats}: need at least 3 (each run is predicted from the others)")
    env = PandaHeapEnv()
    imagination, source = None, None
    if args.checkpoint:
        model, source, context = load_planning_model(None if args.checkpoint == "shipped" else args.checkpoint,
                                                     "cpu", env.config.image_size)
        imagination = Imagination(model, context, 1, 0.0, resolve_precision("fp32", torch.device("cpu")),
                                  torch.device("cpu"))
    tasks = goals(env, args.out, list(range(args.first_seed, args.first_seed + args.tasks)), skip_unusable=True)
    rows = [task_result(env, args.out, goal, args.repeats, args.jitter, imagination)
            for _, goal in tqdm(tasks.values(), desc="tasks", unit="task")]
    pixel = pixel_size_cm(env)
    env.close()
    scored = (*PREDICTIONS, *(("model",) if imagination is not None else ()))
    summary = {name: float(np.nanmean([r[name] for r in rows])) for name in scored}
    summary["landing_spread_cm"] = float(np.median([r["landing_spread_cm"] for r in rows]))
    result = {"tasks": len(rows), "repeats": args.repeats, "jitter_m": args.jitter, "pixel_cm": pixel,
              "checkpoint": None if source is None else recorded_path(source),
              "summary": summary, "machine": machine_record(), "command": invocation(), "rows": rows}
    print(f"{len(rows)} tasks x {args.repeats} runs, grasp and target moved {args.jitter * 100:.1f} cm (a pixel is "
          f"{pixel:.2f} cm on the box floor): the moved object comes to rest {summary['landing_spread_cm']:.1f} cm "
          "from where another run leaves it (median over runs, then tasks). Arrived part of the final frame, PSNR (dB): "
          + ", ".join(f"{name} {summary[name]:.2f}" for name in scored))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
