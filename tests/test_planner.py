import json
import subprocess
import sys
from dataclasses import asdict, replace
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest
import torch
from scipy import ndimage

from collect.episode import ELEMENT_VOCABULARY
from collect.hierarchy import GRASP_AND_MOVE, SemanticAction
from planner.cost import goal_cost
from collect.grasp_sampler import SamplerConfig, centring_offset, heap_points, object_at
from planner.goals import (GOAL_SAMPLER, PERTURBATION, GoalError, judge, make_goal, perturbed_action, read_goal_image,
                           run_semantic_action, start_episode)
from planner.mpc import MPCConfig, VisualMPC
from planner.optim import ICEM, CEMConfig, ICEMConfig, cem, colored_noise
from planner.predictor import Imagination, ModelMismatch, check_model_fits
from planner.run import run_visual_mpc
from planner.proposals import propose
from planner.semantic import SemanticPlan, SemanticPlanner, SemanticPlannerConfig
from sim import PandaHeapEnv
from sim.camera import pixel_points, project_points
from vpgo.device import resolve_precision
from vpgo.model import CONFIGS, CONTEXT_FRAMES, VPGOConfig

LOW, HIGH = -np.ones(2), np.ones(2)


def imagine(model) -> Imagination:
    """The planners' predictions of ``model``: one fp32 sample per candidate at temperature 1."""
    return Imagination(model, CONTEXT_FRAMES, 1, 1.0, resolve_precision("fp32", "cpu"), torch.device("cpu"))


def point_mass_cost(target):
    """Known dynamics x_{t+1} = x_t + a_t from 0, cost ||x_T - target||^2 + 0.5 sum ||a_t||^2.
    Its optimum moves evenly: a_t = target / (T + 0.5)."""
    def score(candidates):
        final = candidates.sum(axis=1)
        return ((final - target) ** 2).sum(1) + 0.5 * (candidates**2).sum(axis=(1, 2))
    return score


def test_cem_finds_the_optimum_of_a_quadratic_cost():
    target = np.array([1.2, -0.6])
    result = cem(point_mass_cost(target), np.zeros((4, 2)), np.full((4, 2), 0.5), LOW, HIGH,
                 CEMConfig(iterations=8, samples=300, elites=20), np.random.default_rng(0))
    optimum = np.tile(target / 4.5, (4, 1))
    assert result.best == pytest.approx(optimum, abs=0.04)
    assert result.cost == pytest.approx(point_mass_cost(target)(optimum[None])[0], abs=2e-3)
    assert result.rollouts == 8 * 300


def test_icem_finds_it_with_fewer_rollouts_and_warm_starts():
    target = np.array([1.2, -0.6])
    cfg = ICEMConfig(iterations=8, samples=300, elites=20, population_decay=1.3)
    planner = ICEM(cfg, np.zeros((4, 2)), np.full((4, 2), 0.5), LOW, HIGH, np.random.default_rng(0))
    result = planner.plan(point_mass_cost(target))
    optimum = np.tile(target / 4.5, (4, 1))
    assert result.best == pytest.approx(optimum, abs=0.05)
    assert result.rollouts < 8 * 300 / 2
    planner.shift()
    assert planner.mean[:3] == pytest.approx(result.best[1:], abs=0.3) and len(planner.kept) == 6
    assert planner.kept[:, -1] == pytest.approx(np.zeros((6, 2)))


def test_colored_noise_puts_power_at_low_frequencies():
    rng = np.random.default_rng(0)
    white, red = colored_noise(0.0, (500, 16, 1), rng), colored_noise(2.5, (500, 16, 1), rng)
    step_change = lambda x: np.abs(np.diff(x, axis=1)).mean()  # noqa: E731
    assert red.std() == pytest.approx(1.0, abs=0.05) and step_change(red) < 0.5 * step_change(white)


