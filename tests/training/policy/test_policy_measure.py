"""Perception dependence and latent diversity are measured, and the model card is written from
the run's outputs: blind ablation on a model that reads its images and one that cannot,
candidate diversity on bimodal data, the measure and card commands end to end."""

import json

import numpy as np
import pytest
import torch
from policy_fixtures import fit, write_dataset

from armor_runtime.robot.model import RobotModel
from armor_train.cli import main
from armor_train.policy.measure import blind_ablation, candidate_diversity

SEEDS = (0, 1, 2)


@pytest.fixture(scope="module")
def robot():
    return RobotModel.load()


def test_blind_gap_is_large_for_a_model_that_reads_its_images(tmp_path, robot):
    # 'reach' data: how far the chunk goes is set by sensor 0's depth, so blinding must hurt
    write_dataset(tmp_path, 48, kind="reach")
    policy, b, _ = fit(tmp_path, 250, kl_weight=0.1)
    m = blind_ablation(policy, b, robot)
    assert m["l1"] < 0.2 and m["blind_gap"] > 0.25 and m["blind_shift_cm"] > 0.5
    # ... and it imitates better than the straight line, whose L1 the result carries beside the gap
    q, a = b["qpos"], b["actions"]
    t = torch.arange(1, a.shape[1] + 1)[None, :, None] / a.shape[1]
    line = q[:, None] + t * (b["goal"] - q)[:, None]
    with torch.no_grad():
        ref = float((policy.normalise_actions(line, q) - policy.normalise_actions(a, q)).abs().mean())
    assert m["l1_straight"] == pytest.approx(ref, rel=1e-5) and m["l1"] < m["l1_straight"]
    # the same in task space: the moving sphere centres' mean distance to the expert's (numpy model)
    moving = robot.moving_links()[robot.spheres.link]
    centres = [robot.sphere_centers(x.double().numpy())[:, :, moving] for x in (line, a)]
    ref_cm = 100 * np.linalg.norm(centres[0] - centres[1], axis=-1).mean()
    assert m["points_cm_straight"] == pytest.approx(ref_cm, rel=1e-3)
    assert m["points_cm"] < m["points_cm_straight"] and m["blind_gap_points"] > 0.25


def test_blind_gap_is_zero_when_nothing_is_seen(tmp_path, robot):
    write_dataset(tmp_path, 48, kind="reach")
    policy, b, _ = fit(tmp_path, 5)
    b = {**b, "valid": torch.zeros_like(b["valid"]), "depth": torch.zeros_like(b["depth"])}  # already blind
    m = blind_ablation(policy, b, robot)
    assert abs(m["blind_gap"]) < 1e-6 and m["blind_shift_cm"] < 1e-6


def test_diversity_separates_a_latent_that_carries_the_mode(tmp_path, robot):
    """Over seeds: whether 250 steps of a tiny CVAE place both modes under the prior depends on
    the seed and on the CPU's float arithmetic (seed 0 did on one machine and not on another),
    so the claim is about the recipe, measured on the median of three seeds."""
    write_dataset(tmp_path, 48, kind="bimodal")
    runs = [fit(tmp_path, 250, seed=seed, kl_weight=0.01) for seed in SEEDS]
    first8 = {k: v[:8] for k, v in runs[0][1].items()}
    carried = [candidate_diversity(policy, first8, robot) for policy, _, _ in runs]
    collapsed, _, _ = fit(tmp_path, 250, kl_weight=10.0)
    d_collapsed = candidate_diversity(collapsed, first8, robot)["diversity_cm"]
    d_carried = float(np.median([d["diversity_cm"] for d in carried]))
    assert d_carried > 3.0 and d_carried > 5 * d_collapsed, ([d["diversity_cm"] for d in carried], d_collapsed)
    assert carried[0]["candidates"] == 32 and carried[0]["latent_scale"] == 1.0  # the runtime's defaults


def test_measure_and_card_commands(tmp_path, real_hash, capsys):
    write_dataset(tmp_path / "d", 64, kind="reach", hash_=real_hash)
    run = tmp_path / "run"
    assert main(["train", str(tmp_path / "d"), "--out", str(run), "--config", "tiny", "--epochs", "2", "--quiet",
                 "--set", "n_sensors=4"]) == 0
    assert main(["measure", str(run / "best.pt"), str(tmp_path / "d"), "--split", "val", "--json",
                 str(run / "m.json"), "--diversity-obs", "4", "--probe", "1000"]) == 0
    m = json.loads((run / "m.json").read_text())
    assert {"blind_gap", "diversity_cm", "l1", "l1_blind"} <= set(m) and m["split"] == "val"
    # 'reach' chunks go a share of the way to the goal: a linear map from the joints finds most of it
    probe = m["probe"]
    assert probe["rows"] == m["observations"] and probe["train_rows"] > probe["rows"] and "l1_geometry" not in probe
    assert probe["l1_joints"] < 0.5 * probe["l1_straight"]
    assert probe["train_l1_joints"] < 0.5 * probe["train_l1_straight"]
    assert probe["mse_joints"] < 0.3 * probe["mse_straight"]
    assert main(["measure", str(run / "best.pt"), str(tmp_path / "d"), "--split", "train", "--probe", "8"]) == 2
    assert "--probe fits on the train split" in capsys.readouterr().err
    assert main(["measure", str(run / "best.pt"), str(tmp_path / "d"), "--oracle"]) == 2
    assert "--oracle needs a policy with path clearance" in capsys.readouterr().err
    assert main(["export", str(run / "best.pt"), "--out", str(tmp_path / "m.onnx")]) == 0
    assert main(["card", str(tmp_path / "m.onnx"), "--run", str(run), "--measure", str(run / "m.json"),
                 "--export-command", "armor-train export RUN/best.pt --out m.onnx", "--out",
                 str(tmp_path / "CARD.md")]) == 0
    card = (tmp_path / "CARD.md").read_text()
    rows = [ln for ln in card.splitlines() if ln.startswith("| 2 |")]  # the learning curve's epoch-2 row
    assert rows and f"{100 * m['blind_gap']:.1f} %" in card and real_hash in card
    assert "armor-train train" in card and "--config tiny" in card and "n_sensors=4" in card
    capsys.readouterr()
    assert main(["measure", str(run / "best.pt"), str(tmp_path / "nope")]) == 2
    assert "nope" in capsys.readouterr().err


def test_the_cards_command_line_carries_the_warm_start():
    """A run that warm-started from another and followed a datagen is reproduced only with both flags."""
    from armor_train.policy.card import train_command

    opts = {"data": "D", "out": "R", "config": "small", "sensor": "tof", "epochs": 5, "seed": 0,
            "init": "A/last.pt", "follow": True, "overrides": {"collision_weight": 1.0}}
    line = train_command(opts)
    assert "--init A/last.pt" in line and " --follow" in line and line.endswith("--set collision_weight=1.0")
    plain = train_command({**opts, "init": None, "follow": False})
    assert "--init" not in plain and "--follow" not in plain
