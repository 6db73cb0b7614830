"""Training beside a running datagen (issue #28): ``armor-train train --follow`` starts on the
finished shards and takes up each new one as it completes, never a half-written one."""

import subprocess
import sys

import pytest
import torch
from policy_fixtures import write_dataset

from armor_runtime.core.errors import InputError
from armor_train.cli import main
from armor_train.dataset import complete_shards, shard_name
from armor_train.policy import train as train_mod
from armor_train.policy.data import PolicyDataset
from armor_train.policy.train import load_checkpoint

ARGS = ["--config", "tiny", "--quiet", "--set", "n_sensors=4", "--gate-rows", "0"]
N = 80


def _unfinished(d, i, n_shards, offset):
    """Shard ``i``: half its planned rows written, as a datagen stopped (or still working) leaves it."""
    write_dataset(d, N, shard=(i, n_shards), planned=2 * N, offset=offset)


_HOLD = """
import json, sys
from armor_train.dataset import ShardSchema, ShardWriter
attrs = {"hash": "sha256:0000000000000000", "exo_hash": "sha256:1111111111111111", "rate_hz": 15.0, "chunk": 5,
         "generator_version": "test", "config": json.dumps({"kind": "reach"}), "run_seed": 0, "shard": "2/3",
         "first_index": 160}
with ShardWriter(sys.argv[1], ShardSchema(chunk=5, n_tof=4), attrs, planned=0):
    print("open", flush=True)
    sys.stdin.read()
"""


def test_only_finished_shards_that_no_writer_holds_count(tmp_path):
    d = tmp_path / "data"
    write_dataset(d, N, shard=(0, 3))
    _unfinished(d, 1, 3, N)
    held = d / shard_name(2, 3)
    # another process holds shard 2 open for writing, as a datagen does (planned 0: "finished" by its count)
    with subprocess.Popen([sys.executable, "-c", _HOLD, str(held)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                          text=True) as writer:
        assert writer.stdout.readline().strip() == "open"
        assert complete_shards(d) == [d / shard_name(0, 3)]
        writer.stdin.close()
        assert writer.wait(60) == 0
    assert complete_shards(d) == [d / shard_name(0, 3), held]
    (d / shard_name(1, 3)).write_bytes(b"not yet hdf5")  # a file a writer has only just created
    assert complete_shards(d) == [d / shard_name(0, 3), held]


def test_extended_rows_are_the_shards_rows_with_their_own_scenes(tmp_path):
    d = tmp_path / "data"
    write_dataset(d, N, shard=(0, 2))
    write_dataset(d, N, shard=(1, 2), offset=N)
    both = PolicyDataset(d, "train")
    first = PolicyDataset([d / shard_name(0, 2)], "train")
    n_first = len(first)
    first.extend(PolicyDataset([d / shard_name(1, 2)], "train"))
    assert len(first) == len(both) and torch.equal(first.qpos, both.qpos) and torch.equal(first.depth, both.depth)
    assert first.scenes([0, n_first, len(first) - 1]) == both.scenes([0, n_first, len(both) - 1])
    other = tmp_path / "other"
    write_dataset(other, N, shard=(0, 1), seed=5)  # another run: its config and seed differ
    with pytest.raises(InputError, match="not mergeable"):
        first.extend(PolicyDataset(other, "train"))


def test_follow_takes_up_a_shard_that_completes_during_the_run(tmp_path, monkeypatch):
    d = tmp_path / "data"
    write_dataset(d, N, shard=(0, 2))
    _unfinished(d, 1, 2, N)
    start = len(PolicyDataset([d / shard_name(0, 2)], "train"))
    looks = []

    def finishing(directory):
        """The datagen finishes shard 1 just before the trainer's second look (its first epoch end)."""
        looks.append(1)
        if len(looks) == 2:
            write_dataset(d, 2 * N, shard=(1, 2), offset=N)  # rewritten whole: every planned scene
        return complete_shards(directory)

    monkeypatch.setattr(train_mod, "complete_shards", finishing)
    out = tmp_path / "run"
    assert main(["train", str(d), "--out", str(out), "--epochs", "3", "--follow", *ARGS]) == 0
    _, ck = load_checkpoint(out / "last.pt")
    everything = len(PolicyDataset(d, "train"))
    assert everything > start
    assert ck["data"]["samples"]["train"] == everything and ck["data"]["shards"] == 2
    assert len(looks) >= 2


def test_follow_without_a_finished_shard_says_so(tmp_path, capsys):
    d = tmp_path / "data"
    _unfinished(d, 0, 1, 0)
    assert main(["train", str(d), "--out", str(tmp_path / "run"), "--follow", *ARGS]) == 2
    assert "no finished shard yet" in capsys.readouterr().err
