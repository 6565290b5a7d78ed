import json
import math
import os
import shutil
import subprocess
import sys
from dataclasses import asdict, replace
from pathlib import Path

import h5py
import pytest
import torch

from vpgo.checkpoint import CheckpointError, load_checkpoint, model_from_checkpoint
from vpgo.model import CONFIGS, ENCODERS, VPGO, VPGOConfig, count_parameters
from vpgo.train import TrainConfig, TrainingDiverged, lr_factor, train


def batch(b=2, t=4, cfg: VPGOConfig = CONFIGS["tiny"]):
    g = torch.Generator().manual_seed(0)
    return (torch.rand(b, t, 3, *cfg.image_size, generator=g), torch.randn(b, t - 1, 5, generator=g),
            torch.randn(b, t, 5, generator=g), torch.zeros(b, t - 1, dtype=torch.long))


@pytest.mark.parametrize("name", ["tiny", "small", "paper"])
def test_shapes_for_every_config(name):
    cfg = CONFIGS[name]
    model = VPGO(cfg)
    images, actions, states, labels = batch(1, 3, cfg)
    out = model(images, actions, states, labels)
    assert out["frames"].shape == (1, 2, 3, 48, 64) and out["kl"].shape == (1, 2)
    assert 0 <= out["frames"].min() and out["frames"].max() <= 1


@pytest.mark.parametrize("encoder", sorted(ENCODERS))
@pytest.mark.parametrize("inputs", [{}, {"use_state": True}, {"use_labels": True}, {"action_offsets": True}])
def test_encoders_and_optional_inputs(encoder, inputs):
    model = VPGO(replace(CONFIGS["tiny"], encoder=encoder, **inputs))
    images, actions, states, labels = batch()
    assert model(images, actions, states, labels)["frames"].shape == (2, 3, 3, 48, 64)
    assert model.predict(images[:, :2], actions, samples=3, states=states[:, :2],
                         labels=labels).shape == (2, 3, 2, 3, 48, 64)


def test_action_offsets_condition_each_step_on_the_translation_and_yaw_commanded_so_far():
    model = VPGO(replace(CONFIGS["tiny"], action_offsets=True))
    images, actions, _, _ = batch(t=4)
    seen = []
    model.offset_encoder.register_forward_hook(lambda module, inputs, output: seen.append(inputs[0]))
    model(images, actions)
    expected = actions[..., :4].cumsum(1) / torch.tensor([0.1, 0.1, 0.1, 1.5])
    assert torch.allclose(torch.stack(seen, 1), expected)
    seen.clear()
    model.predict(images[:, :2], actions, samples=2)
    assert torch.allclose(torch.stack(seen, 1), expected.repeat_interleave(2, dim=0))


def test_parameter_counts():
    paper = count_parameters(VPGO(CONFIGS["paper"]))
    assert abs(paper - 129e6) / 129e6 < 0.10, paper
    assert count_parameters(VPGO(CONFIGS["small"])) <= 5e6


def test_posterior_sees_x_t_and_prior_does_not():
    model = VPGO(CONFIGS["tiny"]).eval()
    calls = {"prior": [], "posterior": []}
    for name in calls:
        getattr(model, name).register_forward_hook(lambda m, i, o, name=name: calls[name].append(o[0].clone()))
    images, actions, states, labels = batch(1, 3)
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
    images, actions, _, _ = batch()
    torch.manual_seed(1)
    first = model.predict(images[:, :2], actions, samples=4)
    torch.manual_seed(1)
    assert torch.equal(first, model.predict(images[:, :2], actions, samples=4))
    assert not torch.allclose(first[:, 0], first[:, 1])


def test_temperature_zero_rolls_out_the_prior_mean():
    model = VPGO(CONFIGS["tiny"]).eval()
    images, actions, _, _ = batch()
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
    del config["action_offsets"]  # a checkpoint saved before the field was added
    path = save_checkpoint(tmp_path / "old.pt", {"model": VPGO(CONFIGS["tiny"]).state_dict(), "model_config": config})
    check_same_config(path, config, asdict(CONFIGS["tiny"]))
    assert model_from_checkpoint(path).cfg.action_offsets is False
    with pytest.raises(CheckpointError, match="action_offsets: checkpoint False vs run True"):
        check_same_config(path, config, asdict(replace(CONFIGS["tiny"], action_offsets=True)))


