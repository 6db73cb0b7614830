"""Data generation end to end: bytes by seed, shards, resume, the reader, splits, the CLI."""

import json
from pathlib import Path

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from armor_runtime.core.errors import InputError
from armor_train.cli import main as cli_main
from armor_train.datagen import DatagenConfig, SampleFactory, rebuild, run, sample_seed
from armor_train.dataset import SPLITS, DatasetReader, split_code, split_of
from armor_train.sim.scene import Scene
from armor_train.strategies import AVOIDANCE, ESTOP, FREE

FIELDS = ("qpos", "goal", "actions", "tof_depth", "tof_valid", "strategy", "seed", "index", "clearance", "mode",
          "n_modes", "straight_clearance", "source", "fallback", "time_scale", "rejected")


@pytest.fixture(scope="module")
def one_shard(tmp_path_factory):
    out = tmp_path_factory.mktemp("a")
    return run(out, 10, 5, DatagenConfig(), workers=1, progress=False)


def _read(path):
    with DatasetReader(path) as r:
        return {k: r.column(k) for k in (*FIELDS, "scene")}


def test_schema_and_attributes(one_shard):
    with h5py.File(one_shard) as f:
        rows = int(f.attrs["written"])
        assert rows >= 10 and f.attrs["scenes_written"] == 10 and f.attrs["generator_version"] == "5"
        assert f["qpos"].shape == (rows, 14) and f["qpos"].dtype == np.float32
        assert f["actions"].shape == (rows, 15, 14)
        assert f["tof_depth"].shape == (rows, 40, 8, 8) and f["tof_valid"].dtype == bool
        assert f["strategy"].dtype == np.uint8 and f["seed"].dtype == np.int64
        assert f["tof_depth"].compression == "gzip"
        assert f.attrs["rate_hz"] == 15 and f.attrs["chunk"] == 15
        assert f.attrs["hash"].startswith("sha256:") and f.attrs["exo_hash"] != f.attrs["hash"]
        assert json.loads(f.attrs["joint_names"])[0] == "left_shoulder_pitch_joint"
        assert "exo_depth" not in f
    d = _read(one_shard)
    assert np.all(d["tof_depth"][~d["tof_valid"]] == 0)
    for s, sc, cl in zip(d["strategy"], d["scene"], d["clearance"]):
        n = len(Scene.from_json(sc))
        assert (n == 0) == (s == FREE) and (np.isinf(cl) == (s == FREE))
    # rows of one scene share seed, index and observation; modes count 0..n_modes-1
    first = np.flatnonzero(d["mode"] == 0)
    np.testing.assert_array_equal(d["seed"][first], sample_seed(5, np.arange(10)))
    np.testing.assert_array_equal(d["index"][first], np.arange(10))
    for i in first:
        n = int(d["n_modes"][i])
        rows = slice(i, i + n)
        np.testing.assert_array_equal(d["mode"][rows], np.arange(n))
        assert np.all(d["seed"][rows] == d["seed"][i]) and np.all(d["index"][rows] == d["index"][i])
        for k in ("qpos", "goal", "tof_depth", "tof_valid"):
            assert np.all(d[k][rows] == d[k][i])
        if n > 1:  # distinct expert paths, each clear
            assert np.abs(d["actions"][i + 1] - d["actions"][i]).max() > 0.1
            assert np.all(d["clearance"][rows] > 0)


def test_same_seed_same_bytes_any_worker_count(one_shard, tmp_path):
    again = run(tmp_path / "b", 10, 5, DatagenConfig(), workers=2, progress=False)
    assert one_shard.read_bytes() == again.read_bytes()
    other = run(tmp_path / "c", 10, 6, DatagenConfig(), workers=1, progress=False)
    assert not np.array_equal(_read(other)["qpos"], _read(one_shard)["qpos"])


