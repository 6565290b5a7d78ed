"""VP-GO: action-conditioned stochastic video prediction (SVG-LP with ConvLSTMs and a VGG encoder).

Frames (3, 48, 64) in [0, 1] are encoded by VGG-style conv3x3 blocks to a 3x4 feature
map. At each step t the predictor ConvLSTM sees the encoding of x_{t-1}, the action
a_{t-1} (one dense layer reshaped to 3x4), the latent z_t and optionally the robot
state, the semantic element label and the actions' running sum (``action_offsets``),
and the decoder (mirroring the encoder, with
skip connections from the last context frame, or with ``skips="latest"`` from the
frame fed in, predicted ones included, or with ``skips="both"`` from the last context
frame plus a learned 1x1 mix of the frame fed in) outputs x_t through a sigmoid. With
``transport``, x_t is composited per pixel from that generated image, the last true frame
and that frame moved by the predicted translations summed (pixel transport after Finn et
al.), so that what the gripper carries can move with it.

z_t is spatial: (z_channels, 3, 4). The posterior q(z_t | x_{0:t}) is a ConvLSTM over
the encodings of x_t and a_{t-1}; the learned prior p(z_t | x_{0:t-1}) a ConvLSTM
over x_{t-1} and a_{t-1}; each ends in a dense head giving mu and log-variance.
Training samples z from the posterior; generation from the prior.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
import torch.nn.functional as F
from torch import nn

# Convolutions per VGG block (channels 64, 128, 256, 512 at width 1) up to the named layer.
ENCODERS = {
    "vgg19_conv4_4": (2, 2, 4, 4),
    "vgg16_conv4_3": (2, 2, 3, 3),
    "vgg16_conv3_3": (2, 2, 3),
}
VGG_CHANNELS = (64, 128, 256, 512)
SKIPS = ("last_context", "latest", "both")
TRANSPORT_PIXELS = 8.0  # the translation's bound per step (pixels at 48x64): the gripper moves 2-5
# Each copy's logit against the generated image's at initialisation: the blend starts at
# 3.5 % copied, 96.5 % generated, so weights trained without transport fine-tune from
# nearly their own predictions.
TRANSPORT_MASK_BIAS = -4.0
HELD_BIAS = -2.0  # the held gate's starting logit: rarely held, as in most steps of an episode
MOTION_DIMS = 3  # the action's (dx, dy, dz), which move what the gripper holds
# The running sum of (dx, dy, dz, dyaw) is divided by this before encoding (m, m, m, rad):
# about the workspace's half-width and a quarter turn.
OFFSET_SCALE = (0.1, 0.1, 0.1, 1.5)


@dataclass(frozen=True)
class VPGOConfig:
    encoder: str = "vgg19_conv4_4"
    width: float = 1.0  # multiplier on the VGG channels
    rnn_channels: int = 512  # predictor ConvLSTM hidden channels
    latent_rnn_channels: int = 512  # prior and posterior ConvLSTM hidden channels
    z_channels: int = 8  # latent z is (z_channels, 3, 4)
    action_dim: int = 5
    action_channels: int = 2  # the paper's 3x4x2 action encoding
    # Actions are divided by these before encoding: the environment's per-step bounds
    # (m, m, m, rad, gripper), so that centimetre displacements are not lost next to
    # the +-1 gripper command.
    action_scale: tuple[float, ...] = (0.03, 0.03, 0.03, 0.2, 1.0)
    use_state: bool = False  # ablation A3
    state_dim: int = 5
    use_labels: bool = False  # the paper's future work: action-element labels as input
    # Also condition step t on the sum of the translations and yaw turns commanded since the
    # first context frame: where the arm was sent, which a long rollout otherwise has to
    # read back from its own, blurring, predictions.
    action_offsets: bool = False
    n_labels: int = 8
    label_channels: int = 2
    image_size: tuple[int, int] = (48, 64)
    groups: int = 8  # GroupNorm groups (no BatchNorm: nothing changes between train and eval)
    # Decoder skips from the last context frame (SVG's; the static scene is easy to copy), from
    # the latest frame fed in (in rollouts the model's own prediction, which can show where a
    # carried object went), or both: the first, plus the second through a 1x1 convolution that
    # starts at zero, so weights trained with the first fine-tune from their own predictions.
    skips: str = "last_context"
    transport: bool = False  # composite each frame with the last true frame, as it is and moved
    # The training data's fixed camera, with which the transport carries along the gripper's
    # commanded path: (fx, fy, cx, cy) in pixels at image_size, then its position (3; m) and
    # rotation (9, row-major; its axes as columns), world frame. Empty: no such path.
    gripper_camera: tuple[float, ...] = ()

    def __post_init__(self):
        if self.skips not in SKIPS:
            raise ValueError(f"skips must be one of {SKIPS}, got {self.skips!r}")
        if self.gripper_camera and (len(self.gripper_camera) != 16 or not self.transport):
            raise ValueError("gripper_camera is 16 numbers (fx, fy, cx, cy, position, rotation) and needs transport")

    @property
    def latent_size(self) -> tuple[int, int]:
        return self.image_size[0] // 16, self.image_size[1] // 16


CONFIGS = {
    "paper": VPGOConfig(z_channels=64),  # 122M parameters (the paper: 129M)
    "small": VPGOConfig(width=0.125, rnn_channels=96, latent_rnn_channels=48, z_channels=4),
    "tiny": VPGOConfig(width=1 / 32, rnn_channels=16, latent_rnn_channels=8, z_channels=2, groups=2),
}


def count_parameters(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def _conv(cin: int, cout: int, groups: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, padding=1), nn.GroupNorm(min(groups, cout), cout),
                         nn.LeakyReLU(0.2, inplace=True))


class Encoder(nn.Module):
    """VGG blocks, each followed by 2x2 max-pooling, down to 1/16 of the image size."""

    def __init__(self, cfg: VPGOConfig):
        super().__init__()
        blocks, cin = [], 3
        self.channels = []
        for convs, base in zip(ENCODERS[cfg.encoder], VGG_CHANNELS):
            cout = max(cfg.groups, round(base * cfg.width))
            blocks.append(nn.Sequential(*[_conv(cin if i == 0 else cout, cout, cfg.groups) for i in range(convs)]))
            self.channels.append(cout)
            cin = cout
        self.blocks = nn.ModuleList(blocks)
        self.pools = 4 - len(blocks) + 1  # pools after the last block, so the output is 1/16

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
        skips = []
        for block in self.blocks:
            x = block(x)
            skips.append(x)
            x = F.max_pool2d(x, 2)
        for _ in range(self.pools - 1):
            x = F.max_pool2d(x, 2)
        return x, skips


class Decoder(nn.Module):
    """The encoder mirrored: upsample, concatenate the skip features, conv blocks; sigmoid output."""

    def __init__(self, cfg: VPGOConfig, encoder: Encoder, in_channels: int):
        super().__init__()
        self.extra_upsamples = encoder.pools - 1
        blocks, cin = [], in_channels
        for convs, cout in reversed(list(zip(ENCODERS[cfg.encoder], encoder.channels))):
            blocks.append(nn.Sequential(*[_conv(cin + cout if i == 0 else cout, cout, cfg.groups)
                                          for i in range(convs)]))
            cin = cout
        self.blocks = nn.ModuleList(blocks)
        self.out = nn.Conv2d(cin, 3, 3, padding=1)
        self.latest = None
        if cfg.skips == "both":  # each block's input gets the fed frame's skip features, mixed
            self.latest = nn.ModuleList(nn.Conv2d(channels, block[0][0].in_channels, 1)
                                        for block, channels in zip(self.blocks, reversed(encoder.channels)))
            for mix in self.latest:
                nn.init.zeros_(mix.weight)
                nn.init.zeros_(mix.bias)
        self.transport = (Transport(in_channels * cfg.latent_size[0] * cfg.latent_size[1], cin,
                                    encoder.channels[0], cfg.groups, bool(cfg.gripper_camera))
                          if cfg.transport else None)

    def forward(self, h: torch.Tensor, skips: list[torch.Tensor], latest_skips: list[torch.Tensor] | None = None,
                action: torch.Tensor | None = None,
                anchor: torch.Tensor | None = None, anchor_features: torch.Tensor | None = None,
                displacement: torch.Tensor | None = None,
                gripper_motion: torch.Tensor | None = None) -> tuple[torch.Tensor, dict | None]:
        """The frame from predictor features ``h`` (B, C, 3, 4) and the encoder's features ``skips``
        (with skips "both" also ``latest_skips``, those of the frame fed in); with transport it is composited
        from ``anchor`` (B, 3, H, W), the last true frame, and ``anchor_features``, the encoder's
        first-block features of it, moved by ``displacement`` (B, 2) plus this step's translation,
        which reads the scaled ``action`` (B, A) and the step's ``gripper_motion`` (B, 2; pixels);
        the transport's outputs are returned too (else None)."""
        state = h
        for _ in range(self.extra_upsamples):
            h = F.interpolate(h, scale_factor=2, mode="nearest")
        for level, (block, skip) in enumerate(zip(self.blocks, reversed(skips))):
            h = F.interpolate(h, size=skip.shape[-2:], mode="nearest")
            h = torch.cat([h, skip], dim=1)
            if self.latest is not None:
                h = h + self.latest[level](latest_skips[-1 - level])
            h = block(h)
        generated = torch.sigmoid(self.out(h))
        if self.transport is None:
            return generated, None
        return self.transport(state, action, h, generated, anchor, anchor_features, displacement, gripper_motion)