class BlobModel:
    """An analytic video model: a bright square whose pixel position is the running sum of
    (dx, dy) in centimetres, from the image centre. It follows the inference API."""

    cfg = VPGOConfig(**{**asdict(CONFIGS["tiny"]), "image_size": (24, 32)})

    def predict(self, context, actions, samples=1, states=None, temperature=1.0, centring=None):
        position = torch.cumsum(actions[:, context.shape[1] - 1:, :2] * 100, dim=1)  # (B, T, 2) px
        b, t = position.shape[:2]
        ys, xs = torch.meshgrid(torch.arange(24.0), torch.arange(32.0), indexing="ij")
        near = ((xs - 16 - position[..., 0, None, None]).abs() < 2.5) & ((ys - 12 - position[..., 1, None, None])
                                                                         .abs() < 2.5)
        frames = near.float()[:, :, None].expand(b, t, 3, 24, 32)
        return frames[:, None].expand(b, samples, -1, -1, -1, -1)


def test_cem_drives_an_analytic_video_model_to_the_goal_image():
    model = BlobModel()
    goal = model.predict(torch.zeros(1, 2, 3, 24, 32), torch.tensor([[[0, 0, 0, 0, 0], [0.05, -0.03, 0, 0, 0]]]))
    imagination = imagine(model)
    frames, past = np.zeros((2, 24, 32, 3), np.uint8), np.zeros((1, 5))

    def score(candidates):
        return goal_cost(imagination.rollouts(frames, past, candidates), goal[0, 0, -1], final_weight=1.0).numpy()

    low, high = np.array([-0.03, -0.03, 0, 0, 0]), np.array([0.03, 0.03, 0, 0, 0])
    result = cem(score, np.zeros((3, 5)), np.full((3, 5), 0.02), low, high, CEMConfig(iterations=6, samples=200),
                 np.random.default_rng(0))
    assert result.best[:, :2].sum(0) == pytest.approx([0.05, -0.03], abs=0.011)


def test_semantic_planner_produces_valid_hierarchical_actions(tiny_checkpoint):
    from vpgo.checkpoint import model_from_checkpoint

    env = PandaHeapEnv()
    frames, actions = start_episode(env, 3)
    goal = torch.from_numpy(frames[-1]).permute(2, 0, 1).float() / 255
    model, centrings = model_from_checkpoint(tiny_checkpoint), []

    def predict(*args, centring=None, **kwargs):  # the model, noting each candidate's grasp centring
        centrings.append(centring)
        return type(model).predict(model, *args, centring=centring, **kwargs)

    model.predict = predict
    planner = SemanticPlanner(imagine(model), lambda f: goal_cost(f, goal),
                              SemanticPlannerConfig(iterations=2, candidates=6, elites=2))
    plan = planner.plan(env, frames, actions, np.random.default_rng(0))
    assert plan.rollouts == 12 and len(plan.costs_per_iteration) == 2
    points = env.point_cloud(env.render(depth=True))
    chosen = centring_offset(points, plan.action.grasp_point, plan.action.yaw, env.config.scene.floor_z)
    given = torch.cat(centrings).numpy()
    assert given.shape == (12, 2) and np.abs(given).max() > 0.002
    assert np.abs(given - chosen).sum(1).min() < 1e-6  # the chosen candidate was predicted from its own
    names = [m.element for m in plan.movements]
    order = [n for i, n in enumerate(names) if i == 0 or names[i - 1] != n]
    assert order == list(GRASP_AND_MOVE.element_names)
    assert all(n in ELEMENT_VOCABULARY for n in names)
    steps = np.array([m.action for m in plan.movements])
    assert np.abs(steps[:, :3]).max() <= env.config.max_translation + 1e-9 and np.abs(steps[:, 4]).max() <= 1
    assert np.all(plan.action.target_point[:2] >= env.workspace_low[:2] - 1e-9)
    assert np.all(plan.action.target_point[:2] <= env.workspace_high[:2] + 1e-9)
    assert plan.predicted.shape == (len(plan.movements), 3, 48, 64)
    env.close()


@pytest.fixture(scope="module")
def goal_task(tmp_path_factory):
    out = tmp_path_factory.mktemp("goal") / "goal.png"
    env = PandaHeapEnv()
    goal = make_goal(env, 1000, out)
    env.close()
    return out, goal


@pytest.mark.slow
def test_the_scripted_goal_succeeds_and_doing_nothing_does_not(goal_task):
    path, goal = goal_task
    assert json.loads(path.with_name("goal.json").read_text())["moved_object"] == goal["moved_object"]
    assert iio.imread(path).shape == (48, 64, 3) and goal["displacement"] >= 0.08
    env = PandaHeapEnv()
    start_episode(env, goal["seed"])
    assert not judge(env, goal)["success"]
    action = SemanticAction.from_json(goal["action"])
    gaps = np.linalg.norm(heap_points(env, SamplerConfig())[:, :2] - action.target_point[:2], axis=1)
    assert gaps.min() >= GOAL_SAMPLER.target_clearance > 0  # dropped on free floor, not onto the heap
    run_semantic_action(env, action)
    verdict = judge(env, goal)
    assert verdict["success"] and verdict["moved_object_error"] < 0.01
    env.close()


