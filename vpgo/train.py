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
weight); ``free_bits`` (nats per frame: the KL of a step counts at least this much, so
the latent is not pushed to carry nothing); ``any_windows`` (with ``windows="action"``, this
fraction of the steps trains on the paper's windows instead: 10 predicted frames from any
start, so the model also sees context frames taken mid-action, with the object already held).

Scalars (losses, KL, validation PSNR) go to ``metrics.jsonl`` and to TensorBoard event
files in the run directory (``tensorboard --logdir runs/``), with a picture of validation
predictions at each validation.
"""

from __future__ import annotations

import json
import math
import os
import signal
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import torch
import torch.distributed as dist
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader, DistributedSampler, default_collate
from tqdm import tqdm

from collect.dataset import EpisodeDataset
from collect.lerobot import LeRobotKeys
from vpgo.carry import camera_numbers
from vpgo.checkpoint import check_same_config, load_checkpoint, load_fine_tuned, save_checkpoint
from vpgo.device import Precision, resolve_device, resolve_precision
from vpgo.metrics import masked_psnr, psnr
from vpgo.model import CONFIGS, CONTEXT_FRAMES, VPGO, VPGOConfig
from vpgo.runlog import RunLog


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
    context: int = CONTEXT_FRAMES
    horizon: int = 10
    grad_clip: float = 10.0
    init: str | None = None  # fine-tune: start from this checkpoint's weights
    resume: bool = False
    device: str = "auto"
    precision: str = "auto"  # auto | fp32 | bf16 | fp16 (vpgo.device.resolve_precision)
    compile: bool = False
    workers: int = 0
    seed: int = 0
    log_every: int = 10
    checkpoint_every: int = 500
    val_every: int = 500
    val_windows: int = 64
    use_state: bool = False
    carry: bool = False  # the carry path (vpgo.carry) through the training episodes' one camera; may be added by --init
    carry_paste: float = 0.0  # with carry: VPGOConfig.carry_paste (pixels; 0: none); may be added by --init
    encoder: str | None = None  # override the named config's encoder (ablation A2)
    windows: str = "any"  # any | action: one window per semantic action
    any_windows: float = 0.0  # with windows="action": fraction of steps on 10-frame windows from any start
    curriculum: int = 0  # steps over which the trained horizon grows from 10 frames to horizon
    own_frames: float = 0.0  # scheduled sampling: probability of feeding the model's own prediction
    own_frames_ramp: int = 0  # steps over which that probability rises from 0
    change_weight: float = 0.0  # extra L1 weight of pixels that differ from the last context frame
    free_bits: float = 0.0  # nats per frame below which the KL is not pushed down
    val_samples: int = 4  # prior samples per validation window (best minus average)
    cache: bool = False
    progress: bool = True
    lerobot: LeRobotKeys = LeRobotKeys()  # which features of LeRobotDataset folders in data

    def __post_init__(self):
        if self.config not in CONFIGS:
            raise ValueError(f"--config must be one of {sorted(CONFIGS)}, got {self.config!r}")
        if self.carry_paste and not self.carry:
            raise ValueError(f"--carry-paste {self.carry_paste} pastes along the carry path: add --carry")
        if not 0 <= self.any_windows < 1:
            raise ValueError(f"--any-windows must be a fraction in [0, 1), got {self.any_windows}")
        if self.any_windows and self.windows != "action":
            raise ValueError("--any-windows mixes windows from any start into --windows action; "
                             f"got --windows {self.windows}")
        if not 0 <= self.own_frames <= 1:
            raise ValueError(f"--own-frames must be a probability in [0, 1], got {self.own_frames}")
        if min(self.curriculum, self.own_frames_ramp, self.change_weight, self.free_bits) < 0:
            raise ValueError("--curriculum, --own-frames-ramp, --change-weight and --free-bits must be >= 0")
        if min(self.steps, self.batch_size, self.context, self.horizon, self.val_samples) < 1:
            raise ValueError("--steps, --batch-size, --context, --horizon and --val-samples must be at least 1")

    def model_config(self) -> VPGOConfig:
        changes = {"use_state": self.use_state, "carry_paste": self.carry_paste,
                   **({"encoder": self.encoder} if self.encoder else {})}
        return replace(CONFIGS[self.config], **changes)


class TrainingDiverged(RuntimeError):
    """The loss became NaN or infinite; the last good checkpoint was kept."""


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


PAPER_HORIZON = 10  # frames predicted in the paper's training windows: the curriculum's start and --any-windows


def ramp(step: int, steps: int) -> float:
    """0 -> 1 linearly over ``steps`` (1 at once when steps is 0)."""
    return 1.0 if steps <= 0 else min(1.0, step / steps)


def trained_length(cfg: TrainConfig, step: int) -> int:
    """Frames of the window trained at ``step``: the curriculum's horizon plus the context."""
    short = min(PAPER_HORIZON, cfg.horizon)
    return cfg.context + short + round((cfg.horizon - short) * ramp(step, cfg.curriculum))