class Transport(nn.Module):
    """Pixel transport: what the gripper carries is moved, not redrawn from the 3x4 code.

    A carried object moves with the gripper, by what the action commands, so each frame's
    translation (x, y; pixels at the image size, at most ``TRANSPORT_PIXELS``) is a gain read
    from the predictor's state times the action, and their sum since the anchor is the
    ``displacement`` from each pixel back to where its content was in the anchor (``warp``'s
    flow). The anchor is the last true frame: the one fed in within the context, the last context frame after it. Moving
    a true frame by the summed motion keeps the object sharp over a long rollout, where moving
    each prediction again by a step would blur it once per step. Each pixel blends three
    sources by a softmax over logits from the decoder's last features and the anchor's first-
    block features, as they are and moved: the generated image, the anchor as it is (the still
    scene) and the anchor moved (``carried``, its weight). Both heads start with zero weights:
    no motion, and the two copies at ``TRANSPORT_MASK_BIAS`` each against the generated image.

    With ``gripper_path``, the translation also follows the gripper's image motion along its
    commanded path (the camera is known), times ``held``, the state's probability that the
    gripper holds what moves; it starts at ``HELD_BIAS``'s.
    """

    def __init__(self, state_size: int, channels: int, anchor_channels: int, groups: int, gripper_path: bool = False):
        super().__init__()
        self.translation = nn.Linear(state_size, 2 * (MOTION_DIMS + 1))
        self.held = nn.Linear(state_size, 1) if gripper_path else None
        self.sources = nn.Sequential(_conv(channels + 2 * anchor_channels, channels, groups),
                                     nn.Conv2d(channels, 3, 3, padding=1))
        for layer in (self.translation, self.sources[-1], self.held):
            if layer is not None:
                nn.init.zeros_(layer.weight)
                nn.init.zeros_(layer.bias)
        with torch.no_grad():  # logits of (generated, anchor as it is, moved)
            self.sources[-1].bias[1:] = TRANSPORT_MASK_BIAS
            if self.held is not None:
                self.held.bias.fill_(HELD_BIAS)

    def forward(self, state: torch.Tensor, action: torch.Tensor, features: torch.Tensor, generated: torch.Tensor,
                anchor: torch.Tensor, anchor_features: torch.Tensor,
                displacement: torch.Tensor,
                gripper_motion: torch.Tensor | None = None) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """``action`` (B, A): the step's, divided by its scale; ``displacement`` (B, 2): the sum of
        the translations since the anchor, before this step's; ``gripper_motion`` (B, 2): the
        gripper's image motion in the step (pixels), with ``gripper_path``."""
        # A carried object's image motion is about linear in the commanded (dx, dy, dz), with a
        # gain that depends on where it is and whether it is held: the state gives that gain.
        gain = self.translation(state.flatten(1)).view(-1, 2, MOTION_DIMS + 1)
        motion = torch.cat([action[:, :MOTION_DIMS], torch.ones_like(action[:, :1])], 1)
        translation = TRANSPORT_PIXELS * torch.tanh((gain @ motion[:, :, None])[..., 0])
        outputs = {}
        if self.held is not None:
            outputs["held"] = torch.sigmoid(self.held(state.flatten(1)))[:, 0]
            # The displacement points back to where content was: against the gripper's motion.
            translation = translation - outputs["held"][:, None] * gripper_motion
        displacement = displacement + translation
        field = displacement[:, :, None, None].expand(-1, -1, *anchor.shape[-2:])
        moved, moved_features = warp(anchor, field), warp(anchor_features, field)
        weights = torch.softmax(self.sources(torch.cat([features, anchor_features, moved_features], 1)), dim=1)
        frame = weights[:, :1] * generated + weights[:, 1:2] * anchor + weights[:, 2:] * moved
        return frame, {"translation": translation, "displacement": displacement, "carried": weights[:, 2], **outputs}


