"""Training loop for VP-GO: single process, or DistributedDataParallel under ``torchrun``.

Loss per batch: mean over batch, frames and pixels of |x_hat - x| (a fixed-variance
Laplace likelihood), plus beta times KL(q || p) summed over z and divided by the
number of pixels of a frame (H x W x 3), averaged over batch and frames. With that
normalisation beta keeps its meaning across image and batch sizes, and beta = b
(the Laplace scale) gives the per-pixel ELBO. beta = 1 is about SVG's 1e-4 (KL
summed, MSE per pixel) at 48x64. The predictor is fed ground-truth frames at every
step during training (SVG-LP's teacher forcing); generation feeds back its own.

Options for the planner's long horizons, each off by default (the paper's training):
``windows="action"`` (one window per semantic action, see ``EpisodeDataset``) with a
``curriculum`` that grows the trained horizon from 10 frames to ``horizon`` over that
many steps; ``own_frames`` (scheduled sampling: after the context, each step feeds the
model's own last prediction with this probability, ramped up from 0 over
``own_frames_ramp`` steps); ``change_weight`` (pixels where the true frame differs
from the last context frame weigh 1 + change_weight in the L1, normalised by the mean
weight); ``object_weight`` (pixels of the objects that move in the window, from the
episodes' segmentation, weigh that much more again: the carried object covers 0.5-1.9 %
of a frame, the arm ten times more); ``arrived_weight`` (the same objects' pixels where they
are now, not where they left, weigh that much more again: the model learns to erase a moved
object long before it learns to draw it); ``free_bits`` (nats per frame: the KL of a step
counts at least this much, so the latent is not pushed to carry nothing); the model's
``skips``; ``flow_weight`` and ``carry_weight`` (with ``transport``: plus these weights times
the L1 error, in pixels, of each step's translation against the simulator's object motion,
and the blend's error as a classifier of displaced object pixels, ``transport_terms``; a
warp's gradient alone reaches about a pixel, so an unsupervised transport learns to copy the
still scene instead of carrying); ``held_weight`` (with ``gripper_path``: the held gate's error
as a classifier, ``carry_weight``'s unless given).
"""

from __future__ import annotations

import json
import math
import os
import signal
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import TextIO

import torch
import torch.distributed as dist
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader, DistributedSampler
from tqdm import tqdm

from collect.dataset import EpisodeDataset
from collect.lerobot import LeRobotKeys
from collect.files import atomic_write
from vpgo.checkpoint import (ADDED_BY_FINE_TUNING, FINE_TUNABLE, check_same_config, load_checkpoint, load_fine_tuned,
                             save_checkpoint)
from vpgo.device import resolve_device
from vpgo.metrics import masked_psnr, psnr
from vpgo.model import CONFIGS, VPGO, VPGOConfig, gripper_camera


