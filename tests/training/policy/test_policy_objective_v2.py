"""ARMOR-Policy v2's objective (issue #28): the clearance rule in torch matches the numpy rule and the
true primitives, its term can bend a path but not stop it short, and a warm start continues training."""

import csv

import numpy as np
import pytest
import torch
from policy_fixtures import write_dataset

from armor_runtime.core.errors import InputError
from armor_runtime.robot import clearance
from armor_runtime.robot.model import RobotModel
from armor_train.cli import main
from armor_train.policy.collision import (
    SphereModel,
    clearance_hinge,
    hold_endpoint,
    obstacle_tensors,
    primitive_sdf,
    sphere_sdf,
)
from armor_train.policy.configuration_act import ACTConfig
from armor_train.policy.train import load_checkpoint
from armor_train.sim.experts import CLEARANCE_MIN_M
from armor_train.sim.scene import Obstacle, Scene

ARGS = ["--config", "tiny", "--quiet", "--set", "n_sensors=4"]


@pytest.fixture(scope="module")
def robot():
    return RobotModel.load()


def _scene(rng) -> Scene:
    obs = []
    for kind, n in (("box", 3), ("sphere", 1), ("cylinder", 2), ("capsule", 2)):
        q = rng.standard_normal(4)
        q /= np.linalg.norm(q)
        obs.append(Obstacle(kind, tuple(rng.uniform(-0.3, 0.3, 3)), tuple(q), tuple(rng.uniform(0.03, 0.3, n))))
    return Scene(tuple(obs)).canonical()


def test_primitive_sdf_is_the_scenes_exact_sdf():
    rng = np.random.default_rng(0)
    scenes = [_scene(rng) for _ in range(5)]
    obs = obstacle_tensors([s.to_json() for s in scenes])
    pts = rng.uniform(-0.6, 0.6, (5, 300, 3))
    d = primitive_sdf(torch.as_tensor(pts, dtype=torch.float32), obs).double().numpy()
    for i, sc in enumerate(scenes):
        for o, ob in enumerate(sc.obstacles):
            np.testing.assert_allclose(d[i, :, o], ob.signed_distance(pts[i]), atol=1e-5)
        assert np.all(d[i, :, len(sc.obstacles):] > 5)  # padding slots are far away


def test_sphere_model_and_its_sdf_follow_the_numpy_rule(robot):
    rng = np.random.default_rng(1)
    q = np.clip(rng.normal(0, 0.6, (2, 6, 14)), robot.lower, robot.upper)
    model = SphereModel(robot)
    moving = robot.moving_links()[robot.spheres.link]
    np.testing.assert_allclose(model(torch.as_tensor(q, dtype=torch.float32)).double().numpy(),
                               robot.sphere_centers(q)[:, :, moving], atol=1e-5)
    with torch.autocast("cpu", dtype=torch.bfloat16):  # as training on a GPU runs it: the FK stays float32
        half = model(torch.as_tensor(q, dtype=torch.float32))
    assert half.dtype == torch.float32
    np.testing.assert_allclose(half.double().numpy(), robot.sphere_centers(q)[:, :, moving], atol=1e-5)
    scenes = [_scene(rng), _scene(rng)]
    d = sphere_sdf(model, torch.as_tensor(q, dtype=torch.float32), obstacle_tensors([s.to_json() for s in scenes]))
    for i, sc in enumerate(scenes):  # the rule over the moving spheres, pose by pose
        centres = robot.sphere_centers(q[i])[:, moving]
        ref = (np.min([o.signed_distance(centres) for o in sc.obstacles], 0) - robot.spheres.radius[moving]).min(-1)
        np.testing.assert_allclose(d[i].double().numpy(), ref, atol=1e-5)