@pytest.mark.slow
def test_closed_loop_runs_write_all_outputs(goal_task, tiny_checkpoint, tmp_path):
    path, goal = goal_task
    fast = MPCConfig(planner="cem", max_steps=2, cem=CEMConfig(iterations=1, samples=8, elites=2))
    result = run_visual_mpc(path, tmp_path / "cem", fast, str(tiny_checkpoint))
    assert result["steps"] == 2 and len(result["planning_seconds_per_replan"]) == 2
    assert result["rollouts_per_replan"] == [8, 8] and isinstance(result["success"], bool)
    assert result["success_detail"]["moved_object"] == goal["moved_object"]  # judged against the goal.json
    saved = json.loads((tmp_path / "cem" / "result.json").read_text())
    assert len(saved["cost_per_step"]) == 4 and saved["seed"] == goal["seed"]
    video = iio.imread(tmp_path / "cem" / "video.gif")
    assert video.shape[0] == 4 and video.shape[2] == 3 * (3 * 64 + 4)
    assert iio.imread(tmp_path / "cem" / "final.png").shape == (48, 64, 3)
    semantic = replace(fast, planner="semantic", max_steps=70,
                       semantic=SemanticPlannerConfig(iterations=1, candidates=3, elites=2))
    result = run_visual_mpc(path, tmp_path / "sem", semantic, str(tiny_checkpoint))
    assert len(result["semantic_actions"]) == 1 and 40 <= result["steps"] <= 70
    assert isinstance(result["success"], bool) and (tmp_path / "sem" / "video.gif").is_file()


@pytest.mark.slow
def test_a_heavy_goal_image_prior_keeps_the_central_proposal(goal_task, tiny_checkpoint):
    from vpgo.checkpoint import model_from_checkpoint

    env = PandaHeapEnv()
    frames, actions = start_episode(env, 1000)
    goal_image = iio.imread(goal_task[0])
    goal = torch.from_numpy(goal_image).permute(2, 0, 1).float() / 255
    imagination = imagine(model_from_checkpoint(tiny_checkpoint))

    def plan(prior_weight: float, avoid: np.ndarray | None = None) -> SemanticPlan:
        cfg = SemanticPlannerConfig(iterations=2, candidates=6, elites=2, prior_weight=prior_weight)
        planner = SemanticPlanner(imagination, lambda f: goal_cost(f, goal), cfg, goal_image=goal_image)
        return planner.plan(env, frames, actions, np.random.default_rng(0), avoid)

    central = SemanticPlanner(imagination, lambda f: goal_cost(f, goal), goal_image=goal_image).central_proposal(
        env, frames[-1]).action
    for prior_weight, keeps in ((0.0, False), (1e6, True)):
        chosen = plan(prior_weight).action
        same = np.allclose(chosen.grasp_point, central.grasp_point) and \
            np.allclose(chosen.target_point, central.target_point)
        assert same == keeps, prior_weight
    # Where the fingers closed on nothing is not grasped again, however heavy the prior toward it.
    elsewhere = plan(1e6, avoid=np.array([central.grasp_point])).action.grasp_point
    assert np.linalg.norm(elsewhere[:2] - central.grasp_point[:2]) > SemanticPlannerConfig().empty_grasp_radius
    env.close()


