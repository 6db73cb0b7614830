"""The ARMOR policy network: an ACT-style conditional VAE transformer over depth images.

::

    training only                             policy (exported; inputs in physical units)
    ─────────────                             ──────────────────────────────────────────
    behaviour encoder                         depth [B,M,H,W] m, valid [B,M,H,W]
    [CLS] [qpos] [a_1 .. a_k]                     │ normalise; invalid -> learned fill
      │  + fixed sinusoid positions               ▼
      ▼                                       shared mono-channel ResNet-18 (per image)
    transformer encoder (n_vae layers)            │ global avg pool -> Linear -> 1 token/sensor
      │ CLS output                                ▼  + learned per-sensor embedding
      ▼                                       [qpos] [goal] [s_1 .. s_M]      (z: [N, Zdim])
    Linear -> mu, logvar [B, Zdim]                │                               │
      │ z = mu + sigma * eps                      │         layout "act"          │ Linear
      └──────────────────────────────────────► [z] + tokens ─► encoder ─► memory  │
                                               layout "shared"                    │
                                               tokens ─► encoder (once) ─► [z]+memory
                                                                  │
                          k learned queries (+ z in "shared") ─► decoder (all layers)
                                                                  │ LayerNorm, Linear
                                                                  ▼
                                    normalised offsets [N,k,14] -> + qpos -> actions [N,k,14] rad

Deviations from ACT (``tonyzhaozh/act``), each on purpose:

* **Decoder-layer bug fixed.** ACT builds DETR's decoder with ``return_intermediate`` and
  then indexes ``[0]``, i.e. it uses the *first* decoder layer's output; layers 2..7 run
  but get no gradient (tonyzhaozh/act#25; LeRobot keeps one layer to match). Here the
  last layer's output (after the final LayerNorm) is the one used, so every layer learns.
* Images are 8x8 depth, not RGB: the ResNet-18 takes one channel, its stem is stride 1
  without max-pool for 8x8 (configurable for camera images), and one pooled 512-d feature
  per sensor becomes one token (ACT uses every feature-map pixel).
* z is an explicit input, so the runtime can sample N candidates; ACT hard-codes zeros.
* Normalisation lives in the module (buffers set from the training split), so the exported
  graph takes and returns physical units.
* The chunk is predicted as an offset from qpos (``predict_delta``); see the config.

Kept from ACT: post-norm layers with positional embeddings added to queries and keys in
every layer (DETR), learned query embeddings on a zero target, the CVAE encoder's fixed
sinusoidal positions, KL summed over latent dimensions and averaged over the batch.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from armor_runtime.core.errors import InputError

from .collision import SphereModel, clearance_hinge, hold_endpoint, point_distance_cm
from .configuration_act import ACTConfig
from .kinematics import POSITION_SCALE_M, SensorKinematics, straight_line

# ---------------------------------------------------------------------------------------------
# Backbone


class BasicBlock(nn.Module):
    """torchvision's ResNet BasicBlock (same parameter names, so its weights load)."""

    def __init__(self, cin: int, cout: int, stride: int):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(cout)
        self.downsample = None
        if stride != 1 or cin != cout:
            self.downsample = nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), nn.BatchNorm2d(cout))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = F.relu(self.bn1(self.conv1(x)))
        y = self.bn2(self.conv2(y))
        return F.relu(y + (x if self.downsample is None else self.downsample(x)))