def test_fine_tuning_may_change_the_decoder_skips_but_not_the_architecture(tmp_path):
    from vpgo.checkpoint import FINE_TUNABLE, check_same_config, save_checkpoint

    config = asdict(CONFIGS["tiny"])
    path = save_checkpoint(tmp_path / "w.pt", {"model": VPGO(CONFIGS["tiny"]).state_dict(), "model_config": config})
    check_same_config(path, config, asdict(replace(CONFIGS["tiny"], skips="latest")), may_differ=FINE_TUNABLE)
    with pytest.raises(CheckpointError, match="skips"):
        check_same_config(path, config, asdict(replace(CONFIGS["tiny"], skips="latest")))
    with pytest.raises(CheckpointError, match="width"):
        check_same_config(path, config, asdict(replace(CONFIGS["tiny"], width=0.5)), may_differ=FINE_TUNABLE)


def test_warp_moves_image_content_by_the_flow():
    from vpgo.model import warp

    image = torch.zeros(1, 3, 6, 8)
    image[:, :, 2, 3] = 1.0
    flow = torch.zeros(1, 2, 6, 8)
    flow[:, 0], flow[:, 1] = -2.0, 1.0  # each pixel samples 2 to its left and 1 below: content moves right, up
    moved = warp(image, flow)
    assert moved[0, 0, 1, 5] == 1.0 and moved.sum() == 3.0
    assert torch.equal(warp(image, torch.zeros_like(flow)), image)


def test_transport_moves_the_anchor_by_the_summed_translations_where_it_is_carried():
    from vpgo.model import Transport

    transport = Transport(state_size=4, channels=2, anchor_channels=1, groups=1)
    with torch.no_grad():
        transport.sources[-1].bias.copy_(torch.tensor([0.0, 0.0, 50.0]))  # every pixel carried
        gain = transport.translation.bias.view(2, 4)  # x and y per (dx, dy, dz, 1)
        gain[:, 1] = torch.atanh(torch.tensor([-3.0, 1.0]) / 8.0)
    anchor = torch.rand(1, 3, 6, 8)
    generated = torch.rand(1, 3, 6, 8)
    action = torch.tensor([[0.0, 1.0, 0.0, 0.5, -1.0]])  # a dy of 1 (scaled); yaw and gripper move nothing
    frame, out = transport(torch.zeros(1, 4), action, torch.zeros(1, 2, 6, 8), generated, anchor,
                           torch.zeros(1, 1, 6, 8), displacement=torch.tensor([[1.0, 0.0]]))
    assert torch.allclose(out["displacement"], torch.tensor([[-2.0, 1.0]]), atol=1e-5)
    assert torch.allclose(out["carried"], torch.ones(1, 6, 8))
    # Content moves 2 to the right and 1 up (the border repeats).
    assert torch.allclose(frame[0, :, 0, 2:], anchor[0, :, 1, :6], atol=1e-4)


def test_rollouts_move_the_last_context_frame_not_their_own_predictions():
    model = VPGO(replace(CONFIGS["tiny"], transport=True)).eval()
    with torch.no_grad():
        model.decoder.transport.sources[-1].bias.copy_(torch.tensor([0.0, 0.0, 50.0]))
        model.decoder.transport.translation.bias.view(2, 4)[0, 3] = math.atanh(1.0 / 8.0)  # whatever the action
    images, actions, _, _ = batch(1, 5)
    frames = model.predict(images[:, :2], actions, temperature=0)[0, 0]
    for k, frame in enumerate(frames, start=1):  # k pixels to the left of the last context frame, unblurred
        assert torch.allclose(frame[..., : -k], images[0, 1, :, :, k:], atol=1e-4)


# The simulator's front camera at 48x64: (fx, fy, cx, cy), position, rotation (row-major).
FRONT_CAMERA = (89.57, 89.57, 32.0, 24.0, 0.98, 0.0, 0.56,
                0.0, -0.721988, 0.691905, 1.0, 0.0, 0.0, 0.0, 0.691905, 0.721988)


def test_project_is_the_simulators_camera_projection():
    from sim.camera import CameraIntrinsics, project_points
    from vpgo.model import project

    points = torch.rand(2, 7, 3, dtype=torch.float64) * 0.3 + torch.tensor([0.5, -0.15, 0.05], dtype=torch.float64)
    camera = CameraIntrinsics(*FRONT_CAMERA[:4], 48, 64)
    expected = project_points(points.view(-1, 3).numpy(), camera, FRONT_CAMERA[4:7], FRONT_CAMERA[7:])
    assert torch.allclose(project(points, FRONT_CAMERA).view(-1, 2), torch.from_numpy(expected))


