"""The training loop's contract: measurements per validation in log.csv and curves.png,
exact mid-epoch resume, atomic checkpoints, SIGTERM / Ctrl-C stop cleanly with last.pt saved,
KL annealing and free bits."""

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from policy_fixtures import write_dataset

from armor_runtime.core.errors import InputError
from armor_train.cli import main
from armor_train.policy import train as train_mod
from armor_train.policy.configuration_act import preset
from armor_train.policy.modeling_act import ACTObjective, ACTPolicy, kl_weight_at
from armor_train.policy.train import load_checkpoint, save_checkpoint

REPO = Path(__file__).resolve().parents[3]
ARGS = ["--config", "tiny", "--quiet", "--set", "n_sensors=4"]


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    d = tmp_path_factory.mktemp("loop") / "data"
    write_dataset(d, 120, kind="reach")
    return d


def test_log_has_the_measurements_and_a_plot(data, tmp_path):
    assert main(["train", str(data), "--out", str(tmp_path), "--epochs", "1", "--val-every", "2", *ARGS]) == 0
    rows = list(csv.DictReader((tmp_path / "log.csv").open()))
    assert len(rows) >= 2 and float(rows[0]["epoch"]) < 1 and float(rows[-1]["epoch"]) == 1
    for key in ("val_l1_blind", "blind_gap", "blind_shift_cm", "diversity_cm", "kl_beta", "best_of_n_l1",
                "val_points_cm", "blind_gap_points"):
        assert all(r[key] != "" for r in rows), key
    assert (tmp_path / "curves.png").stat().st_size > 1000
    assert not list(tmp_path.glob("*.tmp*"))


def test_mid_epoch_resume_equals_an_uninterrupted_run(data, tmp_path):
    straight, split = tmp_path / "a", tmp_path / "b"
    assert main(["train", str(data), "--out", str(straight), "--epochs", "2", "--max-steps", "9", *ARGS]) == 0
    assert main(["train", str(data), "--out", str(split), "--epochs", "2", "--max-steps", "4", *ARGS]) == 0
    assert load_checkpoint(split / "last.pt")[1]["batch"] > 0  # stopped inside an epoch
    assert main(["train", str(data), "--out", str(split), "--epochs", "2", "--max-steps", "9", "--resume", *ARGS]) == 0
    a, b = load_checkpoint(straight / "last.pt"), load_checkpoint(split / "last.pt")
    assert a[1]["step"] == b[1]["step"] == 9
    for k, v in a[0].state_dict().items():
        assert torch.allclose(v.float(), b[0].state_dict()[k].float(), atol=1e-6), k


def test_interrupted_save_keeps_the_old_checkpoint_and_no_temporary(tmp_path, monkeypatch):
    path = tmp_path / "last.pt"
    save_checkpoint(path, step=1)
    real_save = torch.save

    def dying_save(obj, f):
        real_save(obj, f)
        raise KeyboardInterrupt  # Ctrl-C after the bytes were written, before the rename

    monkeypatch.setattr(train_mod.torch, "save", dying_save)
    with pytest.raises(KeyboardInterrupt):
        save_checkpoint(path, step=2)
    monkeypatch.undo()
    assert torch.load(path, weights_only=False)["step"] == 1 and sorted(os.listdir(tmp_path)) == ["last.pt"]


@pytest.mark.parametrize("sig, rc", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_signals_stop_cleanly_and_resume(data, tmp_path, sig, rc):
    env = {**os.environ, "PYTHONPATH": f"{REPO / 'host'}{os.pathsep}{REPO / 'training'}"}
    cmd = [sys.executable, "-m", "armor_train.cli", "train", str(data), "--out", str(tmp_path), "--epochs", "100000",
           "--val-every", "3", *ARGS]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 240
    while not (tmp_path / "log.csv").exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.2)
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == rc, err
    assert "Traceback" not in err
    assert not [p.name for p in tmp_path.iterdir() if ".tmp" in p.name]
    step = load_checkpoint(tmp_path / "last.pt")[1]["step"]
    assert step >= 3
    assert main(["train", str(data), "--out", str(tmp_path), "--epochs", "100000", "--max-steps", str(step + 2),
                 "--resume", *ARGS]) == 0
    assert load_checkpoint(tmp_path / "last.pt")[1]["step"] == step + 2


def test_kl_warmup_and_free_bits():
    cfg = preset("tiny", kl_weight=2.0, kl_warmup_steps=100)
    assert [kl_weight_at(cfg, s) for s in (0, 50, 100, 1000)] == [0.0, 1.0, 2.0, 2.0]
    assert kl_weight_at(preset("tiny"), 0) == preset("tiny").kl_weight
    # free bits: a latent carrying less than the floor gets no push from the KL term
    torch.manual_seed(0)
    p = ACTPolicy(preset("tiny", n_sensors=4, chunk=5, kl_free_bits=10.0)).train()
    b = {"qpos": torch.zeros(8, 14), "goal": torch.zeros(8, 14), "depth": torch.ones(8, 4, 8, 8),
         "valid": torch.ones(8, 4, 8, 8), "actions": torch.zeros(8, 5, 14)}
    out = ACTObjective(p)(**b, beta=1.0)
    assert float((out["loss"] - out["l1"]).detach()) == pytest.approx(10.0 * 32)  # every dimension at the floor
    out["loss"].backward()
    assert float(p.vae_head.weight.grad.abs().sum()) > 0  # L1 still trains the encoder ...
    p.zero_grad()
    kl_only = ACTObjective(p)(**b, beta=1.0)
    (kl_only["loss"] - kl_only["l1"]).backward()
    assert float(p.vae_head.weight.grad.abs().sum()) == 0  # ... but the KL term below the floor does not


def test_latent_dropout_decodes_from_the_prior_in_training_only():
    """With latent dropout the dropped samples' z is a prior sample, so their L1 carries no
    gradient to the behaviour encoder: the decoder has to do without what the posterior saw."""
    b = {"qpos": torch.zeros(8, 14), "goal": torch.zeros(8, 14), "depth": torch.ones(8, 4, 8, 8),
         "valid": torch.ones(8, 4, 8, 8), "actions": torch.randn(8, 5, 14, generator=torch.Generator().manual_seed(1))}

    def l1_grad_to_encoder(dropout: float, training: bool) -> float:
        torch.manual_seed(0)
        p = ACTPolicy(preset("tiny", n_sensors=4, chunk=5, latent_dropout=dropout)).train(training)
        ACTObjective(p)(**b, beta=1.0)["l1"].backward()
        return float(p.vae_head.weight.grad.abs().sum())

    assert l1_grad_to_encoder(0.0, True) > 0
    assert l1_grad_to_encoder(0.999, True) == 0  # every sample decoded from the prior
    assert l1_grad_to_encoder(0.999, False) > 0  # validation keeps the posterior
    with pytest.raises(InputError, match="latent_dropout"):
        preset("tiny", latent_dropout=1.0)