def test_the_term_bends_the_path_and_cannot_stop_it_short(robot):
    """A sphere across the straight line's middle: the hinge is positive, its gradient moves the middle
    poses and not the chunk's endpoint (held at the expert's, which is clear), and a clear path costs 0."""
    model = SphereModel(robot)
    q_start = np.zeros(14)
    goal = np.zeros(14)
    goal[[0, 3]] = (-1.0, -1.2)  # the left arm swings forward and bends
    k = 15
    line = q_start + (np.arange(1, k + 1) / k)[:, None] * (goal - q_start)
    mid = robot.hand_positions(line[k // 2])[0]
    scene = Scene((Obstacle("sphere", tuple(mid), (1, 0, 0, 0), (0.03,)),)).canonical()
    obs = obstacle_tensors([scene.to_json()])
    raw = torch.tensor(line[None], dtype=torch.float32, requires_grad=True)
    end = torch.tensor(goal[None], dtype=torch.float32)
    hinge = clearance_hinge(model, hold_endpoint(raw, end), obs, CLEARANCE_MIN_M)
    assert hinge > 0
    hinge.backward()
    g = raw.grad[0].norm(dim=-1)
    assert g[k // 2] > 0 and g[-1] == 0
    far = Scene((Obstacle("sphere", (2.0, 2.0, 2.0), (1, 0, 0, 0), (0.05,)),)).canonical()
    assert clearance_hinge(model, torch.tensor(line[None], dtype=torch.float32),
                           obstacle_tensors([far.to_json()]), CLEARANCE_MIN_M) == 0


def test_the_loss_margin_is_the_generators():
    assert ACTConfig().collision_margin_m == pytest.approx(CLEARANCE_MIN_M)
    assert CLEARANCE_MIN_M > clearance.MARGIN_M
    with pytest.raises(InputError):
        ACTConfig(collision_weight=-1.0)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    d = tmp_path_factory.mktemp("v2") / "data"
    write_dataset(d, 200, kind="reach")
    return d


def _rows(path):
    return list(csv.DictReader((path / "log.csv").open()))


def test_a_warm_start_continues_with_the_loss_it_stopped_at(data, tmp_path):
    """``--init`` takes a checkpoint's weights and normalisation: its first training window's loss is
    near where the first run ended, far below a fresh run's first window; the history has both runs."""
    first, warm, fresh = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    common = ["--val-every", "10", "--epochs", "100", *ARGS]
    assert main(["train", str(data), "--out", str(first), "--max-steps", "300", *common]) == 0
    assert main(["train", str(data), "--out", str(warm), "--max-steps", "10", "--init", str(first / "last.pt"),
                 *common]) == 0
    assert main(["train", str(data), "--out", str(fresh), "--max-steps", "10", *common]) == 0
    end = float(_rows(first)[-1]["train_l1"])
    w, f = float(_rows(warm)[0]["train_l1"]), float(_rows(fresh)[0]["train_l1"])
    assert abs(w - end) <= 0.35 * end + 0.02, (w, end)
    assert w < 0.75 * f, (w, f)
    hist = load_checkpoint(warm / "last.pt")[1]["history"]
    assert [h["steps"] for h in hist] == [300, 10] and hist[1]["init"] == str(first / "last.pt")
    assert all(h["rows_seen"] == h["steps"] * 16 for h in hist)
    # a warm start needs the same network
    assert main(["train", str(data), "--out", str(tmp_path / "d"), "--max-steps", "2", "--init",
                 str(first / "last.pt"), *ARGS, "--set", "dim_model=64"]) == 2


def test_the_shipped_checkpoint_is_small_and_warm_starts(data, tmp_path):
    """``export --checkpoint-out`` writes fp16 weights without the optimiser; ``--init`` takes it."""
    from armor_train.policy.train import ship_checkpoint

    run = tmp_path / "run"
    assert main(["train", str(data), "--out", str(run), "--max-steps", "20", *ARGS]) == 0
    size = ship_checkpoint(run / "last.pt", tmp_path / "ship.ckpt.pt")
    assert size < 0.7 * (run / "last.pt").stat().st_size
    policy, ck = load_checkpoint(tmp_path / "ship.ckpt.pt")
    assert "optimizer" not in ck and ck["weights"] == "fp16" and ck["history"][0]["steps"] == 20
    learned = {n for n, _ in policy.named_parameters()}
    assert all(ck["model"][n].dtype == torch.float16 for n in learned if ck["model"][n].is_floating_point())
    # the normalisation (and, for a sensor-pose model, the kinematics) buffers keep their precision
    assert ck["model"]["qpos_mean"].dtype == torch.float32
    full, _ = load_checkpoint(run / "last.pt")
    for k, v in full.state_dict().items():
        torch.testing.assert_close(policy.state_dict()[k].float(), v.float(), atol=2e-3, rtol=2e-3)
    assert main(["train", str(data), "--out", str(tmp_path / "warm"), "--max-steps", "5", "--init",
                 str(tmp_path / "ship.ckpt.pt"), *ARGS]) == 0
    assert [h["steps"] for h in load_checkpoint(tmp_path / "warm" / "last.pt")[1]["history"]] == [20, 5]


def _observations(cfg, batch: int):
    """A batch for the objective: joints, depth in (0, 2) m, every zone valid, a chunk near qpos."""
    g = torch.Generator().manual_seed(0)
    q = torch.randn(batch, cfg.n_joints, generator=g) * 0.3
    depth = torch.rand(batch, cfg.n_sensors, *cfg.image_hw, generator=g) * 2
    actions = q[:, None] + 0.1 * torch.randn(batch, cfg.chunk, cfg.n_joints, generator=g)
    return q, depth, torch.ones_like(depth), actions


def test_the_endpoint_term_ties_the_first_chunks_last_step_to_the_experts(robot):
    """``endpoint_weight`` adds that weight times the z = 0 chunk's last-step L1 to the loss, nothing
    else, and its gradient reaches the network."""
    from armor_train.policy.configuration_act import preset
    from armor_train.policy.modeling_act import ACTObjective, ACTPolicy

    batch = 4
    scene = Scene((Obstacle("sphere", (0.3, 0.2, 0.0), (1, 0, 0, 0), (0.05,)),)).canonical()
    obs = obstacle_tensors([scene.to_json()] * batch)
    cfg = preset("tiny", n_sensors=4)
    q, depth, valid, actions = _observations(cfg, batch)
    losses = {}
    for w in (0.0, 3.0):
        torch.manual_seed(1)
        policy = ACTPolicy(cfg.replace(collision_weight=0.5, endpoint_weight=w)).train()
        objective = ACTObjective(policy, robot)
        torch.manual_seed(3)
        losses[w] = objective(q, q + 0.2, depth, valid, actions, obstacles=obs)
    a, b = losses[0.0], losses[3.0]
    assert float(a["l1_end"].detach()) > 0
    torch.testing.assert_close(b["loss"] - a["loss"], 3.0 * b["l1_end"], rtol=1e-4, atol=1e-5)
    b["l1_end"].backward()  # the term alone reaches the network
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in policy.parameters())
    with pytest.raises(InputError, match="endpoint_weight"):
        ACTConfig(endpoint_weight=1.0)  # without the clearance term it would do nothing


def test_point_matching_is_the_mean_distance_of_the_moving_sphere_centres(robot):
    """``point_distance_cm`` against the numpy sphere model; 0 (with a finite gradient) on the expert."""
    from armor_train.policy.collision import point_distance_cm

    rng = np.random.default_rng(4)
    q = np.clip(rng.normal(0, 0.5, (3, 5, 14)), robot.lower, robot.upper)
    e = np.clip(q + rng.normal(0, 0.1, q.shape), robot.lower, robot.upper)
    model = SphereModel(robot)
    moving = robot.moving_links()[robot.spheres.link]
    d2 = ((robot.sphere_centers(q)[:, :, moving] - robot.sphere_centers(e)[:, :, moving]) ** 2).sum(-1)
    ref = 100 * np.sqrt(d2 + 1e-6).mean()  # the norm smoothed by 1 mm, as documented
    expert = model(torch.as_tensor(e, dtype=torch.float32))
    got = point_distance_cm(model, torch.as_tensor(q, dtype=torch.float32), expert)
    assert float(got) == pytest.approx(ref, rel=1e-4)
    same = torch.tensor(e, dtype=torch.float32, requires_grad=True)
    d = point_distance_cm(model, same, expert)
    d.backward()
    assert float(d.detach()) < 0.11 and torch.isfinite(same.grad).all()  # the 1 mm smoothing, no NaN at 0


def test_point_weight_adds_task_space_matching_and_l1_weight_can_drop_joint_l1(robot):
    """loss = l1_weight * L1 + point_weight * points (+ KL): each weight moves the loss by exactly its
    term, for the posterior chunk; the term reaches the network; both at 0 is refused."""
    from armor_train.policy.configuration_act import preset
    from armor_train.policy.modeling_act import ACTObjective, ACTPolicy

    cfg = preset("tiny", n_sensors=4)
    q, depth, valid, actions = _observations(cfg, 4)
    out = {}
    for l1w, pw in ((1.0, 0.0), (1.0, 0.05), (0.0, 0.05)):
        torch.manual_seed(1)
        policy = ACTPolicy(cfg.replace(l1_weight=l1w, point_weight=pw)).train()
        torch.manual_seed(3)
        out[l1w, pw] = ACTObjective(policy, robot)(q, q + 0.2, depth, valid, actions)
    base, both, points = out[1.0, 0.0], out[1.0, 0.05], out[0.0, 0.05]
    assert "points" not in base and float(both["points"].detach()) > 0
    torch.testing.assert_close(both["loss"] - base["loss"], 0.05 * both["points"], rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(both["loss"] - points["loss"], points["l1"], rtol=1e-4, atol=1e-5)
    points["loss"].backward()
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in policy.parameters())
    # with the clearance term, the z = 0 tie is matched by points too (zero_latent_weight 1)
    scene = Scene((Obstacle("sphere", (2.0, 2.0, 2.0), (1, 0, 0, 0), (0.05,)),)).canonical()  # far: hinge 0
    obs = obstacle_tensors([scene.to_json()] * 4)
    tied = {}
    for pw in (0.0, 0.05):
        torch.manual_seed(1)
        policy = ACTPolicy(cfg.replace(point_weight=pw, collision_weight=0.5)).train()
        torch.manual_seed(3)
        tied[pw] = ACTObjective(policy, robot)(q, q + 0.2, depth, valid, actions, obstacles=obs)
    a, b = tied[0.0], tied[0.05]
    assert float(a["collision"].detach()) == 0 and float(b["points_zero"].detach()) > 0
    torch.testing.assert_close(b["loss"] - a["loss"], 0.05 * (b["points"] + b["points_zero"]), rtol=1e-4, atol=1e-5)
    with pytest.raises(InputError, match="nothing ties"):
        ACTConfig(l1_weight=0.0)
    with pytest.raises(InputError, match="point_weight"):
        ACTConfig(point_weight=-0.1)


def test_training_by_points_alone_logs_the_term_and_imitates(data, tmp_path):
    """``--set l1_weight=0 --set point_weight=...``: joint L1 is no longer trained, yet it falls, since
    matching the arm's points matches the joints that move them."""
    run = tmp_path / "pts"
    assert main(["train", str(data), "--out", str(run), "--max-steps", "200", "--val-every", "50", "--epochs", "100",
                 *ARGS, "--set", "l1_weight=0", "--set", "point_weight=0.1"]) == 0
    rows = _rows(run)
    first, last = rows[0], rows[-1]
    assert float(last["train_points"]) < 0.7 * float(first["train_points"])
    assert float(last["train_l1"]) < float(first["train_l1"])


def test_a_log_begun_by_an_older_version_keeps_its_columns(tmp_path):
    """A resumed run appends to the log an earlier version started: its header holds, a new field is left
    out rather than shifting every column after it."""
    from armor_train.policy.train import _write_row

    log = tmp_path / "log.csv"
    log.write_text("epoch,step,train_l1\n0,10,0.5\n")
    _write_row(log, {"epoch": 1, "step": 20, "train_l1": 0.25, "train_points": 3.0})
    assert _rows(tmp_path) == [{"epoch": "0", "step": "10", "train_l1": "0.5"},
                               {"epoch": "1", "step": "20", "train_l1": "0.25"}]


def test_the_full_preset_takes_the_v2_objective(robot):
    """The paper's network (``full``: ResNet-18 per sensor, dim 512, 4 + 7 layers) with the clearance
    term, the endpoint tie and point matching in place of joint L1: every term is there and the loss
    reaches the per-sensor backbone (4 sensors here, to keep the test small; the rest is the preset)."""
    from armor_train.policy.configuration_act import preset
    from armor_train.policy.modeling_act import ACTObjective, ACTPolicy

    cfg = preset("full", n_sensors=4, collision_weight=1.0, endpoint_weight=10.0, l1_weight=0.0, point_weight=0.04)
    policy = ACTPolicy(cfg).train()
    q, depth, valid, actions = _observations(cfg, 2)
    scene = Scene((Obstacle("sphere", (0.3, 0.2, 0.0), (1, 0, 0, 0), (0.05,)),)).canonical()
    obs = obstacle_tensors([scene.to_json()] * 2)
    out = ACTObjective(policy, robot)(q, q + 0.2, depth, valid, actions, obstacles=obs)
    assert {"points", "collision", "l1_end", "l1_zero"} <= set(out) and torch.isfinite(out["loss"])
    out["loss"].backward()
    stem = [p for n, p in policy.named_parameters() if "backbone" in n]
    assert stem and any(p.grad is not None and p.grad.abs().sum() > 0 for p in stem)