class MonoResNet18(nn.Module):
    """ResNet-18 on one-channel images: ``(B, 1, H, W) -> (B, widths[-1])`` (global average pool)."""

    def __init__(self, cfg: ACTConfig):
        super().__init__()
        w = cfg.backbone_widths
        self.conv1 = nn.Conv2d(cfg.image_channels, w[0], 7, cfg.backbone_stem_stride, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(w[0])
        self.maxpool = nn.MaxPool2d(3, 2, 1) if cfg.backbone_maxpool else nn.Identity()
        cin = w[0]
        for i, (cout, stride) in enumerate(zip(w, cfg.backbone_strides), start=1):
            setattr(self, f"layer{i}", nn.Sequential(BasicBlock(cin, cout, stride), BasicBlock(cout, cout, 1)))
            cin = cout
        self.out_dim = w[-1]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.maxpool(F.relu(self.bn1(self.conv1(x))))
        x = self.layer4(self.layer3(self.layer2(self.layer1(x))))
        return x.mean(dim=(2, 3))


class ConvEncoder(nn.Module):
    """A small CNN for CPU budgets: a 3x3 convolution, then stride-2 3x3 convolutions until at
    most 2 x 2 (8x8 ToF) or a few pixels (camera images) remain, flattened (keeps where in the
    image a feature is; a global pool would not). ``(B, C, H, W) -> (B, out_dim)``."""

    def __init__(self, cfg: ACTConfig):
        super().__init__()
        w = cfg.encoder_width
        layers: list[nn.Module] = [nn.Conv2d(cfg.image_channels, w, 3, 1, 1), nn.ReLU()]
        h, wd, cin = *cfg.image_hw, w
        while h * wd > 4:
            cout = min(2 * cin, 2 * w)
            layers += [nn.Conv2d(cin, cout, 3, 2, 1), nn.ReLU()]
            h, wd, cin = (h + 1) // 2, (wd + 1) // 2, cout
        self.net = nn.Sequential(*layers)
        self.out_dim = cin * h * wd

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x).flatten(1)


class MLPEncoder(nn.Module):
    """Two hidden layers on the flattened image: the cheapest encoder, for 8x8 ToF images."""

    def __init__(self, cfg: ACTConfig):
        super().__init__()
        h, w = cfg.image_hw
        hidden = 4 * cfg.encoder_width
        self.net = nn.Sequential(nn.Linear(cfg.image_channels * h * w, hidden), nn.ReLU(),
                                 nn.Linear(hidden, hidden), nn.ReLU())
        self.out_dim = hidden

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x.flatten(1))


def build_encoder(cfg: ACTConfig) -> nn.Module:
    return {"resnet18": MonoResNet18, "conv": ConvEncoder, "mlp": MLPEncoder}[cfg.sensor_encoder](cfg)


def load_pretrained_backbone(backbone: MonoResNet18, state_dict: dict[str, torch.Tensor]) -> None:
    """Load torchvision ResNet-18 weights (an RGB ``state_dict``): the first convolution's
    weights are averaged over the three colour channels; ``fc`` is dropped."""
    sd = {k: v for k, v in state_dict.items() if not k.startswith("fc.")}
    if not isinstance(backbone, MonoResNet18):
        raise InputError("pretrained backbone: only the resnet18 sensor encoder takes torchvision weights")
    if "conv1.weight" not in sd:
        raise InputError("pretrained backbone: the state dict has no 'conv1.weight' (not a ResNet-18?)")
    sd["conv1.weight"] = sd["conv1.weight"].mean(dim=1, keepdim=True)
    mine = backbone.state_dict()
    wrong = [k for k, v in sd.items() if k not in mine or mine[k].shape != v.shape]
    if wrong:
        raise InputError(f"pretrained backbone: {len(wrong)} tensors do not fit (first: {wrong[0]}); "
                         "pretrained weights need backbone_widths (64, 128, 256, 512)")
    missing = [k for k in mine if k not in sd and not k.endswith("num_batches_tracked")]
    if missing:
        raise InputError(f"pretrained backbone: missing {len(missing)} tensors (first: {missing[0]})")
    backbone.load_state_dict(sd, strict=False)


# ---------------------------------------------------------------------------------------------
# Transformer (DETR layers: positions added to queries and keys in every layer)


def _ffn(cfg: ACTConfig) -> nn.Sequential:
    return nn.Sequential(nn.Linear(cfg.dim_model, cfg.dim_feedforward), nn.ReLU(), nn.Dropout(cfg.dropout),
                         nn.Linear(cfg.dim_feedforward, cfg.dim_model))


class EncoderLayer(nn.Module):
    def __init__(self, cfg: ACTConfig):
        super().__init__()
        self.self_attn = nn.MultiheadAttention(cfg.dim_model, cfg.n_heads, dropout=cfg.dropout, batch_first=True)
        self.ffn = _ffn(cfg)
        self.norm1, self.norm2 = nn.LayerNorm(cfg.dim_model), nn.LayerNorm(cfg.dim_model)
        self.drop1, self.drop2 = nn.Dropout(cfg.dropout), nn.Dropout(cfg.dropout)
        self.pre_norm = cfg.pre_norm

    def forward(self, x: torch.Tensor, pos: torch.Tensor) -> torch.Tensor:
        """``x (B, T, D)``, ``pos (B or 1, T, D)``."""
        h = self.norm1(x) if self.pre_norm else x
        qk = h + pos
        x = x + self.drop1(self.self_attn(qk, qk, h, need_weights=False)[0])
        if not self.pre_norm:
            x = self.norm1(x)
        h = self.norm2(x) if self.pre_norm else x
        x = x + self.drop2(self.ffn(h))
        return x if self.pre_norm else self.norm2(x)