def gripper_camera(intrinsics, position, rotation) -> tuple[float, ...]:
    """A ``VPGOConfig.gripper_camera``: ``intrinsics`` (fx, fy, cx, cy at the model's image size),
    world-frame ``position`` (3,; m) and ``rotation`` (3, 3), row-major."""
    return tuple(float(x) for x in (intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy,
                                    *position, *rotation.ravel()))


def project(points: torch.Tensor, camera: tuple[float, ...]) -> torch.Tensor:
    """Pixel coordinates (..., 2) as (x, y) of world points (..., 3; m) through ``camera``, a
    ``VPGOConfig.gripper_camera`` (``sim.camera.project_points``'s convention)."""
    fx, fy, cx, cy = camera[:4]
    position, rotation = points.new_tensor(camera[4:7]), points.new_tensor(camera[7:]).view(3, 3)
    local = ((points - position)[..., :, None] * rotation).sum(-2)  # not a matmul: autocast keeps it fp32
    depth = -local[..., 2]
    return torch.stack([local[..., 0] / depth * fx + cx, -local[..., 1] / depth * fy + cy], -1)


def warp(image: torch.Tensor, flow: torch.Tensor) -> torch.Tensor:
    """``image`` (B, C, H, W) sampled bilinearly at each pixel plus ``flow`` (B, 2, H, W; x and y in
    pixels): the content at (x + fx, y + fy) moves to (x, y). Borders repeat."""
    b, _, height, width = image.shape
    ys, xs = torch.meshgrid(torch.arange(height, device=image.device, dtype=flow.dtype),
                            torch.arange(width, device=image.device, dtype=flow.dtype), indexing="ij")
    x = (xs + flow[:, 0] + 0.5) / width * 2 - 1  # align_corners=False: pixel centres at (i + 0.5) / size
    y = (ys + flow[:, 1] + 0.5) / height * 2 - 1
    return F.grid_sample(image, torch.stack([x, y], -1).to(image.dtype), mode="bilinear",
                         padding_mode="border", align_corners=False)


