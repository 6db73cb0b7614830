"""The path clearance input (policy/pathclear.py): the sphere cover holds the robot, the push is the
true gradient of its potential, the robot's own body and a blinded view push nothing, and the bent
path descends that potential with the goal held."""

import numpy as np
import pytest
import torch

from armor_runtime.core.errors import InputError
from armor_runtime.robot.model import ARM_JOINTS, RobotModel
from armor_runtime.sensors.constellation import load_constellation
from armor_train.policy.configuration_act import preset
from armor_train.policy.modeling_act import ACTPolicy
from armor_train.policy.pathclear import PathClearance, _distances, sphere_cover

RANGE = 0.2


@pytest.fixture(scope="module")
def robot():
    return RobotModel.load()


@pytest.fixture(scope="module")
def clearance(robot):
    pc = PathClearance(14, 15, 5, 64, 160, RANGE, 0.03).double()
    pc.set_from(robot)
    return pc


def _pose() -> torch.Tensor:
    q = torch.zeros(1, 14, dtype=torch.float64)
    q[0, 3], q[0, 10] = -0.6, -0.6  # elbows bent: the hands in front of the body
    return q


@pytest.mark.parametrize("n, moving", [(48, True), (64, True), (160, False)])
def test_the_cover_holds_every_sphere_of_its_links(robot, n, moving):
    cover = sphere_cover(robot, n, moving)
    assert len(cover) == n
    sp = robot.spheres
    keep = robot.moving_links()[sp.link] if moving else np.ones(len(sp.radius), bool)
    for i in np.flatnonzero(keep):
        link = robot.link_names[sp.link[i]]
        inside = [np.linalg.norm(sp.center[i] - c) + sp.radius[i] <= r + 1e-9 for lk, c, r in cover if lk == link]
        assert any(inside), f"sphere {i} on {link} is outside the cover"
    if moving:  # no cover sphere on a link no arm joint moves
        assert {lk for lk, _, _ in cover} <= {robot.link_names[li] for li in np.flatnonzero(robot.moving_links())}


def _potential(pc: PathClearance, q: torch.Tensor, points: torch.Tensor, ok: torch.Tensor) -> torch.Tensor:
    """sum over spheres and points of relu(range - gap)^3 / 3: the push is minus its gradient."""
    gap = _distances(pc.path.centres(q), points) - pc.path.radius[:, None]
    gap = torch.where((pc.path.live[:, None] > 0) & ok[:, None], gap, torch.full_like(gap, 1e3))
    return (torch.relu(RANGE - gap) ** 3 / 3).sum()


def test_the_push_is_minus_the_gradient_of_the_potential(clearance):
    q = _pose()
    goal = q.clone()
    goal[0, 0] += 0.3
    gen = torch.Generator().manual_seed(0)
    points = (clearance.path.centres(goal) + 0.1 * torch.randn(1, 64, 3, generator=gen, dtype=torch.float64))
    points = points.reshape(1, -1, 3)
    ok = torch.ones(1, points.shape[1], dtype=torch.bool)
    feat, _ = clearance(q, goal, points, ok)  # the last query reads the line's last pose, the goal
    push = feat[0, -1, :14] * torch.expm1(feat[0, -1, 14]) * 1e-3
    # the self filter runs at qpos: the same points count in the reference
    body = _distances(clearance.body.centres(q), points) - clearance.body.radius[:, None]
    body = torch.where(clearance.body.live[:, None] > 0, body, torch.full_like(body, 1e3))
    ok = ok & (body.amin(1) > 0.03)
    eps, ref = 1e-6, torch.zeros(14, dtype=torch.float64)
    for j in range(14):
        up, down = goal.clone(), goal.clone()
        up[0, j] += eps
        down[0, j] -= eps
        ref[j] = -(_potential(clearance, up, points, ok) - _potential(clearance, down, points, ok)) / (2 * eps)
    assert ref.norm() > 1e-2  # the points are near the arm: there is a push to check
    assert torch.allclose(push, ref, rtol=1e-5, atol=1e-8)


