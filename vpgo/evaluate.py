"""``evaluate-vpgo``: the papers' protocol (FACTS section 4) on held-out windows.

For every test sequence (``context`` ground-truth frames, then ``horizon`` frames to
predict from the recorded actions) the model draws N futures from its learned prior.
Per metric, "best" is the sample with the best time-averaged score of that sequence
(chosen per metric, as SVG and VP-GO do) and "average" the mean over the N samples
(what one-sample planning sees); both are reported as mean +- standard error over
sequences. FVD compares the I3D features of the real clips (context + future) with
those of the generated clips (context + prediction): one distance per sample index
over a batch of ``fvd_batch`` sequences, reported as mean +- standard error over the
sample indices. Two baselines run in the same pass: the last context frame repeated,
and the model given another sequence's actions.

Object PSNR says whether the model foresees what the arm does to the heap: PSNR
inside the mask of the objects that move in the window (where each truly is in a
frame, together with where it was at the last context frame), from the episodes'
segmentation. It splits in two: ``arrived_psnr``, where the moved objects are now (a
model that does not draw a carried object where it is put scores low there), and
``left_psnr``, where they were at the last context frame and are no longer (a model
that does not erase it scores low there). Frames with an empty mask get no score;
sequences in which nothing moves are left out of those metrics (their n says how many count).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from collect.dataset import EpisodeDataset
from collect.lerobot import LeRobotKeys
from collect.episode import ELEMENT_VOCABULARY
from collect.files import recorded_path
from vpgo.checkpoint import load_checkpoint, model_from_checkpoint, resolve_checkpoint
from vpgo.device import resolve_device, resolve_precision
from vpgo.metrics import (LPIPS, MIN_FRAMES, RESIZE_METHOD, MetricUnavailable, frechet_distance, i3d_features,
                          load_i3d, masked_psnr, psnr, ssim)
from vpgo.model import CONTEXT_FRAMES, VPGO

OBJECT_METRICS = ("object_psnr", "arrived_psnr", "left_psnr")  # each inside its mask of the moved objects
FRAME_METRICS = ("psnr", "ssim", "lpips", *OBJECT_METRICS)
ALL_METRICS = (*FRAME_METRICS, "fvd")
HIGHER_IS_BETTER = {**{m: True for m in FRAME_METRICS}, "lpips": False, "fvd": False}
# The paper's Table A4/5 stages, from the element that produced each predicted frame.
PHASES = {"approaching": ("approach",), "grasping": ("grasp",), "moving": ("lift", "move", "lower", "drop", "hold")}
VARIANTS = ("model", "shuffled_actions", "copy_last_frame")


PAPER_HORIZON = 10  # the paper's protocol: 2 context frames, 10 predicted


@dataclass(frozen=True)
class EvalConfig:
    data: tuple[str, ...]
    out: str
    checkpoint: str | None = None  # None: the shipped model
    split: str = "test"
    samples: int = 100
    sequences: int = 256
    batch_size: int = 4  # sequences per model call; each call runs batch_size x samples rollouts
    device: str = "auto"
    precision: str = "auto"  # of the model's predictions (vpgo.device.resolve_precision)
    context: int | None = None  # None: the checkpoint's training context
    horizon: int | None = None  # None: PAPER_HORIZON, or with windows "action" the checkpoint's training horizon
    windows: str = "any"  # any | action (collect.dataset.EpisodeDataset's starts)
    metrics: tuple[str, ...] = ALL_METRICS  # a name may also be a comma-separated list of names
    seed: int = 0
    lpips_backbone: str | None = None
    lpips_net: str = "alex"
    i3d_weights: str | None = None
    fvd_batch: int = 256
    fvd_samples: int | None = None  # generated clips per sequence for FVD; None: all samples
    grid_sequences: int = 4
    progress: bool = True
    lerobot: LeRobotKeys = LeRobotKeys()  # which features of LeRobotDataset folders in data

    def __post_init__(self):
        names = tuple(name.strip() for item in self.metrics for name in item.split(",") if name.strip())
        unknown = set(names) - set(ALL_METRICS)
        if unknown:
            raise ValueError(f"--metrics: unknown {sorted(unknown)}; choose from {','.join(ALL_METRICS)}")
        object.__setattr__(self, "metrics", names)
        if min(self.samples, self.sequences, self.batch_size, self.context or 1, self.horizon or 1) < 1:
            raise ValueError("--samples, --sequences, --batch-size, --context and --horizon must be at least 1")

    def resolved(self, train_config: dict) -> EvalConfig:
        """This config with the checkpoint path, context and horizon filled in, from the
        checkpoint's ``train_config`` where they are None."""
        horizon = self.horizon or (train_config.get("horizon", PAPER_HORIZON) if self.windows == "action"
                                   else PAPER_HORIZON)
        return replace(self, checkpoint=str(resolve_checkpoint(self.checkpoint)), horizon=horizon,
                       context=self.context or train_config.get("context", CONTEXT_FRAMES))


