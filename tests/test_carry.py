from dataclasses import replace

import mujoco
import numpy as np
import pytest
import torch

from sim import PandaHeapEnv
from sim.camera import CameraIntrinsics
from vpgo.carry import camera_numbers, carry_path, carry_points, project, shift, tcp_path, window
from vpgo.model import CONFIGS, VPGO


@pytest.fixture(scope="module")
def camera():
    env = PandaHeapEnv()
    env.reset(seed=0)
    numbers = camera_numbers(env.camera_intrinsics(48, 64), *env.camera_pose())
    env.close()
    return numbers


def test_projection_agrees_with_the_renderer_within_a_pixel_on_a_marker(camera):
    """A small red sphere rendered by MuJoCo through the environment's camera (at 96x128) lands
    where project() says, for points across the box."""
    position, rotation = np.array(camera[4:7]), np.array(camera[7:]).reshape(3, 3)
    quaternion = np.zeros(4)
    mujoco.mju_mat2Quat(quaternion, rotation.ravel())
    markers = [(0.45, -0.1, 0.05), (0.52, 0.0, 0.15), (0.6, 0.12, 0.03), (0.47, 0.1, 0.12)]
    height, width = 96, 128
    fovy = np.rad2deg(2 * np.arctan(24 / camera[1]))  # from fy at 48 rows
    scale = height / 48
    for marker in markers:
        xml = f"""<mujoco><visual><global offwidth="{width}" offheight="{height}"/></visual><worldbody>
          <camera name="front" pos="{' '.join(map(str, position))}" quat="{' '.join(map(str, quaternion))}"
                  fovy="{fovy}"/>
          <geom type="sphere" size="0.006" pos="{' '.join(map(str, marker))}" rgba="1 0 0 1"/>
          </worldbody></mujoco>"""
        model = mujoco.MjModel.from_xml_string(xml)
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        with mujoco.Renderer(model, height, width) as renderer:
            renderer.enable_segmentation_rendering()
            renderer.update_scene(data, camera="front")
            seen = renderer.render()[..., 0] >= 0  # geom ids; -1 where nothing is
        rows, cols = np.nonzero(seen)
        rendered = np.array([cols.mean() + 0.5, rows.mean() + 0.5])  # pixel centres
        projected = project(torch.tensor(marker), camera).numpy() * scale
        assert len(rows) > 3 and np.linalg.norm(rendered - projected) < 1.0, (marker, rendered, projected)
    intrinsics = CameraIntrinsics.from_fovy(fovy, 48, 64)
    assert camera[:4] == pytest.approx((intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy))


def grasp_and_move_actions(closed_steps: int = 6) -> torch.Tensor:
    """3 steps down (gripper open), 2 closing, lift 2 x 3 cm, move 3 x 2 cm in y, open, back up."""
    steps = ([(0, 0, -0.02, 0, -1)] * 3 + [(0, 0, 0, 0, 1)] * 2 + [(0, 0, 0.03, 0, 1)] * 2
             + [(0, 0.02, 0, 0, 1)] * 3 + [(0, 0, 0, 0, -1)] + [(0, 0, 0.03, 0, -1)] * 2)
    return torch.tensor(steps, dtype=torch.float32)[None]


def test_the_carry_point_waits_at_the_grasp_follows_the_closed_gripper_and_drops_below_its_release():
    start = torch.tensor([[0.5, 0.0, 0.2]])
    point, grasp, closed = carry_points(start, grasp_and_move_actions(), lag=1.0, sag=0.0)  # the TCP where sent
    assert torch.allclose(grasp, torch.tensor([[0.5, 0.0, 0.14]]))
    assert closed.tolist() == [[False] * 3 + [True] * 10]
    assert torch.allclose(point[0, :5], grasp.expand(5, 3))  # before and while closing: where it will be
    assert torch.allclose(point[0, 6], torch.tensor([0.5, 0.0, 0.2]))  # lifted 6 cm
    assert torch.allclose(point[0, 9], torch.tensor([0.5, 0.06, 0.2]))  # moved 6 cm
    # Released: below where it opened, at the grasp's height, while the gripper goes up.
    assert torch.allclose(point[0, 10:], torch.tensor([0.5, 0.06, 0.14]).expand(3, 3))