@dataclass(frozen=True)
class TrainConfig:
    data: tuple[str, ...]
    out: str
    config: str = "small"
    steps: int = 10_000
    batch_size: int = 16  # per process
    lr: float = 1e-3
    warmup: int = 200
    min_lr: float | None = None  # cosine decay from lr to this over the steps after warmup; None: constant lr
    beta: float = 1.0
    context: int = 2
    horizon: int = 10
    grad_clip: float = 10.0
    init: str | None = None  # fine-tune: start from this checkpoint's weights
    resume: bool = False
    device: str = "auto"
    precision: str = "fp32"  # fp32 | bf16 | fp16
    compile: bool = False
    workers: int = 0
    seed: int = 0
    log_every: int = 10
    checkpoint_every: int = 500
    val_every: int = 500
    val_windows: int = 64
    use_state: bool = False
    use_labels: bool = False
    action_offsets: bool = False  # condition on the actions' running sum too (see VPGOConfig)
    encoder: str | None = None  # override the named config's encoder (ablation A2)
    skips: str | None = None  # override the named config's decoder skips: last_context | latest | both
    transport: bool = False  # pixel transport (VPGOConfig.transport); may be added when fine-tuning
    gripper_path: bool = False  # the transport also carries along the gripper's path (VPGOConfig.gripper_camera)
    transport_only: bool = False  # train the transport's heads alone; the rest keeps its initial weights
    head_lr_scale: float = 1.0  # learning rate of heads added when fine-tuning (transport, both skips' mix), in lr
    windows: str = "any"  # any | action: one window per semantic action
    curriculum: int = 0  # steps over which the trained horizon grows from 10 frames to horizon
    own_frames: float = 0.0  # scheduled sampling: probability of feeding the model's own prediction
    own_frames_ramp: int = 0  # steps over which that probability rises from 0
    change_weight: float = 0.0  # extra L1 weight of pixels that differ from the last context frame
    object_weight: float = 0.0  # extra L1 weight of the moving objects' pixels (needs segmented episodes)
    arrived_weight: float = 0.0  # and of their pixels where they are now only, not where they were
    free_bits: float = 0.0  # nats per frame below which the KL is not pushed down
    flow_weight: float = 0.0  # weight of the transport translation's error against the objects' flow (needs transport)
    carry_weight: float = 0.0  # weight of the blend's classification of displaced object pixels (needs transport)
    held_weight: float | None = None  # weight of the held gate's classification (gripper path); None: carry_weight
    val_samples: int = 4  # prior samples per validation window (best minus average)
    cache: bool = False
    progress: bool = True
    lerobot: LeRobotKeys = LeRobotKeys()  # which features of LeRobotDataset folders in data

    @property
    def held_nll_weight(self) -> float:
        return self.carry_weight if self.held_weight is None else self.held_weight

    def model_config(self) -> VPGOConfig:
        from collect.episode import ELEMENT_VOCABULARY

        base = CONFIGS[self.config]
        changes = {"use_state": self.use_state, "use_labels": self.use_labels, "n_labels": len(ELEMENT_VOCABULARY),
                   "action_offsets": self.action_offsets}
        if self.encoder:
            changes["encoder"] = self.encoder
        if self.skips:
            changes["skips"] = self.skips
        if self.transport:
            changes["transport"] = True
        return VPGOConfig(**{**asdict(base), **changes})


def parameter_groups(model: VPGO, cfg: TrainConfig) -> list[dict]:
    """Adam's parameter groups: the heads that fine-tuning adds (``ADDED_BY_FINE_TUNING``) at
    ``cfg.head_lr_scale`` times the rest's rate. They start neutral (the transport's mask almost
    closed, which scales its gradients by about 0.018; both skips' mix at zero), and at the body's
    rate learn little in a short run. With ``cfg.transport_only``, the heads' group alone."""
    named = list(model.named_parameters())
    heads = [p for name, p in named if name.startswith(ADDED_BY_FINE_TUNING)]
    if not heads:
        return [{"params": [p for _, p in named]}]
    body = [p for name, p in named if not name.startswith(ADDED_BY_FINE_TUNING)]
    added = {"params": heads, "lr": cfg.lr * cfg.head_lr_scale}
    return [added] if cfg.transport_only else [{"params": body}, added]


class TrainingDiverged(RuntimeError):
    """The loss became NaN or infinite; the last good checkpoint was kept."""


def open_metrics_log(path: Path, step: int) -> TextIO:
    """Open the metrics log for appending after ``step``: a fresh run (step 0) starts an empty log,
    a resumed one drops the lines logged after its checkpoint, so no step appears twice."""
    kept = []
    for line in path.read_text().splitlines() if path.exists() else []:
        try:
            if json.loads(line)["step"] <= step:
                kept.append(line)
        except json.JSONDecodeError:  # the last line of a run killed while writing it
            break
    with atomic_write(path) as tmp:
        tmp.write_text("".join(line + "\n" for line in kept))
    return open(path, "a")