@pytest.mark.slow
def test_the_predicted_gain_stop_ends_a_run_at_a_plan_predicted_no_better(goal_task, tiny_checkpoint, monkeypatch):
    import planner.mpc
    from vpgo.checkpoint import model_from_checkpoint

    monkeypatch.setattr(planner.mpc, "observed_cost", lambda frame, goal, cfg: 0.0)  # every frame looks perfect
    env = PandaHeapEnv()
    cfg = MPCConfig(planner="semantic", semantic=SemanticPlannerConfig(iterations=1, candidates=3, elites=2))
    model, goal = model_from_checkpoint(tiny_checkpoint), iio.imread(goal_task[0])
    trajectory = VisualMPC(env, model, goal, cfg).run(1000)
    # The first action is taken (the start differs from the goal); the next plan cannot beat 0.
    assert len(trajectory.semantic_actions) == 1 and len(trajectory.actions) > 40
    assert trajectory.stop_reason.startswith("the best plan's predicted cost")
    # Without the stop the second action is taken, and the observed cost ends the run.
    trajectory = VisualMPC(env, model, goal, replace(cfg, predicted_gain_ratio=float("inf"))).run(1000)
    assert len(trajectory.semantic_actions) == 2, trajectory.stop_reason
    assert trajectory.stop_reason == "observed cost did not fall for 2 action(s)"
    with pytest.raises(ValueError, match="l1 or l2"):
        VisualMPC(env, None, goal, replace(cfg, final_weight=0.5))
    with pytest.raises(ValueError, match="above 0"):
        VisualMPC(env, None, goal, replace(cfg, predicted_gain_ratio=0.0))
    env.close()


@pytest.mark.slow
def test_after_an_empty_grasp_the_predicted_gain_stop_waits_and_the_grasp_moves(goal_task, tiny_checkpoint,
                                                                                  monkeypatch):
    from collect.hierarchy import elementary_movements
    from vpgo.checkpoint import model_from_checkpoint

    path, goal = goal_task
    scripted = SemanticAction.from_json(goal["action"])
    above = np.array([0.0, 0.0, 0.12])  # closes on air over the object
    missed = replace(scripted, grasp_point=scripted.grasp_point + above, target_point=scripted.target_point + above)
    plans, avoided = iter([missed, scripted]), []

    def next_plan(planner, env, frames, actions, rng, avoid=None):
        avoided.append(avoid)
        action = next(plans, None)
        # Predicted cost 1: no better than any frame, so a stop that counted the empty grasp would end the run.
        return None if action is None else SemanticPlan(action, elementary_movements(env, action), None, 1.0, 0, 0.0, [])

    monkeypatch.setattr(SemanticPlanner, "plan", next_plan)
    env = PandaHeapEnv()
    trajectory = VisualMPC(env, model_from_checkpoint(tiny_checkpoint), read_goal_image(path, env.config.image_size),
                           MPCConfig(planner="semantic")).run(goal["seed"])
    assert len(trajectory.semantic_actions) == 2, trajectory.stop_reason
    first, second = trajectory.semantic_actions
    assert not first["held"] and second["held"]
    assert len(avoided[0]) == 0 and np.allclose(avoided[1], [missed.grasp_point])
    assert judge(env, goal)["success"]
    env.close()


@pytest.mark.slow
def test_icem_and_random_planners_close_the_loop(goal_task, tiny_checkpoint):
    from vpgo.checkpoint import model_from_checkpoint

    env = PandaHeapEnv()
    goal = iio.imread(goal_task[0])
    cfg = MPCConfig(planner="icem", max_steps=3, icem=ICEMConfig(iterations=2, samples=8, elites=2))
    trajectory = VisualMPC(env, model_from_checkpoint(tiny_checkpoint), goal, cfg).run(1000)
    # Populations 8 then 8 / 1.25 = 6, one kept elite in the second iteration and the mean in
    # the last; from the second control step on, the shifted kept elite joins the first too.
    assert len(trajectory.frames) == 5 and trajectory.rollouts == [16, 17, 17]
    assert all(p is not None for p in trajectory.predicted[2:])
    random = VisualMPC(env, None, goal, replace(cfg, planner="random")).run(1000)
    assert len(random.frames) == 5 and random.plan_seconds == []
    env.close()


def test_bad_goal_images_are_refused_clearly(tmp_path):
    with pytest.raises(GoalError, match="no such file"):
        read_goal_image(tmp_path / "none.png", (48, 64))
    (tmp_path / "text.png").write_text("not an image")
    with pytest.raises(GoalError, match="not a readable image"):
        read_goal_image(tmp_path / "text.png", (48, 64))
    iio.imwrite(tmp_path / "grey.png", np.zeros((48, 64), np.uint8))
    with pytest.raises(GoalError, match="grey-scale"):
        read_goal_image(tmp_path / "grey.png", (48, 64))
    iio.imwrite(tmp_path / "alpha.png", np.zeros((48, 64, 4), np.uint8))
    with pytest.raises(GoalError, match="alpha channel"):
        read_goal_image(tmp_path / "alpha.png", (48, 64))
    iio.imwrite(tmp_path / "big.png", np.full((96, 128, 3), 200, np.uint8))
    with pytest.warns(UserWarning, match="96x128 resized to the camera's 48x64"):
        assert read_goal_image(tmp_path / "big.png", (48, 64)).shape == (48, 64, 3)