def test_the_robot_itself_and_a_blinded_view_push_nothing(clearance):
    q = _pose()
    goal = q.clone()
    goal[0, 1] += 0.4
    empty, _ = clearance(q, goal, torch.zeros(1, 4, 3, dtype=torch.float64), torch.zeros(1, 4, dtype=torch.bool))
    assert torch.all(empty[..., :15] == 0) and torch.all(empty[..., 15] == 1)  # nothing within range
    own = clearance.body.centres(q).reshape(1, -1, 3)  # points inside the body at qpos
    seen, _ = clearance(q, goal, own, torch.ones(1, own.shape[1], dtype=torch.bool))
    assert torch.equal(seen, empty)
    # the same points, seen from another pose, are obstacles in the way
    other, _ = clearance(q + 0.5, goal, own, torch.ones(1, own.shape[1], dtype=torch.bool))
    assert other[..., 14].max() > 0


def test_points_near_the_path_change_the_chunk(robot):
    """A model with path clearance reads an obstacle on its way even with its sensor tokens the same:
    the per-query input moves the chunk; blinded, it is the empty view's."""
    torch.manual_seed(0)
    p = ACTPolicy(preset("tiny", n_sensors=40, sensor_encoder="mlp", sensor_pose=True, zone_points=True,
                         layout="shared", path_clearance=True)).eval()
    p.set_kinematics(robot, load_constellation(robot=robot))
    q = _pose().float()
    goal = q + 0.3
    z = torch.zeros(1, p.cfg.latent_dim)
    depth = torch.full((1, 40, 8, 8), 0.3)
    with torch.no_grad():
        seen = p(q, goal, depth, torch.ones_like(depth), z)
        blind = p(q, goal, torch.zeros_like(depth), torch.zeros_like(depth), z)
        ctx = p.encode_observation(q, goal, depth, torch.ones_like(depth))
    assert ctx.shape[1] == 2 + 40 + p.cfg.chunk  # tokens, then one path embedding per query
    assert (seen - blind).abs().max() > 1e-4


def _near_view(latent_dim: int):
    """qpos, a goal 0.3 rad away, every zone at 0.3 m, and the policy's arguments for them (z = 0)."""
    q = _pose().float()
    goal = q + 0.3
    depth = torch.full((1, 40, 8, 8), 0.3)
    return q, goal, depth, (q, goal, depth, torch.ones_like(depth), torch.zeros(1, latent_dim))


def test_the_push_head_moves_each_step_along_its_push(robot):
    """With path_push_head the chunk is the decoder's plus a learned distance along the push: zero at
    start (the same chunk as without the head), and a gain moves each step along its own direction."""
    torch.manual_seed(0)
    cfg = dict(n_sensors=40, sensor_encoder="mlp", sensor_pose=True, zone_points=True, layout="shared",
               path_clearance=True)
    plain = ACTPolicy(preset("tiny", **cfg)).eval()
    head = ACTPolicy(preset("tiny", **cfg, path_push_head=True)).eval()
    head.load_state_dict(plain.state_dict(), strict=False)
    c = load_constellation(robot=robot)
    for p in (plain, head):
        p.set_kinematics(robot, c)
    q, goal, depth, args = _near_view(plain.cfg.latent_dim)
    with torch.no_grad():
        assert torch.allclose(plain(*args), head(*args))
        head.push_gain.bias.fill_(0.05)  # 5 cm-ish along every step's push
        moved = head(*args) - plain(*args)
        ctx = head.encode_observation(*args[:4])
    push = ctx[0, -head.cfg.chunk:, :14]
    assert push.norm(dim=-1).max() > 0.5  # points in the way: unit directions
    assert torch.allclose(moved[0], 0.05 * push, atol=1e-5)


