"""Configuration of the ARMOR policy: an ACT-style conditional VAE transformer.

One frozen dataclass, every field documented, invariants checked on construction so a bad
config fails before a model is built. Two named presets: ``full`` (the paper's size, about
84 M parameters, which ACT's own defaults reproduce) and ``small`` (trains and runs on a
2-core CPU; the model that ships with the runtime). ``tiny`` exists for tests.

Where a value comes from ACT (Zhao et al. 2023, ``tonyzhaozh/act``) it says so; where we
deviate from ACT it says why.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass

from armor_runtime.core.errors import InputError
from armor_runtime.robot.model import N_ARM_JOINTS

LAYOUTS = ("act", "shared")
#: Per-sensor image encoders: the paper's mono ResNet-18, a small strided CNN, or an MLP on the
#: flattened image (docs/policy.md "Encoder" has the samples/s of each on a 2-core CPU).
ENCODERS = ("resnet18", "conv", "mlp")


@dataclass(frozen=True)
class ACTConfig:
    """Shape and training hyper-parameters of one policy.

    Sensors: ``n_sensors`` depth images of ``image_hw`` each (40 x (8, 8) for the ToF
    constellation; 4 x (45, 80) for the exocentric D435 rig, same class).
    """

    name: str = "custom"
    #: Sensor images per observation (40 VL53L5CX, or 4 exocentric cameras).
    n_sensors: int = 40
    #: Image height and width in pixels (8 x 8 zones for the VL53L5CX).
    image_hw: tuple[int, int] = (8, 8)
    #: Joints per action: the robot's arm-joint count (ARM_JOINTS order; 14 for the GR1T2).
    n_joints: int = N_ARM_JOINTS
    #: Actions per chunk k (15 = one second at the 15 Hz control rate, interfaces.md).
    chunk: int = 15
    #: Size of the latent z (32 in ACT, hard-coded in DETRVAE).
    latent_dim: int = 32
    #: Transformer width (512 in ACT's README command).
    dim_model: int = 512
    n_heads: int = 8
    #: Feed-forward width (3200 in ACT).
    dim_feedforward: int = 3200
    n_encoder_layers: int = 4
    #: ACT configures 7 but, through a bug, uses only the first layer's output. We use all of
    #: them (see modeling_act.py); 7 keeps the paper's parameter count.
    n_decoder_layers: int = 7
    #: Layers of the behaviour (CVAE) encoder, training only (4 in ACT).
    n_vae_encoder_layers: int = 4
    dropout: float = 0.1
    #: Post-norm layers as in ACT/DETR (``pre_norm = False``).
    pre_norm: bool = False
    #: ResNet-18 stage widths; (64, 128, 256, 512) is the torchvision ResNet-18.
    backbone_widths: tuple[int, int, int, int] = (64, 128, 256, 512)
    #: Stride of the 7x7 stem. 1 for 8x8 ToF images (a stride-2 stem and max-pool would leave
    #: 2x2 before the first stage); 2 for camera-sized images.
    backbone_stem_stride: int = 1
    #: Max-pool after the stem, as torchvision has it; off for 8x8 images.
    backbone_maxpool: bool = False
    #: Strides of the four stages (torchvision: 1, 2, 2, 2).
    backbone_strides: tuple[int, int, int, int] = (1, 2, 2, 2)
    #: ``act``: z is an encoder token, so the observation is re-encoded for every candidate
    #: (ACT-faithful). ``shared``: the observation encoder runs once and z enters the decoder
    #: only, so N candidates cost N decoder passes.
    layout: str = "act"
    #: Per-sensor encoder (ENCODERS). ``resnet18`` is the paper's; see backbone_* above.
    sensor_encoder: str = "resnet18"
    #: Width of the ``conv`` / ``mlp`` encoders' hidden layers.
    encoder_width: int = 64
    #: Add each sensor's pose (forward kinematics of its link at qpos, computed inside the
    #: network: kinematics.py) to its token. Off is the paper's variant (learned per-sensor
    #: embedding only).
    sensor_pose: bool = False
    #: Give the encoder each pixel's base-frame point (x, y, z from depth, ray and pose) and the
    #: valid mask as extra input channels, besides the normalised depth.
    zone_points: bool = False
    #: Predict the chunk as an offset from the current joints (normalised by statistics of
    #: the offsets). ACT predicts absolute actions; offsets are the same contract (the graph
    #: adds qpos back) and are far easier to learn from small data.
    predict_delta: bool = True
    #: Predict the chunk as a residual over the straight joint-space line to the goal (the action
    #: head starts at zero, so an untrained policy is the straight line, or with the push head at
    #: path_push_init 1.0 the bent line): the network spends its steps on the detour, not the reach.
    straight_residual: bool = False
    #: Weight of the KL term (10 in ACT).
    kl_weight: float = 10.0
    #: Free bits (Kingma et al. 2016): nats per latent dimension that cost nothing, so the
    #: posterior may carry that much information before the KL term pushes back (0: off).
    kl_free_bits: float = 0.0
    #: Linear KL annealing: the KL weight ramps from 0 to kl_weight over this many optimiser
    #: steps (0: the full weight from the start, as ACT).
    kl_warmup_steps: int = 0
    #: Latent dropout: the share of training samples whose posterior z is replaced by a prior
    #: sample. The posterior sees the expert chunk, so a decoder can read the detour from z
    #: instead of from the sensors, and at run time z carries nothing; on the dropped samples it
    #: must predict from the observation alone (0: off, as ACT).
    latent_dropout: float = 0.0
    #: AdamW learning rate and weight decay (ACT: 1e-5 and 1e-4; 1e-5 needs thousands of
    #: epochs, so our presets use a larger rate with the small data we can generate here).
    lr: float = 1e-4
    weight_decay: float = 1e-4
    #: Gradient-norm clip (LeRobot's default 10; ACT has none). 0 turns it off.
    grad_clip: float = 10.0
    #: Training batch size (ACT: 8).
    batch_size: int = 32
    #: Weight of the joint-space L1 imitation term (1: ACT's objective). With ``point_weight`` it may be
    #: 0: task-space point matching in place of joint L1.
    l1_weight: float = 1.0
    #: Weight of task-space point matching (issue #28; Motion Policy Networks' imitation loss): the
    #: mean distance (cm) between the runtime sphere model's moving sphere centres along the predicted
    #: chunk and along the expert's (policy/collision.py). Joint L1 weighs a wrist roll that no scene
    #: reveals like a shoulder swing; this weighs each joint by how far it moves the arm. 0: off.
    point_weight: float = 0.0
    #: ARMOR-Policy v2 (issue #28, docs/policy.md "Objective v2"): weight of the clearance term, the
    #: kit's clearance rule against the row's true obstacles (policy/collision.py) on the chunk the
    #: runtime sends first (z = 0), its endpoint held at the expert's so the term can only bend the
    #: path (0: off, the v1 objective, L1 + KL).
    collision_weight: float = 0.0
    #: The clearance term's margin (m): the generator's, the runtime's 2 cm plus the 2 cm noise
    #: allowance (armor_train.sim.experts.CLEARANCE_MIN_M), which every expert keeps.
    collision_margin_m: float = 0.04
    #: The collision weight ramps from 0 over this many steps (the network first learns to imitate).
    collision_warmup_steps: int = 0
    #: Weight of the z = 0 chunk's own L1 against the expert (ties the collision-shaped chunk to
    #: imitation; only with collision_weight > 0).
    zero_latent_weight: float = 1.0
    #: Weight of the z = 0 chunk's last step's L1 against the expert's (only with collision_weight >
    #: 0): the endpoint tie the shared weights need, since the clearance term's push on the waypoints
    #: also moved the endpoint (with collision_weight 1.0 the policy stood still; docs/policy.md).
    endpoint_weight: float = 0.0
    #: Path clearance (policy/pathclear.py, docs/policy.md): the decoder's query for each step also gets
    #: where the straight line to the goal runs into the seen points (the joints' push away from them
    #: and the nearest distance), computed in the graph from the robot's spheres (no parameters).
    path_clearance: bool = False
    #: Poses of the straight line it is computed at (each query reads the nearest at or after its time).
    path_steps: int = 5
    #: Bounding spheres of the moving links for the push (a fixed count, so a model is rebuilt from
    #: its config), and of the whole body for the self filter (bounding spheres of the links' own).
    path_spheres: int = 64
    path_body_spheres: int = 160
    #: Points farther than this from the arm do not push (m); points this close to the body at qpos
    #: are the robot itself (m, the runtime's self-filter margin).
    path_range_m: float = 0.2
    path_self_margin_m: float = 0.03
    #: Each step may also move along the push direction by a distance the decoder sets (a head of
    #: one output per step): the detour's direction from geometry, its size learned.
    path_push_head: bool = False
    #: The push head's starting gain (rad): 0 starts from the decoder's chunk alone; the pushed-line
    #: baseline's best fixed gain (docs/policy.md) starts from that baseline.
    path_push_init: float = 0.0
    #: One gain per joint instead of one per step: the head may reshape the push (or the bent path's
    #: displacement) in joint space, towards the expert's own detour, not only scale it.
    path_push_joints: bool = False
    #: Bend the straight line off the seen points first: this many fixed steps of ``path_bend_rad``
    #: along each pose's own push, the goal pose held (an unrolled descent on the push's potential, no
    #: parameters). The input is then read at the bent path and also gets its displacement, and the push
    #: head scales the displacement (path_push_init 1.0 starts at the bent path, the gates' bent-line
    #: baseline). 0: the straight line, as before.
    path_bend_steps: int = 0
    path_bend_rad: float = 0.1

    def __post_init__(self) -> None:
        def bad(key: str, why: str) -> InputError:
            return InputError(f"policy config {self.name!r}: {key} {why}")

        for key in ("n_sensors", "n_joints", "chunk", "latent_dim", "dim_model", "n_heads",
                    "dim_feedforward", "n_encoder_layers", "n_decoder_layers", "n_vae_encoder_layers",
                    "batch_size", "backbone_stem_stride", "path_steps", "path_spheres", "path_body_spheres"):
            v = getattr(self, key)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise bad(key, f"must be a positive integer, got {v!r}")
        if len(self.image_hw) != 2 or any(not isinstance(v, int) or v < 1 for v in self.image_hw):
            raise bad("image_hw", f"must be two positive integers, got {self.image_hw!r}")
        if self.dim_model % self.n_heads:
            raise bad("dim_model", f"({self.dim_model}) must be divisible by n_heads ({self.n_heads})")
        if len(self.backbone_widths) != 4 or any(not isinstance(w, int) or w < 1 for w in self.backbone_widths):
            raise bad("backbone_widths", f"must be four positive integers, got {self.backbone_widths!r}")
        if len(self.backbone_strides) != 4 or any(s not in (1, 2) for s in self.backbone_strides):
            raise bad("backbone_strides", f"must be four of 1 or 2, got {self.backbone_strides!r}")
        if self.layout not in LAYOUTS:
            raise bad("layout", f"must be one of {', '.join(LAYOUTS)}, got {self.layout!r}")
        if not 0.0 <= self.dropout < 1.0:
            raise bad("dropout", f"must be in [0, 1), got {self.dropout!r}")
        if self.kl_weight < 0:
            raise bad("kl_weight", f"must be >= 0, got {self.kl_weight!r}")
        if not 0.0 <= self.latent_dropout < 1.0:
            raise bad("latent_dropout", f"must be in [0, 1), got {self.latent_dropout!r}")
        if self.kl_free_bits < 0:
            raise bad("kl_free_bits", f"must be >= 0, got {self.kl_free_bits!r}")
        for key in ("collision_weight", "collision_margin_m", "zero_latent_weight", "endpoint_weight",
                    "path_self_margin_m", "l1_weight", "point_weight"):
            v = getattr(self, key)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or v < 0:
                raise bad(key, f"must be a number >= 0, got {v!r}")
        if self.l1_weight == 0 and self.point_weight == 0:
            raise bad("l1_weight", "and point_weight are both 0: nothing ties the policy to the expert")
        if self.path_push_head and not self.path_clearance:
            raise bad("path_push_head", "needs the push it moves along: set path_clearance too")
        if self.path_push_joints and not self.path_push_head:
            raise bad("path_push_joints", "sets the push head's gains: set path_push_head too")
        if self.endpoint_weight > 0 and self.collision_weight == 0:
            raise bad("endpoint_weight", "acts only with the clearance term: set collision_weight > 0 too")
        cw = self.collision_warmup_steps
        if not isinstance(cw, int) or isinstance(cw, bool) or cw < 0:
            raise bad("collision_warmup_steps", f"must be a non-negative integer, got {cw!r}")
        warm = self.kl_warmup_steps
        if not isinstance(warm, int) or isinstance(warm, bool) or warm < 0:
            raise bad("kl_warmup_steps", f"must be a non-negative integer, got {self.kl_warmup_steps!r}")
        if self.sensor_encoder not in ENCODERS:
            raise bad("sensor_encoder", f"must be one of {', '.join(ENCODERS)}, got {self.sensor_encoder!r}")
        if not isinstance(self.encoder_width, int) or isinstance(self.encoder_width, bool) or self.encoder_width < 1:
            raise bad("encoder_width", f"must be a positive integer, got {self.encoder_width!r}")
        if not isinstance(self.path_push_init, (int, float)) or isinstance(self.path_push_init, bool):
            raise bad("path_push_init", f"must be a number, got {self.path_push_init!r}")
        bs = self.path_bend_steps
        if not isinstance(bs, int) or isinstance(bs, bool) or bs < 0:
            raise bad("path_bend_steps", f"must be a non-negative integer, got {bs!r}")
        if bs and not self.path_clearance:
            raise bad("path_bend_steps", "bends the path clearance's line: set path_clearance too")
        if not isinstance(self.path_bend_rad, (int, float)) or isinstance(self.path_bend_rad, bool) \
                or not self.path_bend_rad > 0:
            raise bad("path_bend_rad", f"must be a number > 0, got {self.path_bend_rad!r}")
        if not isinstance(self.path_range_m, (int, float)) or not self.path_range_m > 0:
            raise bad("path_range_m", f"must be a number > 0, got {self.path_range_m!r}")
        for key in ("sensor_pose", "zone_points", "predict_delta", "pre_norm", "backbone_maxpool", "path_clearance",
                    "path_push_head", "straight_residual", "path_push_joints"):
            if not isinstance(getattr(self, key), bool):
                raise bad(key, f"must be true or false, got {getattr(self, key)!r}")
        if not self.lr > 0 or self.weight_decay < 0 or self.grad_clip < 0:
            raise bad("lr/weight_decay/grad_clip", "must be lr > 0, weight_decay >= 0, grad_clip >= 0")
        h, w = self.image_hw
        stride = self.backbone_stem_stride * (2 if self.backbone_maxpool else 1)
        for s in self.backbone_strides:
            stride *= s
        if h * w < 1 or max(h, w) < stride // 2:
            raise bad("image_hw", f"{self.image_hw} is too small for a backbone of total stride {stride}")

    @property
    def needs_kinematics(self) -> bool:
        """Whether the network computes sensor poses from qpos (kinematics.py)."""
        return self.sensor_pose or self.zone_points or self.path_clearance

    @property
    def image_channels(self) -> int:
        """Encoder input channels: normalised depth, plus valid and x, y, z with zone_points."""
        return 5 if self.zone_points else 1

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_dict(cls, d: dict, where: str = "config") -> ACTConfig:
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise InputError(f"{where}: unknown policy config key(s) {', '.join(unknown)}")
        d = dict(d)
        for key in ("image_hw", "backbone_widths", "backbone_strides"):
            if key in d:
                d[key] = tuple(d[key])
        return cls(**d)

    def replace(self, **changes) -> ACTConfig:
        return dataclasses.replace(self, **changes)


#: The paper's size: ACT's layout and defaults (dim 512, FFN 3200, 4 encoder, 7 decoder,
#: 4 CVAE layers, ResNet-18) with 40 ToF images: 83.9 M parameters (paper: about 84 M).
FULL = ACTConfig(name="full", batch_size=8, lr=1e-5)

#: The CPU model that ships: a narrow transformer (dim 128) over per-sensor MLP tokens that
#: know their sensor's pose and see their zones as base-frame points (docs/policy.md, "Encoder");
#: KL weight 1 with 0.1 free nats per latent dimension against posterior collapse ("The latent").
SMALL = ACTConfig(
    name="small", dim_model=128, n_heads=4, dim_feedforward=512, n_encoder_layers=2,
    n_decoder_layers=2, n_vae_encoder_layers=2, backbone_widths=(16, 32, 64, 128),
    sensor_encoder="mlp", encoder_width=64, sensor_pose=True, zone_points=True, layout="shared",
    batch_size=32, lr=3e-4, kl_weight=1.0, kl_free_bits=0.1,
)

#: For tests: trains in seconds.
TINY = ACTConfig(
    name="tiny", dim_model=32, n_heads=4, dim_feedforward=64, n_encoder_layers=1,
    n_decoder_layers=1, n_vae_encoder_layers=1, backbone_widths=(4, 8, 8, 16),
    dropout=0.0, batch_size=16, lr=1e-3, kl_weight=1.0,
)

PRESETS: dict[str, ACTConfig] = {"full": FULL, "small": SMALL, "tiny": TINY}


def preset(name: str, **overrides) -> ACTConfig:
    """A named preset with fields replaced; raises InputError for an unknown name or key."""
    if name not in PRESETS:
        raise InputError(f"unknown policy config {name!r} (choose from {', '.join(PRESETS)})")
    return ACTConfig.from_dict({**PRESETS[name].to_dict(), **overrides}, where=f"config {name}")


def exo_variant(cfg: ACTConfig, n_cameras: int, image_hw: tuple[int, int]) -> ACTConfig:
    """The identical policy fed by an exocentric rig: camera-sized images get the ResNet-18 with
    torchvision's stride-2 stem and max-pool instead of the MLP (whose first layer would grow
    with the pixel count: 5 x 45 x 80 inputs; the stride-2 stem made it 2.6x faster than the
    stride-1 CNN in bench_policy_encoders); everything else is unchanged."""
    big = min(image_hw) >= 32
    encoder = "resnet18" if big and cfg.sensor_encoder == "mlp" else cfg.sensor_encoder
    return cfg.replace(n_sensors=n_cameras, image_hw=tuple(image_hw), sensor_encoder=encoder,
                       backbone_stem_stride=2 if big else 1, backbone_maxpool=big)
