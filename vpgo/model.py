"""VP-GO: action-conditioned stochastic video prediction (SVG-LP with ConvLSTMs and a VGG encoder).

Frames (3, 48, 64) in [0, 1] are encoded by VGG-style conv3x3 blocks to a 3x4 feature
map. At each step t the predictor ConvLSTM sees the encoding of x_{t-1}, the action
a_{t-1} (one dense layer reshaped to 3x4), the latent z_t and optionally the robot
state, and the decoder (mirroring the encoder, with skip connections from the last
context frame) outputs x_t through a sigmoid. With a ``camera`` (the training data's, at the image
size), the decoder's skip features of the last context frame are, around where a held
object now is, replaced by those features moved along the gripper's commanded path
(:mod:`vpgo.carry`) from the middle of what the fingers close on, times a gate read from the predictor's state (is anything held?), so
that the decoder draws what the gripper carries where it goes, as it draws the still scene
from the skips.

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

from vpgo.carry import LAG, SAG, carry_path, shift, window

# Convolutions per VGG block (channels 64, 128, 256, 512 at width 1) up to the named layer.
ENCODERS = {
    "vgg19_conv4_4": (2, 2, 4, 4),
    "vgg16_conv4_3": (2, 2, 3, 3),
    "vgg16_conv3_3": (2, 2, 3),
}
VGG_CHANNELS = (64, 128, 256, 512)
CONTEXT_FRAMES = 2  # the paper's: predictions start from two true frames
HELD_PRIOR = 0.94  # the held gate's starting logit: 72 % of the collection's grasps hold their object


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
    image_size: tuple[int, int] = (48, 64)
    groups: int = 8  # GroupNorm groups (no BatchNorm: nothing changes between train and eval)
    # The fixed camera of the training data (vpgo.carry.camera_numbers: 16 numbers, pixels at
    # image_size, metres, world frame); empty: no carry path.
    camera: tuple[float, ...] = ()
    carry_radius: float = 2.5  # pixels at image_size: the window's standard deviation around the carry point
    # Pixels at image_size: the standard deviation of a second window in which the last context
    # frame's own pixels, moved along the path, take the place of the decoder's; 0: none.
    carry_paste: float = 0.0
    carry_lag: float = LAG  # fraction of its gap to the commanded pose the TCP closes per step (vpgo.carry)
    carry_sag: float = SAG  # m a lifted object hangs below where it was grasped (vpgo.carry)

    def __post_init__(self):
        if self.encoder not in ENCODERS:
            raise ValueError(f"encoder must be one of {sorted(ENCODERS)}, got {self.encoder!r}")
        if len(self.camera) not in (0, 16):
            raise ValueError(f"camera is 16 numbers (fx, fy, cx, cy, position, rotation), got {len(self.camera)}")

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
    """The encoder mirrored: upsample, concatenate the skip features, conv blocks; sigmoid output.

    Each block's first convolution sees [upsampled features, skip features]; a convolution
    is linear, so it is computed as the sum of its part over the upsampled features and its
    part over the skips (:meth:`skip_terms`), which a rollout computes once for every step
    that reuses the same skips, instead of concatenating them again at each step. With the
    carry path, the skip part also sees the change that carrying makes to the skips (the
    moved features in place of the still ones around the carry point), times the ``held``
    gate: the same weights draw the carried object as draw the still scene.
    """

    def __init__(self, cfg: VPGOConfig, encoder: Encoder, in_channels: int):
        super().__init__()
        self.extra_upsamples = encoder.pools - 1
        blocks, cin = [], in_channels
        self.upsampled_channels = []
        for convs, cout in reversed(list(zip(ENCODERS[cfg.encoder], encoder.channels))):
            blocks.append(nn.Sequential(*[_conv(cin + cout if i == 0 else cout, cout, cfg.groups)
                                          for i in range(convs)]))
            self.upsampled_channels.append(cin)
            cin = cout
        self.blocks = nn.ModuleList(blocks)
        self.out = nn.Conv2d(cin, 3, 3, padding=1)
        if cfg.camera:
            self.held = nn.Linear(in_channels * cfg.latent_size[0] * cfg.latent_size[1], 1)
            nn.init.zeros_(self.held.weight)
            nn.init.constant_(self.held.bias, HELD_PRIOR)

    def held_gate(self, h: torch.Tensor) -> torch.Tensor:
        """(B, 1, 1, 1) in (0, 1), from predictor features ``h``: is anything held?"""
        return torch.sigmoid(self.held(h.flatten(1)))[:, :, None, None]

    def skip_terms(self, skips: list[torch.Tensor]) -> list[torch.Tensor]:
        """Each block's first convolution applied to its skip features alone (no bias), deepest first."""
        terms = []
        for block, channels, skip in zip(self.blocks, self.upsampled_channels, reversed(skips)):
            terms.append(F.conv2d(skip, block[0][0].weight[:, channels:], padding=1))
        return terms

    def forward(self, h: torch.Tensor, skip_terms: list[torch.Tensor],
                carried: list[torch.Tensor] | None = None) -> torch.Tensor:
        """The frame (B, 3, H, W) in [0, 1] from predictor features ``h`` (B, C, 3, 4), the
        skips' :meth:`skip_terms` (batch B or 1) and, with the carry path, the change
        ``carried`` makes to the skips (B, C_l, H_l, W_l), deepest first."""
        gate = None if carried is None else self.held_gate(h)
        for _ in range(self.extra_upsamples):
            h = F.interpolate(h, scale_factor=2, mode="nearest")
        for level, (block, channels, term) in enumerate(zip(self.blocks, self.upsampled_channels, skip_terms)):
            h = F.interpolate(h, size=term.shape[-2:], mode="nearest")
            first, norm, activation = block[0]
            x = F.conv2d(h, first.weight[:, :channels], first.bias, padding=1) + term
            if carried is not None:
                x = x + gate * F.conv2d(carried[level], first.weight[:, channels:], padding=1)
            h = block[1:](activation(norm(x)))
        return torch.sigmoid(self.out(h))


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
                f"carry path {'on' if c.camera else 'off'}")

    def _map(self, layer: nn.Module, x: torch.Tensor) -> torch.Tensor:
        return layer(x).view(x.shape[0], -1, *self.cfg.latent_size)

    def _conditioning(self, action: torch.Tensor, state: torch.Tensor | None) -> list[torch.Tensor]:
        parts = [self._map(self.action_encoder, action)]  # already divided by action_scale
        if self.cfg.use_state:
            parts.append(self._map(self.state_encoder, state))
        return parts

    def _carry_path(self, states: torch.Tensor | None, actions: torch.Tensor, context: int,
                    centring: torch.Tensor | None = None) -> dict | None:
        """:func:`vpgo.carry.carry_path` of the predicted frames, from the TCP at the last context
        frame (``states`` (B or 1, >= context, S), position first); None without a camera."""
        if not self.cfg.camera:
            return None
        if states is None:
            raise ValueError("this model carries along the gripper's path: give it the context states (B, c, S)")
        start = states[:, context - 1, :3].expand(len(actions), -1)
        return carry_path(start, actions[:, context - 1:], self.cfg.camera, self.cfg.carry_lag, self.cfg.carry_sag,
                          centring)

    def _carried(self, skips: list[torch.Tensor], path: dict | None, index: int) -> list[torch.Tensor] | None:
        """The change to the last context frame's ``skips`` (batch B or 1, shallowest first) that
        carrying makes at predicted frame ``index``: around the carry point (a window), the skips
        moved along ``path`` in place of the still ones; deepest first; None without a path."""
        if path is None:
            return None
        displacement, position = path["displacement"][:, index], path["position"][:, index]
        carrying = path["carrying"][:, index, None, None, None]
        carried = []
        for skip in skips:
            scale = skip.shape[-1] / self.cfg.image_size[1]  # this level's pixels per image pixel
            near = window(position * scale, skip.shape[-2:], max(0.5, self.cfg.carry_radius * scale))
            carried.append((shift(skip, displacement * scale) - skip) * (carrying * near).to(skip.dtype))
        return carried[::-1]

    def _pasted(self, frame: torch.Tensor, h: torch.Tensor, last_frame: torch.Tensor, path: dict | None,
                index: int) -> torch.Tensor:
        """``frame`` (B, 3, H, W) with, within ``carry_paste`` pixels of the carry point at predicted
        frame ``index``, the ``last_frame`` (B or 1, 3, H, W) of the context moved along ``path`` in
        place of it, times the held gate read from ``h``: the carried object's own pixels."""
        if path is None or not self.cfg.carry_paste:
            return frame
        near = window(path["position"][:, index], frame.shape[-2:], self.cfg.carry_paste)
        near = near * path["carrying"][:, index, None, None, None] * self.decoder.held_gate(h)
        return frame + near.to(frame.dtype) * (shift(last_frame, path["displacement"][:, index]) - frame)

    def _predict_frame(self, h_prev, conditioning, z, states):
        x = torch.cat([h_prev, *conditioning, z], dim=1)
        new_states = []
        for cell, state in zip(self.predictor, states):
            x, state = cell(x, state)
            new_states.append(state)
        return x, new_states

    def forward(self, images: torch.Tensor, actions: torch.Tensor, states: torch.Tensor | None = None,
                context: int = CONTEXT_FRAMES, own_frames: float = 0.0,
                centring: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """Pass with posterior z: images (B, T, 3, H, W), actions (B, T-1, A), states (B, T, S),
        ``centring`` (B, 2) the carry path's (:func:`vpgo.carry.carry_path`; None: zero).

        Returns ``frames`` (B, T-1, 3, H, W), the predictions of x_1..x_{T-1}, and ``kl``
        (B, T-1), KL(q || p) summed over z per step. After the context each sequence is fed,
        with probability ``own_frames`` per step, the model's own last prediction instead of
        the true frame (scheduled sampling; no gradient flows through the fed-back frame),
        else the true one (teacher forcing, SVG-LP's). Within the context the decoder's skips
        come from the frame fed in, after it from the last context frame.
        """
        b, t = images.shape[:2]
        encoded, skips_all = self.encoder(images.flatten(0, 1))
        encoded = encoded.view(b, t, *encoded.shape[1:])
        context_skips = [s.view(b, t, *s.shape[1:])[:, :context].flatten(0, 1) for s in skips_all]
        skip_terms = [term.view(b, context, *term.shape[1:]) for term in self.decoder.skip_terms(context_skips)]
        last_skips = [s.view(b, context, *s.shape[1:])[:, -1] for s in context_skips]
        path = self._carry_path(states, actions, context, centring)
        post_state = prior_state = None
        pred_states = [None, None]
        frames, kls = [], []
        scaled = actions / self.action_scale
        for step in range(1, t):
            h_prev = encoded[:, step - 1]
            if step > context and own_frames > 0:
                own = (torch.rand(b, device=images.device) < own_frames).view(b, 1, 1, 1)
                h_prev = torch.where(own, self.encoder(frames[-1].detach())[0], h_prev)
            conditioning = self._conditioning(scaled[:, step - 1], None if states is None else states[:, step - 1])
            mu_q, logvar_q, post_state = self.posterior(torch.cat([encoded[:, step], conditioning[0]], 1), post_state)
            mu_p, logvar_p, prior_state = self.prior(torch.cat([h_prev, conditioning[0]], 1), prior_state)
            z = mu_q + torch.randn_like(mu_q) * torch.exp(0.5 * logvar_q)
            h, pred_states = self._predict_frame(h_prev, conditioning, z, pred_states)
            fed = min(step, context) - 1  # the context frame whose skips this step's decoder uses
            carried = self._carried(last_skips, path, step - context) if step >= context else None
            frame = self.decoder(h, [term[:, fed] for term in skip_terms], carried)
            frames.append(self._pasted(frame, h, images[:, context - 1], path, step - context) if step >= context
                          else frame)
            kl = 0.5 * (logvar_p - logvar_q + (logvar_q.exp() + (mu_q - mu_p) ** 2) / logvar_p.exp() - 1)
            kls.append(kl.flatten(1).sum(1))
        return {"frames": torch.stack(frames, 1), "kl": torch.stack(kls, 1)}

    @torch.no_grad()
    def predict(self, context_frames: torch.Tensor, actions: torch.Tensor, samples: int = 1,
                states: torch.Tensor | None = None, temperature: float = 1.0,
                centring: torch.Tensor | None = None) -> torch.Tensor:
        """Sample futures from the learned prior, all B x samples rollouts in one batch.

        context_frames (B, c, 3, H, W), or (1, c, ...) shared by every row of actions, encoded
        once; actions (B, c - 1 + horizon, A): those between the context frames, then the
        future ones; states (B or 1, c, S) (only the context is known; later steps reuse the
        last); centring (B, 2), the carry path's (:func:`vpgo.carry.carry_path`; None: zero).
        ``temperature`` scales the latent's prior standard deviation: 0 rolls out the
        prior's mean, one deterministic future per input. Returns (B, samples, horizon, 3, H, W).
        """
        b, c = actions.shape[0], context_frames.shape[1]
        rows = b * samples
        horizon = actions.shape[1] - (c - 1)
        encoded, skips = self.encoder(context_frames.flatten(0, 1))
        encoded = encoded.view(-1, c, *encoded.shape[1:])
        last_skips = [s.view(-1, c, *s.shape[1:])[:, -1] for s in skips]
        skip_terms = self.decoder.skip_terms(last_skips)
        last_frame = context_frames[:, -1]
        if len(context_frames) != 1:  # one context per rollout; a shared one broadcasts
            last_frame = last_frame.repeat_interleave(samples, dim=0)
            encoded = encoded.repeat_interleave(samples, dim=0)
            skip_terms = [term.repeat_interleave(samples, dim=0) for term in skip_terms]
            last_skips = [skip.repeat_interleave(samples, dim=0) for skip in last_skips]
        actions = actions.repeat_interleave(samples, dim=0)
        if states is not None and len(states) != 1:
            states = states.repeat_interleave(samples, dim=0)
        if centring is not None:
            centring = centring.repeat_interleave(samples, dim=0)
        path = self._carry_path(states, actions, c, centring)
        prior_state, pred_states = None, [None, None]
        h_prev, outputs = encoded[:, 0].expand(rows, -1, -1, -1), []
        scaled = actions / self.action_scale
        for step in range(1, c + horizon):
            state = None if states is None else states[:, min(step - 1, c - 1)].expand(rows, -1)
            conditioning = self._conditioning(scaled[:, step - 1], state)
            mu_p, logvar_p, prior_state = self.prior(torch.cat([h_prev, conditioning[0]], 1), prior_state)
            z = mu_p + temperature * torch.randn_like(mu_p) * torch.exp(0.5 * logvar_p)
            h, pred_states = self._predict_frame(h_prev, conditioning, z, pred_states)
            if step < c:  # warm up on the known context frames
                h_prev = encoded[:, step].expand(rows, -1, -1, -1)
                continue
            frame = self._pasted(self.decoder(h, skip_terms, self._carried(last_skips, path, step - c)), h,
                                 last_frame, path, step - c)
            outputs.append(frame)
            if step < c + horizon - 1:
                h_prev = self.encoder(frame)[0]
        return torch.stack(outputs, 1).view(b, samples, horizon, *outputs[0].shape[1:])

    def config_dict(self) -> dict:
        return asdict(self.cfg)