def test_a_held_transport_carries_along_the_gripper_commanded_path():
    from vpgo.model import project

    model = VPGO(replace(CONFIGS["tiny"], transport=True, gripper_camera=FRONT_CAMERA)).eval()
    with torch.no_grad():
        model.decoder.transport.held.bias.fill_(50.0)  # always held
    images, actions, states, labels = batch(1, 6)
    states[..., :3] = torch.tensor([0.55, 0.05, 0.25])  # over the box
    actions = actions * model.action_scale  # within the environment's bounds
    out = model(images, actions, states, context=2)
    assert torch.allclose(out["held"], torch.ones(1, 5))
    # Back to the anchor: the last context position, moved by the actions from it on.
    path = torch.cat([states[:, 1:2, :3], states[:, 1:2, :3] + actions[:, 1:, :3].cumsum(1)], 1)
    expected = -(project(path[:, 1:], FRONT_CAMERA) - project(path[:, :1], FRONT_CAMERA))
    assert torch.allclose(out["displacement"][:, 1:], expected, atol=1e-4)
    with pytest.raises(ValueError, match="context states"):
        model.predict(images[:, :2], actions)
    assert model.predict(images[:, :2], actions, states=states[:, :2]).shape == (1, 1, 4, 3, 48, 64)
    with pytest.raises(ValueError, match="gripper_camera is 16 numbers"):
        replace(CONFIGS["tiny"], gripper_camera=FRONT_CAMERA)  # without transport


def test_the_segmentation_teaches_whether_the_gripper_holds_what_moves():
    from vpgo.train import transport_terms

    model = VPGO(replace(CONFIGS["tiny"], transport=True, gripper_camera=FRONT_CAMERA))
    images, actions, states, labels = batch(2, 5)
    states[..., :3] = torch.tensor([0.55, 0.05, 0.25])
    actions = actions * model.action_scale
    motion = model._gripper_motion(states, actions, 2)  # (B, 4, 2)
    assert motion[:, 1:].norm(dim=2).min() > 0.5  # the gripper moves after the first context frame
    flow = torch.full((2, 4, 2, 48, 64), float("nan"))
    flow[:, :, :, 0:20, 0:20] = 0.0  # a still object
    flow[0, :, :, 20:30, 30:40] = -motion[0, :, :, None, None]  # the first gripper carries one
    flow[1, :, :, 20:30, 30:40] = motion[1, :, :, None, None]  # the second's moves against it
    data = {"images": images, "actions": actions, "states": states, "labels": labels,
            "object_flow": flow, "object_displacement": flow}
    gate, seen = model.decoder.transport.held, []
    hook = gate.register_forward_hook(lambda module, args, output: seen.append(args[0].detach()))
    out = model(images, actions, states)
    hook.remove()
    assert transport_terms(out, data)["held_accuracy"] == 0.5  # none held at first
    inputs = torch.stack(seen, 1)  # (B, T - 1, state): what the gate reads, trained alone on it
    optimizer = torch.optim.Adam(gate.parameters(), lr=0.1)
    for _ in range(300):
        optimizer.zero_grad()
        out["held"] = torch.sigmoid(gate(inputs))[..., 0]
        transport_terms(out, data)["held_nll"].backward()
        optimizer.step()
    assert out["held"][0, 1:].min() > 0.9 and out["held"][1, 1:].max() < 0.1


def test_transport_fine_tunes_from_weights_without_it(episode_dir, tmp_path, tiny_checkpoint):
    from vpgo.checkpoint import load_checkpoint, load_fine_tuned
    from vpgo.model import TRANSPORT_MASK_BIAS
    from vpgo.train import train

    plain = model_from_checkpoint(tiny_checkpoint).eval()
    transport = VPGO(replace(plain.cfg, transport=True)).eval()
    load_fine_tuned(tiny_checkpoint, transport, load_checkpoint(tiny_checkpoint)["model"])
    images, actions, _, _ = batch(2, 6)
    torch.manual_seed(0)
    before = plain.predict(images[:, :2], actions, temperature=0)
    torch.manual_seed(0)
    after = transport.predict(images[:, :2], actions, temperature=0)
    # At first only the biases blend in the fed-in frame (not moved): nearly the same predictions.
    copied = 2 / (2 + math.exp(-TRANSPORT_MASK_BIAS))
    assert 0 < (after - before).abs().max() <= copied + 1e-6
    with pytest.raises(CheckpointError, match="missing"):
        load_fine_tuned(tiny_checkpoint, transport, {k: v for k, v in plain.state_dict().items()
                                                     if not k.startswith("encoder.")})
    from vpgo.checkpoint import save_checkpoint

    cfg = run_config(episode_dir, tmp_path, steps=2, precision="bf16")
    untrained = VPGO(cfg.model_config())  # the run's own config (its label vocabulary), without transport
    init = save_checkpoint(tmp_path / "plain.pt", {"model": untrained.state_dict(),
                                                   "model_config": asdict(untrained.cfg)})
    train(replace(cfg, transport=True, init=str(init)))
    trained = load_checkpoint(tmp_path / "final.pt")
    assert trained["model_config"]["transport"] and trained["model"]["decoder.transport.sources.1.weight"].abs().sum() > 0


