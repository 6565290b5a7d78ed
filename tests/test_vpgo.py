import json
import math
import os
import shutil
import subprocess
import sys
from dataclasses import asdict, replace
from pathlib import Path

import warnings

import h5py
import pytest
import torch
import torch.nn.functional as F

from vpgo.checkpoint import CheckpointError, load_checkpoint, model_from_checkpoint
from vpgo.model import CONFIGS, ENCODERS, VPGO, VPGOConfig, count_parameters
from vpgo.train import TrainConfig, TrainingDiverged, lr_factor, train


def batch(b=2, t=4, cfg: VPGOConfig = CONFIGS["tiny"]):
    g = torch.Generator().manual_seed(0)
    return (torch.rand(b, t, 3, *cfg.image_size, generator=g), torch.randn(b, t - 1, 5, generator=g),
            torch.randn(b, t, 5, generator=g))


@pytest.mark.parametrize("name", ["tiny", "small", "paper"])
def test_shapes_for_every_config(name):
    cfg = CONFIGS[name]
    model = VPGO(cfg)
    images, actions, states = batch(1, 3, cfg)
    out = model(images, actions, states)
    assert out["frames"].shape == (1, 2, 3, 48, 64) and out["kl"].shape == (1, 2)
    assert 0 <= out["frames"].min() and out["frames"].max() <= 1


@pytest.mark.parametrize("encoder", sorted(ENCODERS))
@pytest.mark.parametrize("use_state", [False, True])
def test_encoders_and_optional_inputs(encoder, use_state):
    model = VPGO(replace(CONFIGS["tiny"], encoder=encoder, use_state=use_state))
    images, actions, states = batch()
    assert model(images, actions, states)["frames"].shape == (2, 3, 3, 48, 64)
    assert model.predict(images[:, :2], actions, samples=3, states=states[:, :2]).shape == (2, 3, 2, 3, 48, 64)


