"""The runtime's policy loader against real exported models (ONNX Runtime, CPU provider)."""

import json
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from armor_runtime.core.contract import METADATA_KEYS, PolicyMetadata
from armor_runtime.core.errors import ContractError, InputError
from armor_runtime.planning.policy import DEFAULT_MODEL, PolicyModel
from armor_runtime.robot.model import ARM_JOINTS, RobotModel
from armor_runtime.sensors.constellation import EXO_CONSTELLATION, load_constellation
from armor_runtime.sensors.fingerprint import content_hash

torch_export = pytest.importorskip("armor_train.policy.export")


@pytest.fixture(scope="module")
def hashes():
    robot = RobotModel.load()
    exo = load_constellation(EXO_CONSTELLATION, robot)
    return content_hash(robot, load_constellation(robot=robot)), content_hash(robot, exo)


@pytest.fixture(scope="module")
def model_file(tmp_path_factory, hashes):
    """A tiny untrained policy exported through the real pipeline (weights do not matter here)."""
    from armor_train.policy.configuration_act import preset
    from armor_train.policy.modeling_act import ACTPolicy
    from armor_train.policy.train import save_checkpoint

    root = tmp_path_factory.mktemp("model")
    cfg = preset("tiny", n_sensors=40, chunk=15)
    policy = ACTPolicy(cfg)
    policy.depth_mean.fill_(1.0)
    data = {"samples": {"train": 0, "val": 0}, "sensor": "tof"}
    save_checkpoint(root / "c.pt", config=cfg.to_dict(), model=policy.state_dict(), hash=hashes[0], rate_hz=15.0,
                    joint_names=list(ARM_JOINTS), data=data, step=0, epoch=0, sensor="tof")
    torch_export.export(root / "c.pt", root / "tiny.onnx", expected_hash=hashes[0])
    return root / "tiny.onnx", policy.eval()


def test_runs_the_contract(model_file, hashes):
    path, policy = model_file
    m = PolicyModel.load(path, expected_hash=hashes[0], intra_op_threads=1,
                         providers=["TensorrtExecutionProvider", "CPUExecutionProvider"])
    assert m.providers == ["CPUExecutionProvider"]  # unavailable providers are skipped
    assert (m.info.chunk, m.info.rate_hz, m.info.latent_dim, m.info.layout) == (15, 15.0, 32, "act")
    rng = np.random.default_rng(0)
    q, g = rng.uniform(-1, 1, 14), rng.uniform(-1, 1, 14)
    depth = rng.uniform(0, 3, (40, 64)).astype(np.float32)  # a Snapshot's (M, Z) layout
    valid = depth > 0.5
    z = rng.standard_normal((32, 32)).astype(np.float32)
    out = m.run(q, g, depth, valid, z)
    assert out.shape == (32, 15, 14) and out.dtype == np.float32
    with torch.no_grad():
        ref = policy(torch.tensor(q, dtype=torch.float32)[None], torch.tensor(g, dtype=torch.float32)[None],
                     torch.tensor(depth * valid).reshape(1, 40, 8, 8), torch.tensor(valid, dtype=torch.float32)
                     .reshape(1, 40, 8, 8), torch.tensor(z)).numpy()
    np.testing.assert_allclose(out, ref, atol=1e-4)


def test_mismatched_constellation_is_refused_naming_both(model_file, hashes):
    with pytest.raises(InputError) as e:
        PolicyModel.load(model_file[0], expected_hash=hashes[1])
    msg = str(e.value)
    assert hashes[0] in msg and hashes[1] in msg and "\n" not in msg


def test_bad_inputs_are_contract_errors_not_user_errors(model_file, hashes):
    """The tick calls run(); a wrong shape there is a bug between stages (core/errors.py), so it is a
    ContractError (exit 1 at the CLI), never the InputError (exit 2) a user could fix."""
    m = PolicyModel.load(model_file[0], expected_hash=hashes[0], warmup=0, intra_op_threads=1)
    ok = np.zeros((40, 8, 8))
    for args, words in (((np.zeros(7), np.zeros(14), ok, ok, np.zeros((1, 32))), "14 joints"),
                        ((np.zeros(14), np.zeros(14), np.zeros((20, 64)), ok, np.zeros((1, 32))), "depth"),
                        ((np.zeros(14), np.zeros(14), ok, ok, np.zeros((4, 16))), r"z: shape \(4, 16\)")):
        with pytest.raises(ContractError, match=words) as e:
            m.run(*args)
        assert not isinstance(e.value, InputError) and "\n" not in str(e.value)


def test_model_without_metadata_is_refused(model_file, tmp_path):
    model = onnx.load(str(model_file[0]))
    del model.metadata_props[:]
    onnx.save(model, str(tmp_path / "bare.onnx"))
    with pytest.raises(InputError, match="not an ARMOR policy model"):
        PolicyModel.load(tmp_path / "bare.onnx")
    (tmp_path / "junk.onnx").write_bytes(b"not onnx")
    with pytest.raises(InputError, match="cannot load"):
        PolicyModel.load(tmp_path / "junk.onnx")