def test_heads_added_by_fine_tuning_learn_at_their_own_rate(episode_dir, tmp_path):
    from vpgo.train import parameter_groups

    cfg = replace(run_config(episode_dir, tmp_path, steps=1), transport=True, head_lr_scale=10.0)
    model = VPGO(cfg.model_config())
    body, head = parameter_groups(model, cfg)
    assert head["lr"] == 10 * cfg.lr and "lr" not in body
    assert {id(p) for p in head["params"]} == {id(p) for p in model.decoder.transport.parameters()}
    assert len(body["params"]) + len(head["params"]) == len(list(model.parameters()))
    assert len(parameter_groups(VPGO(replace(cfg, transport=False).model_config()), cfg)) == 1
    both = VPGO(replace(cfg, transport=False, skips="both").model_config())
    mixes = {id(p) for p in both.decoder.latest.parameters()}
    assert {id(p) for p in parameter_groups(both, cfg)[1]["params"]} == mixes
    only = replace(cfg, transport_only=True)
    assert [group["params"] for group in parameter_groups(model, only)] == [head["params"]]
    # Trained so, the rest keeps its initial weights.
    from vpgo.checkpoint import save_checkpoint

    init = save_checkpoint(tmp_path / "init.pt", {"model": model.state_dict(), "model_config": asdict(model.cfg)})
    train(replace(only, init=str(init), steps=2, out=str(tmp_path / "only")))
    trained = load_checkpoint(tmp_path / "only" / "final.pt")["model"]
    changed = {k for k, v in model.state_dict().items() if not torch.equal(v, trained[k])}
    assert changed and all(k.startswith("decoder.transport.") for k in changed)


def test_the_held_gate_is_weighted_as_the_blend_unless_given_its_own_weight(episode_dir, tmp_path):
    from vpgo.train import loss_terms

    cfg = replace(run_config(episode_dir, tmp_path, context=2, horizon=3), transport=True)
    model = VPGO(replace(cfg.model_config(), gripper_camera=FRONT_CAMERA))
    images, actions, states, labels = batch(2, 5)
    states[..., :3] = torch.tensor([0.55, 0.05, 0.25])
    flow = torch.full((2, 4, 2, 48, 64), float("nan"))
    flow[:, :, :, 20:30, 30:40] = 1.0
    data = {"images": images, "actions": actions * model.action_scale, "states": states, "labels": labels,
            "object_flow": flow, "object_displacement": flow}

    def loss(**weights) -> dict[str, torch.Tensor]:
        torch.manual_seed(0)
        return loss_terms(model, data, replace(cfg, flow_weight=1.0, **weights))

    base, both, held_only = loss(), loss(carry_weight=0.5), loss(carry_weight=0.0, held_weight=0.5)
    assert (both["loss"] - base["loss"]).item() == pytest.approx(0.5 * (both["carry_nll"] + both["held_nll"]).item(),
                                                                 rel=1e-4)
    assert held_only["held_nll"] > 0 and (held_only["loss"] - base["loss"]).item() == pytest.approx(
        0.5 * held_only["held_nll"].item(), rel=1e-4)
    with pytest.raises(ValueError, match="--held-weight .* add --gripper-path"):
        train(replace(cfg, held_weight=0.5))