def lr_factor(cfg: TrainConfig, step: int) -> float:
    """The learning rate at ``step`` as a fraction of ``cfg.lr``: linear warmup, then constant or,
    with ``cfg.min_lr``, cosine decay to it at ``cfg.steps`` (nanoGPT's schedule)."""
    if step < cfg.warmup:
        return (step + 1) / cfg.warmup
    if cfg.min_lr is None:
        return 1.0
    progress = min(1.0, (step - cfg.warmup) / max(1, cfg.steps - cfg.warmup))
    floor = cfg.min_lr / cfg.lr
    return floor + (1 - floor) * 0.5 * (1 + math.cos(math.pi * progress))


CHANGED = 0.05  # a pixel has changed when a channel differs from the last context frame by this much
FLOWING = 0.5  # an object pixel moves in a step when its true flow is longer than this (pixels)
HELD_TOLERANCE = 0.5  # what moves is held when its flow is within this fraction of the gripper's motion


def ramp(step: int, steps: int) -> float:
    """0 -> 1 linearly over ``steps`` (1 at once when steps is 0)."""
    return 1.0 if steps <= 0 else min(1.0, step / steps)


def trained_length(cfg: TrainConfig, step: int) -> int:
    """Frames of the window trained at ``step``: the curriculum's horizon plus the context."""
    short = min(10, cfg.horizon)
    return cfg.context + short + round((cfg.horizon - short) * ramp(step, cfg.curriculum))


def loss_terms(model: torch.nn.Module, batch: dict, cfg: TrainConfig, step: int = 0) -> dict[str, torch.Tensor]:
    length = trained_length(cfg, step)
    images = batch["images"][:, :length]
    labels = batch["labels"][:, : length - 1]
    out = model(images, batch["actions"][:, : length - 1], batch["states"][:, :length], labels,
                context=cfg.context, own_frames=cfg.own_frames * ramp(step, cfg.own_frames_ramp))
    target = images[:, 1:]
    error = (out["frames"].float() - target).abs()
    plain = error.mean()
    reconstruction = plain
    if cfg.change_weight or cfg.object_weight or cfg.arrived_weight:
        weight = torch.ones_like(error[:, :, :1])
        if cfg.change_weight:
            changed = (target - images[:, cfg.context - 1: cfg.context]).abs().amax(2, keepdim=True) > CHANGED
            weight = weight + cfg.change_weight * changed.float()
        if cfg.object_weight:
            weight = weight + cfg.object_weight * batch["object_mask"][:, 1:length, None].to(weight.dtype)
        if cfg.arrived_weight:
            weight = weight + cfg.arrived_weight * batch["arrived_mask"][:, 1:length, None].to(weight.dtype)
        reconstruction = (error * weight).mean() / weight.mean()
    kl_per_frame = out["kl"].float().mean(0)  # (T - 1,) nats, batch mean
    kl = kl_per_frame.mean() / target[0, 0].numel()
    penalised = kl_per_frame.clamp(min=cfg.free_bits).mean() / target[0, 0].numel()
    terms = {"loss": reconstruction + cfg.beta * penalised, "l1": plain, "kl": kl,
             "kl_nats_per_frame": kl_per_frame.mean()}
    if cfg.flow_weight or cfg.carry_weight or cfg.held_nll_weight:
        terms.update(transport_terms(out, batch))
        terms["loss"] = (terms["loss"] + cfg.flow_weight * terms["flow_px"] + cfg.carry_weight * terms["carry_nll"]
                         + cfg.held_nll_weight * terms.get("held_nll", 0))
    return terms