def test_a_carry_model_is_refused_by_an_environment_with_another_camera():
    from planner.predictor import check_model_camera
    from vpgo.carry import camera_numbers
    from vpgo.model import VPGO

    env = PandaHeapEnv()
    try:
        env.reset(seed=0)
        k, position, rotation = env.camera_intrinsics(48, 64), *env.camera_pose()
        camera = camera_numbers(k, position, rotation)
        check_model_camera(VPGO(replace(CONFIGS["tiny"], camera=camera)), k, position, rotation, "own.pt")
        moved = VPGO(replace(CONFIGS["tiny"], camera=(*camera[:4], camera[4] + 0.05, *camera[5:])))
        with pytest.raises(ModelMismatch, match="training camera at .*; the environment's camera is at"):
            VisualMPC(env, moved, np.zeros((48, 64, 3), np.uint8), MPCConfig(precision="fp32")).run(seed=0)
    finally:
        env.close()


@pytest.mark.slow
def test_mismatched_checkpoints_are_refused(tiny_checkpoint, tmp_path):
    from vpgo.checkpoint import model_from_checkpoint

    model = model_from_checkpoint(tiny_checkpoint)
    check_model_fits(model, (48, 64), 5, "tiny.pt")
    with pytest.raises(ModelMismatch, match="trained on 48x64 images, the environment renders 96x128"):
        check_model_fits(model, (96, 128), 5, "tiny.pt")
    with pytest.raises(ModelMismatch, match="4-d"):
        check_model_fits(model, (48, 64), 4, "tiny.pt")
    cli = Path(sys.executable).with_name("run-visual-mpc")
    iio.imwrite(tmp_path / "goal.png", np.zeros((48, 64, 4), np.uint8))
    run = subprocess.run([str(cli), "--goal", str(tmp_path / "goal.png"), "--checkpoint", str(tiny_checkpoint),
                          "--out", str(tmp_path / "o")], capture_output=True, text=True)
    assert run.returncode != 0 and "alpha channel" in run.stderr.strip().splitlines()[-1]


def test_a_strip_two_pixels_tall_on_the_floor_proposes_targets_under_it():
    # An object dropped by the front wall shows in the goal image as such a strip.
    env = PandaHeapEnv()
    frames, _ = start_episode(env, 0)
    current, heap = frames[-1], heap_points(env, SamplerConfig())
    height, width = current.shape[:2]
    intrinsics, pose = env.camera_intrinsics(height, width), env.camera_pose()
    seen = pixel_points(env.render(height, width, depth=True), intrinsics, *pose)
    scene = env.config.scene
    floor = np.all(np.abs(seen[..., :2] - scene.box_center) < np.array(scene.box_inner) / 2 - 0.02, axis=-1) & (
        seen[..., 2] < scene.floor_z + 0.005)
    row, column = np.argwhere(ndimage.binary_erosion(floor, np.ones((4, 10))))[-1] - [1, 4]
    goal = current.copy()
    goal[row : row + 2, column : column + 8] = [200, 40, 120]
    proposals = propose(env, heap, current, goal)
    uv = np.floor(project_points(proposals.target_points, intrinsics, *pose)).astype(int)
    strip = {(u, v) for v in range(row, row + 2) for u in range(column, column + 8)}
    assert len(uv) == len(strip) and set(map(tuple, uv)) == strip
    env.close()


@pytest.mark.slow
def test_the_proposal_benchmark_measures_the_centres_against_the_goals_truth(goal_task):
    from benchmarks.proposal_accuracy import centre_errors, table

    path, goal = goal_task
    env = PandaHeapEnv()
    read, blind = centre_errors(env, path, goal, [2, 60])  # no region of the 48x64 image is 60 px wide
    env.close()
    assert read["grasp_centre_error"] < 0.04 and read["target_centre_error"] < 0.04 and read["targets"] > 0
    assert blind["targets"] == 0 and blind["target_centre_error"] is None
    assert blind["grasp_centre_error"] == read["grasp_centre_error"]
    lines = table([read, blind], 0.04).splitlines()
    assert lines[2] == "| 2 | 1 | 1 | 1 | 0 | 0 |" and lines[3] == "| 60 | 1 | 1 | 0 | 1 | 0 |"