def test_the_bent_path_descends_the_potential_and_keeps_the_goal(robot):
    """``bend_steps`` fixed steps along the push lower the push's potential at every pose that had one,
    leave the goal pose where it was, reach the chunk through the displacement (exact when the chunk
    has one step per pose), and with nothing seen leave the straight line as it is."""
    pc = PathClearance(14, 5, 5, 64, 160, RANGE, 0.03, bend_steps=6, bend_rad=0.05).double()
    pc.set_from(robot)
    q = _pose()
    goal = q.clone()
    goal[0, 0] += 0.4
    gen = torch.Generator().manual_seed(1)
    points = pc.path.centres(pc.line(q, goal)[:, 2]) + 0.08 * torch.randn(1, 64, 3, generator=gen, dtype=torch.float64)
    ok = pc.visible(q, points, torch.ones(1, 64, dtype=torch.bool))
    straight, bent = pc.line(q, goal), pc.bend(q, goal, points, ok)
    assert torch.equal(bent[:, -1], goal)
    before = torch.stack([_potential(pc, straight[:, t], points, ok) for t in range(5)])
    after = torch.stack([_potential(pc, bent[:, t], points, ok) for t in range(5)])
    had = before[:-1] > 0  # the goal pose (last) is held
    assert before[2] > 0 and torch.all(after[:-1][had] < before[:-1][had])
    feat, push = pc(q, goal, points, torch.ones(1, 64, dtype=torch.bool))
    assert feat.shape == (1, 5, 14 + 2 + 14)
    assert torch.allclose(push, bent - straight) and torch.allclose(feat[..., 16:], push / (6 * 0.05))
    unseen = torch.zeros_like(ok)  # every zone invalid
    _, none = pc(q, goal, points, unseen)
    assert torch.all(none == 0) and torch.equal(pc.bend(q, goal, points, unseen), straight)


def test_the_bent_path_reaches_a_longer_chunk_linearly(robot):
    """With fewer poses than chunk steps, step i gets the displacement interpolated at its time (0 at
    qpos, the goal's 0 at the end)."""
    pc = PathClearance(14, 15, 5, 64, 160, RANGE, 0.03, bend_steps=3).double()
    pc.set_from(robot)
    q = _pose()
    goal = q + 0.3
    points = pc.path.centres(pc.line(q, goal)[:, 1]) + 0.05
    _, push = pc(q, goal, points, torch.ones(1, points.shape[1], dtype=torch.bool))
    d = pc.bend(q, goal, points, pc.visible(q, points, torch.ones(1, points.shape[1], dtype=torch.bool)))
    d = torch.cat([torch.zeros(1, 1, 14, dtype=d.dtype), d - pc.line(q, goal)], 1)  # at t = 0, 1/5, ..., 1
    assert push.abs().max() > 0
    for i in range(15):
        t = (i + 1) / 15 * 5
        lo = int(np.floor(t - 1e-9))
        ref = d[0, lo] + (t - lo) * (d[0, min(lo + 1, 5)] - d[0, lo])
        assert torch.allclose(push[0, i], ref, atol=1e-12), i
    assert torch.all(push[0, -1] == 0)


def test_the_push_head_on_a_bent_path_starts_at_the_bent_line(robot):
    """path_push_init 1.0 with bend steps: the chunk is the decoder's plus the bent path's displacement."""
    torch.manual_seed(0)
    cfg = dict(n_sensors=40, sensor_encoder="mlp", sensor_pose=True, zone_points=True, layout="shared",
               path_clearance=True, path_bend_steps=4)
    head = ACTPolicy(preset("tiny", **cfg, path_push_head=True, path_push_init=1.0)).eval()
    c = load_constellation(robot=robot)
    head.set_kinematics(robot, c)
    q, goal, depth, args = _near_view(head.cfg.latent_dim)
    with torch.no_grad():
        moved = head(*args)
        head.push_gain.bias.fill_(0.0)
        plain = head(*args)
        points, ok = head.path.points(depth, torch.ones_like(depth), *head.kinematics(q), head.kinematics.rays)
        bent = head.path.bend(q, goal, points, head.path.visible(q, points, ok))
    shift = head.path.interp @ (bent - head.path.line(q, goal))
    assert shift.abs().max() > 1e-2 and torch.allclose(moved - plain, shift, atol=1e-5)
    assert torch.allclose((moved - plain)[0, -1], torch.zeros(14), atol=1e-5)  # the goal pose is held