def test_flow_and_carry_weights_teach_the_transport_the_carried_objects_motion(episode_dir, tmp_path):
    from vpgo.train import loss_terms

    cfg = replace(run_config(episode_dir, tmp_path, context=2, horizon=3), transport=True)
    model = VPGO(cfg.model_config())
    images, actions, states, labels = batch(2, 5)
    actions = actions * model.action_scale  # within the environment's bounds, as collected
    unseen = {"images": images, "actions": actions, "states": states, "labels": labels,
              "object_flow": torch.full((2, 4, 2, 48, 64), float("nan"))}
    unseen["object_displacement"] = unseen["object_flow"]
    carried = {**unseen, "object_flow": unseen["object_flow"].clone()}
    carried["object_flow"][:, :, :, 0:40, 0:30] = 0.0  # a still object, 12 times the carried one's pixels
    carried["object_flow"][:, :, 0, 10:20, 30:40], carried["object_flow"][:, :, 1, 10:20, 30:40] = 2.0, -1.0
    # Back to the anchor: a step within the context, then 2 and 3 steps.
    carried["object_displacement"] = carried["object_flow"] * torch.tensor([1.0, 1.0, 2.0, 3.0])[:, None, None, None]
    taught = replace(cfg, flow_weight=1.0, carry_weight=1.0)
    terms = {}
    for name, data, weights in (("plain", unseen, cfg), ("unseen", unseen, replace(cfg, flow_weight=1.0)),
                                ("carried", carried, taught)):
        torch.manual_seed(0)
        terms[name] = loss_terms(model, data, weights)
    assert torch.equal(terms["plain"]["loss"], terms["unseen"]["loss"])  # no object seen: no flow term
    # The translation starts at zero: |2| + |-1| on the carried object; the still one does not count.
    assert terms["carried"]["flow_px"].item() == pytest.approx(3.0)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-2)
    for _ in range(40):
        optimizer.zero_grad()
        step = loss_terms(model, carried, taught)
        (step["flow_px"] + step["carry_nll"]).backward()
        optimizer.step()
    after = loss_terms(model, carried, taught)
    assert after["flow_px"] < 0.5 and after["carried_weight"] > 3 * terms["carried"]["carried_weight"]
    # Where objects are seen and none moves, the translation is taught zero: the learned (2, -1) is its error.
    still = {**carried, "object_flow": carried["object_flow"].clamp(max=0.0) * 0}
    torch.manual_seed(0)
    assert loss_terms(model, still, taught)["flow_px"].item() == pytest.approx(3.0, abs=0.5)
    # Training reads the flow from the episodes' segmentation; without transport there is no flow to teach.
    metrics = train(replace(taught, steps=2, batch_size=1, windows="action", horizon=20))
    assert math.isfinite(metrics["flow_px"]) and math.isfinite(metrics["carry_nll"])
    with pytest.raises(ValueError, match="--carry-weight.* add --transport"):
        train(replace(cfg, transport=False, carry_weight=1.0))
    # With the gripper's path, the run's model carries the episodes' camera.
    train(replace(taught, steps=1, batch_size=1, windows="action", horizon=20, gripper_path=True))
    camera = load_checkpoint(tmp_path / "final.pt")["model_config"]["gripper_camera"]
    assert len(camera) == 16 and tuple(camera[2:4]) == (32.0, 24.0)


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
    metrics = train(run_config(episode_dir, tmp_path / "bf16", steps=2, precision="bf16"))
    assert metrics["step"] == 2 and math.isfinite(metrics["loss"]) and metrics["loss"] > 0


def test_scheduled_sampling_feeds_back_the_models_own_frames():
    model = VPGO(CONFIGS["tiny"])
    calls = []
    model.encoder.register_forward_hook(lambda m, i, o: calls.append(i[0].shape[0]))
    images, actions, _, _ = batch(2, 6)
    torch.manual_seed(0)
    forced = model(images, actions)["frames"]
    assert calls == [12]  # teacher forcing: the true frames, encoded once
    calls.clear()
    torch.manual_seed(0)
    fed_back = model(images, actions, own_frames=1.0)["frames"]
    assert calls == [12, 2, 2, 2]  # and the model's own last prediction at each step after the context
    assert torch.allclose(forced[:, :2], fed_back[:, :2]) and not torch.allclose(forced[:, 2:], fed_back[:, 2:])


def test_skips_from_the_latest_frame_change_rollouts_after_the_first_frame():
    torch.manual_seed(0)
    last_context = VPGO(CONFIGS["tiny"]).eval()
    latest = VPGO(replace(CONFIGS["tiny"], skips="latest")).eval()
    latest.load_state_dict(last_context.state_dict())
    images, actions, _, _ = batch(2, 5)
    outputs = []
    for model in (last_context, latest):
        torch.manual_seed(1)
        outputs.append(model.predict(images[:, :2], actions, 1))
    assert torch.equal(outputs[0][:, :, 0], outputs[1][:, :, 0])
    assert not torch.allclose(outputs[0][:, :, 1:], outputs[1][:, :, 1:])
    with pytest.raises(ValueError, match="skips"):
        VPGOConfig(skips="first")