@pytest.mark.slow
def test_goal_image_proposals_land_on_the_goal_object(goal_task):
    path, goal = goal_task
    env = PandaHeapEnv()
    frames, _ = start_episode(env, goal["seed"])
    heap = heap_points(env, SamplerConfig())
    proposals = propose(env, heap, frames[-1], read_goal_image(path, env.config.image_size))
    moved = goal["moved_object"]
    on_goal_object = np.mean([object_at(env, p) == moved for p in proposals.grasp_points])
    uniform = np.mean([object_at(env, p) == moved for p in heap])
    assert on_goal_object > 0.5 and on_goal_object > 2 * uniform
    where = np.array(goal["object_positions"][moved])[:2]
    assert np.linalg.norm(np.median(proposals.target_points[:, :2], axis=0) - where) < 0.05
    # Nothing differs from the current frame itself: nothing is proposed.
    same = propose(env, heap, frames[-1], frames[-1])
    assert not same.difference.any() and len(same.grasp_points) == len(same.target_points) == 0
    env.close()


@pytest.mark.slow
def test_the_oracle_perturbed_action_moves_grasp_and_target_by_the_same_seeded_centimetre(goal_task):
    action = SemanticAction.from_json(goal_task[1]["action"])
    first, again, other = perturbed_action(action, 7), perturbed_action(action, 7), perturbed_action(action, 8)
    assert np.array_equal(first.grasp_point, again.grasp_point) and np.array_equal(first.target_point,
                                                                                   again.target_point)
    assert not np.allclose(first.grasp_point, other.grasp_point)
    for moved, original in ((first.grasp_point, action.grasp_point), (first.target_point, action.target_point)):
        shift = moved - original
        assert np.linalg.norm(shift) == pytest.approx(PERTURBATION) and shift[2] == 0
    assert (first.yaw, first.opening) == (action.yaw, action.opening)
    grasp_only, target_only = perturbed_action(action, 7, parts=("grasp",)), perturbed_action(action, 7, parts=("target",))
    assert np.array_equal(grasp_only.grasp_point, first.grasp_point) and np.array_equal(grasp_only.target_point,
                                                                                        action.target_point)
    assert np.array_equal(target_only.target_point, first.target_point) and np.array_equal(target_only.grasp_point,
                                                                                           action.grasp_point)
    with pytest.raises(ValueError, match="perturbed parts"):
        perturbed_action(action, 7, parts=("yaw",))


@pytest.mark.slow
def test_the_benchmark_oracle_row_reaches_its_goal(goal_task):
    from benchmarks.visual_mpc import run_task

    env = PandaHeapEnv()
    row = run_task(env, None, "oracle", *goal_task, MPCConfig())
    env.close()
    assert row["success"] and row["moved_object_error"] < 0.01 and row["after_actions"] == []


@pytest.mark.slow
def test_a_run_goes_on_after_a_failed_first_action(goal_task, monkeypatch):
    path, goal = goal_task
    scripted = SemanticAction.from_json(goal["action"])
    env = PandaHeapEnv()
    above = np.array([0.0, 0.0, 0.12])  # closes on air over the object: grasps nothing, moves nothing
    missed = replace(scripted, grasp_point=scripted.grasp_point + above, target_point=scripted.target_point + above)
    plans = iter([missed, scripted])
    black = torch.zeros(1, 3, *env.config.image_size)  # the second plan "predicts" a black end state

    def next_plan(planner, env, frame):
        from collect.hierarchy import elementary_movements

        action = next(plans, None)  # then: the heap looks empty
        if action is None:
            return None
        predicted = None if action is missed else black
        return SemanticPlan(action, elementary_movements(env, action), predicted, float("nan"), 0, 0.0, [])

    monkeypatch.setattr(SemanticPlanner, "central_proposal", next_plan)
    trajectory = VisualMPC(env, None, read_goal_image(path, env.config.image_size), MPCConfig(planner="proposals"),
                           observe=lambda: judge(env, goal)).run(goal["seed"])
    assert len(trajectory.semantic_actions) == 2, trajectory.stop_reason
    first, second = trajectory.semantic_actions
    assert first["grasp_point"] == list(missed.grasp_point)
    assert not first["observed"]["success"] and second["observed"]["success"]  # judged after each action
    assert second["differing_pixels_after"] < first["differing_pixels_after"]
    assert first["observed_cost_after"] == second["observed_cost_before"]
    assert second["observed_cost_after"] == trajectory.costs[-1] < first["observed_cost_after"]
    assert "predicted_final_error" not in first  # nothing was predicted
    assert second["predicted_final_error"] == pytest.approx(float(((trajectory.frames[-1] / 255) ** 2).mean()), rel=1e-5)
    assert trajectory.stop_reason == "the scene looks like the goal image"  # not asked for a third plan
    assert judge(env, goal)["success"]
    env.close()