def is_any_window_step(cfg: TrainConfig, step: int) -> bool:
    """Whether optimiser step ``step`` (from 0) trains on a window from any start: an evenly
    spread ``cfg.any_windows`` of the steps, fixed by the step so that a resumed run agrees."""
    return math.floor((step + 1) * cfg.any_windows) > math.floor(step * cfg.any_windows)


def loss_terms(model: torch.nn.Module, batch: dict, cfg: TrainConfig, step: int = 0) -> dict[str, torch.Tensor]:
    length = trained_length(cfg, step)
    images = batch["images"][:, :length]
    out = model(images, batch["actions"][:, : length - 1], batch["states"][:, :length], context=cfg.context,
                own_frames=cfg.own_frames * ramp(step, cfg.own_frames_ramp), centring=batch.get("centring"))
    target = images[:, 1:]
    error = (out["frames"].float() - target).abs()
    plain = reconstruction = error.mean()
    if cfg.change_weight:
        changed = (target - images[:, cfg.context - 1: cfg.context]).abs().amax(2, keepdim=True) > CHANGED
        weight = 1 + cfg.change_weight * changed.float()
        reconstruction = (error * weight).mean() / weight.mean()
    kl_per_frame = out["kl"].float().mean(0)  # (T - 1,) nats, batch mean
    kl = kl_per_frame.mean() / target[0, 0].numel()
    penalised = kl_per_frame.clamp(min=cfg.free_bits).mean() / target[0, 0].numel()
    return {"loss": reconstruction + cfg.beta * penalised, "l1": plain, "kl": kl,
            "kl_nats_per_frame": kl_per_frame.mean()}


PICTURED_FRAMES = 8  # predicted frames, evenly spaced, in the validation picture


@torch.no_grad()
def validate(model: VPGO, loader: DataLoader, context: int, device: torch.device, limit: int,
             samples: int) -> tuple[dict[str, float], torch.Tensor]:
    """Validation PSNR over the predicted frames: the mean and best of ``samples`` prior samples,
    copy-last-frame and shuffled actions; and the same inside the moving objects' masks. Also a
    picture (3, 2H, PICTURED_FRAMES x W): the first window's true frames over its first sample."""
    model.eval()
    sums: dict[str, float] = {}
    count, picture = 0, None

    def add(name: str, values: torch.Tensor) -> None:
        finite = values[torch.isfinite(values)]
        total, n = sums.get(name, (0.0, 0))
        sums[name] = (total + finite.sum().item(), n + len(finite))

    for batch in loader:
        images, actions = batch["images"].to(device), batch["actions"].to(device)
        states, centring = batch["states"].to(device)[:, :context], batch["centring"].to(device)
        mask = batch["object_mask"].to(device)[:, context:]
        future = images[:, context:]
        predicted = model.predict(images[:, :context], actions, samples, states, centring=centring)
        shuffled = model.predict(images[:, :context], actions.roll(1, dims=0), 1, states,
                                 centring=centring.roll(1, dims=0))[:, 0]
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
        if picture is None:
            shown = torch.linspace(0, future.shape[1] - 1, min(PICTURED_FRAMES, future.shape[1])).round().long()
            pair = torch.cat([future[0, shown], predicted[0, 0, shown]], dim=-2)  # (F, 3, 2H, W)
            picture = pair.permute(1, 2, 0, 3).flatten(2).clamp(0, 1).cpu()
        count += len(images)
        if count >= limit:
            break
    model.train()
    result = {f"val_psnr_{k}": total / n for k, (total, n) in sums.items() if n}
    if "val_psnr_model_best" in result:
        result["val_psnr_best_minus_average"] = result["val_psnr_model_best"] - result["val_psnr_model"]
    return result, picture


def _distributed() -> tuple[int, int, int]:
    return int(os.environ.get("RANK", 0)), int(os.environ.get("WORLD_SIZE", 1)), int(os.environ.get("LOCAL_RANK", 0))


@dataclass
class TrainingState:
    """Everything a run needs and a checkpoint restores; ``step`` counts optimiser steps."""

    cfg: TrainConfig
    device: torch.device
    precision: Precision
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
    any_set: EpisodeDataset | None  # the training split's 10-frame windows from any start (cfg.any_windows)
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
    precision = resolve_precision(cfg.precision, device)
    model_cfg = cfg.model_config()
    torch.manual_seed(cfg.seed + rank)
    train_set = EpisodeDataset(list(cfg.data), "train", cfg.context, cfg.horizon, model_cfg.image_size,
                               cache=cfg.cache, starts=cfg.windows, lerobot=cfg.lerobot)
    val_set = EpisodeDataset(list(cfg.data), "val", cfg.context, cfg.horizon, model_cfg.image_size,
                             object_masks=True, starts=cfg.windows, lerobot=cfg.lerobot)
    any_set = train_set.with_windows(min(PAPER_HORIZON, cfg.horizon)) if cfg.any_windows else None
    if len(train_set) < cfg.batch_size * world:
        raise ValueError(f"--data {' '.join(cfg.data)}: {len(train_set)} training windows of "
                         f"{cfg.context + cfg.horizon} frames, fewer than one batch ({cfg.batch_size} x {world})")
    if cfg.carry:
        model_cfg = replace(model_cfg, camera=camera_numbers(*train_set.camera()))
    sampler = DistributedSampler(train_set, num_replicas=world, rank=rank, shuffle=True, seed=cfg.seed, drop_last=True)
    model = VPGO(model_cfg).to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda s: lr_factor(cfg, s))
    scaler = torch.amp.GradScaler(device.type, enabled=precision.name == "fp16")
    net = DistributedDataParallel(model, device_ids=[local_rank] if device.type == "cuda" else None) \
        if world > 1 else model
    state = TrainingState(cfg, device, precision, rank, world, model, torch.compile(net) if cfg.compile else net,
                          optimizer, scheduler, scaler, train_set, val_set, sampler, any_set)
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
        check_same_config(cfg.init, saved["model_config"], asdict(model_cfg), fine_tuning=True)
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
    dtype = state.precision.dtype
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
    return terms, float(grad_norm)