def test_shards_merge_into_the_same_samples(one_shard, tmp_path):
    for i in range(3):
        run(tmp_path, 10, 5, DatagenConfig(), shard=(i, 3), workers=1, progress=False)
    merged, whole = _read(tmp_path), _read(one_shard)
    for k in whole:
        np.testing.assert_array_equal(merged[k], whole[k])


def test_resume_after_interruption(one_shard, tmp_path):
    path = run(tmp_path, 10, 5, DatagenConfig(), workers=1, progress=False)
    with h5py.File(path, "r+") as f:  # as if killed after 4 scenes, mid-way through a block
        rows = int(np.sum(f["index"][:] < 4))
        f.attrs["written"] = rows
        f.attrs["scenes_written"] = 4
        f["qpos"][rows:] = 0
        f.attrs.pop("complete")
    run(tmp_path, 10, 5, DatagenConfig(), workers=1, progress=False)
    resumed, whole = _read(path), _read(one_shard)
    for k in whole:
        np.testing.assert_array_equal(resumed[k], whole[k])
    with h5py.File(path) as f:
        assert f.attrs["complete"]


def test_refuses_to_mix_runs(one_shard):
    with pytest.raises(InputError, match="another run"):
        run(one_shard.parent, 10, 99, DatagenConfig(), workers=1, progress=False)


def test_rebuild_from_seed(one_shard):
    d = _read(one_shard)
    with h5py.File(one_shard) as f:
        cfg = DatagenConfig.from_json(f.attrs["config"])
    k = int(np.flatnonzero(d["mode"] > 0)[0]) if (d["mode"] > 0).any() else 3
    row = rebuild(int(d["seed"][k]), cfg, mode=int(d["mode"][k]))
    assert row["scene"] == d["scene"][k]
    np.testing.assert_array_equal(row["actions"].astype(np.float32), d["actions"][k])
    np.testing.assert_array_equal(row["tof_depth"], d["tof_depth"][k])


def test_exo_images(tmp_path):
    path = run(tmp_path, 2, 0, DatagenConfig(exo=True, mix=(0, 0, 1)), workers=1, progress=False)
    with h5py.File(path) as f:  # free motion: one row per scene
        assert f["exo_depth"].shape == (2, 4, 45, 80) and list(f.attrs["exo_size"]) == [80, 45]


def test_mix_is_respected():
    f = SampleFactory(DatagenConfig(mix=(0, 1, 0)))
    assert {f.sample(s)["strategy"] for s in range(3)} == {ESTOP}


