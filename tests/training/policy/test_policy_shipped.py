"""The training checkpoints shipped beside the models (issue #28): each is the model it sits beside,
small, and carries the history a later run on another machine continues. The ego v2 candidate ships
beside the runtime's default (still v1: docs/policy.md, "Gate B"); the exocentric one has none yet."""

from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest
import torch

from armor_runtime.core.contract import INPUT_NAMES, OUTPUT_NAME
from armor_runtime.planning.policy import PolicyModel
from armor_train.policy.export import example_inputs
from armor_train.policy.train import load_checkpoint

MODELS = Path(__file__).resolve().parents[3] / "training" / "armor_train" / "models"
SHIPPED = [(MODELS / "armor_small_v2.onnx", MODELS / "armor_small_v2.ckpt.pt"),
           (MODELS / "armor_small_exo.onnx", MODELS / "armor_small_exo.ckpt.pt")]


@pytest.mark.parametrize("model, checkpoint", SHIPPED, ids=["ego", "exo"])
def test_each_shipped_checkpoint_is_its_model(model, checkpoint):
    if not checkpoint.is_file():
        pytest.skip(f"{checkpoint.name} is not shipped (the model beside it is still v1)")
    assert checkpoint.stat().st_size <= 12e6 and model.stat().st_size <= 12e6
    policy, ck = load_checkpoint(checkpoint)
    info = PolicyModel.load(model, warmup=0).info
    assert ck["hash"] == info.hash and ck["weights"] == "fp16" and "optimizer" not in ck
    history = ck["history"]
    assert history and all(h["steps"] > 0 and h["cpu_minutes"] > 0 for h in history)
    sess = ort.InferenceSession(str(model), providers=["CPUExecutionProvider"])
    for seed in (0, 1):
        q, g, depth, valid, z = example_inputs(policy.eval(), 4, seed=seed)
        for args in ((q, g, depth, valid, z), (q, g, torch.zeros_like(depth), torch.zeros_like(valid), z)):
            with torch.inference_mode():
                want = policy(*args).numpy()
            got = sess.run([OUTPUT_NAME], {k: v.numpy() for k, v in zip(INPUT_NAMES, args)})[0]
            assert np.isfinite(got).all()
            # the model's small weights stay fp32 in the ONNX file, the checkpoint's are fp16
            np.testing.assert_allclose(got, want, atol=2e-3)