def select_sequences(n_windows: int, wanted: int, seed: int) -> np.ndarray:
    """Sorted window indices: all of them, or ``wanted`` drawn without replacement."""
    if n_windows <= wanted:
        return np.arange(n_windows)
    return np.sort(np.random.default_rng(seed).choice(n_windows, wanted, replace=False))


def phase_of_labels(labels: np.ndarray) -> np.ndarray:
    """Element indices -> phase names ('' for unlabelled or other elements)."""
    names = {ELEMENT_VOCABULARY.index(e): phase for phase, elements in PHASES.items() for e in elements}
    return np.vectorize(lambda i: names.get(int(i), ""), otypes=[object])(labels)


def mean_se(values: np.ndarray) -> dict[str, float]:
    values = np.asarray(values, dtype=np.float64)
    se = values.std(ddof=1) / np.sqrt(len(values)) if len(values) > 1 else 0.0
    return {"mean": float(values.mean()), "se": float(se), "n": int(len(values))}


def _mean(values: np.ndarray, weights: np.ndarray, axis) -> np.ndarray:
    """Weighted mean that ignores NaN scores (frames without one); NaN where nothing counts."""
    weights = weights * np.isfinite(values)
    total = weights.sum(axis)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(total > 0, (np.nan_to_num(values) * weights).sum(axis) / total, np.nan)


def _mean_se_finite(values: np.ndarray) -> dict[str, float] | None:
    values = values[np.isfinite(values)]
    return mean_se(values) if len(values) else None


def summarise_frame_metric(scores: np.ndarray, higher_is_better: bool, phases: np.ndarray | None) -> dict:
    """scores (S, N, H) per sequence, sample and predicted frame -> the paper's table entries.

    The best sample is chosen once per sequence by its time-averaged score; the phase and
    final-goal rows report that same sample's frames. NaN scores (the object metric where
    no object is in view) are left out of every mean.
    """
    ones = np.ones_like(scores)
    per_sample = _mean(scores, ones, 2)  # (S, N)
    ranked = np.where(np.isfinite(per_sample), per_sample, -np.inf if higher_is_better else np.inf)
    best = ranked.argmax(1) if higher_is_better else ranked.argmin(1)
    best_frames = scores[np.arange(len(scores)), best]  # (S, H)
    per_sequence = _mean(per_sample, ones[:, :, 0], 1)
    result = {"best": _mean_se_finite(_mean(best_frames, ones[:, 0], 1)), "average": _mean_se_finite(per_sequence),
              "best_sample_index": best.tolist(),
              "per_frame": {"best": _mean(best_frames, ones[:, 0], 0).tolist(),
                            "average": _mean(scores, ones, (0, 1)).tolist()},
              "final_goal": {"best": _mean_se_finite(best_frames[:, -1]),
                             "average": _mean_se_finite(_mean(scores[:, :, -1], ones[:, :, 0], 1))}}
    if phases is not None:
        result["phases"] = {}
        for phase in PHASES:
            weights = (phases == phase).astype(np.float64)  # (S, H)
            best_phase = _mean_se_finite(_mean(best_frames, weights, 1))
            if best_phase is None:
                continue
            average = _mean(_mean(scores, np.broadcast_to(weights[:, None], scores.shape), 2), ones[:, :, 0], 1)
            result["phases"][phase] = {"best": best_phase, "average": _mean_se_finite(average)}
    return result


def fvd_over_samples(real: np.ndarray, generated: np.ndarray, batch: int) -> dict:
    """real (S, 400), generated (S, K, 400): one FVD per sample index and batch of sequences."""
    values = [frechet_distance(real[start: start + batch], generated[start: start + batch, k])
              for start in range(0, len(real), batch) if len(real[start: start + batch]) >= 2
              for k in range(generated.shape[1])]
    return {**mean_se(np.array(values)), "values": values}