@pytest.mark.parametrize("layout", ["shared", "act"])
def test_a_straight_residual_policy_starts_as_the_straight_or_the_bent_line(robot, layout):
    """straight_residual: untrained, the chunk is the straight line to the goal; with the bent path and
    the push head at 1.0, it is the bent line the gates report (decoder at zero)."""
    torch.manual_seed(0)
    base = dict(n_sensors=40, sensor_encoder="mlp", sensor_pose=True, zone_points=True, layout=layout,
                straight_residual=True)
    c = load_constellation(robot=robot)
    q, goal, depth, args = _near_view(32)
    s = (torch.arange(1, 6) / 5)[None, :, None]
    for extra in ({}, {"path_clearance": True, "path_bend_steps": 4, "path_push_head": True, "path_push_init": 1.0}):
        p = ACTPolicy(preset("tiny", chunk=5, **base, **extra)).eval()
        p.set_kinematics(robot, c)
        with torch.no_grad():
            out = p(*args[:4], torch.zeros(2, p.cfg.latent_dim))
            want = q[:, None] + s * (goal - q)[:, None]
            if extra:
                points, ok = p.path.points(depth, torch.ones_like(depth), *p.kinematics(q), p.kinematics.rays)
                want = p.path.bend(q, goal, points, p.path.visible(q, points, ok))
                assert (want - (q[:, None] + s * (goal - q)[:, None])).abs().max() > 1e-2
        assert torch.allclose(out, want.expand_as(out), atol=1e-5)


def test_the_push_head_with_a_gain_per_joint(robot):
    """path_push_joints: the head's gains are per joint, each scaling its own component of the push."""
    torch.manual_seed(0)
    cfg = dict(n_sensors=40, sensor_encoder="mlp", sensor_pose=True, zone_points=True, layout="shared",
               path_clearance=True, path_push_head=True)
    head = ACTPolicy(preset("tiny", **cfg, path_push_joints=True)).eval()
    head.set_kinematics(robot, load_constellation(robot=robot))
    assert head.push_gain.out_features == 14
    q, goal, depth, args = _near_view(head.cfg.latent_dim)
    gains = torch.linspace(-0.1, 0.1, 14)
    with torch.no_grad():
        plain = head(*args)
        head.push_gain.bias.copy_(gains)
        moved = head(*args) - plain
        push = head.encode_observation(*args[:4])[0, -head.cfg.chunk:, :14]
    assert torch.allclose(moved[0], gains * push, atol=1e-5)


def test_path_settings_are_checked():
    with pytest.raises(InputError, match="path_range_m"):
        preset("tiny", path_clearance=True, path_range_m=0.0)
    with pytest.raises(InputError, match="path_push_head"):
        preset("tiny", path_push_head=True)
    with pytest.raises(InputError, match="path_push_init"):
        preset("tiny", path_clearance=True, path_push_head=True, path_push_init="far")
    with pytest.raises(InputError, match="path_push_joints"):
        preset("tiny", path_clearance=True, path_push_joints=True)
    with pytest.raises(InputError, match="path_bend_steps"):
        preset("tiny", path_bend_steps=3)
    with pytest.raises(InputError, match="path_bend_steps"):
        preset("tiny", path_clearance=True, path_bend_steps=-1)
    with pytest.raises(InputError, match="path_bend_rad"):
        preset("tiny", path_clearance=True, path_bend_steps=2, path_bend_rad=0)
    head = ACTPolicy(preset("tiny", path_clearance=True, path_push_head=True, path_push_init=0.3)).push_gain
    assert torch.all(head.weight == 0) and head.bias.item() == pytest.approx(0.3)  # starts at the fixed gain


def test_the_memo_returns_what_it_would_compute(clearance):
    """Training keeps each row's result: the same rows give the same tensors, new rows are computed,
    and a batch mixing both is in its own order."""
    q = torch.cat([_pose(), _pose() + 0.1, _pose() - 0.1])
    goal = q + 0.3
    gen = torch.Generator().manual_seed(2)
    points = clearance.path.centres(goal).reshape(3, -1, 3) + 0.05 * torch.randn(3, 64, 3, generator=gen,
                                                                                    dtype=torch.float64)
    ok = torch.ones(3, 64, dtype=torch.bool)
    ref = clearance(q, goal, points, ok)
    clearance.memo = {}
    try:
        first = clearance(q[:2], goal[:2], points[:2], ok[:2])
        assert len(clearance.memo) == 2
        mixed = clearance(q[[2, 0]], goal[[2, 0]], points[[2, 0]], ok[[2, 0]])
        assert len(clearance.memo) == 3
        for got, want in zip(first + mixed, (ref[0][:2], ref[1][:2], ref[0][[2, 0]], ref[1][[2, 0]])):
            assert torch.allclose(got, want, atol=1e-12)
        blind = clearance(q[:1], goal[:1], points[:1], torch.zeros_like(ok[:1]))  # other inputs: another row
        assert len(clearance.memo) == 4 and not torch.equal(blind[0], first[0][:1])
    finally:
        clearance.memo = None


