"""The built-in motion generator and the coverage tool."""

import json

import numpy as np
import pytest

from armor_train.cli import main as cli_main
from armor_train.coverage import _visible, coverage_report, in_frustum, limb_frustum_coverage
from armor_train.motions.generator import MotionGenerator, min_jerk


@pytest.fixture(scope="module")
def gen(sim_noexo):
    return MotionGenerator(sim_noexo.robot, sim_noexo.self_collisions)


@pytest.mark.parametrize("seed", range(4))
def test_generated_motions_are_smooth_limited_and_collision_free(gen, sim_noexo, seed):
    q = gen.generate(np.random.default_rng(seed), 5.0)
    robot = sim_noexo.robot
    assert q.shape[1] == 14 and len(q) >= 76
    assert np.all(q >= robot.lower) and np.all(q <= robot.upper)
    vel = np.abs(np.diff(q, axis=0)) * 15
    assert np.all(vel <= robot.velocity_limit * gen.speed_fraction + 1e-6)  # time-scaled below the limits
    assert not sim_noexo.self_collisions(q).any()
    assert np.ptp(q, axis=0).max() > 0.3  # it actually moves


def test_generator_is_seeded(gen):
    a = gen.generate(np.random.default_rng(9), 3.0)
    b = gen.generate(np.random.default_rng(9), 3.0)
    np.testing.assert_array_equal(a, b)


def test_min_jerk_profile():
    s = np.linspace(0, 1, 101)
    p = min_jerk(s)
    assert p[0] == 0 and p[-1] == 1 and np.all(np.diff(p) >= 0)
    v = np.gradient(p, s)
    assert v[0] == pytest.approx(0, abs=1e-3) and v[50] == pytest.approx(1.875, rel=1e-3)


def test_visibility_geometry(sim):
    """A point on a free sensor's axis is seen; one behind it or outside its field of view is not."""
    sim.set_joints(np.array([-0.26, 0.15, 0, -0.5, 0, 0, 0, -0.26, -0.15, 0, -0.5, 0, 0, 0]))
    r, t = sim.sensor_poses("tof")
    sub = sim.tof_subrays()
    s = int(np.flatnonzero(np.all(np.isnan(sub), axis=(1, 2)))[0])
    ahead = t[s] + r[s][:, 2] * 0.3
    behind = t[s] - r[s][:, 2] * 0.3
    aside = t[s] + r[s] @ np.array([0.3, 0, 0.1])  # 71 deg off axis: outside 45 deg
    pts = np.stack([ahead, behind, aside])
    sites, excl = sim.sensor_sites("tof")
    seen = _visible(sim, sites[s:s + 1], excl[s:s + 1],
                    lambda k: sim.constellation.sensors[s].optics, pts)
    assert seen.tolist() == [True, False, False]