def mean_object_flow(flow: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """From ``object_flow`` (..., 2, H, W; NaN where no object is seen): where objects are seen
    (...,) and the mean flow (..., 2) of the object pixels that move (zero where none does)."""
    seen = flow[..., 0, :, :].isfinite().flatten(-2).any(-1)
    flow = flow.nan_to_num()
    moving = flow.norm(dim=-3, keepdim=True) > FLOWING
    return seen, (flow * moving).sum((-2, -1)) / moving.sum((-2, -1)).clamp(min=1)


def gripper_holds(mean_flow: torch.Tensor, gripper_motion: torch.Tensor) -> torch.Tensor:
    """(...,) bool: what moves in a step follows the gripper: its mean flow (back, ..., 2) is
    within ``HELD_TOLERANCE`` of the gripper's image motion (forward, ..., 2), reversed."""
    return (mean_flow + gripper_motion).norm(dim=-1) < HELD_TOLERANCE * gripper_motion.norm(dim=-1)


def transport_terms(out: dict, batch: dict) -> dict[str, torch.Tensor]:
    """``flow_px``: the L1 error (pixels) of the transport's translation against each frame's mean
    flow of the object pixels that move in the step (zero in frames where objects are seen and
    none moves); ``carry_nll``: the negative log-likelihood of the moved anchor's weight as a
    classifier of the pixels of objects displaced since the anchor (carried) against all others,
    each class's mean; ``carried_weight``: its mean on carried pixels. With a gripper path,
    ``held_nll``: the negative log-likelihood of the held gate on the steps where the gripper
    moves and objects are seen, held where the moving object pixels' mean flow follows the
    gripper (within ``HELD_TOLERANCE`` of its motion); ``held_accuracy``. Zero where the batch has
    no such pixels or frames.

    The translations are summed into the displacement, so every step's is taught, still ones
    included: taught only where objects move, the sum drifted to 18.5 pixels off where no
    motion is 10.0 (100 steps). The step's translation is taught, not the sum: a sum's error
    grows with each step's, and taught directly it swung by more than the motion itself (10-14
    pixels off against 8, 90 steps). The others include the arm: taught only on pixels equal to
    the anchor, the blend moved the anchor over the arm too."""
    steps = out["translation"].shape[1]
    seen, mean_flow = mean_object_flow(batch["object_flow"][:, :steps])  # (B, T - 1), (B, T - 1, 2)
    displaced = batch["object_displacement"][:, :steps].nan_to_num().norm(dim=2) > FLOWING
    carried = out["carried"].float().clamp(1e-4, 1 - 1e-4)
    zero = out["translation"].sum() * 0
    terms = {"flow_px": zero, "carry_nll": -torch.log1p(-carried)[~displaced].mean(), "carried_weight": zero}
    if seen.any():
        terms["flow_px"] = (out["translation"].float() - mean_flow).abs().sum(2)[seen].mean()
    if displaced.any():
        terms["carry_nll"] = terms["carry_nll"] - torch.log(carried)[displaced].mean()
        terms["carried_weight"] = carried[displaced].mean().detach()
    if "held" in out:
        motion = out["gripper_motion"][:, :steps].float()
        labelled = seen & (motion.norm(dim=2) > FLOWING)
        held = gripper_holds(mean_flow, motion).float()
        gate = out["held"].float().clamp(1e-4, 1 - 1e-4)
        terms["held_nll"], terms["held_accuracy"] = zero, zero
        if labelled.any():
            gate, held = gate[labelled], held[labelled]
            terms["held_nll"] = -(held * gate.log() + (1 - held) * torch.log1p(-gate)).mean()
            terms["held_accuracy"] = ((gate > 0.5).float() == held).float().mean().detach()
    return terms


@torch.no_grad()
def validate(model: VPGO, loader: DataLoader, context: int, device: torch.device, limit: int,
             samples: int) -> dict[str, float]:
    """Validation PSNR over the predicted frames: the mean and best of ``samples`` prior samples,
    copy-last-frame and shuffled actions; and the same inside the moving objects' masks."""
    model.eval()
    sums: dict[str, float] = {}
    count = 0

    def add(name: str, values: torch.Tensor) -> None:
        finite = values[torch.isfinite(values)]
        total, n = sums.get(name, (0.0, 0))
        sums[name] = (total + finite.sum().item(), n + len(finite))

    for batch in loader:
        images, actions = batch["images"].to(device), batch["actions"].to(device)
        states = batch["states"].to(device)[:, :context]
        labels, mask = batch["labels"].to(device), batch["object_mask"].to(device)[:, context:]
        future = images[:, context:]
        predicted = model.predict(images[:, :context], actions, samples, states, labels)
        shuffled = model.predict(images[:, :context], actions.roll(1, dims=0), 1, states, labels)[:, 0]
        last = images[:, context - 1: context].expand_as(future)
        per_sample = psnr(predicted, future[:, None]).mean(2)  # (B, samples)
        add("model", per_sample.mean(1))
        add("model_best", per_sample.amax(1))
        for name, frames in (("copy_last_frame", last), ("shuffled_actions", shuffled)):
            add(name, psnr(frames, future).mean(1))
        object_psnr = masked_psnr(predicted, future[:, None], mask[:, None].expand(-1, samples, -1, -1, -1))
        add("object_model", object_psnr.nanmean(2).mean(1))
        for name, frames in (("object_copy_last_frame", last), ("object_shuffled_actions", shuffled)):
            add(name, masked_psnr(frames, future, mask).nanmean(1))
        count += len(images)
        if count >= limit:
            break
    model.train()
    result = {f"val_psnr_{k}": total / n for k, (total, n) in sums.items() if n}
    if "val_psnr_model_best" in result:
        result["val_psnr_best_minus_average"] = result["val_psnr_model_best"] - result["val_psnr_model"]
    return result


def _distributed() -> tuple[int, int, int]:
    return int(os.environ.get("RANK", 0)), int(os.environ.get("WORLD_SIZE", 1)), int(os.environ.get("LOCAL_RANK", 0))


@dataclass
class TrainingState:
    """Everything a run needs and a checkpoint restores; ``step`` counts optimiser steps."""

    cfg: TrainConfig
    device: torch.device
    rank: int
    world: int
    model: VPGO
    net: torch.nn.Module  # what the loss calls: the model, wrapped in DDP and/or compiled
    optimizer: torch.optim.Optimizer
    scheduler: torch.optim.lr_scheduler.LambdaLR
    scaler: torch.amp.GradScaler
    train_set: EpisodeDataset
    val_set: EpisodeDataset
    sampler: DistributedSampler
    step: int = 0
    epoch: int = 0
    batch_in_epoch: int = 0

    @property
    def main(self) -> bool:
        return self.rank == 0


def setup(cfg: TrainConfig) -> TrainingState:
    """Data, model and optimiser of a run: fresh, from ``cfg.init``'s weights, or resumed
    exactly from ``cfg.out``'s checkpoint (weights, optimiser, schedule, data position, RNG)."""
    rank, world, local_rank = _distributed()
    device = resolve_device(cfg.device, local_rank)
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
    model_cfg = cfg.model_config()
    if (cfg.flow_weight or cfg.carry_weight or cfg.gripper_path or cfg.transport_only) and not model_cfg.transport:
        raise ValueError("--flow-weight, --carry-weight, --gripper-path and --transport-only are parts of pixel "
                         "transport: add --transport")
    if cfg.held_weight and not cfg.gripper_path:
        raise ValueError("--held-weight weights the gripper path's held gate: add --gripper-path")
    torch.manual_seed(cfg.seed + rank)
    train_set = EpisodeDataset(list(cfg.data), "train", cfg.context, cfg.horizon, model_cfg.image_size,
                               cache=cfg.cache, object_masks=cfg.object_weight > 0 or cfg.arrived_weight > 0,
                               object_flow=cfg.flow_weight + cfg.carry_weight + cfg.held_nll_weight > 0,
                               starts=cfg.windows, lerobot=cfg.lerobot)
    val_set = EpisodeDataset(list(cfg.data), "val", cfg.context, cfg.horizon, model_cfg.image_size,
                             object_masks=True, starts=cfg.windows, lerobot=cfg.lerobot)
    if len(train_set) < cfg.batch_size * world:
        raise ValueError(f"--data {' '.join(cfg.data)}: {len(train_set)} training windows of "
                         f"{cfg.context + cfg.horizon} frames, fewer than one batch ({cfg.batch_size} x {world})")
    if cfg.gripper_path:
        model_cfg = replace(model_cfg, gripper_camera=gripper_camera(*train_set.camera()))
    sampler = DistributedSampler(train_set, num_replicas=world, rank=rank, shuffle=True, seed=cfg.seed, drop_last=True)
    model = VPGO(model_cfg).to(device)
    if cfg.transport_only:  # no gradients through the frozen body: cheaper steps
        model.requires_grad_(False)
        model.decoder.transport.requires_grad_(True)
    optimizer = torch.optim.Adam(parameter_groups(model, cfg), lr=cfg.lr)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda s: lr_factor(cfg, s))
    scaler = torch.amp.GradScaler(device.type, enabled=cfg.precision == "fp16")
    net = DistributedDataParallel(model, device_ids=[local_rank] if device.type == "cuda" else None) \
        if world > 1 else model
    state = TrainingState(cfg, device, rank, world, model, torch.compile(net) if cfg.compile else net, optimizer,
                          scheduler, scaler, train_set, val_set, sampler)
    if cfg.resume:
        path = Path(cfg.out) / "checkpoint.pt"
        saved = load_checkpoint(path, device)
        check_same_config(path, saved["model_config"], asdict(model_cfg))
        model.load_state_dict(saved["model"])
        optimizer.load_state_dict(saved["optimizer"])
        scheduler.load_state_dict(saved["scheduler"])
        scaler.load_state_dict(saved["scaler"])
        state.step, state.epoch, state.batch_in_epoch = saved["step"], saved["epoch"], saved["batch_in_epoch"]
        torch.set_rng_state(saved["rng"][rank % len(saved["rng"])])
    elif cfg.init:
        saved = load_checkpoint(cfg.init, device)
        check_same_config(cfg.init, saved["model_config"], asdict(model_cfg), may_differ=FINE_TUNABLE)
        load_fine_tuned(cfg.init, model, saved["model"])
    return state


