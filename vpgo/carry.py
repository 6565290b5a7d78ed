"""Where a grasped object goes in the image: the gripper's commanded path through the known camera.

The robot knows where it sends its gripper, and the camera is fixed and calibrated, so the
carried object's image motion need not be learned from pixels (robot-aware foresight, after
Hu et al. 2022). From the TCP position at the last context frame and the commanded
displacements after it, the TCP's path is estimated (it closes a fraction ``lag`` of its gap
to the commanded pose per step), and the carry point is: where the gripper first closes,
until it closes; the TCP while it stays closed, less the ``sag`` of a lifted object below
the fingers; and after it opens, the point on the grasp's height below where it opened (the
object falls there). Its projection gives, per predicted frame, where a held object is now
and how far it is from where it lay in the last context frame. Whether anything is held is
not known here: the model decides that.
"""

from __future__ import annotations

import numpy as np
import torch

CLOSED = 0.99  # a gripper command above this closes the fingers (collect.hierarchy's CLOSED is 1)
# The simulator's TCP closes this fraction of its gap to the commanded pose per step, and a
# lifted object hangs this far (m) lower in the fingers than it was grasped: chosen on the
# train split of the first 1521 episodes by benchmarks.carry_geometry (median image error
# while held 3.3 px without either, 2.0 px with them).
LAG, SAG = 0.6, 0.015


def camera_numbers(intrinsics, position: np.ndarray, rotation: np.ndarray) -> tuple[float, ...]:
    """A ``VPGOConfig.camera``: (fx, fy, cx, cy) in pixels at the model's image size, the
    world-frame position (3; m) and rotation (3 x 3, row-major; the camera's axes as columns)."""
    return tuple(float(x) for x in (intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy,
                                    *np.asarray(position).ravel(), *np.asarray(rotation).ravel()))


def project(points: torch.Tensor, camera: tuple[float, ...]) -> torch.Tensor:
    """Pixel coordinates (..., 2) as (x, y) of world points (..., 3; m): ``sim.camera.project_points``'s
    convention (pixel (u, v) covers [u, u + 1) x [v, v + 1)), in float32 whatever autocast says."""
    fx, fy, cx, cy = camera[:4]
    points = points.float()
    position, rotation = points.new_tensor(camera[4:7]), points.new_tensor(camera[7:]).view(3, 3)
    local = ((points - position)[..., :, None] * rotation).sum(-2)  # not a matmul: autocast would make it bf16
    depth = -local[..., 2]
    return torch.stack([local[..., 0] / depth * fx + cx, -local[..., 1] / depth * fy + cy], -1)


def tcp_path(start: torch.Tensor, actions: torch.Tensor, lag: float = LAG) -> torch.Tensor:
    """The TCP (B, T, 3; m) after each of ``actions`` (B, T, A) from ``start`` (B, 3): each step it
    closes the fraction ``lag`` of its gap to the commanded position (1: it is where it was sent)."""
    commanded = start[:, None, :3] + actions[..., :3].cumsum(1)
    tcp, steps = start[:, :3], []
    for target in commanded.unbind(1):
        tcp = tcp + lag * (target - tcp)
        steps.append(tcp)
    return torch.stack(steps, 1)


def carry_points(start: torch.Tensor, actions: torch.Tensor, lag: float = LAG,
                 sag: float = SAG) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The carry point (B, T, 3; m, world) after each of ``actions`` (B, T, A; unscaled, their first
    three entries the TCP displacement in m, their last the gripper command) from the TCP at
    ``start`` (B, 3); where the gripper first closes (B, 3); and whether it has closed by each
    step (B, T; bool). Before it closes the carry point is where it will close."""
    tcp = tcp_path(start, actions, lag)
    closed = actions[..., -1] > CLOSED
    has_closed = closed.cumsum(1) > 0
    released = (has_closed & ~closed).cumsum(1) > 0
    rows = torch.arange(len(tcp), device=tcp.device)
    grasp = tcp[rows, closed.int().argmax(1)]  # the first closed step (step 0 if none: unused then)
    opened = tcp[rows, (has_closed & ~closed).int().argmax(1)]
    dropped = torch.cat([opened[:, :2], grasp[:, 2:]], -1)  # fallen to the grasp's height
    lifted = (tcp[..., 2:] - grasp[:, None, 2:]).clamp(0, sag)  # the sag grows as it is lifted
    held = tcp - torch.cat([torch.zeros_like(tcp[..., :2]), lifted], -1)
    point = torch.where(released[..., None], dropped[:, None], torch.where(has_closed[..., None], held, grasp[:, None]))
    return point, grasp, has_closed


def carry_path(start: torch.Tensor, actions: torch.Tensor, camera: tuple[float, ...], lag: float = LAG,
               sag: float = SAG, centring: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
    """The carried object's image path (pixels at the camera's image size) after each of ``actions``
    from the TCP at ``start`` (see :func:`carry_points`): ``point`` (B, T, 3; m, world), the carry
    point; ``position`` (B, T, 2; x, y), where it is in the image; ``displacement`` (B, T, 2), from
    where it lay at the last context frame; ``carrying`` (B, T), 1 once the gripper has closed, else 0.
    ``centring`` (B, 2; m, world xy; None: zero) is how far the middle of what the fingers close
    on lies from where they close (``collect.grasp_sampler.centring_offset``): closing centres it
    under the gripper, so what is carried comes from there."""
    point, grasp, has_closed = carry_points(start.float(), actions.float(), lag, sag)
    if centring is not None:
        grasp = grasp + torch.cat([centring.to(grasp), torch.zeros_like(grasp[:, 2:])], -1)
    position = project(point, camera)
    return {"point": point, "position": position, "displacement": position - project(grasp, camera)[:, None],
            "carrying": has_closed.float()}


def window(position: torch.Tensor, size: tuple[int, int], radius: float) -> torch.Tensor:
    """A Gaussian (B, 1, H, W) of standard deviation ``radius`` (pixels of a ``size`` image) around
    ``position`` (B, 2; x, y in those pixels), 1 at its centre."""
    ys = torch.arange(size[0], device=position.device, dtype=torch.float32) + 0.5
    xs = torch.arange(size[1], device=position.device, dtype=torch.float32) + 0.5
    dx = xs[None, None, :] - position[:, 0, None, None]
    dy = ys[None, :, None] - position[:, 1, None, None]
    return torch.exp(-(dx**2 + dy**2) / (2 * radius**2))[:, None]


def shift(image: torch.Tensor, displacement: torch.Tensor) -> torch.Tensor:
    """``image`` (B or 1, C, H, W) moved by ``displacement`` (B, 2; x, y pixels), bilinearly:
    the content at p lands at p + displacement. Borders repeat."""
    b, (_, c, height, width) = len(displacement), image.shape
    ys, xs = torch.meshgrid(torch.arange(height, device=image.device, dtype=torch.float32),
                            torch.arange(width, device=image.device, dtype=torch.float32), indexing="ij")
    x = (xs[None] - displacement[:, 0, None, None] + 0.5) / width * 2 - 1  # align_corners=False: centres at i + 0.5
    y = (ys[None] - displacement[:, 1, None, None] + 0.5) / height * 2 - 1
    return torch.nn.functional.grid_sample(image.expand(b, c, height, width),
                                           torch.stack([x, y], -1).to(image.dtype), mode="bilinear",
                                           padding_mode="border", align_corners=False)