class _Metrics:
    """The frame metrics and FVD network that are available, and why the others are not."""

    def __init__(self, cfg: EvalConfig, device: torch.device):
        self.names = [m for m in ALL_METRICS if m in cfg.metrics]
        self.unavailable: dict[str, str] = {}
        self.lpips = self.i3d = None
        self.i3d_path: Path | None = None
        if "lpips" in self.names:
            try:
                self.lpips = LPIPS(cfg.lpips_backbone, cfg.lpips_net).to(device)
            except MetricUnavailable as error:
                self.unavailable["lpips"] = str(error)
        if "fvd" in self.names:
            if cfg.context + cfg.horizon < MIN_FRAMES:
                raise ValueError(f"--context {cfg.context} + --horizon {cfg.horizon} = {cfg.context + cfg.horizon} "
                                 f"frames: FVD's I3D needs clips of at least {MIN_FRAMES}")
            try:
                self.i3d, self.i3d_path = load_i3d(cfg.i3d_weights)
                self.i3d.to(device)
            except MetricUnavailable as error:
                self.unavailable["fvd"] = str(error)
        self.frame = [m for m in FRAME_METRICS if m in self.names and m not in self.unavailable]

    def per_frame(self, prediction: torch.Tensor, target: torch.Tensor,
                  masks: dict[str, torch.Tensor]) -> dict[str, np.ndarray]:
        """prediction (B, N, H, 3, h, w), target (B, H, 3, h, w), ``masks`` of the object metrics
        (each (B, H, h, w)) -> {metric: (B, N, H)}."""
        target = target[:, None].expand_as(prediction)

        def inside(name: str):
            return lambda p, t: masked_psnr(p, t, masks[name][:, None].expand(*p.shape[:3], *p.shape[4:]))

        functions = {"psnr": psnr, "ssim": ssim, "lpips": self.lpips, **{m: inside(m) for m in OBJECT_METRICS}}
        return {m: functions[m](prediction, target).cpu().numpy() for m in self.frame}