def test_the_tcp_lags_its_commanded_path_and_a_lifted_object_sags():
    start = torch.tensor([[0.5, 0.0, 0.2]])
    down = torch.tensor([[[0.0, 0.0, -0.02, 0.0, -1.0]] * 4])
    tcp = tcp_path(start, down, lag=0.5)
    commanded = 0.2 - 0.02 * torch.arange(1, 5)
    gaps = tcp[0, :, 2] - commanded  # how far above where it was sent
    assert gaps[0] == pytest.approx(0.01) and (gaps[1:] > gaps[:-1]).all()  # falling behind, geometrically
    assert gaps[-1] < 0.02  # by at most one step: 0.02 * 0.5 / 0.5
    point, grasp, _ = carry_points(start, grasp_and_move_actions(), lag=1.0, sag=0.015)
    assert point[0, 5, 2] == pytest.approx(0.2 - 0.03 - 0.015)  # lifted 3 cm: the full sag
    assert point[0, -1, 2] == pytest.approx(grasp[0, 2])  # fallen to the grasp's height, no sag


def test_the_carry_path_moves_a_constructed_blob_along_the_projected_path(camera):
    start = torch.tensor([[0.5, 0.0, 0.2]])
    actions = grasp_and_move_actions()
    path = carry_path(start, actions, camera)
    grasp_pixel = project(carry_points(start, actions)[1][0], camera)  # where the object lay
    ys, xs = torch.meshgrid(torch.arange(48.0) + 0.5, torch.arange(64.0) + 0.5, indexing="ij")
    blob = torch.exp(-((xs - grasp_pixel[0]) ** 2 + (ys - grasp_pixel[1]) ** 2) / 2.0)[None, None]  # in context
    moved = shift(blob, path["displacement"][0]) * window(path["position"][0], (48, 64), 3.0)
    mass = moved.flatten(1).sum(1)
    centre = torch.stack([(moved[:, 0] * xs).flatten(1).sum(1), (moved[:, 0] * ys).flatten(1).sum(1)], 1) / mass[:, None]
    assert (centre - path["position"][0]).norm(dim=1).max() < 0.3  # the blob is where the path says
    assert (path["position"][0, -1] - grasp_pixel).norm() > 3  # and that is elsewhere at the end
    assert path["carrying"][0].tolist() == [0.0] * 3 + [1.0] * 10


def test_with_a_centring_the_carry_path_moves_what_lay_there_to_the_carry_point(camera):
    start = torch.tensor([[0.5, 0.0, 0.2]])
    actions = grasp_and_move_actions()
    centring = torch.tensor([[0.0, 0.03]])  # the object's middle 3 cm beside where the fingers close
    path = carry_path(start, actions, camera, centring=centring)
    grasp = carry_points(start, actions)[1]
    middle = project(grasp[0] + torch.tensor([0.0, 0.03, 0.0]), camera)
    torch.testing.assert_close(path["position"], carry_path(start, actions, camera)["position"])  # the same path
    torch.testing.assert_close(path["displacement"], path["position"] - middle)  # from the middle
    assert (middle - project(grasp[0], camera)).norm() > 2  # pixels apart


def test_the_centring_is_the_middle_of_the_surface_run_the_fingers_close_across():
    from collect.grasp_sampler import centring_offset

    floor = 0.0
    x, y = np.meshgrid(np.arange(0.401, 0.6, 0.002), np.arange(-0.049, 0.05, 0.002))  # a 2 mm depth grid
    z = np.where((x > 0.48) & (x < 0.53), 0.04, floor)  # a 5 cm wide object lying on the floor
    z = np.where((x > 0.43) & (x < 0.46), 0.03, z)  # another, 2 cm from it
    points = np.stack([x, y, z], -1).reshape(-1, 3)
    grasp = np.array([0.49, 0.0, 0.02])  # 1.5 cm off the first object's middle
    assert centring_offset(points, grasp, 0.0, floor) == pytest.approx([0.015, 0.0], abs=0.002)  # closing along x
    assert centring_offset(points, grasp, np.pi / 2, floor) == pytest.approx([0.0, 0.0], abs=0.002)  # along y
    touching = np.where((x > 0.531) & (x < 0.55), 0.04, z)  # an object 1 mm beside it: one surface
    assert centring_offset(np.stack([x, y, touching], -1).reshape(-1, 3), grasp, 0.0, floor)[0] == \
        pytest.approx((0.481 + 0.549) / 2 - 0.49, abs=0.002)
    bare = np.stack([x, y, np.full_like(x, floor)], -1).reshape(-1, 3)
    assert np.array_equal(centring_offset(bare, grasp, 0.0, floor), np.zeros(2))  # nothing but floor