def _path_policy(robot, bend: int = 4, **extra) -> ACTPolicy:
    cfg = dict(n_sensors=40, sensor_encoder="mlp", sensor_pose=True, zone_points=True, layout="shared",
               path_clearance=True, path_bend_steps=bend, **extra)
    policy = ACTPolicy(preset("tiny", **cfg)).eval()
    policy.set_kinematics(robot, load_constellation(robot=robot))
    return policy


def test_the_oracle_finds_the_gains_of_an_expert_made_of_the_geometry(robot):
    """policy/oracle.py: an expert that is the straight line plus half the bent path's displacement is
    found exactly by one gain per row (cosine 1, a large gap); one made with a gain per joint only by
    the joint family, not by its blind control (a bump), which finds a bump-made expert instead; an
    expert on the straight line leaves nothing to gain; nothing seen, nothing moves."""
    from armor_train.policy.gates import push_directions
    from armor_train.policy.kinematics import straight_line
    from armor_train.policy.oracle import displacement_oracle

    policy = _path_policy(robot)
    q, goal, depth, _ = _near_view(policy.cfg.latent_dim)
    valid = torch.ones_like(depth)
    with torch.no_grad():
        disp = push_directions(policy, q, goal, depth, valid)
    line = straight_line(q, goal, policy.cfg.chunk)
    assert disp.abs().max() > 1e-2
    batch = {"qpos": q, "goal": goal, "depth": depth, "valid": valid, "actions": line + 0.5 * disp}
    got = displacement_oracle(policy, batch, robot)
    assert got["l1_row"] < 1e-5 and got["l1_straight"] > 0.01 and got["l1_geometry"] > 0.01
    assert got["gap_row"] > 100 and got["cosine_median"] == pytest.approx(1.0, abs=1e-4)
    assert got["points_cm_row"] < 0.11 < got["points_cm_straight"] and got["moving_observations"] == 1
    per_joint = torch.linspace(-1.0, 1.5, 14)
    got = displacement_oracle(policy, {**batch, "actions": line + per_joint * disp}, robot)
    assert got["l1_joint"] < 1e-5 < 0.1 * got["l1_row"] and got["l1_step"] > 1e-3
    assert got["l1_bump_joint"] > 100 * got["l1_joint"]  # the control, which sees nothing, cannot
    k = policy.cfg.chunk
    bump = torch.sin(torch.pi * torch.arange(1, k + 1) / k)[None, :, None] * per_joint
    got = displacement_oracle(policy, {**batch, "actions": line + 0.2 * bump}, robot)
    assert got["l1_bump_joint"] < 1e-5 < got["l1_joint"]  # ... and an expert that is a bump it finds
    on_line = displacement_oracle(policy, {**batch, "actions": line}, robot)
    assert on_line["l1_row"] == on_line["l1_straight"] == 0 and on_line["gap_row"] == 0
    blind = displacement_oracle(policy, {**batch, "valid": torch.zeros_like(depth)}, robot)
    assert blind["moving_observations"] == 0 and blind["l1_row"] == blind["l1_straight"]