@pytest.mark.skipif(not DEFAULT_MODEL.is_file(), reason="shipped model not built")
def test_shipped_model_fits_the_shipped_robot(hashes, shipped_model_mismatch):
    stale = shipped_model_mismatch(DEFAULT_MODEL)
    if stale:  # the refusal still holds; the model itself waits for retraining (issue #18)
        with pytest.raises(InputError, match="retrain or pick the matching model"):
            PolicyModel.load(expected_hash=hashes[0])
        pytest.xfail(stale)
    m = PolicyModel.load(expected_hash=hashes[0])
    out = m.run(np.zeros(14), np.zeros(14), np.zeros((40, 64)), np.zeros((40, 64)), np.zeros((1, m.info.latent_dim)))
    assert out.shape == (1, m.info.chunk, 14) and np.isfinite(out).all()
    assert m.info.data["samples"]["train"] > 1000


@settings(max_examples=200, deadline=None)
@given(st.dictionaries(st.sampled_from(METADATA_KEYS), st.text(max_size=40), max_size=len(METADATA_KEYS)))
def test_metadata_parser_never_crashes(props):
    """Whatever a model file's metadata holds, loading ends in a parsed PolicyMetadata or an InputError."""
    try:
        info = PolicyMetadata.from_props(props, str(Path("m.onnx")))
    except InputError as e:
        assert "m.onnx" in str(e) and "\n" not in str(e)
    else:
        assert isinstance(info.chunk, int) and info.chunk >= 1 and len(info.image_hw) == 2


def _valid_props(**changes):
    meta = PolicyMetadata(hash="sha256:00", joint_names=("a", "b"), chunk=15, rate_hz=15.0, latent_dim=4,
                          layout="shared", n_sensors=40, image_hw=(8, 8), config={"name": "tiny"},
                          data={"samples": 0}, version="t", digest="sha256:11")
    return {**meta.to_props(), **changes}


@settings(max_examples=200, deadline=None)
@given(st.sampled_from(METADATA_KEYS), st.text(max_size=20))
def test_one_bad_value_in_good_metadata_is_an_input_error_or_parses(key, value):
    """Targeted at the values: one key of otherwise valid metadata replaced by arbitrary text."""
    try:
        info = PolicyMetadata.from_props(_valid_props(**{key: value}), "m.onnx")
    except InputError as e:
        assert str(e).startswith("m.onnx: ") and "\n" not in str(e)
    else:
        assert info.n_sensors >= 1 and min(info.image_hw) >= 1 and info.rate_hz > 0


def test_metadata_round_trips_and_old_files_fall_back_to_armor_config():
    props = _valid_props()
    assert PolicyMetadata.from_props(props).to_props() == props
    # a file exported before armor.n_sensors / armor.image_hw: the shapes come from training's config
    old = {k: v for k, v in props.items() if k not in ("armor.n_sensors", "armor.image_hw")}
    old["armor.config"] = '{"n_sensors": 4, "image_hw": [45, 80]}'
    info = PolicyMetadata.from_props(old)
    assert (info.n_sensors, info.image_hw) == (4, (45, 80))
    # a current file: the contract keys win, training's config is not read for them
    info = PolicyMetadata.from_props({**props, "armor.config": "{}"})
    assert (info.n_sensors, info.image_hw) == (40, (8, 8))
    for bad, words in (({"armor.image_hw": "[8]"}, "image_hw must be two positive sizes"),
                       ({"armor.n_sensors": "0"}, "n_sensors must be at least 1"),
                       ({"armor.rate_hz": "nan"}, "rate_hz must be a positive number"),
                       ({"armor.config": "[1]"}, "armor.config must be a JSON object")):
        with pytest.raises(InputError, match=words):
            PolicyMetadata.from_props({**props, **bad}, "m.onnx")


def test_a_model_that_predates_the_shape_keys_still_loads(model_path, tmp_path):
    """Models exported before ``armor.n_sensors`` and ``armor.image_hw`` (v1's shipped ones) are read
    through the config's fallback (metadata is outside the digest, so removing the keys keeps it)."""
    m = onnx.load(str(model_path))
    keep = [p for p in m.metadata_props if p.key not in ("armor.n_sensors", "armor.image_hw")]
    assert len(keep) == len(m.metadata_props) - 2
    for p in keep:  # as the old exports wrote it: the shapes only in training's configuration
        if p.key == "armor.config":
            p.value = json.dumps({**json.loads(p.value), "n_sensors": 40, "image_hw": [8, 8]})
    del m.metadata_props[:]
    m.metadata_props.extend(keep)
    onnx.save(m, str(tmp_path / "old.onnx"))
    old = PolicyModel.load(tmp_path / "old.onnx", warmup=0)
    assert (old.info.n_sensors, old.info.image_hw) == (40, (8, 8))


def test_metadata_that_disagrees_with_the_graph_is_refused(model_path, tmp_path):
    """A model whose armor.n_sensors is not what its graph takes fails at load, not in the first tick
    (metadata is outside the digest, so only this check catches an edited or mis-exported key)."""
    m = onnx.load(str(model_path))
    for p in m.metadata_props:
        if p.key == "armor.n_sensors":
            p.value = "20"
    onnx.save(m, str(tmp_path / "edited.onnx"))
    with pytest.raises(InputError) as e:
        PolicyModel.load(tmp_path / "edited.onnx", warmup=0)
    assert "input depth has shape [1, 40, 8, 8], but the metadata says 20 images of 8 x 8" in str(e.value)
    assert PolicyModel.load(model_path, warmup=0).info.n_sensors == 40