def test_a_carry_model_predicts_as_the_model_it_fine_tunes_until_the_gripper_closes(camera):
    from vpgo.checkpoint import load_fine_tuned

    torch.manual_seed(0)
    plain = VPGO(CONFIGS["tiny"]).eval()
    carrying = VPGO(replace(CONFIGS["tiny"], camera=camera)).eval()
    load_fine_tuned("plain.pt", carrying, plain.state_dict())
    images = torch.rand(2, 15, 3, 48, 64)
    actions = torch.cat([torch.zeros(2, 1, 5), grasp_and_move_actions().expand(2, -1, -1)], 1)
    states = torch.tensor([0.5, 0.0, 0.2, 0.0, 0.08]).expand(2, 2, 5)

    def rollout(model):
        torch.manual_seed(1)
        return model.predict(images[:, :2], actions, 2, states)

    changed = (rollout(plain) - rollout(carrying)).abs().flatten(3).amax(3)  # (B, samples, frames)
    # The gripper closes at frame 3: before, nothing is carried; once lifted (frame 6 on) it shows.
    assert changed[..., :3].max() < 1e-5 and changed[..., 6:].min() > 1e-3
    with torch.no_grad():
        carrying.decoder.held.bias.fill_(-30.0)  # holds nothing: the model it fine-tunes
    torch.testing.assert_close(rollout(plain), rollout(carrying), atol=1e-6, rtol=0)
    with pytest.raises(ValueError, match="give it the context states"):
        carrying.predict(images[:, :2], actions, 1)


def test_the_pixel_paste_draws_the_context_frames_blob_at_the_carry_point_while_held(camera):
    torch.manual_seed(0)
    plain = VPGO(replace(CONFIGS["tiny"], camera=camera)).eval()
    pasting = VPGO(replace(CONFIGS["tiny"], camera=camera, carry_paste=3.0)).eval()
    pasting.load_state_dict(plain.state_dict())
    start = torch.tensor([[0.5, 0.0, 0.2]])
    moves = grasp_and_move_actions()
    actions = torch.cat([torch.zeros(1, 1, 5), moves], 1)
    states = torch.cat([start, torch.tensor([[0.0, 0.08]])], 1).expand(1, 2, 5)
    grasp_pixel = project(carry_points(start, moves, plain.cfg.carry_lag, plain.cfg.carry_sag)[1][0], camera)
    ys, xs = torch.meshgrid(torch.arange(48.0) + 0.5, torch.arange(64.0) + 0.5, indexing="ij")
    context = torch.zeros(1, 2, 3, 48, 64)
    context[:, 1] = torch.exp(-((xs - grasp_pixel[0]) ** 2 + (ys - grasp_pixel[1]) ** 2) / 8.0)

    def rollout(model):
        return model.predict(context, actions, 1, states, temperature=0.0)[0, 0]

    with torch.no_grad():
        for model in (plain, pasting):
            model.decoder.held.bias.fill_(30.0)  # holds what it closed on
    pasted, unpasted = rollout(pasting), rollout(plain)
    torch.testing.assert_close(pasted[:3], unpasted[:3])  # nothing is carried before the gripper closes
    carried = carry_path(start, moves, camera, plain.cfg.carry_lag, plain.cfg.carry_sag)["position"][0, 6]
    x, y = carried.long().tolist()
    assert pasted[6, 0, y, x] > 0.8 > unpasted[6, 0, y, x] + 0.2  # lifted: the blob is drawn there
    far = (xs - carried[0]) ** 2 + (ys - carried[1]) ** 2 > 15**2
    assert (pasted[6] - unpasted[6])[:, far].abs().max() < 0.01  # elsewhere only the fed-back frames' small change
    with torch.no_grad():
        pasting.decoder.held.bias.fill_(-30.0)
        plain.decoder.held.bias.fill_(-30.0)
    torch.testing.assert_close(rollout(pasting), rollout(plain))  # holding nothing, nothing is pasted