def test_goal_reached_counts_the_runs_each_threshold_would_stop():
    from benchmarks.goal_reached import table

    rows = [{"success": True, "differing_pixels": 5, "start_differing_pixels": 100},
            {"success": True, "differing_pixels": 35, "start_differing_pixels": 140},
            {"success": False, "differing_pixels": 25, "start_differing_pixels": 50},
            {"success": False, "differing_pixels": 90, "start_differing_pixels": 100}]
    text = table(rows)
    assert "| 10 pixels | 1/2 | 0/2 |" in text and "| 30 pixels | 1/2 | 1/2 |" in text
    assert "| 40 pixels | 2/2 | 1/2 |" in text and "| 30% of the start's | 2/2 | 0/2 |" in text
    assert "| 50% of the start's | 2/2 | 0/2 |" in text


def test_goal_costs_score_what_they_say():
    goal = torch.zeros(3, 4, 5)
    frames = torch.zeros(2, 1, 3, 3, 4, 5)  # (candidates, samples, frames, 3, h, w)
    frames[0, 0, :2] = 0.5  # candidate 0: wrong on the way, right at the end
    frames[1, 0, 2] = 0.1  # candidate 1: right on the way, a little wrong at the end
    last_only = goal_cost(frames, goal, "l2", final_weight=1.0)
    assert last_only.tolist() == pytest.approx([0.0, 0.01])
    assert goal_cost(frames, goal, "l1", final_weight=1.0).tolist() == pytest.approx([0.0, 0.1])
    ramped = goal_cost(frames, goal, "l2", final_weight=0.5)  # half on the last, the rest rising to it
    assert ramped.tolist() == pytest.approx([0.5 * (1 / 3 + 2 / 3) * 0.25, 0.5 * 0.01])
    with pytest.raises(ValueError, match="cost must be one of"):
        goal_cost(frames, goal, "l3")


def test_the_ranking_probe_scores_each_cost_by_the_candidate_it_ranks_first():
    from benchmarks.cost_ranking import summarise
    from planner.cost import COSTS

    rows = []
    for seed in (1, 2):
        for i, error in enumerate([0.01, 0.05, 0.20]):  # candidate 0, the central proposal, succeeds
            rows.append({"seed": seed, "candidate": i, "success": error < 0.04, "moved_object_error": error,
                         "max_other_error": 0.0, "theta": [0.1 * i, 0.0, 0.0, 0.0, 0.0],
                         "predicted": {k: 1.0 - error for k in COSTS},  # a model that ranks backwards
                         "real": {k: error for k in COSTS}})
    lines = summarise(rows, prior_weights=(0.01, 10)).splitlines()
    assert "Any candidate succeeds on 2 tasks; the central proposal (the no-model baseline's choice) on 2." in lines[0]
    assert "| l2 | predicted frames | -1.00 | 0/2 | 20.0 |" in lines
    assert "| l2 | real frames | +1.00 | 2/2 | 1.0 |" in lines
    # A light prior leaves the model's choice; a heavy one keeps the central proposal.
    assert "| l2 + prior 0.01 | predicted frames | -1.00 | 0/2 | 20.0 |" in lines
    assert "| l2 + prior 10 | predicted frames | +1.00 | 2/2 | 1.0 |" in lines