class Encoder(nn.Module):
    def __init__(self, cfg: ACTConfig, n_layers: int):
        super().__init__()
        self.layers = nn.ModuleList(EncoderLayer(cfg) for _ in range(n_layers))
        self.norm = nn.LayerNorm(cfg.dim_model) if cfg.pre_norm else nn.Identity()

    def forward(self, x: torch.Tensor, pos: torch.Tensor) -> torch.Tensor:
        for layer in self.layers:
            x = layer(x, pos)
        return self.norm(x)


class DecoderLayer(nn.Module):
    def __init__(self, cfg: ACTConfig):
        super().__init__()
        d = cfg.dim_model
        self.self_attn = nn.MultiheadAttention(d, cfg.n_heads, dropout=cfg.dropout, batch_first=True)
        self.cross_attn = nn.MultiheadAttention(d, cfg.n_heads, dropout=cfg.dropout, batch_first=True)
        self.ffn = _ffn(cfg)
        self.norm1, self.norm2, self.norm3 = nn.LayerNorm(d), nn.LayerNorm(d), nn.LayerNorm(d)
        self.drop1, self.drop2, self.drop3 = (nn.Dropout(cfg.dropout) for _ in range(3))
        self.pre_norm = cfg.pre_norm

    def forward(self, x, memory, query_pos, memory_pos):
        """``x (N, k, D)`` targets, ``memory (N, T, D)``, positions broadcastable to them."""
        h = self.norm1(x) if self.pre_norm else x
        q = h + query_pos
        x = x + self.drop1(self.self_attn(q, q, h, need_weights=False)[0])
        if not self.pre_norm:
            x = self.norm1(x)
        h = self.norm2(x) if self.pre_norm else x
        x = x + self.drop2(self.cross_attn(h + query_pos, memory + memory_pos, memory, need_weights=False)[0])
        if not self.pre_norm:
            x = self.norm2(x)
        h = self.norm3(x) if self.pre_norm else x
        x = x + self.drop3(self.ffn(h))
        return x if self.pre_norm else self.norm3(x)


class Decoder(nn.Module):
    """All layers in sequence; the LAST layer's output is used (ACT used the first: see top)."""

    def __init__(self, cfg: ACTConfig):
        super().__init__()
        self.layers = nn.ModuleList(DecoderLayer(cfg) for _ in range(cfg.n_decoder_layers))
        self.norm = nn.LayerNorm(cfg.dim_model)

    def forward(self, x, memory, query_pos, memory_pos):
        for layer in self.layers:
            x = layer(x, memory, query_pos, memory_pos)
        return self.norm(x)


def sinusoid_table(n: int, d: int) -> torch.Tensor:
    """Fixed 1-D sinusoidal positions ``(n, d)``, as ACT's CVAE encoder uses."""
    pos = torch.arange(n, dtype=torch.float32)[:, None]
    i = torch.arange(d, dtype=torch.float32)[None, :]
    angle = pos / torch.pow(10000.0, 2 * torch.div(i, 2, rounding_mode="floor") / d)
    return torch.where(i.long() % 2 == 0, torch.sin(angle), torch.cos(angle))