def test_carrying_draws_the_last_context_frames_features_where_the_carry_point_is(camera):
    """The decoder's input skips, as the carry path changes them, show the context's blob moved."""
    model = VPGO(replace(CONFIGS["tiny"], camera=camera))
    path = model._carry_path(torch.tensor([[[0.5, 0.0, 0.2, 0.0, 0.08]] * 2]), torch.cat(
        [torch.zeros(1, 1, 5), grasp_and_move_actions()], 1), 2)
    grasp_pixel = project(carry_points(torch.tensor([[0.5, 0.0, 0.2]]), grasp_and_move_actions())[1][0], camera)
    ys, xs = torch.meshgrid(torch.arange(48.0) + 0.5, torch.arange(64.0) + 0.5, indexing="ij")
    blob = torch.exp(-((xs - grasp_pixel[0]) ** 2 + (ys - grasp_pixel[1]) ** 2) / 2.0)[None, None]
    last = len(path["position"][0]) - 1
    change = model._carried([blob], path, last)[0][0, 0]  # what carrying adds to the skips at the last frame
    peak = torch.nonzero(change == change.max())[0].float() + 0.5
    assert (peak.flip(0) - path["position"][0, last]).norm() < 1.0 and change.max() > 0.8
    assert change.abs()[(ys - grasp_pixel[1]).abs() + (xs - grasp_pixel[0]).abs() < 2].max() < 0.05  # not at the grasp


def test_pasting_along_the_path_moves_the_context_frames_object_to_where_it_is_dropped(camera):
    from benchmarks.carry_capacity import pasted_along_path

    model = VPGO(replace(CONFIGS["tiny"], camera=camera))
    start = torch.tensor([[0.5, 0.0, 0.2]])
    moves = grasp_and_move_actions()
    actions = torch.cat([torch.zeros(1, 1, 5), moves], 1)  # the step into the last context frame first
    states = torch.cat([start, torch.tensor([[0.0, 0.08]])], 1).expand(1, 2, 5)
    grasp_pixel = project(carry_points(start, moves, model.cfg.carry_lag, model.cfg.carry_sag)[1][0], camera)
    ys, xs = torch.meshgrid(torch.arange(48.0) + 0.5, torch.arange(64.0) + 0.5, indexing="ij")
    blob = torch.exp(-((xs - grasp_pixel[0]) ** 2 + (ys - grasp_pixel[1]) ** 2) / 2.0)
    images = torch.zeros(1, 2 + len(moves[0]), 3, 48, 64)
    images[:, 1] = blob
    pasted = pasted_along_path(model, images, actions, states, context=2, radius=4.0)[0, 0]
    landed = carry_path(start, moves, camera, model.cfg.carry_lag, model.cfg.carry_sag)["position"][0, -1]
    x, y = landed.long().tolist()
    assert float(pasted[y, x]) > 0.5 > float(blob[y, x])  # the object is drawn where it is put
    far = ((xs - landed[0]) ** 2 + (ys - landed[1]) ** 2 > 15**2)
    torch.testing.assert_close(pasted[far], blob[far], atol=1e-4, rtol=0)  # the rest is the frame as it was


def test_the_landing_ceiling_scores_each_run_from_the_others_only():
    from benchmarks.landing_ceiling import arrived_scores

    def run_frame(row: int) -> np.ndarray:  # grey box floor, the object white at rows row..row+2
        frame = np.full((16, 16, 3), 128, np.uint8)
        frame[row:row + 3, 4:7] = 255
        return frame

    frames = np.stack([run_frame(2), run_frame(2), run_frame(10)])  # two runs land alike, one elsewhere
    arrived = np.all(frames == 255, axis=-1)
    start = np.full((16, 16, 3), 128, np.uint8)
    miss = 10 * np.log10(1 / (127 / 255) ** 2)  # grey where white was expected
    half = 10 * np.log10(1 / (127 / 255 / 2) ** 2)  # the mean of one white and one grey
    scores = arrived_scores(frames, arrived, start)
    assert scores["sample"] == pytest.approx(((100 + miss) / 2 * 2 + miss) / 3, abs=1e-3)
    assert scores["best_sample"] == pytest.approx((100 + 100 + miss) / 3, abs=1e-3)
    assert scores["mean_image"] == pytest.approx((half * 2 + miss) / 3, abs=1e-3)
    assert scores["median_image"] == pytest.approx(miss, abs=1e-3)  # of two, torch takes the lower: grey
    assert scores["copy"] == pytest.approx(miss, abs=1e-3)
