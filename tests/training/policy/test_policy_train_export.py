"""`armor-train train` and `export` end to end on a tiny dataset."""

import csv
import json

import numpy as np
import onnx
import pytest
import torch
from policy_fixtures import write_dataset

from armor_runtime.core.contract import INPUT_NAMES
from armor_runtime.core.errors import InputError
from armor_train.cli import main
from armor_train.policy.export import PARITY_N, export, parity
from armor_train.policy.train import load_checkpoint


@pytest.fixture(scope="module")
def trained(tmp_path_factory, real_hash):
    root = tmp_path_factory.mktemp("policy")
    write_dataset(root / "data", 64, kind="reach", hash_=real_hash)
    rc = main(["train", str(root / "data"), "--out", str(root / "run"), "--config", "tiny", "--epochs", "2",
               "--quiet", "--set", f"n_sensors={4}"])
    assert rc == 0
    return root


def test_train_writes_checkpoints_and_log(trained):
    run = trained / "run"
    rows = list(csv.DictReader((run / "log.csv").open()))
    assert [int(r["epoch"]) for r in rows] == [1, 2]
    assert all(np.isfinite(float(r["val_loss"])) and float(r["val_l1_prior"]) > 0 for r in rows)
    policy, ck = load_checkpoint(run / "last.pt")
    assert ck["step"] == int(rows[-1]["step"]) and ck["hash"].startswith("sha256:")
    assert (run / "best.pt").is_file()
    # statistics come from the train split and are stored with the weights
    assert float(policy.depth_mean) > 0.1 and ck["data"]["samples"]["train"] > ck["data"]["samples"]["val"] > 0


def test_resume_continues_where_it_stopped(trained):
    run = trained / "run"
    before = load_checkpoint(run / "last.pt")[1]["step"]
    assert main(["train", str(trained / "data"), "--out", str(run), "--config", "tiny", "--epochs", "3",
                 "--quiet", "--resume", "--set", "n_sensors=4"]) == 0
    rows = list(csv.DictReader((run / "log.csv").open()))
    assert [int(r["epoch"]) for r in rows] == [1, 2, 3]
    assert load_checkpoint(run / "last.pt")[1]["step"] > before


def test_export_parity_and_metadata(trained, real_hash, tmp_path):
    out = tmp_path / "m.onnx"
    r = export(trained / "run" / "best.pt", out, expected_hash=real_hash)
    assert set(r["parity"]) == set(PARITY_N) and max(r["parity"].values()) <= 1e-4
    props = {p.key: p.value for p in onnx.load(str(out)).metadata_props}
    assert props["armor.hash"] == real_hash
    assert json.loads(props["armor.joint_names"])[0] == "left_shoulder_pitch_joint"
    assert props["armor.chunk"] == "5" and props["armor.latent_dim"] == "32" and props["armor.layout"] == "act"
    assert json.loads(props["armor.config"])["name"] == "tiny"
    assert json.loads(props["armor.data"])["samples"]["train"] > 0
    graph = onnx.load(str(out)).graph
    assert tuple(i.name for i in graph.input) == INPUT_NAMES
    assert graph.input[4].type.tensor_type.shape.dim[0].dim_param  # N is symbolic


def test_shared_layout_exports_with_legacy_exporter(trained, tmp_path):
    run = tmp_path / "shared"
    assert main(["train", str(trained / "data"), "--out", str(run), "--config", "tiny", "--epochs", "1", "--quiet",
                 "--set", "n_sensors=4", "--set", "layout=shared"]) == 0
    r = export(run / "last.pt", tmp_path / "s.onnx", legacy=True)
    assert max(r["parity"].values()) <= 1e-4
    assert r["metadata"]["armor.layout"] == "shared"


def test_parity_check_refuses_a_training_mode_model(trained, tmp_path):
    policy, _ = load_checkpoint(trained / "run" / "last.pt")
    export(trained / "run" / "last.pt", tmp_path / "p.onnx")
    policy.train()
    with pytest.raises(RuntimeError, match="eval mode"):
        parity(policy, tmp_path / "p.onnx")


def test_parity_checks_a_blinded_view_and_nan_fails_it(trained, tmp_path):
    """A graph that differs from torch only where nothing is seen (the bent path's 0 / 0 once did, and
    the exported model returned NaN there) fails the parity check: it runs a blinded view too."""
    export(trained / "run" / "last.pt", tmp_path / "p.onnx")
    policy, _ = load_checkpoint(trained / "run" / "last.pt")
    policy.eval()
    inner = policy.forward

    def nan_when_blind(qpos, goal, depth, valid, z):
        out = inner(qpos, goal, depth, valid, z)
        return out * float("nan") if not valid.any() else out

    assert max(parity(policy, tmp_path / "p.onnx").values()) <= 1e-4
    policy.forward = nan_when_blind
    errs = parity(policy, tmp_path / "p.onnx")
    assert all(np.isnan(e) for e in errs.values()) and not any(e <= 1e-4 for e in errs.values())


def test_export_refuses_another_constellation(trained, tmp_path):
    with pytest.raises(InputError, match="sha256:5e115c1b0636d00a"):
        export(trained / "run" / "last.pt", tmp_path / "x.onnx", expected_hash="sha256:5e115c1b0636d00a")
    assert not (tmp_path / "x.onnx").exists()


def test_bad_checkpoint_is_one_line_error(tmp_path, capsys):
    bad = tmp_path / "bad.pt"
    torch.save({"weights": 1}, bad)
    assert main(["export", str(bad), "--out", str(tmp_path / "o.onnx")]) == 2
    assert "not an ARMOR policy checkpoint" in capsys.readouterr().err


def test_fp16_storage_shrinks_the_file_and_keeps_parity(trained, tmp_path):
    ck = trained / "run" / "best.pt"
    full = export(ck, tmp_path / "f32.onnx")
    half = export(ck, tmp_path / "f16.onnx", weights="fp16")
    assert max(half["parity"].values()) <= 1e-4 and half["metadata"]["armor.weights"] == "fp16"
    inits = onnx.load(str(tmp_path / "f16.onnx")).graph.initializer
    n16 = sum(int(np.prod(i.dims)) for i in inits if i.data_type == onnx.TensorProto.FLOAT16)
    assert n16 > 0 and full["bytes"] - half["bytes"] >= 1.9 * n16  # 2 bytes saved per stored weight


def test_exocentric_rig_trains_the_same_class(tmp_path):
    write_dataset(tmp_path / "exo", 40, kind="reach", exo_hw=(45, 80))
    assert main(["train", str(tmp_path / "exo"), "--out", str(tmp_path / "run"), "--config", "tiny", "--sensor", "exo",
                 "--epochs", "1", "--max-steps", "1", "--quiet"]) == 0
    policy, ck = load_checkpoint(tmp_path / "run" / "last.pt")
    cfg = policy.cfg
    assert (cfg.n_sensors, cfg.image_hw, cfg.backbone_stem_stride) == (2, (45, 80), 2)
    assert ck["hash"] == "sha256:1111111111111111" and ck["sensor"] == "exo"  # the exo rig's hash, not the ToF one