class ConvLSTMCell(nn.Module):
    def __init__(self, in_channels: int, hidden: int):
        super().__init__()
        self.hidden = hidden
        self.gates = nn.Conv2d(in_channels + hidden, 4 * hidden, 3, padding=1)

    def forward(self, x: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor] | None):
        if state is None:
            zeros = x.new_zeros(x.shape[0], self.hidden, *x.shape[-2:])
            state = (zeros, zeros)
        h, c = state
        i, f, o, g = self.gates(torch.cat([x, h], dim=1)).chunk(4, dim=1)
        c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
        h = torch.sigmoid(o) * torch.tanh(c)
        return h, (h, c)


class GaussianLSTM(nn.Module):
    """One ConvLSTM layer and a dense head: mu and log-variance of the spatial z."""

    def __init__(self, in_channels: int, hidden: int, z_channels: int, size: tuple[int, int]):
        super().__init__()
        self.cell = ConvLSTMCell(in_channels, hidden)
        self.z_shape = (z_channels, *size)
        n = z_channels * size[0] * size[1]
        self.head = nn.Linear(hidden * size[0] * size[1], 2 * n)

    def forward(self, x, state):
        h, state = self.cell(x, state)
        mu, logvar = self.head(h.flatten(1)).chunk(2, dim=1)
        return mu.view(-1, *self.z_shape), logvar.view(-1, *self.z_shape), state