def test_the_decoder_sums_its_parts_of_the_concatenated_convolution():
    decoder = VPGO(CONFIGS["tiny"]).decoder
    h = torch.randn(2, CONFIGS["tiny"].rnn_channels, 3, 4)
    skips = [torch.randn(2, c, 48 // 2**i, 64 // 2**i) for i, c in enumerate(VPGO(CONFIGS["tiny"]).encoder.channels)]
    x = h  # the decoder as written in the paper: upsample, concatenate, convolve
    for block, skip in zip(decoder.blocks, reversed(skips)):
        x = block(torch.cat([F.interpolate(x, size=skip.shape[-2:], mode="nearest"), skip], 1))
    torch.testing.assert_close(decoder(h, decoder.skip_terms(skips)), torch.sigmoid(decoder.out(x)), atol=1e-5,
                               rtol=1e-4)


def test_a_shared_context_predicts_what_one_context_per_row_does():
    model = VPGO(CONFIGS["tiny"]).eval()
    images, actions, states = batch(3, 5)
    shared = images[:1, :2]
    for temperature in (0.0, 1.0):
        torch.manual_seed(1)
        broadcast = model.predict(shared, actions, samples=2, states=states[:1, :2], temperature=temperature)
        torch.manual_seed(1)
        per_row = model.predict(shared.expand(3, -1, -1, -1, -1), actions, samples=2,
                                states=states[:1, :2].expand(3, -1, -1), temperature=temperature)
        torch.testing.assert_close(broadcast, per_row, atol=1e-5, rtol=1e-4)


def test_parameter_counts():
    with torch.device("meta"):  # shapes only: no memory or time for 122M weights
        paper, small = (count_parameters(VPGO(CONFIGS[name])) for name in ("paper", "small"))
    assert abs(paper - 129e6) / 129e6 < 0.10, paper
    assert small <= 5e6


def test_posterior_sees_x_t_and_prior_does_not():
    model = VPGO(CONFIGS["tiny"]).eval()
    calls = {"prior": [], "posterior": []}
    for name in calls:
        getattr(model, name).register_forward_hook(lambda m, i, o, name=name: calls[name].append(o[0].clone()))
    images, actions, _ = batch(1, 3)
    model(images, actions)
    changed = images.clone()
    changed[:, 2] = 1 - changed[:, 2]  # only the last frame, x_2
    model(changed, actions)
    prior_before, prior_after = calls["prior"][1], calls["prior"][3]  # step t=2 of each pass
    post_before, post_after = calls["posterior"][1], calls["posterior"][3]
    assert torch.allclose(prior_before, prior_after)
    assert not torch.allclose(post_before, post_after)


def test_prior_samples_differ_and_are_reproducible():
    model = VPGO(CONFIGS["tiny"]).eval()
    images, actions, _ = batch()
    torch.manual_seed(1)
    first = model.predict(images[:, :2], actions, samples=4)
    torch.manual_seed(1)
    assert torch.equal(first, model.predict(images[:, :2], actions, samples=4))
    assert not torch.allclose(first[:, 0], first[:, 1])


def test_temperature_zero_rolls_out_the_prior_mean():
    model = VPGO(CONFIGS["tiny"]).eval()
    images, actions, _ = batch()
    mean = model.predict(images[:, :2], actions, samples=3, temperature=0.0)
    # Equal up to rounding: rows of one batch may take differently blocked kernels (seen on AMD EPYC).
    torch.testing.assert_close(mean[:, 1:], mean[:, :1].expand_as(mean[:, 1:]), rtol=0, atol=1e-5)
    nearer = model.predict(images[:, :2], actions, samples=8, temperature=0.25)
    farther = model.predict(images[:, :2], actions, samples=8, temperature=1.0)
    spread = lambda x: (x - mean[:, :1]).abs().mean().item()  # noqa: E731
    assert 0 < spread(nearer) < spread(farther)


def run_config(data: Path, out: Path, **changes) -> TrainConfig:
    base = TrainConfig(data=(str(data),), out=str(out), config="tiny", steps=6, batch_size=4, lr=3e-3,
                       warmup=1, log_every=1, checkpoint_every=1000, val_every=1000, progress=False)
    return replace(base, **changes)


def losses(out: Path) -> list[float]:
    return [json.loads(line)["loss"] for line in (out / "metrics.jsonl").read_text().splitlines()]


@pytest.mark.slow
def test_tiny_overfits_a_handful_of_sequences(episode_dir, tmp_path):
    from collect.episode_file import read_episode, write_episode

    episode = read_episode(next(episode_dir.glob("*.hdf5")))
    # The first 16 frames: 5 windows. With 20 the loss ratio at step 150 was 0.485-0.499, too near
    # the bound; with 5 it is 0.40.
    frames, steps = slice(0, 16), slice(0, 15)
    write_episode(tmp_path / "few" / "episode_000000.hdf5", replace(
        episode, rgb=episode.rgb[frames], depth=episode.depth[frames], states=episode.states[frames],
        joint_pos=episode.joint_pos[frames], object_positions=episode.object_positions[frames],
        segmentation=episode.segmentation[frames], actions=episode.actions[steps],
        semantic_index=episode.semantic_index[steps], element_index=episode.element_index[steps],
        movement_index=episode.movement_index[steps]))
    train(run_config(tmp_path / "few", tmp_path / "run", steps=150))
    history = losses(tmp_path / "run")
    assert sum(history[-10:]) / 10 < 0.5 * sum(history[:5]) / 5, (history[:5], history[-10:])


def test_cosine_schedule_warms_up_then_decays_to_min_lr():
    constant = TrainConfig(data=(), out="", steps=100, lr=1e-3, warmup=10)
    cosine = replace(constant, min_lr=1e-4)
    assert lr_factor(cosine, 0) == lr_factor(constant, 0) == pytest.approx(0.1)
    assert lr_factor(cosine, 10) == pytest.approx(1.0)
    assert lr_factor(cosine, 55) == pytest.approx(0.55)  # halfway between 1 and 0.1
    assert lr_factor(cosine, 100) == lr_factor(cosine, 500) == pytest.approx(0.1)
    assert lr_factor(constant, 100) == 1.0


@pytest.mark.slow
def test_resume_continues_exactly(episode_dir, tmp_path):
    train(run_config(episode_dir, tmp_path / "straight"))
    train(run_config(episode_dir, tmp_path / "resumed", steps=2))
    train(run_config(episode_dir, tmp_path / "resumed", steps=3))  # a fresh run in the same --out starts anew
    with open(tmp_path / "resumed" / "metrics.jsonl", "a") as log:  # killed past its checkpoint, mid-line
        log.write(json.dumps({"step": 4, "loss": -1.0}) + "\n" + '{"step": 5, "lo')
    train(run_config(episode_dir, tmp_path / "resumed", steps=6, resume=True))
    straight, resumed = losses(tmp_path / "straight"), losses(tmp_path / "resumed")
    steps = [json.loads(line)["step"] for line in (tmp_path / "resumed" / "metrics.jsonl").read_text().splitlines()]
    assert steps == [1, 2, 3, 4, 5, 6]
    # Same batches, weights, optimiser moments and z noise: equal up to float reassociation
    # (two identical fresh runs differ by up to 1.1e-4 relative on AMD EPYC).
    assert resumed[3:] == pytest.approx(straight[3:], rel=1e-3)
    assert resumed[:3] == pytest.approx(straight[:3], rel=1e-3)
    final = load_checkpoint(tmp_path / "resumed" / "final.pt")
    assert final["step"] == 6 and final["data"]["train_episodes"] == 2


def test_a_saved_state_restores_every_part_of_training(episode_dir, tmp_path):
    from torch.utils.data import DataLoader

    from vpgo.train import save, setup, train_step

    cfg = run_config(episode_dir, tmp_path / "run")
    state = setup(cfg)
    batch = next(iter(DataLoader(state.train_set, batch_size=4)))
    for _ in range(2):
        train_step(state, batch)
    state.epoch, state.batch_in_epoch = 3, 1
    (tmp_path / "run").mkdir()
    save(state, tmp_path / "run" / "checkpoint.pt")
    saved = load_checkpoint(tmp_path / "run" / "checkpoint.pt")
    assert (saved["step"], saved["epoch"], saved["batch_in_epoch"]) == (2, 3, 1)
    assert saved["train_config"]["out"] == str(tmp_path / "run") and saved["data"]["train_episodes"] == 2
    again = setup(replace(cfg, resume=True))
    assert (again.step, again.epoch, again.batch_in_epoch) == (2, 3, 1)
    for name, value in state.model.state_dict().items():
        assert torch.equal(value, again.model.state_dict()[name]), name
    assert again.scheduler.get_last_lr() == state.scheduler.get_last_lr()
    moments = [s["exp_avg"] for s in state.optimizer.state_dict()["state"].values()]
    restored = [s["exp_avg"] for s in again.optimizer.state_dict()["state"].values()]
    assert len(moments) == len(restored) > 0 and all(torch.equal(a, b) for a, b in zip(moments, restored))


def test_any_windows_are_mixed_in_at_steps_a_resumed_run_repeats(episode_dir, tmp_path):
    from vpgo.train import is_any_window_step, setup, training_batches

    cfg = run_config(episode_dir, tmp_path / "run", windows="action", horizon=20, batch_size=2, any_windows=0.25)
    assert [is_any_window_step(cfg, s) for s in range(8)] == [False, False, False, True] * 2

    def first_frames_and_lengths(state, steps):
        batches, seen = training_batches(state), []
        for _ in range(steps):
            batch = next(batches)
            seen.append((batch["images"].shape[1], batch["images"][:, 0].sum().item()))
            state.step += 1
        return seen

    straight = first_frames_and_lengths(setup(cfg), 8)
    assert [length for length, _ in straight] == [22, 22, 22, 12] * 2  # 2 context + 20 or 10 predicted
    assert len({first for length, first in straight if length == 12}) == 2  # not the same windows each time
    interrupted = setup(cfg)
    first_frames_and_lengths(interrupted, 5)
    assert (interrupted.epoch, interrupted.batch_in_epoch) == (3, 1)  # one sampler batch per epoch here
    again = setup(cfg)
    again.step, again.epoch, again.batch_in_epoch = interrupted.step, interrupted.epoch, interrupted.batch_in_epoch
    assert first_frames_and_lengths(again, 3) == straight[5:]
    with pytest.raises(ValueError, match="--any-windows"):
        replace(cfg, windows="any")


def test_fine_tune_starts_from_the_checkpoint(episode_dir, tmp_path):
    train(run_config(episode_dir, tmp_path / "pre", steps=2))
    pretrained = model_from_checkpoint(tmp_path / "pre" / "final.pt")
    train(run_config(episode_dir, tmp_path / "fine", steps=1, lr=0.0, init=str(tmp_path / "pre" / "final.pt")))
    tuned = model_from_checkpoint(tmp_path / "fine" / "final.pt")
    for a, b in zip(pretrained.state_dict().values(), tuned.state_dict().values()):
        assert torch.equal(a, b)
    with pytest.raises(CheckpointError, match="another model config"):
        train(run_config(episode_dir, tmp_path / "other", steps=1, config="small",
                         init=str(tmp_path / "pre" / "final.pt")))
    # Fine-tuning may add the carry path, through the episodes' camera, and nothing else.
    train(run_config(episode_dir, tmp_path / "carry", steps=1, init=str(tmp_path / "pre" / "final.pt"), carry=True,
                     windows="action", horizon=20, batch_size=2))
    camera = load_checkpoint(tmp_path / "carry" / "final.pt")["model_config"]["camera"]
    assert len(camera) == 16 and tuple(camera[2:4]) == (32.0, 24.0)  # the principal point at 48x64
    with pytest.raises(CheckpointError, match="camera"):  # not taken away again
        train(run_config(episode_dir, tmp_path / "uncarried", steps=1, init=str(tmp_path / "carry" / "final.pt")))


def test_nan_loss_stops_without_saving(episode_dir, tmp_path):
    poisoned = tmp_path / "poisoned"
    poisoned.mkdir()
    for path in episode_dir.glob("*.hdf5"):
        shutil.copy(path, poisoned / path.name)
        with h5py.File(poisoned / path.name, "a") as f:
            f["policy/actions"][...] = float("nan")
    with pytest.raises(TrainingDiverged, match="loss became nan at step 1"):
        train(run_config(poisoned, tmp_path / "run", checkpoint_every=1))
    assert not (tmp_path / "run" / "checkpoint.pt").exists()


def test_corrupt_and_foreign_checkpoints_are_refused(tmp_path):
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"\x00\x01 not a checkpoint" * 50)
    with pytest.raises(CheckpointError, match="garbage.pt: not a readable checkpoint"):
        load_checkpoint(garbage)
    foreign = tmp_path / "foreign.pt"
    torch.save({"state_dict": {}}, foreign)
    with pytest.raises(CheckpointError, match="not a VP-GO checkpoint"):
        load_checkpoint(foreign)
    with pytest.raises(CheckpointError, match="no such checkpoint"):
        load_checkpoint(tmp_path / "missing.pt")


def test_checkpoints_from_before_a_config_field_existed_load_with_its_default(tmp_path):
    from vpgo.checkpoint import check_same_config, save_checkpoint

    config = asdict(CONFIGS["tiny"])
    del config["use_state"]  # a checkpoint saved before the field was added
    path = save_checkpoint(tmp_path / "old.pt", {"model": VPGO(CONFIGS["tiny"]).state_dict(), "model_config": config})
    check_same_config(path, config, asdict(CONFIGS["tiny"]))
    assert model_from_checkpoint(path).cfg.use_state is False
    with pytest.raises(CheckpointError, match="use_state: checkpoint False vs run True"):
        check_same_config(path, config, asdict(replace(CONFIGS["tiny"], use_state=True)))


def test_fine_tuning_may_add_the_pixel_paste_to_a_carry_model_and_resuming_may_not(tmp_path):
    from vpgo.checkpoint import check_same_config

    carrying = asdict(replace(CONFIGS["tiny"], camera=tuple(range(16))))
    pasting = {**carrying, "carry_paste": 4.0}
    check_same_config("carry.pt", carrying, pasting, fine_tuning=True)
    with pytest.raises(CheckpointError, match="carry_paste: checkpoint 0.0 vs run 4.0"):
        check_same_config("carry.pt", carrying, pasting)  # --resume: the same run, the same model
    with pytest.raises(CheckpointError, match="rnn_channels"):
        check_same_config("carry.pt", carrying, {**pasting, "rnn_channels": 32}, fine_tuning=True)


def test_exporting_may_switch_the_pixel_paste_on_for_a_carry_model_only(tmp_path):
    from vpgo.checkpoint import export_weights, save_checkpoint

    carrying = VPGO(replace(CONFIGS["tiny"], camera=tuple(range(16))))
    source = save_checkpoint(tmp_path / "carry.pt", {"model": carrying.state_dict(), "step": 3,
                                                     "model_config": asdict(carrying.cfg), "optimizer": {}})
    exported = load_checkpoint(export_weights(source, tmp_path / "pasting.pt", carry_paste=2.5))
    assert "optimizer" not in exported and exported["step"] == 3
    pasting = model_from_checkpoint(tmp_path / "pasting.pt")
    assert pasting.cfg.carry_paste == 2.5
    assert all(torch.equal(w, carrying.state_dict()[k]) for k, w in pasting.state_dict().items())
    plain = save_checkpoint(tmp_path / "plain.pt", {"model": VPGO(CONFIGS["tiny"]).state_dict(),
                                                    "model_config": asdict(CONFIGS["tiny"])})
    with pytest.raises(CheckpointError, match="plain.pt: --carry-paste pastes along the carry path"):
        export_weights(plain, tmp_path / "never.pt", carry_paste=2.5)
    assert not (tmp_path / "never.pt").exists()


def test_checkpoints_of_removed_experiments_load_only_with_them_off(tmp_path):
    from vpgo.checkpoint import save_checkpoint

    weights = VPGO(CONFIGS["tiny"]).state_dict()
    off = {**asdict(CONFIGS["tiny"]), "use_labels": False, "n_labels": 11, "skips": "last_context"}
    assert model_from_checkpoint(save_checkpoint(tmp_path / "off.pt", {"model": weights, "model_config": off})).cfg \
        == CONFIGS["tiny"]
    on = save_checkpoint(tmp_path / "on.pt", {"model": weights, "model_config": {**off, "skips": "latest"}})
    with pytest.raises(CheckpointError, match="on.pt: made with skips='latest'.*experiments-2026-12"):
        model_from_checkpoint(on)


@pytest.mark.slow
def test_two_process_gloo_ddp(episode_dir, tmp_path):
    script = Path(sys.executable).with_name("train-vpgo")
    assert script.exists(), "the package is not installed: pip install -e ."
    out = tmp_path / "ddp"
    command = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node=2", "--master_port=29517",
               str(script), "--data", str(episode_dir), "--out", str(out), "--config", "tiny", "--steps", "3",
               "--batch-size", "2", "--device", "cpu"]
    result = subprocess.run(command, capture_output=True, text=True, timeout=300,
                            env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.count("VP-GO") == 1  # rank 0 alone logs
    assert load_checkpoint(out / "final.pt")["step"] == 3


@pytest.mark.slow
def test_sigterm_saves_a_checkpoint_that_resumes(episode_dir, tmp_path):
    import signal
    import time

    out = tmp_path / "run"
    script = Path(sys.executable).with_name("train-vpgo")
    process = subprocess.Popen([str(script), "--data", str(episode_dir), "--out", str(out), "--config", "tiny",
                                "--steps", "100000", "--batch-size", "2", "--checkpoint-every", "100000"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while time.time() < deadline and not (out / "metrics.jsonl").exists():
        time.sleep(0.2)
    time.sleep(2.0)
    process.send_signal(signal.SIGTERM)
    stdout, _ = process.communicate(timeout=120)
    assert process.returncode == 0 and "stopped by SIGTERM" in stdout
    step = load_checkpoint(out / "checkpoint.pt")["step"]
    assert step > 0 and not (out / "final.pt").exists()
    train(run_config(episode_dir, out, steps=step + 2, batch_size=2, resume=True))
    assert load_checkpoint(out / "final.pt")["step"] == step + 2


def test_bf16_autocast_trains_on_cpu(episode_dir, tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # emulated on CPUs without native bf16: slow, still correct
        metrics = train(run_config(episode_dir, tmp_path / "bf16", steps=2, precision="bf16"))
    assert metrics["step"] == 2 and math.isfinite(metrics["loss"]) and metrics["loss"] > 0
    recorded = json.loads((tmp_path / "bf16" / "config.json").read_text())["precision_resolved"]
    assert recorded == {"name": "bf16", "reason": "requested"}


def test_training_writes_tensorboard_events_with_the_loss(episode_dir, tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from collect.dataset import split_of

    data = tmp_path / "data"
    shutil.copytree(episode_dir, data)
    val_name = next(f"episode_{i:06d}.hdf5" for i in range(100, 1000) if split_of(f"episode_{i:06d}.hdf5") == "val")
    shutil.copy(next(episode_dir.glob("*.hdf5")), data / val_name)  # so that validation runs
    train(run_config(data, tmp_path / "run", steps=3, val_every=3, val_windows=2, val_samples=2))
    events = EventAccumulator(str(tmp_path / "run"), size_guidance={"images": 0}).Reload()
    losses_logged = [(e.step, e.value) for e in events.Scalars("train/loss")]
    assert [step for step, _ in losses_logged] == [1, 2, 3]
    assert [value for _, value in losses_logged] == pytest.approx(losses(tmp_path / "run"))
    assert "validation/val_psnr_model" in events.Tags()["scalars"]
    assert events.Images("validation/truth_over_prediction")[0].height == 2 * 48


def test_scheduled_sampling_feeds_back_the_models_own_frames():
    model = VPGO(CONFIGS["tiny"])
    calls = []
    model.encoder.register_forward_hook(lambda m, i, o: calls.append(i[0].shape[0]))
    images, actions, _ = batch(2, 6)
    torch.manual_seed(0)
    forced = model(images, actions)["frames"]
    assert calls == [12]  # teacher forcing: the true frames, encoded once
    calls.clear()
    torch.manual_seed(0)
    fed_back = model(images, actions, own_frames=1.0)["frames"]
    assert calls == [12, 2, 2, 2]  # and the model's own last prediction at each step after the context
    assert torch.allclose(forced[:, :2], fed_back[:, :2]) and not torch.allclose(forced[:, 2:], fed_back[:, 2:])


def test_change_weighted_loss_weighs_only_changed_pixels(episode_dir, tmp_path):
    from vpgo.train import loss_terms, trained_length

    model = VPGO(CONFIGS["tiny"])
    images, actions, states = batch(2, 5)
    cfg = run_config(episode_dir, tmp_path, context=2, horizon=3)
    moving = {"images": images, "actions": actions, "states": states}
    still = {**moving, "images": images[:, 1:2].expand_as(images).clone()}  # nothing changes after x_1
    for data, differs in ((moving, True), (still, False)):
        terms = []
        for weight in (0.0, 5.0):
            torch.manual_seed(0)
            terms.append(loss_terms(model, data, replace(cfg, change_weight=weight)))
        assert torch.equal(terms[0]["l1"], terms[1]["l1"])  # the plain L1 is logged either way
        assert bool(terms[0]["loss"] != terms[1]["loss"]) == differs
    curriculum = replace(cfg, horizon=30, curriculum=100)
    assert [trained_length(curriculum, s) for s in (0, 50, 100, 500)] == [12, 22, 32, 32]


@pytest.mark.slow
def test_action_windows_start_two_frames_before_each_semantic_action(tmp_path):
    from collect.dataset import EpisodeDataset
    from collect.episode_file import write_episode
    from collect.policies import grasp_episode
    from sim import PandaHeapEnv

    episode = grasp_episode(PandaHeapEnv(), seed=3, actions_per_episode=2)
    write_episode(tmp_path / "episode_000000.hdf5", episode)
    starts = [int(t) for t in range(len(episode.semantic_index))
              if episode.semantic_index[t] >= 0 and (t == 0 or episode.semantic_index[t - 1] != episode.semantic_index[t])]
    dataset = EpisodeDataset([tmp_path], "all", context=2, horizon=20, starts="action")
    assert starts[0] == 1 and [w[1] for w in dataset.windows] == [s - 1 for s in starts]
    second = dataset[1]
    assert second["labels"][1].item() == episode.element_index[starts[1]]  # first movement after the context
    whole = EpisodeDataset([tmp_path], "all", context=2, horizon=episode.length - 2, starts="action")
    assert len(whole) == 1  # the second action has no room for so long a window: skipped


@pytest.mark.slow
def test_kl_stays_informative_after_a_tiny_run(episode_dir, tmp_path):
    from torch.utils.data import DataLoader

    from collect.dataset import EpisodeDataset
    from vpgo.train import validate

    train(run_config(episode_dir, tmp_path / "run", steps=12, batch_size=2, free_bits=2.0, windows="action",
                     horizon=10, own_frames=0.5, change_weight=4.0))
    lines = [json.loads(line) for line in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert all(line["kl"] > 0 for line in lines)
    assert lines[-1]["kl_nats_per_frame"] > 0.1, lines[-1]  # not collapsed onto the prior (~0.01)
    model = model_from_checkpoint(tmp_path / "run" / "final.pt")
    windows = EpisodeDataset([episode_dir], "all", 2, 10, object_masks=True, starts="action")
    scores, picture = validate(model, DataLoader(windows, batch_size=2), 2, torch.device("cpu"), 2, samples=3)
    assert picture.shape == (3, 2 * 48, 8 * 64)
    assert scores["val_psnr_best_minus_average"] > 0  # samples differ
    assert {"val_psnr_object_model", "val_psnr_object_copy_last_frame", "val_psnr_object_shuffled_actions"} <= set(scores)