def save(state: TrainingState, path: Path) -> None:
    """Checkpoint ``state`` to ``path`` (rank 0 writes; every rank's RNG state is kept)."""
    rng = [torch.get_rng_state()]
    if state.world > 1:
        rng = [None] * state.world
        dist.all_gather_object(rng, torch.get_rng_state())
    if state.main:
        cfg = state.cfg
        save_checkpoint(path, {
            "model": state.model.state_dict(), "optimizer": state.optimizer.state_dict(),
            "scheduler": state.scheduler.state_dict(), "scaler": state.scaler.state_dict(), "step": state.step,
            "epoch": state.epoch, "batch_in_epoch": state.batch_in_epoch, "rng": rng,
            "model_config": asdict(state.model.cfg), "train_config": asdict(cfg),
            "data": {"sources": list(cfg.data), "train_episodes": len(state.train_set.episodes),
                     "train_windows": len(state.train_set)}})


def train_step(state: TrainingState, batch: dict) -> tuple[dict[str, torch.Tensor], float]:
    """One optimiser step on ``batch``; returns the loss terms and the gradient norm."""
    cfg = state.cfg
    dtype = {"bf16": torch.bfloat16, "fp16": torch.float16}.get(cfg.precision)
    with torch.autocast(state.device.type, dtype=dtype, enabled=dtype is not None):
        terms = loss_terms(state.net, batch, cfg, state.step)
    if not torch.isfinite(terms["loss"]):
        last = Path(cfg.out) / "checkpoint.pt"
        raise TrainingDiverged(f"loss became {terms['loss'].item()} at step {state.step + 1}; stopped without "
                               f"saving. The last good checkpoint is {last if last.exists() else 'none'}; "
                               "try a lower --lr or --precision fp32")
    state.optimizer.zero_grad(set_to_none=True)
    state.scaler.scale(terms["loss"]).backward()
    state.scaler.unscale_(state.optimizer)
    grad_norm = torch.nn.utils.clip_grad_norm_(state.model.parameters(), cfg.grad_clip)
    state.scaler.step(state.optimizer)
    state.scaler.update()
    state.scheduler.step()
    state.step += 1
    state.batch_in_epoch += 1
    return terms, float(grad_norm)