@pytest.mark.slow
def test_the_ranking_probe_varies_only_the_part_it_names(goal_task, tiny_checkpoint):
    from benchmarks.cost_ranking import probe_task
    from vpgo.checkpoint import model_from_checkpoint

    env = PandaHeapEnv()
    model = model_from_checkpoint(tiny_checkpoint).eval()
    cfg = MPCConfig(precision="fp32", semantic=SemanticPlannerConfig(candidates=3))
    grasps = probe_task(env, model, *goal_task, cfg, vary="grasp")
    assert len({tuple(r["theta"][2:4]) for r in grasps}) == 1 and len({tuple(r["theta"][:2]) for r in grasps}) > 1
    both = probe_task(env, model, *goal_task, cfg, vary="both")
    assert len({tuple(r["theta"][2:4]) for r in both}) == 3
    # Candidate 0 of both is the central action, with the same real outcome.
    assert both[0]["moved_object_error"] == pytest.approx(grasps[0]["moved_object_error"], abs=1e-6)
    # --real-from: the same candidates take their real outcomes from the earlier rows, unsimulated.
    known = {(r["seed"], r["candidate"]): r | {"moved_object_error": 1.0 + i} for i, r in enumerate(grasps)}
    reused = probe_task(env, model, *goal_task, cfg, vary="grasp", known=known)
    assert [r["moved_object_error"] for r in reused] == [1.0, 2.0, 3.0]
    assert [r["theta"] for r in reused] == [r["theta"] for r in grasps]
    moved = {key: row | {"theta": [x + 0.01 for x in row["theta"]]} for key, row in known.items()}
    with pytest.raises(ValueError, match="other parameters"):
        probe_task(env, model, *goal_task, cfg, vary="grasp", known=moved)
    env.close()


def test_stop_rule_replays_the_stop_from_a_run_without_it():
    from benchmarks.stop_rule import stopped_outcome

    def action(success, predicted, observed):
        return {"success": success, "predicted_cost": predicted, "observed_cost_before": observed}

    # First action reached the goal; the second (predicted no better than the scene) undid it.
    row = {"success": False, "after_actions": [action(True, 0.02, 0.05), action(False, 0.011, 0.01)]}
    assert stopped_outcome(row, 1.0) == (True, 1)
    assert stopped_outcome(row, 1.2) == (False, 2)  # the looser stop lets the second action run
    assert stopped_outcome(row, float("inf")) == (False, 2)
    # The first action is always taken, whatever it predicts.
    assert stopped_outcome({"success": True, "after_actions": [action(True, 9.0, 0.01)]}, 1.0) == (True, 1)


def test_planner_pairs_counts_rescues_undos_and_stops_on_paired_tasks(tmp_path):
    from benchmarks.planner_pairs import summary

    def run(planner, seed, verdicts, stop):
        return {"planner": planner, "seed": seed, "success": verdicts[-1], "stop_reason": stop,
                "after_actions": [{"success": v} for v in verdicts]}

    rows = [run("semantic", 1, [False, True], "the scene looks like the goal image"),  # rescued
            run("proposals", 1, [True, False], "step budget used"),  # reached, then undone
            run("semantic", 2, [False], "the best plan's predicted cost 0.00164 is not below 0.8 x ..."),
            run("proposals", 2, [False], "observed cost did not fall for 2 action(s)"),
            run("semantic", 3, [True], "the scene looks like the goal image")]  # proposals never ran seed 3
    path = tmp_path / "results.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))
    text = summary([path], ("semantic", "proposals"))
    assert text.startswith("2 tasks that both ran")
    assert "| success | 1 | 0 |" in text
    assert "| first action succeeded | 0 | 1 |" in text
    assert "| first action missed, rescued later | 1 | 0 |" in text
    assert "| a reached goal undone later | 0 | 1 |" in text
    assert "| failed, ended by: predicted-gain stop | 1 | 0 |" in text
    assert "| failed, ended by: step budget used | 0 | 1 |" in text
    assert "First action succeeded for proposals only: 1 [1]" in text
    assert "Success 1/2 (50.0 %) against 0/2 (0.0 %): +50.0 points" in text
    assert text.endswith("Reached by one planner only: semantic 1, proposals 0 (exact two-sided sign test: p = 1.000)")
    with pytest.raises(ValueError, match="no task that both"):
        summary([path], ("semantic", "random"))