def test_both_skips_start_as_the_last_context_model_they_fine_tune_then_learn_a_mix():
    from vpgo.checkpoint import load_fine_tuned

    torch.manual_seed(0)
    last_context = VPGO(CONFIGS["tiny"]).eval()
    both = VPGO(replace(CONFIGS["tiny"], skips="both")).eval()
    load_fine_tuned("w.pt", both, last_context.state_dict())  # the latest frame's mix is new: zero
    images, actions, _, _ = batch(2, 5)

    def rollout(model):
        torch.manual_seed(1)
        return model.predict(images[:, :2], actions, 1)

    assert torch.equal(rollout(last_context), rollout(both))
    with torch.no_grad():
        for mix in both.decoder.latest:
            mix.weight.normal_(std=0.1)
    assert not torch.allclose(rollout(last_context), rollout(both), atol=1e-3)


def test_change_weighted_loss_weighs_only_changed_pixels(episode_dir, tmp_path):
    from vpgo.train import loss_terms, trained_length

    model = VPGO(CONFIGS["tiny"])
    images, actions, states, labels = batch(2, 5)
    cfg = run_config(episode_dir, tmp_path, context=2, horizon=3)
    moving = {"images": images, "actions": actions, "states": states, "labels": labels}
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


def test_object_and_arrived_weighted_losses_weigh_only_their_pixels(episode_dir, tmp_path):
    from vpgo.train import loss_terms, train

    model = VPGO(CONFIGS["tiny"])
    images, actions, states, labels = batch(2, 5)
    cfg = run_config(episode_dir, tmp_path, context=2, horizon=3)
    nothing = {"images": images, "actions": actions, "states": states, "labels": labels,
               "object_mask": torch.zeros(2, 5, 48, 64, dtype=torch.bool),
               "arrived_mask": torch.zeros(2, 5, 48, 64, dtype=torch.bool)}
    carried = {**nothing, **{key: nothing[key].clone() for key in ("object_mask", "arrived_mask")}}
    carried["object_mask"][:, 2:, 10:20, 30:40] = True
    carried["arrived_mask"][:, 2:, 15:20, 30:40] = True
    terms = []
    for weights in ("object_weight", "arrived_weight"):
        for data, weight in ((nothing, 0.0), (nothing, 10.0), (carried, 10.0)):
            torch.manual_seed(0)
            terms.append(loss_terms(model, data, replace(cfg, **{weights: weight})))
    for plain, nothing_moved, moved in (terms[:3], terms[3:]):
        assert torch.equal(plain["loss"], nothing_moved["loss"])  # no moving object: the plain L1
        assert moved["loss"] != plain["loss"] and torch.equal(moved["l1"], plain["l1"])
    assert terms[2]["loss"] != terms[5]["loss"]  # each reads its own mask
    # Training reads the masks from the episodes' segmentation.
    metrics = train(replace(cfg, object_weight=10.0, arrived_weight=10.0, steps=2, batch_size=1, windows="action",
                            horizon=20))
    assert math.isfinite(metrics["loss"])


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


def test_kl_stays_informative_after_a_tiny_run(episode_dir, tmp_path):
    from torch.utils.data import DataLoader

    from collect.dataset import EpisodeDataset
    from vpgo.train import validate

    train(run_config(episode_dir, tmp_path / "run", steps=12, batch_size=2, free_bits=2.0, windows="action",
                     horizon=10, own_frames=0.5, change_weight=4.0, skips="latest"))
    lines = [json.loads(line) for line in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert all(line["kl"] > 0 for line in lines)
    assert lines[-1]["kl_nats_per_frame"] > 0.1, lines[-1]  # not collapsed onto the prior (~0.01)
    model = model_from_checkpoint(tmp_path / "run" / "final.pt")
    assert model.cfg.skips == "latest"
    windows = EpisodeDataset([episode_dir], "all", 2, 10, object_masks=True, starts="action")
    scores = validate(model, DataLoader(windows, batch_size=2), 2, torch.device("cpu"), 2, samples=3)
    assert scores["val_psnr_best_minus_average"] > 0  # samples differ
    assert {"val_psnr_object_model", "val_psnr_object_copy_last_frame", "val_psnr_object_shuffled_actions"} <= set(scores)