def train(cfg: TrainConfig) -> dict:
    """Train until ``cfg.steps``; returns the last logged metrics. Rank 0 writes everything.
    SIGINT or SIGTERM stops after the current step with a checkpoint to resume from."""
    state = setup(cfg)
    out = Path(cfg.out)
    if state.main:
        out.mkdir(parents=True, exist_ok=True)
        (out / "config.json").write_text(json.dumps(asdict(cfg), indent=2))
        print(state.model.summary())
        print(f"{len(state.train_set)} training windows from {len(state.train_set.episodes)} episodes, "
              f"{len(state.val_set)} validation windows; {state.world} process(es) on {state.device}")
        if state.train_set.too_short:
            print(f"skipped {state.train_set.too_short} training episodes shorter than the "
                  f"{cfg.context + cfg.horizon}-frame window")
    stop: dict[str, str | None] = {"signal": None}
    previous = {s: signal.signal(s, lambda signum, _: stop.update(signal=signal.Signals(signum).name))
                for s in (signal.SIGINT, signal.SIGTERM)}
    val_loader = DataLoader(state.val_set, batch_size=cfg.batch_size, shuffle=False, num_workers=cfg.workers)
    log = open_metrics_log(out / "metrics.jsonl", state.step) if state.main else None
    bar = tqdm(total=cfg.steps, initial=state.step, disable=not (state.main and cfg.progress), unit="step",
               desc="train")
    metrics: dict = {}
    start_time, start_step = time.perf_counter(), state.step
    batches_per_epoch = len(state.sampler) // cfg.batch_size
    try:
        while state.step < cfg.steps and stop["signal"] is None:
            state.sampler.set_epoch(state.epoch)
            indices = list(state.sampler)[state.batch_in_epoch * cfg.batch_size: batches_per_epoch * cfg.batch_size]
            loader = DataLoader(state.train_set, batch_size=cfg.batch_size, sampler=indices,
                                num_workers=cfg.workers, drop_last=True)
            for batch in loader:
                terms, grad_norm = train_step(state, {k: v.to(state.device, non_blocking=True)
                                                      for k, v in batch.items()})
                step = state.step
                bar.update(1)
                if step % cfg.log_every == 0 or step == cfg.steps:
                    elapsed = time.perf_counter() - start_time
                    metrics = {"step": step, **{k: v.item() for k, v in terms.items()}, "grad_norm": grad_norm,
                               "lr": state.scheduler.get_last_lr()[0],
                               "samples_per_s": (step - start_step) * cfg.batch_size * state.world / elapsed}
                    bar.set_postfix(loss=f"{metrics['loss']:.4f}", l1=f"{metrics['l1']:.4f}")
                if state.main and state.val_set.windows and (step % cfg.val_every == 0 or step == cfg.steps):
                    metrics.update(validate(state.model, val_loader, cfg.context, state.device, cfg.val_windows,
                                            cfg.val_samples))
                if state.main and metrics.get("step") == step:
                    log.write(json.dumps(metrics) + "\n")
                    log.flush()
                if step % cfg.checkpoint_every == 0:
                    save(state, out / "checkpoint.pt")
                if step >= cfg.steps or stop["signal"] is not None:
                    break
            else:
                state.epoch, state.batch_in_epoch = state.epoch + 1, 0
        save(state, out / "checkpoint.pt")
        if state.step >= cfg.steps:
            save(state, out / "final.pt")
        if state.main and stop["signal"]:
            print(f"stopped by {stop['signal']} at step {state.step}; resume with --resume --out {out}")
    finally:
        bar.close()
        for s, handler in previous.items():
            signal.signal(s, handler)
        if log:
            log.close()
    return metrics