def kl_divergence(mu: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """KL(N(mu, sigma) || N(0, I)) summed over latent dims, averaged over the batch (ACT)."""
    return (-0.5 * (1 + logvar - mu.pow(2) - logvar.exp())).sum(-1).mean()


# ---------------------------------------------------------------------------------------------
# The policy


class ACTPolicy(nn.Module):
    """Current joints, goal joints, depth images and z -> the next k joint targets.

    ``forward`` is the exported graph: physical units in and out, observation batch 1 (or
    B) and z batch N (or B); the observation is broadcast over the N candidates.
    """

    def __init__(self, cfg: ACTConfig):
        super().__init__()
        self.cfg = cfg
        d, j, m = cfg.dim_model, cfg.n_joints, cfg.n_sensors
        self.backbone = build_encoder(cfg)
        self.sensor_proj = nn.Linear(self.backbone.out_dim, d)
        # Sensor poses from qpos (exact FK, inside the graph); buffers set by set_kinematics.
        self.kinematics = SensorKinematics(m, cfg.image_hw) if cfg.needs_kinematics else None
        self.pose_proj = (nn.Sequential(nn.Linear(9, d), nn.ReLU(), nn.Linear(d, d))
                          if cfg.sensor_pose else None)
        # Where the straight line meets the seen points, per query step (pathclear.py); buffers set by set_kinematics.
        self.path = None
        if cfg.path_clearance:
            from .pathclear import PathClearance

            self.path = PathClearance(j, cfg.chunk, cfg.path_steps, cfg.path_spheres, cfg.path_body_spheres,
                                      cfg.path_range_m, cfg.path_self_margin_m, cfg.path_bend_steps,
                                      cfg.path_bend_rad)
            self.path_proj = nn.Sequential(nn.Linear(self.path.features, d), nn.ReLU(), nn.Linear(d, d))
        # With path_push_head each step may also move along the push by a learned gain (rad), path_push_init at start.
        self.push_gain = None
        if cfg.path_push_head:
            self.push_gain = nn.Linear(d, j if cfg.path_push_joints else 1)
            nn.init.zeros_(self.push_gain.weight)
            nn.init.constant_(self.push_gain.bias, cfg.path_push_init)
        # What an invalid zone reads as, learned: 0 m is not a distance.
        self.invalid_fill = nn.Parameter(torch.zeros(()))
        self.qpos_proj = nn.Linear(j, d)
        self.goal_proj = nn.Linear(j, d)
        self.z_proj = nn.Linear(cfg.latent_dim, d)
        self.sensor_embed = nn.Parameter(torch.randn(m, d) * 0.02)  # learned per-sensor embeddings
        self.token_embed = nn.Parameter(torch.randn(3, d) * 0.02)  # z, qpos, goal
        self.encoder = Encoder(cfg, cfg.n_encoder_layers)
        self.decoder = Decoder(cfg)
        self.query_embed = nn.Parameter(torch.randn(cfg.chunk, d) * 0.02)
        self.z_query = nn.Linear(cfg.latent_dim, d) if cfg.layout == "shared" else None
        self.action_head = nn.Linear(d, j)
        if cfg.straight_residual:  # starts as the straight line (decode adds it)
            nn.init.zeros_(self.action_head.weight)
            nn.init.zeros_(self.action_head.bias)
        # Behaviour (CVAE) encoder, training only.
        self.vae_cls = nn.Parameter(torch.randn(1, 1, d) * 0.02)
        self.vae_qpos_proj = nn.Linear(j, d)
        self.vae_action_proj = nn.Linear(j, d)
        self.vae_encoder = Encoder(cfg, cfg.n_vae_encoder_layers)
        self.vae_head = nn.Linear(d, 2 * cfg.latent_dim)
        self.register_buffer("vae_pos", sinusoid_table(cfg.chunk + 2, d)[None], persistent=False)
        # Normalisation statistics (set_stats, from the training split; saved in state_dict).
        self.register_buffer("qpos_mean", torch.zeros(j))
        self.register_buffer("qpos_std", torch.ones(j))
        self.register_buffer("action_mean", torch.zeros(j))
        self.register_buffer("action_std", torch.ones(j))
        self.register_buffer("depth_mean", torch.zeros(()))
        self.register_buffer("depth_std", torch.ones(()))

    # --- normalisation -------------------------------------------------------------------

    def set_stats(self, stats: dict) -> None:
        """Copy statistics (see data.compute_stats) into the buffers."""
        for key in ("qpos_mean", "qpos_std", "action_mean", "action_std", "depth_mean", "depth_std"):
            getattr(self, key).copy_(torch.as_tensor(stats[key], dtype=torch.float32))

    def normalise_actions(self, actions: torch.Tensor, qpos: torch.Tensor) -> torch.Tensor:
        """``actions (B, k, J)`` rad -> the normalised training target."""
        if self.cfg.predict_delta:
            actions = actions - qpos[:, None, :]
        return (actions - self.action_mean) / self.action_std

    def denormalise_actions(self, out: torch.Tensor, qpos: torch.Tensor) -> torch.Tensor:
        a = out * self.action_std + self.action_mean
        return a + qpos[:, None, :] if self.cfg.predict_delta else a

    # --- policy --------------------------------------------------------------------------

    def set_kinematics(self, robot, constellation) -> None:
        """Fill the FK constants for the robot + constellation the data were made with."""
        if self.kinematics is not None:
            self.kinematics.set_from(robot, constellation, self.cfg.image_hw)
        if self.path is not None:
            self.path.set_from(robot)

    def sensor_tokens(self, depth: torch.Tensor, valid: torch.Tensor, pose) -> torch.Tensor:
        """``depth, valid (B, M, H, W)`` -> ``(B, M, D)``: one shared encoder for all sensors,
        plus (``sensor_pose``) an embedding of each sensor's FK pose at ``qpos`` (``pose``: its
        rotations and translations, None without kinematics)."""
        b, m, h, w = depth.shape
        ok = valid > 0.5
        x = torch.where(ok, (depth - self.depth_mean) / self.depth_std, self.invalid_fill)[:, :, None]
        if self.cfg.zone_points:
            pts = self.kinematics.points(depth, *pose) / POSITION_SCALE_M  # (B, M, 3, H, W)
            okf = ok.to(depth.dtype)[:, :, None]
            x = torch.cat([x, okf, pts * okf], dim=2)
        feat = self.backbone(x.reshape(b * m, -1, h, w))
        tokens = self.sensor_proj(feat).reshape(b, m, -1)
        if self.pose_proj is not None:
            tokens = tokens + self.pose_proj(self.kinematics.pose_features(*pose))
        return tokens

    def _positions(self) -> torch.Tensor:
        """``(1, 3 + M, D)``: z, qpos, goal, then the per-sensor embeddings."""
        return torch.cat([self.token_embed, self.sensor_embed], dim=0)[None]

    def encode_observation(self, qpos, goal, depth, valid) -> torch.Tensor:
        """The z-independent part: ``(B, 2 + M, D)`` tokens ("act") or encoder memory ("shared");
        with ``path_clearance`` followed by the k per-query path embeddings and, with ``path_push_head``, the
        k push directions, and with ``straight_residual`` the straight line's k steps in the output's
        units (:meth:`decode` splits them off)."""
        q = (qpos - self.qpos_mean) / self.qpos_std
        g = (goal - self.qpos_mean) / self.qpos_std
        pose = self.kinematics(qpos) if self.kinematics is not None else None
        tokens = torch.cat([self.qpos_proj(q)[:, None], self.goal_proj(g)[:, None],
                            self.sensor_tokens(depth, valid, pose)], dim=1)
        if self.cfg.layout == "shared":
            tokens = self.encoder(tokens, self._positions()[:, 1:])
        parts = [tokens]
        if self.path is not None:
            parts += self.path_tokens(qpos, goal, depth, valid, pose)
        if self.cfg.straight_residual:  # the straight line's steps, zero-padded to a token's width
            line = self.normalise_actions(straight_line(qpos, goal, self.cfg.chunk), qpos)
            parts.append(F.pad(line, (0, self.cfg.dim_model - self.cfg.n_joints)))
        return torch.cat(parts, dim=1)

    def path_geometry(self, qpos, goal, depth, valid, pose=None) -> tuple[torch.Tensor, torch.Tensor]:
        """The path clearance's input for an observation, none of it learned: the per-step feature and
        what the push head moves along (policy/pathclear.py). ``pose``: ``self.kinematics(qpos)`` if
        already computed."""
        pose = self.kinematics(qpos) if pose is None else pose
        return self.path(qpos, goal, *self.path.points(depth, valid, *pose, self.kinematics.rays))

    def path_tokens(self, qpos, goal, depth, valid, pose) -> list[torch.Tensor]:
        """The per-query path embeddings and, with the push head, what it moves along (zero-padded)."""
        with torch.no_grad():  # fixed geometry of the inputs: nothing to learn through it
            feat, push = self.path_geometry(qpos, goal, depth, valid, pose)
        parts = [self.path_proj(feat)]
        if self.push_gain is not None:  # what the head moves along, zero-padded to a token's width
            parts.append(F.pad(push, (0, self.cfg.dim_model - self.cfg.n_joints)))
        return parts

    def decode(self, context: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """``context (1 or N, T, D)``, ``z (N, Zdim)`` -> normalised chunk ``(N, k, J)``."""
        n, k = z.shape[0], self.cfg.chunk
        query_pos = self.query_embed[None]
        push = line = None
        if self.cfg.straight_residual:  # the straight line rides last
            context, line = context[:, :-k], context[:, -k:, :self.cfg.n_joints]
        if self.push_gain is not None:  # then the push directions
            context, push = context[:, :-k], context[:, -k:, :self.cfg.n_joints]
        if self.path is not None:  # then the per-query path embeddings
            context, path = context[:, :-k], context[:, -k:]
            query_pos = query_pos + path
        query_pos = query_pos.expand(n, -1, -1)
        context = context.expand(n, -1, -1)
        pos = self._positions()
        seq = torch.cat([self.z_proj(z)[:, None], context], dim=1)
        memory = self.encoder(seq, pos) if self.cfg.layout == "act" else seq
        # "act": DETR's zero target; "shared": z also enters every query directly.
        tgt = torch.zeros_like(query_pos) if self.z_query is None else self.z_query(z)[:, None, :].expand_as(query_pos)
        h = self.decoder(tgt, memory, query_pos, pos)
        out = self.action_head(h)
        if push is not None:  # a learned gain on the push (or on the bent path), in the output's units
            out = out + self.push_gain(h) * push / self.action_std
        if line is not None:
            out = out + line
        return out

    def predict_normalised(self, qpos, goal, depth, valid, z) -> torch.Tensor:
        return self.decode(self.encode_observation(qpos, goal, depth, valid), z)

    def forward(self, qpos, goal, depth, valid, z) -> torch.Tensor:
        """``qpos, goal (B, J)`` rad, ``depth, valid (B, M, H, W)`` (m; 1/0), ``z (N, Zdim)``
        with B = 1 or B = N -> ``actions (N, k, J)`` absolute joint targets (rad)."""
        out = self.predict_normalised(qpos, goal, depth, valid, z)
        return self.denormalise_actions(out, qpos)

    # --- behaviour encoder (training) ----------------------------------------------------

    def encode_behaviour(self, qpos: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``qpos (B, J)``, ``actions (B, k, J)`` rad -> ``mu, logvar (B, Zdim)``."""
        q = (qpos - self.qpos_mean) / self.qpos_std
        a = self.normalise_actions(actions, qpos)
        b = qpos.shape[0]
        seq = torch.cat([self.vae_cls.expand(b, -1, -1), self.vae_qpos_proj(q)[:, None],
                         self.vae_action_proj(a)], dim=1)
        out = self.vae_encoder(seq, self.vae_pos)[:, 0]
        mu, logvar = self.vae_head(out).chunk(2, dim=-1)
        return mu, logvar


def kl_per_dim(mu: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """KL of each latent dimension, averaged over the batch: ``(Zdim,)``."""
    return (-0.5 * (1 + logvar - mu.pow(2) - logvar.exp())).mean(0)


def kl_weight_at(cfg: ACTConfig, step: int) -> float:
    """The KL weight at an optimiser step: linear warm-up over ``kl_warmup_steps``, then flat."""
    if cfg.kl_warmup_steps <= 0:
        return cfg.kl_weight
    return cfg.kl_weight * min(1.0, step / cfg.kl_warmup_steps)


class ACTObjective(nn.Module):
    """The training loss, as a module so DistributedDataParallel can wrap it:
    ``L1(pred, target) + beta * KL_fb``, z drawn from the behaviour encoder's posterior; with
    ``point_weight`` the imitation term is ``l1_weight * L1 + point_weight * points`` (task-space point
    matching, :func:`~.collision.point_distance_cm`), for the posterior chunk and for the z = 0 tie alike.

    With ``latent_dropout`` a share of the samples decode from a prior sample instead (their
    KL still counts). ``KL_fb`` is the KL with free bits: each latent dimension's batch-mean KL counts as at
    least ``kl_free_bits`` nats (no gradient below it), so the optimiser gains nothing by
    squeezing a dimension's information under that floor. ``kl`` in the result is the plain
    KL (what the latent carries), ``beta`` the weight passed in (annealing; default the
    config's ``kl_weight``)."""

    def __init__(self, policy: ACTPolicy, robot=None):
        super().__init__()
        self.policy = policy
        # the v2 clearance and point terms need the robot's sphere model (validation passes the robot for
        # the point term only: it has no obstacles for the clearance term)
        self.spheres = None
        if (policy.cfg.collision_weight > 0 or policy.cfg.point_weight > 0) and robot is not None:
            self.spheres = SphereModel(robot)

    def forward(self, qpos, goal, depth, valid, actions, beta: float | None = None, obstacles=None,
                collision_scale: float = 1.0) -> dict[str, torch.Tensor]:
        """The loss terms. ``obstacles``: the rows' ``obs_*`` tensors (policy/collision.py), needed by
        the v2 clearance term; ``collision_scale`` its warm-up factor (0-1)."""
        p = self.policy
        mu, logvar = p.encode_behaviour(qpos, actions)
        z = mu + torch.exp(0.5 * logvar) * torch.randn_like(mu)
        if p.cfg.latent_dropout > 0 and p.training:
            drop = torch.rand(z.shape[0], 1, device=z.device) < p.cfg.latent_dropout
            z = torch.where(drop, torch.randn_like(z), z)  # a prior sample: nothing about this chunk
        context = p.encode_observation(qpos, goal, depth, valid)  # once for both decodes below
        pred = p.decode(context, z)
        target = p.normalise_actions(actions, qpos)
        points = self.spheres is not None and p.cfg.point_weight > 0
        expert = self.spheres(actions.float()).detach() if points else None

        def imitation(chunk: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
            """(joint L1, the weighted imitation term, the point distance or None) of a normalised chunk."""
            l1 = (chunk.float() - target).abs().mean()
            if not points:
                return l1, p.cfg.l1_weight * l1, None
            cm = point_distance_cm(self.spheres, p.denormalise_actions(chunk, qpos).float(), expert)
            return l1, p.cfg.l1_weight * l1 + p.cfg.point_weight * cm, cm

        l1, term, cm = imitation(pred)
        per_dim = kl_per_dim(mu.float(), logvar.float())
        kl = per_dim.sum()
        fb = p.cfg.kl_free_bits
        kl_term = per_dim.clamp_min(fb).sum() if fb > 0 else kl
        beta = p.cfg.kl_weight if beta is None else beta
        out = {"loss": term + beta * kl_term, "l1": l1, "kl": kl}
        if cm is not None:
            out["points"] = cm
        if self.spheres is not None and obstacles is not None:
            # the chunk the runtime sends first (z = 0), tied to imitation by its own L1 ...
            pred0 = p.decode(context, torch.zeros_like(z))
            l1_zero, tie, cm0 = imitation(pred0)
            # ... and its path with the endpoint held at the expert's: the clearance term can bend the
            # path but gains nothing by stopping short (a term on the raw chunk made the policy stand still)
            shaped = hold_endpoint(p.denormalise_actions(pred0, qpos).float(), actions[:, -1].float())
            hinge = clearance_hinge(self.spheres, shaped, obstacles, p.cfg.collision_margin_m)
            # ... and its last step to the expert's own (the shared weights carry the push on the
            # waypoints to the endpoint as well, so the hold above alone does not keep it)
            l1_end = (pred0[:, -1].float() - target[:, -1]).abs().mean()
            out["loss"] = (out["loss"] + p.cfg.zero_latent_weight * tie + p.cfg.endpoint_weight * l1_end
                           + collision_scale * p.cfg.collision_weight * hinge)
            out.update(l1_zero=l1_zero, collision=hinge, l1_end=l1_end)
            if cm0 is not None:
                out["points_zero"] = cm0
        return out


def count_parameters(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def inference_parameters(policy: ACTPolicy) -> int:
    """Parameters the exported graph uses (the behaviour encoder is dropped)."""
    vae = sum(count_parameters(m) for m in (policy.vae_qpos_proj, policy.vae_action_proj,
                                             policy.vae_encoder, policy.vae_head))
    return count_parameters(policy) - vae - policy.vae_cls.numel()