class VPGO(nn.Module):
    def __init__(self, cfg: VPGOConfig):
        super().__init__()
        self.cfg = cfg
        size = cfg.latent_size
        self.encoder = Encoder(cfg)
        g = self.encoder.channels[-1]
        cells = size[0] * size[1]
        self.action_encoder = nn.Linear(cfg.action_dim, cfg.action_channels * cells)
        self.register_buffer("action_scale", torch.tensor(cfg.action_scale, dtype=torch.float32), persistent=False)
        conditioning = cfg.action_channels
        if cfg.use_state:
            self.state_encoder = nn.Linear(cfg.state_dim, cfg.action_channels * cells)
            conditioning += cfg.action_channels
        if cfg.use_labels:
            self.label_embedding = nn.Embedding(cfg.n_labels, cfg.label_channels * cells)
            conditioning += cfg.label_channels
        if cfg.action_offsets:
            self.offset_encoder = nn.Linear(len(OFFSET_SCALE), cfg.action_channels * cells)
            self.register_buffer("offset_scale", torch.tensor(OFFSET_SCALE), persistent=False)
            conditioning += cfg.action_channels
        self.posterior = GaussianLSTM(g + cfg.action_channels, cfg.latent_rnn_channels, cfg.z_channels, size)
        self.prior = GaussianLSTM(g + cfg.action_channels, cfg.latent_rnn_channels, cfg.z_channels, size)
        self.predictor = nn.ModuleList([ConvLSTMCell(g + conditioning + cfg.z_channels, cfg.rnn_channels),
                                        ConvLSTMCell(cfg.rnn_channels, cfg.rnn_channels)])
        self.decoder = Decoder(cfg, self.encoder, cfg.rnn_channels)

    def summary(self) -> str:
        c = self.cfg
        return (f"VP-GO {c.encoder} x{c.width:g}: {count_parameters(self) / 1e6:.2f}M parameters, "
                f"rnn {c.rnn_channels}, prior/posterior {c.latent_rnn_channels}, z {c.z_channels}x"
                f"{c.latent_size[0]}x{c.latent_size[1]}, state {'on' if c.use_state else 'off'}, "
                f"labels {'on' if c.use_labels else 'off'}, action offsets {'on' if c.action_offsets else 'off'}, "
                f"transport {'on' if c.transport else 'off'}{' along the gripper path' if c.gripper_camera else ''}")

    def _map(self, layer: nn.Module, x: torch.Tensor) -> torch.Tensor:
        return layer(x).view(x.shape[0], -1, *self.cfg.latent_size)

    def _offsets(self, actions: torch.Tensor) -> torch.Tensor | None:
        """(B, T, 4) commanded (dx, dy, dz, dyaw) summed up to and including each step; None when unused."""
        return actions[..., : len(OFFSET_SCALE)].cumsum(1) if self.cfg.action_offsets else None

    def _gripper_motion(self, states: torch.Tensor | None, actions: torch.Tensor, context: int) -> torch.Tensor | None:
        """(B, T - 1, 2): the gripper's image motion (pixels) in each step, along the path it was
        sent: its measured positions in the context, then the last context one plus the actions'
        summed translations. ``states`` (B, >= context, S) start with the gripper's position (m,
        world frame); actions (B, T - 1, A) are unscaled. None without a gripper camera."""
        if not self.cfg.gripper_camera:
            return None
        if states is None:
            raise ValueError("this model carries along the gripper's path: give it the context states (B, c, S)")
        start = states[:, context - 1: context, :MOTION_DIMS]
        path = torch.cat([states[:, :context, :MOTION_DIMS],
                          start + actions[:, context - 1:, :MOTION_DIMS].cumsum(1)], 1)
        return project(path.float(), self.cfg.gripper_camera).diff(dim=1)

    def _conditioning(self, action, state, label, offset) -> list[torch.Tensor]:
        parts = [self._map(self.action_encoder, action)]  # already divided by action_scale
        if self.cfg.use_state:
            parts.append(self._map(self.state_encoder, state))
        if self.cfg.use_labels:
            parts.append(self._map(self.label_embedding, label.clamp(min=0)))
        if self.cfg.action_offsets:
            parts.append(self._map(self.offset_encoder, offset / self.offset_scale))
        return parts

    def _predict_frame(self, h_prev, conditioning, z, states):
        x = torch.cat([h_prev, *conditioning, z], dim=1)
        new_states = []
        for cell, state in zip(self.predictor, states):
            x, state = cell(x, state)
            new_states.append(state)
        return x, new_states

    def forward(self, images: torch.Tensor, actions: torch.Tensor, states: torch.Tensor | None = None,
                labels: torch.Tensor | None = None, context: int = 2, own_frames: float = 0.0) -> dict[str, torch.Tensor]:
        """Pass with posterior z: images (B, T, 3, H, W), actions (B, T-1, A).

        Returns ``frames`` (B, T-1, 3, H, W), the predictions of x_1..x_{T-1}, ``kl``
        (B, T-1), KL(q || p) summed over z per step, and with transport ``translation`` and
        ``displacement`` (B, T-1, 2), each step's (x, y) in pixels and their sum back to the
        anchor, ``carried`` (B, T-1, H, W), the moved anchor's weight, and with a gripper camera
        ``held`` (B, T-1), the probability that the gripper holds what moves, and
        ``gripper_motion`` (B, T-1, 2), its image motion per step; that needs ``states``.
        After the context each sequence is fed, with probability ``own_frames`` per step, the
        model's own last prediction instead of the true frame (scheduled sampling; no gradient
        flows through the fed-back frame), else the true one (teacher forcing, SVG-LP's).
        """
        b, t = images.shape[:2]
        encoded, skips_all = self.encoder(images.flatten(0, 1))
        encoded = encoded.view(b, t, *encoded.shape[1:])
        skips_all = [s.view(b, t, *s.shape[1:]) for s in skips_all]
        post_state = prior_state = None
        pred_states = [None, None]
        frames, kls, transports = [], [], []
        offsets, scaled = self._offsets(actions), actions / self.action_scale
        gripper_motion = self._gripper_motion(states, actions, context)
        for step in range(1, t):
            h_prev, fed_skips = encoded[:, step - 1], [s[:, step - 1] for s in skips_all]
            if step > context and own_frames > 0:
                own = (torch.rand(b, device=images.device) < own_frames).view(b, 1, 1, 1)
                h_own, skips_own = self.encoder(frames[-1].detach())
                h_prev = torch.where(own, h_own, h_prev)
                fed_skips = [torch.where(own, o, s) for o, s in zip(skips_own, fed_skips)]
            if step <= context or self.cfg.skips == "latest":
                skips = fed_skips
            if step <= context:  # the anchor: the last true frame the step may see
                anchor, anchor_features = images[:, step - 1], skips_all[0][:, step - 1]
                displacement = images.new_zeros(b, 2)
            conditioning = self._conditioning(scaled[:, step - 1], None if states is None else states[:, step - 1],
                                              None if labels is None else labels[:, step - 1],
                                              None if offsets is None else offsets[:, step - 1])
            mu_q, logvar_q, post_state = self.posterior(torch.cat([encoded[:, step], conditioning[0]], 1), post_state)
            mu_p, logvar_p, prior_state = self.prior(torch.cat([h_prev, conditioning[0]], 1), prior_state)
            z = mu_q + torch.randn_like(mu_q) * torch.exp(0.5 * logvar_q)
            h, pred_states = self._predict_frame(h_prev, conditioning, z, pred_states)
            motion = None if gripper_motion is None else gripper_motion[:, step - 1]
            frame, transport = self.decoder(h, skips, fed_skips, scaled[:, step - 1], anchor, anchor_features,
                                            displacement, motion)
            frames.append(frame)
            transports.append(transport)
            if transport is not None:
                displacement = transport["displacement"]
            kl = 0.5 * (logvar_p - logvar_q + (logvar_q.exp() + (mu_q - mu_p) ** 2) / logvar_p.exp() - 1)
            kls.append(kl.flatten(1).sum(1))
        out = {"frames": torch.stack(frames, 1), "kl": torch.stack(kls, 1)}
        if self.cfg.transport:
            out.update({key: torch.stack([t[key] for t in transports], 1) for key in transports[0]})
        if gripper_motion is not None:
            out["gripper_motion"] = gripper_motion
        return out

    @torch.no_grad()
    def predict(self, context_frames: torch.Tensor, actions: torch.Tensor, samples: int = 1,
                states: torch.Tensor | None = None, labels: torch.Tensor | None = None,
                temperature: float = 1.0) -> torch.Tensor:
        """Sample futures from the learned prior, all B x samples rollouts in one batch.

        context_frames (B, c, 3, H, W); actions (B, c - 1 + horizon, A): those between
        the context frames, then the future ones; states (B, c, S) (only the context is
        known; later states are not used; a model with a gripper camera needs them); labels
        (B, c - 1 + horizon). ``temperature``
        scales the latent's prior standard deviation: 0 rolls out the prior's mean, one
        deterministic future per input. Returns (B, samples, horizon, 3, H, W).
        """
        b, c = context_frames.shape[:2]
        horizon = actions.shape[1] - (c - 1)
        repeat = lambda x: None if x is None else x.repeat_interleave(samples, dim=0)  # noqa: E731
        frames, actions, states, labels = map(repeat, (context_frames, actions, states, labels))
        encoded, skips = self.encoder(frames.flatten(0, 1))
        encoded = encoded.view(b * samples, c, *encoded.shape[1:])
        skips = fed_skips = [s.view(b * samples, c, *s.shape[1:])[:, -1] for s in skips]
        prior_state, pred_states = None, [None, None]
        h_prev, outputs, anchor, displacement = encoded[:, 0], [], frames[:, -1], frames.new_zeros(b * samples, 2)
        anchor_features = skips[0]
        offsets, scaled = self._offsets(actions), actions / self.action_scale
        gripper_motion = self._gripper_motion(states, actions, c)
        for step in range(1, c + horizon):
            state = None if states is None else states[:, min(step - 1, c - 1)]
            label = None if labels is None else labels[:, step - 1]
            offset = None if offsets is None else offsets[:, step - 1]
            conditioning = self._conditioning(scaled[:, step - 1], state, label, offset)
            mu_p, logvar_p, prior_state = self.prior(torch.cat([h_prev, conditioning[0]], 1), prior_state)
            z = mu_p + temperature * torch.randn_like(mu_p) * torch.exp(0.5 * logvar_p)
            h, pred_states = self._predict_frame(h_prev, conditioning, z, pred_states)
            if step < c:  # warm up on the known context frames
                h_prev = encoded[:, step]
                continue
            motion = None if gripper_motion is None else gripper_motion[:, step - 1]
            frame, transport = self.decoder(h, skips, fed_skips, scaled[:, step - 1], anchor, anchor_features,
                                            displacement, motion)
            outputs.append(frame)
            if transport is not None:
                displacement = transport["displacement"]
            h_prev, fed_skips = self.encoder(frame)
            if self.cfg.skips == "latest":
                skips = fed_skips
        return torch.stack(outputs, 1).view(b, samples, horizon, *outputs[0].shape[1:])

    def config_dict(self) -> dict:
        return asdict(self.cfg)