def training_batches(state: TrainingState):
    """Batches from ``state.step`` on: the sampler's windows epoch after epoch, with a batch of
    ``state.any_set`` drawn at every step that ``is_any_window_step`` picks. ``state.epoch`` and
    ``state.batch_in_epoch`` count the sampler's batches handed out, so a checkpoint resumes there."""
    cfg = state.cfg
    batches_per_epoch = len(state.sampler) // cfg.batch_size
    while True:
        state.sampler.set_epoch(state.epoch)
        indices = list(state.sampler)[state.batch_in_epoch * cfg.batch_size: batches_per_epoch * cfg.batch_size]
        for batch in DataLoader(state.train_set, batch_size=cfg.batch_size, sampler=indices,
                                num_workers=cfg.workers, drop_last=True):
            while is_any_window_step(cfg, state.step):
                draw = torch.Generator().manual_seed(cfg.seed + state.world * state.step + state.rank)
                picks = torch.randint(len(state.any_set), (cfg.batch_size,), generator=draw).tolist()
                yield default_collate([state.any_set[i] for i in picks])
            state.batch_in_epoch += 1
            yield batch
        state.epoch, state.batch_in_epoch = state.epoch + 1, 0


def train(cfg: TrainConfig) -> dict:
    """Train until ``cfg.steps``; returns the last logged metrics. Rank 0 writes everything.
    SIGINT or SIGTERM stops after the current step with a checkpoint to resume from."""
    state = setup(cfg)
    out = Path(cfg.out)
    if state.main:
        out.mkdir(parents=True, exist_ok=True)
        (out / "config.json").write_text(json.dumps(
            {**asdict(cfg), "precision_resolved": {"name": state.precision.name, "reason": state.precision.reason}},
            indent=2))
        print(state.model.summary(), f"; {state.precision.name} ({state.precision.reason})")
        print(f"{len(state.train_set)} training windows from {len(state.train_set.episodes)} episodes, "
              f"{len(state.val_set)} validation windows; {state.world} process(es) on {state.device}")
        if state.train_set.too_short:
            print(f"skipped {state.train_set.too_short} training episodes shorter than the "
                  f"{cfg.context + cfg.horizon}-frame window")
    stop: dict[str, str | None] = {"signal": None}
    previous = {s: signal.signal(s, lambda signum, _: stop.update(signal=signal.Signals(signum).name))
                for s in (signal.SIGINT, signal.SIGTERM)}
    val_loader = DataLoader(state.val_set, batch_size=cfg.batch_size, shuffle=False, num_workers=cfg.workers)
    log = RunLog(out, state.step) if state.main else None
    bar = tqdm(total=cfg.steps, initial=state.step, disable=not (state.main and cfg.progress), unit="step",
               desc="train")
    metrics: dict = {}
    start_time, start_step = time.perf_counter(), state.step
    try:
        batches = training_batches(state)  # advanced only for a step that will be trained, so a checkpoint counts it
        while state.step < cfg.steps and stop["signal"] is None:
            terms, grad_norm = train_step(state, {k: v.to(state.device, non_blocking=True)
                                                  for k, v in next(batches).items()})
            step = state.step
            bar.update(1)
            if step % cfg.log_every == 0 or step == cfg.steps:
                elapsed = time.perf_counter() - start_time
                metrics = {"step": step, **{k: v.item() for k, v in terms.items()}, "grad_norm": grad_norm,
                           "lr": state.scheduler.get_last_lr()[0],
                           "samples_per_s": (step - start_step) * cfg.batch_size * state.world / elapsed}
                bar.set_postfix(loss=f"{metrics['loss']:.4f}", l1=f"{metrics['l1']:.4f}")
            if state.main and state.val_set.windows and (step % cfg.val_every == 0 or step == cfg.steps):
                scores, picture = validate(state.model, val_loader, cfg.context, state.device, cfg.val_windows,
                                           cfg.val_samples)
                metrics.update(scores)
                log.image("validation/truth_over_prediction", picture, step)
            if state.main and metrics.get("step") == step:
                log.scalars(metrics)
            if step % cfg.checkpoint_every == 0:
                save(state, out / "checkpoint.pt")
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