def test_reader_rejects_foreign_and_corrupt_files(tmp_path, one_shard):
    bad = tmp_path / "shard-00000-of-00001.h5"
    bad.write_bytes(b"not hdf5 at all")
    with pytest.raises(InputError, match="not a readable HDF5 file"):
        DatasetReader(bad)
    blob = one_shard.read_bytes()
    bad.write_bytes(blob[: len(blob) // 3])  # a shard cut short (disk full, copy interrupted)
    with pytest.raises(InputError, match="not a readable HDF5 file"):
        DatasetReader(bad)
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["x"] = [1]
    with pytest.raises(InputError, match="not an ARMOR dataset shard"):
        DatasetReader(other)
    with pytest.raises(InputError, match="no such"):
        DatasetReader(tmp_path / "missing")
    mismatch = tmp_path / "m"
    run(mismatch, 4, 1, DatagenConfig(mix=(1, 0, 0)), shard=(0, 2), workers=1, progress=False)
    run(mismatch, 4, 1, DatagenConfig(mix=(0, 0, 1)), shard=(1, 2), workers=1, progress=False)
    with pytest.raises(InputError, match="not mergeable"):
        DatasetReader(mismatch)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.binary(max_size=3000))
def test_reader_fuzz(tmp_path, data):
    p = tmp_path / "fuzz.h5"
    p.write_bytes(b"\x89HDF\r\n\x1a\n" + data)
    with pytest.raises(InputError) as e:
        DatasetReader(p)
    assert "\n" not in str(e.value)


def test_reader_read_rows(one_shard):
    with DatasetReader(one_shard) as r:
        rows = r.read(["qpos", "scene"], [7, 2, 7])
        whole = r.column("qpos")
        np.testing.assert_array_equal(rows["qpos"], whole[[7, 2, 7]])
        assert len(rows["scene"]) == 3
        parts = [r.indices(s) for s in SPLITS]
        assert sum(len(p) for p in parts) == len(r)
        firsts = [r.indices(s, one_per_scene=True) for s in SPLITS]
        assert sum(len(p) for p in firsts) == int((r.column("mode") == 0).sum())


def test_splits_by_seed():
    seeds = np.arange(40000)
    code = split_code(seeds, np.full(seeds.shape, AVOIDANCE), np.ones(seeds.shape))
    share = np.bincount(code, minlength=3) / len(seeds)
    np.testing.assert_allclose(share, [0.90, 0.05, 0.05], atol=0.01)
    # test holds only avoidance samples with obstacles
    free = split_code(seeds, np.full(seeds.shape, FREE), np.zeros(seeds.shape))
    assert not (free == 2).any()
    empty_avoid = split_code(seeds, np.full(seeds.shape, AVOIDANCE), np.zeros(seeds.shape))
    assert not (empty_avoid == 2).any()


@given(st.integers(-(2**63), 2**63 - 1))
def test_split_of_is_a_function_of_the_seed(seed):
    s = split_of(seed)
    assert s in SPLITS and split_of(seed) == s
    assert split_of(seed, ESTOP) in ("train", "val")


def test_cli_datagen_and_errors(tmp_path, capsys):
    assert cli_main(["datagen", "--count", "2", "--seed", "3", "--out", str(tmp_path), "--workers", "1",
                     "--no-progress", "--mix", "0,0,1"]) == 0
    assert (tmp_path / "shard-00000-of-00001.h5").exists()
    assert cli_main(["datagen", "--count", "2", "--out", str(tmp_path), "--shard", "3/2"]) == 2
    assert "--shard 3/2" in capsys.readouterr().err
    assert cli_main(["datagen", "--count", "2", "--out", str(tmp_path / "x"), "--mix", "1,-1,0"]) == 2
    with pytest.raises(SystemExit):
        cli_main(["datagen", "--count", "2", "--out", str(tmp_path), "--mix", "1,2"])


def test_reading_a_shard_being_written_fails_clearly(tmp_path):
    import multiprocessing as mp

    from armor_train.dataset import ShardSchema, ShardWriter

    w = ShardWriter(tmp_path / "shard-00000-of-00001.h5", ShardSchema(chunk=15), {"hash": "x"}, 4)
    try:
        ctx = mp.get_context("spawn")
        with ctx.Pool(1) as pool:
            msg = pool.apply(_try_read, (str(tmp_path),))
        assert "open for writing" in msg
    finally:
        w.close()


def _try_read(path):
    try:
        DatasetReader(path)
    except InputError as e:
        return str(e)
    return "opened"


def test_stats_command(one_shard, tmp_path, capsys):
    png, js = tmp_path / "s.png", tmp_path / "s.json"
    assert cli_main(["stats", str(one_shard.parent), "--png", str(png), "--json", str(js), "--samples", "2"]) == 0
    out = capsys.readouterr().out
    assert "straight joint-space line" in out and "more than one expert" in out
    st = json.loads(js.read_text())
    d = _read(one_shard)
    first = d["mode"] == 0
    assert st["rows"] == len(d["seed"]) and st["scenes"] == 10
    avoid = st["per_strategy"]["avoidance"]
    scenes = first & (d["strategy"] == AVOIDANCE)
    assert avoid["scenes"] == scenes.sum()
    assert avoid["straight_line_collides"] == pytest.approx(np.mean(d["straight_clearance"][scenes] < 0))
    assert avoid["multimodal_scenes"] == pytest.approx(np.mean(d["n_modes"][scenes] > 1))
    assert avoid["clearance_m"]["p0"] == pytest.approx(d["clearance"][d["strategy"] == AVOIDANCE].min(), abs=1e-6)
    assert png.stat().st_size > 10_000
    assert cli_main(["stats", str(tmp_path / "missing")]) == 2
    assert "no such" in capsys.readouterr().err


def test_independent_checker_agrees_with_the_generator(one_shard):
    """Pinocchio + Coal on the URDF (tests/training/sim/independent_check.py), an implementation
    independent of the generator: the URDF geometry keeps at least the clearance the generator's rule
    measured on the sphere model that covers it (generator v5), and every straight line that
    collides on the URDF collides under the rule too."""
    import independent_check as ic

    from armor_runtime.robot.model import RobotModel

    rows, attrs = ic.load_rows(one_shard)
    robot = RobotModel.load()
    checker = ic.Checker(robot.urdf_path, json.loads(attrs["joint_names"]))
    np.testing.assert_allclose(checker.vlim, robot.velocity_limit)
    res = ic.check_rows(checker, rows, float(attrs["rate_hz"]))
    d = _read(one_shard)
    has = np.isfinite(d["clearance"])
    assert np.all(res["clearance"][has] >= d["clearance"][has] - 2e-3)  # between the rule's check points
    assert np.all(res["clearance"][has] > 0)
    assert np.all(np.isinf(res["clearance"][~has]))
    sc = d["straight_clearance"]
    fin = np.isfinite(sc)
    assert np.all(sc[fin][res["straight"][fin] < 0] < 0)
    assert not res["self"].any() and np.all(res["speed"] <= 1.0 + 1e-6)
    inside = json.dumps({"obstacles": [{"kind": "sphere", "pos": [0.0, 0.0, 0.0], "quat": [1, 0, 0, 0],
                                        "size": [0.03]}]})  # inside the torso
    assert checker.path_clearance(np.zeros((1, 14)), checker.obstacles(inside)) < -0.03


def test_importing_the_simulator_starts_no_gl_library_probe():
    """MuJoCo's OpenGL renderer is never used: pyGLFW, which probes its libraries in subprocesses at
    import (a Ctrl-C then left one printing a BrokenPipeError traceback), is not loaded; a user's own
    MUJOCO_GL is kept."""
    import os
    import subprocess
    import sys

    code = "import os, sys, armor_train.sim.simulator; print('glfw' in sys.modules, os.environ['MUJOCO_GL'])"
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    got = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert got.stdout.split() == ["False", "disable"]
    code = "import os, armor_train; print(os.environ['MUJOCO_GL'])"
    got = subprocess.run([sys.executable, "-c", code], env={**env, "MUJOCO_GL": "egl"}, capture_output=True,
                         text=True, check=True)
    assert got.stdout.strip() == "egl"


def test_a_ctrl_c_while_the_pool_starts_is_held_back_not_lost(monkeypatch):
    """The workers' start takes seconds on a busy machine; a Ctrl-C then used to be ignored, and the
    run went on to its end. It is now raised once the pool is up, and the pool is stopped; also one
    that comes while the fork server is forked, with SIGINT blocked so that it and its forks, the
    workers, start deaf to it."""
    import multiprocessing as mp
    import os
    import signal
    from multiprocessing import forkserver

    from armor_train.datagen import _start_pool

    class Pool:
        stopped = False

        def terminate(self):
            Pool.stopped = True

        def join(self):
            pass

    class Ctx:
        def get_start_method(self):
            return "forkserver"

        def Pool(self, *args, **kwargs):  # noqa: N802 - multiprocessing's name
            os.kill(os.getpid(), signal.SIGINT)  # the user's Ctrl-C, mid-start
            return Pool()

    before = signal.getsignal(signal.SIGINT)
    with pytest.raises(KeyboardInterrupt):
        _start_pool(Ctx(), 2, ())
    assert Pool.stopped and signal.getsignal(signal.SIGINT) is before
    assert signal.SIGINT not in signal.pthread_sigmask(signal.SIG_BLOCK, set())  # unblocked again
    server = forkserver._forkserver._forkserver_pid  # only _start_pool starts one in this code base
    status = Path(f"/proc/{server}/status").read_text().splitlines()
    blocked = int(next(line for line in status if line.startswith("SigBlk:")).split()[1], 16)
    assert blocked & (1 << (signal.SIGINT - 1))  # the fork server, so each worker from birth, blocks Ctrl-C

    class Starting(Ctx):  # a Ctrl-C while the fork server is forked (SIGINT blocked there) is held back too
        def Pool(self, *args, **kwargs):  # noqa: N802
            return Pool()

    def ensure_running():
        os.kill(os.getpid(), signal.SIGINT)
        forkserver._forkserver.ensure_running()

    Pool.stopped = False
    with monkeypatch.context() as m:  # undone even if the test fails here
        m.setattr(forkserver, "ensure_running", ensure_running)
        with pytest.raises(KeyboardInterrupt):
            _start_pool(Starting(), 2, ())
    assert Pool.stopped and signal.getsignal(signal.SIGINT) is before

    class Quiet(Ctx):
        def Pool(self, *args, **kwargs):  # noqa: N802
            return Pool()

    Pool.stopped = False
    assert isinstance(_start_pool(Quiet(), 2, ()), Pool) and not Pool.stopped  # no Ctrl-C: the pool runs
    # and a real pool still starts and works under the held-back handler
    with _start_pool(mp.get_context("forkserver"), 1, (DatagenConfig().to_json(), True, os.getpid())) as pool:
        assert pool.apply(os.getpid) != os.getpid()
    assert signal.getsignal(signal.SIGINT) is before


def test_sigterm_and_ctrl_c_stop_cleanly_and_the_run_resumes(tmp_path):
    """A scheduler's SIGTERM (to the parent) and Ctrl-C (SIGINT to the whole process group), also
    while the worker pool starts, end datagen with exit 143 / 130 and no traceback from the parent,
    the workers or any child; the same command then completes the shard."""
    import os
    import signal
    import subprocess
    import sys
    import time

    cmd = [sys.executable, "-m", "armor_train.cli", "datagen", "--count", "400", "--seed", "2", "--out",
           str(tmp_path), "--workers", "2", "--no-progress"]
    shard = tmp_path / "shard-00000-of-00001.h5"
    # first a Ctrl-C as the new shard appears (the pool is starting; later runs find the shard at once)
    for code, stop, wait in ((130, lambda p: os.killpg(p.pid, signal.SIGINT), 0),
                             (143, lambda p: p.send_signal(signal.SIGTERM), 2),
                             (130, lambda p: os.killpg(p.pid, signal.SIGINT), 2)):
        p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
        t0 = time.monotonic()
        while not shard.exists() and p.poll() is None and time.monotonic() - t0 < 120:
            time.sleep(0.05)  # the shard exists once the run has started (and handles the signals)
        time.sleep(wait)
        stop(p)
        out, err = p.communicate(timeout=60)
        if p.returncode == 0 and wait:  # finished before the signal on a fast machine: nothing to interrupt
            pytest.skip("the run finished before the signal")
        assert p.returncode == code, err
        assert "Traceback" not in err
    assert subprocess.run(cmd, capture_output=True, text=True).returncode == 0
    with DatasetReader(tmp_path) as r:
        assert len(np.unique(r.column("seed"))) == 400
        np.testing.assert_array_equal(np.unique(r.column("index")), np.arange(400))


def test_line_experts_leave_the_straight_line_only_by_a_detour_round_the_blocker(tmp_path):
    """``--avoidance-path line``: an avoidance expert is the straight joint-space line plus one smooth
    detour (shoulder and elbow joints, zero at both ends), so the scene alone sets how it leaves the
    line; the default run's stored config is v5's, byte for byte."""
    from armor_train.sim.experts import ExpertConfig, detour_profile

    with pytest.raises(ValueError, match="avoidance_path"):
        ExpertConfig(avoidance_path="spline")
    default = DatagenConfig()
    assert "avoidance_path" not in default.to_json()  # older shards still resume
    line = DatagenConfig(mix=(1.0, 0.0, 0.0), expert=ExpertConfig(avoidance_path="line"))
    assert DatagenConfig.from_json(line.to_json()) == line and DatagenConfig.from_json(default.to_json()) == default
    factory = SampleFactory(line)
    bump = detour_profile(line.expert.chunk)[1:, 0]
    seen = 0
    for seed in range(6):
        for row in factory.samples(seed):
            if row["strategy"] != AVOIDANCE or row["fallback"]:
                continue
            k = line.expert.chunk
            q0, goal = row["qpos"].astype(float), row["goal"].astype(float)
            dev = row["actions"].astype(float) - (q0 + np.arange(1, k + 1)[:, None] / k * (goal - q0))
            delta = dev[k // 2 - 1] / bump[k // 2 - 1]
            np.testing.assert_allclose(dev, bump[:, None] * delta[None], atol=2e-5)  # one detour, nothing else
            assert np.abs(delta[[4, 5, 6, 11, 12, 13]]).max() < 2e-5  # the wrists stay on the line
            seen += 1
    assert seen >= 3
    from armor_train.stats import dataset_stats, format_stats

    run(tmp_path, 8, 3, line, workers=1, progress=False)  # the file says which experts it holds
    st = dataset_stats(tmp_path, admission_rows=0)
    assert st["avoidance_path"] == "line" and "--avoidance-path line" in format_stats(st).splitlines()[0]


def test_least_choice_experts_take_the_smallest_detour_that_clears_the_finished_scene():
    """``--avoidance-choice least``: one expert per scene, the path itself or the first detour of the
    fixed library, by size, that the rule passes on the stored scene and that is feasible; every
    smaller one is blocked or infeasible. A function of the start, the goal and the scene."""
    from armor_runtime.robot import clearance as rule
    from armor_train.sim.experts import ExpertConfig, detour_library, detour_profile, swept_gaps

    with pytest.raises(ValueError, match="avoidance_choice"):
        ExpertConfig(avoidance_choice="nearest")
    cfg = ExpertConfig(avoidance_path="line", avoidance_choice="least", least_library=24)
    config = DatagenConfig(mix=(1.0, 0.0, 0.0), expert=cfg)
    assert DatagenConfig.from_json(config.to_json()) == config
    factory = SampleFactory(config)
    lib = detour_library(24, cfg.detour)
    order = [np.zeros(14), *lib[np.argsort(np.abs(lib).sum(1), kind="stable")]]
    bump = detour_profile(cfg.chunk)
    seen = 0
    for seed in range(8):
        rows = factory.samples(seed)
        row = rows[0]
        if row["strategy"] != AVOIDANCE or row["fallback"]:
            continue
        assert len(rows) == 1 and row["n_modes"] == 1
        q0, goal = row["qpos"].astype(float), row["goal"].astype(float)
        line = q0 + np.linspace(0, 1, cfg.chunk + 1)[:, None] * (goal - q0)
        obstacles = Scene.from_json(row["scene"]).obstacles
        path = np.concatenate([q0[None], row["actions"].astype(float)])
        hit = [k for k, d in enumerate(order) if np.abs(line + bump * d - path).max() < 1e-4]
        assert hit, "the expert is the line or one of the library's detours"
        for d in order[:hit[0]]:  # every smaller one: blocked by the scene, or not feasible
            cand = line + bump * d
            assert not rule.is_clear(swept_gaps(factory.sim.robot, obstacles, cand, cfg.substeps).min(),
                                     cfg.clearance_min) or not factory.expert._feasible(cand)
        seen += 1
    assert seen >= 3