def test_coverage_report_and_cli(tmp_path, sim):
    rep = coverage_report(2, 40, (0.05, 0.2), seed=1, sim=sim)
    for r in ("tof40", "d435x4"):
        assert 0 < rep["rigs"][r]["total"] < 1
        assert set(rep["rigs"][r]["per_link"]) == set(rep["links"])
    from armor_train.coverage import ARM_LINK_WORDS

    arm_links = {n for n, ln in sim.robot.urdf.links.items() if ln.collisions and any(w in n for w in ARM_LINK_WORDS)}
    assert any("left_upper_arm" in ln for ln in rep["links"]) and set(rep["links"]) == arm_links  # from the URDF
    png, js, limbs = tmp_path / "c.png", tmp_path / "c.json", tmp_path / "l.png"
    assert cli_main(["coverage", "--poses", "1", "--points", "20", "--png", str(png), "--json", str(js),
                     "--limb-motions", "3", "--limb-png", str(limbs)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and limbs.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    doc = json.loads(js.read_text())
    assert set(doc["rigs"]) == {"tof40", "d435x4"} and 0 < doc["limb_frustum"]["total"] <= 1
    assert cli_main(["coverage", "--limb-motions", "0"]) == 2
    assert cli_main(["coverage", "--shell", "0.3,0.1"]) == 2


def test_coverage_writes_only_where_it_was_pointed(tmp_path, monkeypatch):
    """Without --limb-png the limb picture goes beside --png, never into ./build of the working folder."""
    work, out = tmp_path / "work", tmp_path / "out"
    work.mkdir()
    monkeypatch.chdir(work)
    assert cli_main(["coverage", "--poses", "1", "--points", "10", "--limb-motions", "1",
                     "--png", str(out / "c.png")]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["c.png", "c_limbs.png"]
    assert list(work.iterdir()) == []


def test_motions_curve_and_change_speed(gen, robot):
    """Generator v4: inside one-second windows the joint path leaves its straight chord (via-poses
    and a spline, not straight segments) and the speed varies within the window."""
    rng = np.random.default_rng(4)
    bends, speed_ratio = [], []
    for _ in range(12):
        q = gen.generate(rng, 3.0)
        s = int(rng.integers(0, len(q) - 16))
        w = q[s:s + 16]
        chord = w[0] + np.linspace(0, 1, 16)[:, None] * (w[-1] - w[0])
        bends.append(np.abs(w - chord).max())
        v = np.linalg.norm(np.diff(w, axis=0), axis=1)
        speed_ratio.append(v.max() / max(v.min(), 1e-6))
    assert np.median(bends) > 0.1  # rad off the straight joint-space line
    assert np.median(speed_ratio) > 2  # fastest step at least twice the slowest


def test_frustum_geometry(sim):
    """On the axis inside the depth range: in; behind, too near, or past half the field of view: out."""
    robot, exo = sim.robot, sim.exo
    q = np.zeros((1, 14))
    r, t = exo.sensor_poses(robot, q)
    r, t = r[0, 1], t[0, 1]
    rays = {"axis 1 m": (0, 0, 1.0), "behind": (0, 0, -1.0), "too near": (0, 0, 0.2),
            "40 deg right": (np.tan(np.deg2rad(40)), 0, 1.0), "47 deg right": (np.tan(np.deg2rad(47)), 0, 1.0),
            "26 deg down": (0, np.tan(np.deg2rad(26)), 1.0), "32 deg down": (0, np.tan(np.deg2rad(32)), 1.0)}
    pts = np.array([t + r @ np.array(v) for v in rays.values()])
    flags = in_frustum(exo, robot, q, pts[None])[0, :, 1]
    assert dict(zip(rays, flags.tolist())) == {"axis 1 m": True, "behind": False, "too near": False,
                                               "40 deg right": True, "47 deg right": False,
                                               "26 deg down": True, "32 deg down": False}


def _rig(tmp_path, sim, height, distance):
    import importlib.util
    from pathlib import Path

    from armor_runtime.sensors.constellation import load_constellation

    path = Path(__file__).resolve().parents[3] / "scripts" / "make_constellations.py"
    spec = importlib.util.spec_from_file_location("make_constellations", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = tmp_path / f"exo_{height}_{distance}.toml"
    mod.exo(height, distance, path=out)
    return load_constellation(out, sim.robot)


def test_shipped_exo_rig_frames_the_data_hands_and_elbows(sim, tmp_path):
    """The issue's criterion: >= 90 % of the generator's hand and elbow positions in some camera's frustum.

    The previous placement (1 m out at 0.30 m) misses almost half of the hands, so the test can fail.
    """
    rep = limb_frustum_coverage(sim, n_motions=60, seed=3)
    assert rep["poses"] > 3000
    assert rep["hand"] >= 0.9 and rep["elbow"] >= 0.9
    old = limb_frustum_coverage(sim, constellation=_rig(tmp_path, sim, 0.30, 1.0), n_motions=60, seed=3)
    assert old["hand"] < 0.7
    from armor_runtime.sensors.fingerprint import content_hash

    mod_rig = _rig(tmp_path, sim, 0.55, 0.80)  # the script's defaults reproduce the shipped file
    assert content_hash(sim.robot, mod_rig) == content_hash(sim.robot, sim.exo)