def evaluate(cfg: EvalConfig) -> dict:
    """Run the protocol; writes ``metrics.json``, ``report.md`` and pictures to ``cfg.out``."""
    from vpgo.report import write_report

    payload = load_checkpoint(resolve_checkpoint(cfg.checkpoint))
    cfg = cfg.resolved(payload.get("train_config", {}))
    device = resolve_device(cfg.device)
    precision = resolve_precision(cfg.precision, device)
    model: VPGO = model_from_checkpoint(cfg.checkpoint).to(device).eval()
    image_size = model.cfg.image_size
    objects = [m for m in OBJECT_METRICS if m in cfg.metrics]
    dataset = EpisodeDataset(list(cfg.data), cfg.split, cfg.context, cfg.horizon, image_size,
                             object_masks=bool(objects), starts=cfg.windows, lerobot=cfg.lerobot)
    if not len(dataset):
        raise ValueError(f"--data {' '.join(cfg.data)} --split {cfg.split}: no windows of "
                         f"{cfg.context + cfg.horizon} frames")
    metrics = _Metrics(cfg, device)
    chosen = select_sequences(len(dataset), cfg.sequences, cfg.seed)
    items = [dataset[int(i)] for i in chosen]
    episodes = [dataset.episodes[dataset.windows[int(i)][0]] for i in chosen]
    labelled = all(e.labelled for e in episodes)
    if objects and not all(e.segmented for e in episodes):
        for name in objects:
            metrics.frame.remove(name)
            metrics.unavailable[name] = (f"{name} unavailable: some test files have no env/cam0_segmentation "
                                         "(RoboNet's, or collected before it was recorded)")
        objects = []
    fvd_k = min(cfg.samples, cfg.fvd_samples or cfg.samples)
    # Picture rows spread over the selection (neighbouring windows look alike).
    pictured = set(np.linspace(0, len(items) - 1, cfg.grid_sequences).round().astype(int).tolist()) \
        if cfg.grid_sequences else set()

    scores = {v: {m: [] for m in metrics.frame} for v in VARIANTS}
    features = {"real": [], **{v: [] for v in VARIANTS}}
    grid, phases = [], []
    started = time.perf_counter()
    bar = tqdm(total=len(items), unit="seq", desc="evaluate", disable=not cfg.progress)
    for start in range(0, len(items), cfg.batch_size):
        batch = items[start: start + cfg.batch_size]
        others = [items[(start + j + 1) % len(items)] for j in range(len(batch))]  # another sequence's actions
        images = torch.stack([b["images"] for b in batch]).to(device)
        context, future = images[:, : cfg.context], images[:, cfg.context:]
        stack = lambda key, src: torch.stack([b[key] for b in src]).to(device)  # noqa: E731
        states, labels = stack("states", batch)[:, : cfg.context], stack("labels", batch)
        masks = {}
        if objects:
            union, arrived = stack("object_mask", batch)[:, cfg.context:], stack("arrived_mask", batch)[:, cfg.context:]
            masks = {"object_psnr": union, "arrived_psnr": arrived, "left_psnr": union & ~arrived}
        torch.manual_seed(cfg.seed * 1_000_003 + start)
        with torch.autocast(device.type, dtype=precision.dtype, enabled=precision.dtype is not None):
            # Another sequence's actions with the centring of their grasp: what those actions would carry.
            generated = {"model": model.predict(context, stack("actions", batch), cfg.samples, states,
                                                centring=stack("centring", batch)),
                         "shuffled_actions": model.predict(context, stack("actions", others), cfg.samples, states,
                                                           centring=stack("centring", others))}
        generated = {name: frames.float() for name, frames in generated.items()}
        generated["copy_last_frame"] = context[:, -1:, None].expand(-1, 1, cfg.horizon, -1, -1, -1)
        for variant, frames in generated.items():
            for name, value in metrics.per_frame(frames, future, masks).items():
                scores[variant][name].append(value)
        if metrics.i3d is not None:
            features["real"].append(i3d_features(metrics.i3d, images))
            for variant, frames in generated.items():
                k = min(fvd_k, frames.shape[1])
                clips = torch.cat([context[:, None].expand(-1, k, -1, -1, -1, -1), frames[:, :k]], dim=2)
                features[variant].append(i3d_features(metrics.i3d, clips.flatten(0, 1)).reshape(len(batch), k, -1))
        phases.append(phase_of_labels(labels[:, cfg.context - 1:].cpu().numpy()))
        for j in range(len(batch)):
            if start + j in pictured:
                grid.append({"index": start + j, "truth": images[j].cpu(), "samples": generated["model"][j].cpu(),
                             "object_mask": batch[j]["object_mask"] if objects else None})
        bar.update(len(batch))
    bar.close()
    seconds = time.perf_counter() - started

    phase_array = np.concatenate(phases) if labelled else None
    results: dict = {v: {} for v in VARIANTS}
    for variant in VARIANTS:
        for name in metrics.frame:
            results[variant][name] = summarise_frame_metric(np.concatenate(scores[variant][name]),
                                                            HIGHER_IS_BETTER[name], phase_array)
        if metrics.i3d is not None:
            results[variant]["fvd"] = fvd_over_samples(np.concatenate(features["real"]),
                                                       np.concatenate(features[variant]), cfg.fvd_batch)
    protocol = {
        "checkpoint": recorded_path(cfg.checkpoint), "model_config": payload["model_config"],
        "trained_steps": payload.get("step"), "data": list(cfg.data), "split": cfg.split,
        "sequences": len(items), "windows_available": len(dataset),
        "episodes": len({dataset.windows[int(i)][0] for i in chosen}), "samples": cfg.samples,
        "context": cfg.context, "horizon": cfg.horizon, "windows": cfg.windows, "seed": cfg.seed,
        "device": str(device), "precision": {"name": precision.name, "reason": precision.reason},
        "psnr": "per frame, data range 1.0, MSE + 1e-10 (identical frames: 100 dB)",
        "ssim": "per frame, 11x11 Gaussian window sigma 1.5, K1 0.01, K2 0.03, data range 1.0, valid region",
        "lpips": metrics.lpips.describe() if metrics.lpips is not None else None,
        "fvd": None if metrics.i3d is None else {
            "network": "I3D Kinetics-400 logits (400-d, averaged over time)", "weights": recorded_path(metrics.i3d_path),
            "resize": RESIZE_METHOD, "frames": cfg.context + cfg.horizon, "batch": min(cfg.fvd_batch, len(items)),
            "generated_per_sequence": fvd_k, "real_videos": len(items), "generated_videos": len(items) * fvd_k},
        "best_of_n": "per metric, the sample with the best time-averaged score of each sequence",
        "phases": {k: list(v) for k, v in PHASES.items()} if labelled else "unlabelled data: overall only",
        "unavailable": metrics.unavailable, "seconds": seconds,
        "config": {**asdict(cfg), "checkpoint": recorded_path(cfg.checkpoint), "out": recorded_path(cfg.out)}}
    report = {"protocol": protocol, "results": results}
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    write_report(out, report, grid)
    return report