def test_the_linear_probe_reads_a_deviation_the_geometry_carries(robot):
    """An expert that is the line plus 0.3 rad along the unit push, on 240 different views: fitted on 180, the
    probe with the geometry predicts the 60 held-out ones; from the joints alone it cannot."""
    from armor_train.policy.gates import push_directions
    from armor_train.policy.kinematics import straight_line
    from armor_train.policy.oracle import linear_probe

    policy = _path_policy(robot, bend=0, chunk=3)  # the push alone: 3 x (14 + 2) + 3 x 14 + 42 inputs
    gen = torch.Generator().manual_seed(0)
    n = 240
    q = _pose().float() + 0.1 * torch.randn(n, 14, generator=gen)
    goal = q + 0.3
    depth = 0.1 + 0.4 * torch.rand(n, 40, 8, 8, generator=gen)
    valid = torch.ones_like(depth)
    with torch.no_grad():
        disp = push_directions(policy, q, goal, depth, valid)
    rows = {"qpos": q, "goal": goal, "depth": depth, "valid": valid,
            "actions": straight_line(q, goal, 3) + 0.3 * disp}
    fit, held = ({k: v[sl] for k, v in rows.items()} for sl in (slice(0, 180), slice(180, None)))
    probe = linear_probe(policy, fit, held, ridge=1e-4)
    assert probe["l1_straight"] > 0.01 and probe["l1_geometry"] < 0.2 * min(probe["l1_joints"], probe["l1_straight"])
    assert probe["mse_geometry"] < 0.05 * probe["mse_straight"] and probe["train_rows"] == 180


def test_the_probe_does_not_shrink_the_mean_deviation(robot):
    """The intercept is not penalised: a constant deviation is predicted as itself at any ridge."""
    from armor_train.policy.kinematics import straight_line
    from armor_train.policy.oracle import linear_probe

    policy = ACTPolicy(preset("tiny", n_sensors=4)).eval()
    gen = torch.Generator().manual_seed(1)
    q = torch.randn(50, 14, generator=gen) * 0.3
    goal = q + 0.2
    depth = torch.rand(50, 4, 8, 8, generator=gen)
    rows = {"qpos": q, "goal": goal, "depth": depth, "valid": torch.ones_like(depth),
            "actions": straight_line(q, goal, policy.cfg.chunk) + 0.1}
    probe = linear_probe(policy, rows, rows, ridge=100.0)
    assert probe["l1_joints"] < 1e-4 * probe["l1_straight"]


def test_the_gate_recipe_exports_to_onnx_runtime_with_parity(robot, tmp_path):
    """The recipe the v2 models are trained with (bent path, per-joint push head, straight residual)
    runs in ONNX Runtime as in torch, on a view where the bend moves the chunk: the runtime gets the
    policy that was measured."""
    import onnxruntime as ort

    from armor_runtime.core.contract import INPUT_NAMES
    from armor_train.policy.export import export
    from armor_train.policy.train import save_checkpoint

    torch.manual_seed(0)
    cfg = preset("tiny", n_sensors=40, sensor_encoder="mlp", sensor_pose=True, zone_points=True, layout="shared",
                 straight_residual=True, path_clearance=True, path_bend_steps=8, path_push_head=True,
                 path_push_init=1.0, path_push_joints=True)
    policy = ACTPolicy(cfg)
    policy.set_kinematics(robot, load_constellation(robot=robot))
    ck = tmp_path / "bent.pt"
    save_checkpoint(ck, config=cfg.to_dict(), model=policy.state_dict(), hash="sha256:test", rate_hz=15.0,
                    joint_names=list(ARM_JOINTS), data={}, step=0, epoch=0)
    r = export(ck, tmp_path / "bent.onnx")
    assert max(r["parity"].values()) <= 1e-4
    # the "nothing here" distance is a scalar, not a full_like tensor the exporter folds into a
    # constant per bend step (8 x 0.8 MB: it once made the shipped model 14.5 MB instead of 6.7)
    assert r["bytes"] < 3e6, r["bytes"]
    q, goal, depth, args = _near_view(cfg.latent_dim)
    z = torch.zeros(3, cfg.latent_dim)
    got = ort.InferenceSession(str(tmp_path / "bent.onnx"), providers=["CPUExecutionProvider"]).run(
        None, {k: v.numpy() for k, v in zip(INPUT_NAMES, (*args[:4], z))})[0]
    with torch.no_grad():
        want = policy.eval()(*args[:4], z).numpy()
    s = (np.arange(1, cfg.chunk + 1) / cfg.chunk)[:, None]
    line = q.numpy() + s * (goal - q).numpy()
    assert np.abs(want - line).max() > 1e-2  # the seen points bend it
    np.testing.assert_allclose(got, want, atol=1e-4)
