"""The CI-sized evaluation (issue #12): every method x rig x family runs through the runtime's
tick and command path, no executed trajectory breaks the velocity limits, the report has the
paper's structure, and the shipped example scene file runs. The full evaluation is `make eval`."""

import re
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco")
pytest.importorskip("ompl")

from armor_runtime.core.joints import JointHistory  # noqa: E402
from armor_runtime.planning.policy import DEFAULT_MODEL  # noqa: E402
from armor_runtime.planning.tick import Runtime  # noqa: E402
from armor_train.cli import main  # noqa: E402
from armor_train.evaluation.families import FAMILIES  # noqa: E402
from armor_train.evaluation.methods import METHODS, NAMES, PERCEIVING, runtime_config, snapshot  # noqa: E402
from armor_train.evaluation.metrics import speed_ratio  # noqa: E402
from armor_train.evaluation.report import plot, write_report  # noqa: E402
from armor_train.evaluation.runner import EvalConfig, build_methods, evaluate  # noqa: E402
from armor_train.evaluation.testset import regenerate  # noqa: E402
from armor_train.sim.simulator import Simulator  # noqa: E402

EXAMPLE = Path(__file__).resolve().parents[2] / "docs" / "examples" / "scenes.json"
SMALL = dict(sequences=1, families=FAMILIES, family_sequences=1, horizon=8, candidates=4, sampling_time_s=0.05)


@pytest.fixture(scope="module")
def result(exo_model_path, shipped_model_mismatch):
    if not DEFAULT_MODEL.exists():
        pytest.fail(f"shipped model missing: {DEFAULT_MODEL}")
    stale = shipped_model_mismatch(DEFAULT_MODEL)
    if stale:
        pytest.skip(stale)
    cfg = EvalConfig(data=None, models={"ego": DEFAULT_MODEL, "exo": exo_model_path}, **SMALL)
    return evaluate(cfg)


def test_every_method_rig_family_and_mode_ran(result):
    fams = {"test", *FAMILIES}
    assert set(result.families) == fams
    for f in fams:
        for mode in ("open", "closed"):
            got = {(rig, m) for (ff, rig, m, md) in result.cells if ff == f and md == mode}
            assert got == {(r, m) for r in ("ego", "exo") for m in PERCEIVING} | {("-", "straight"), ("-", "hold")}
            assert all(c.n == 1 for (ff, _, _, md), c in result.cells.items() if ff == f and md == mode)


def test_no_executed_trajectory_exceeds_the_velocity_limits(result, robot):
    worst = max(speed_ratio(robot, e.start, e.executed, e.dt) for c in result.cells.values() for e in c.episodes)
    assert 0.05 < worst <= 1.0 + 1e-9
    # the check can fail: the same start with a target far away in one step
    e = next(iter(result.cells.values())).episodes[0]
    assert speed_ratio(robot, e.start, e.start[None] + 0.5, e.dt) > 1.0


def test_closed_loop_runs_the_horizon_and_open_loop_a_whole_command(result):
    for (_, _, _, mode), c in result.cells.items():
        e = c.episodes[0]
        if mode == "closed":
            assert len(e.executed) == 8
        else:
            assert len(e.executed) >= 15  # at least one chunk; a time-scaled plan may take longer


def test_hold_holds_and_straight_line_goes_straight(result):
    h = result.cells["test", "-", "hold", "open"].episodes[0]
    assert np.allclose(h.executed, h.start) and h.holds == 1 and h.motion_s == 0
    s = result.cells["across", "-", "straight", "open"].episodes[0]
    assert s.score.collided  # the family puts an obstacle across the straight line
    d = s.executed - s.start
    direction = d[-1] / np.linalg.norm(d[-1])
    assert np.allclose(d - (d @ direction)[:, None] * direction, 0, atol=1e-9)


def test_the_evaluation_calls_the_runtimes_tick(robot, tmp_path, model_path):
    """For one snapshot the evaluation's ARMOR-Policy and a runtime built from the defaults send the same command.

    Any model whose hash matches will do (the analytic one: the shipped model waits for
    retraining on the geometry fitted to Fourier's meshes)."""
    sim = Simulator(robot=robot, exo=False)
    cfg = EvalConfig(data=None, models={"ego": model_path}, rigs=("ego",), methods=("armor",), sequences=1)
    methods, _, k, dt = build_methods(cfg, robot, sim)
    _, cols = regenerate(0, 1)
    q0, goal = cols["qpos"][0], cols["goal"][0]
    from armor_train.sim.scene import Scene

    sim.set_scene(Scene.from_json(cols["scene"][0]))
    sim.set_joints(q0)
    depth, valid = sim.tof_depth(np.random.default_rng(0))
    snap = snapshot(depth, valid, 0.0, 3)
    hist = JointHistory()
    hist.add(0.0, q0)
    ours = methods["ego", "armor"].decide(snap, hist, goal, 0.0).command
    reference = Runtime.from_config(runtime_config(model_path, None, 32), check_deadline=False)
    theirs = reference.tick(snap, hist, goal, 0.0).command
    assert ours.hold == theirs.hold and ours.candidate == theirs.candidate
    np.testing.assert_array_equal(ours.positions, theirs.positions)
    assert speed_ratio(robot, q0, ours.positions, dt) <= 1.0 + 1e-9  # Safety.clamp ran
    rt = methods["ego", "armor"].runtime
    from armor_runtime.planning.ranker import Ranker

    default_kind = Ranker(robot).kind  # the runtime's default ("auto": the compiled kernel where numba is)
    assert rt.planner.candidates == 32 and rt.ranker.kind == default_kind and k == 15
    assert not rt.refiner.enabled  # the paper's row: refinement is its own row (issue #27)


def test_the_refinement_rows_are_the_tick_with_refine_on_and_the_line_for_the_policy(robot, model_path):
    """Issue #27: "ARMOR-Policy + refinement" is the runtime with [refine] on; "straight line +
    refinement" the same with the straight line to the goal as its one candidate and no policy
    in its recovery."""
    sim = Simulator(robot=robot, exo=False)
    cfg = EvalConfig(data=None, models={"ego": model_path}, rigs=("ego",), methods=("armor_refine", "straight_refine"),
                     sequences=1)
    methods, _, k, _ = build_methods(cfg, robot, sim)
    ar, sr = methods["ego", "armor_refine"].runtime, methods["ego", "straight_refine"].runtime
    assert ar.refiner.enabled and sr.refiner.enabled and ar.planner.candidates == 32
    q, goal = np.zeros(14), np.full(14, 0.3)
    line = sr.planner.plan(q, goal, None)
    assert line.shape == (1, k, 14)
    np.testing.assert_allclose(line[0, -1], goal)
    np.testing.assert_allclose(np.diff(line[0], axis=0), np.broadcast_to((goal - q) / k, (k - 1, 14)))
    assert sr.recovery.strategies == ("retreat",)


def test_report_has_every_row_and_the_papers_comparisons(result, tmp_path):
    report = tmp_path / "results.md"
    write_report(result, report, plot(result, tmp_path / "results"), "test")
    text = report.read_text()
    for paper in ("-63.7 %", "+78.7 %", "-31.6 %", "+16.9 %", "26x less", "-19.4 %", "arXiv:2412.00396"):
        assert paper in text
    rows = re.findall(r"^\| (ego|exo|-) \| ([^|]+) \| (\d+) \| \d+ \(", text, flags=re.M)
    assert len(rows) == 2 * 6 * 14  # modes x families x (6 perceiving methods x 2 rigs + 2 baselines)
    assert {m.strip() for _, m, _ in rows} == {NAMES[m] for m in METHODS}
    assert "Contacts by robot part" in text and "collision-free success" in text
    assert (tmp_path / "results" / "results_open.png").stat().st_size > 10_000


def test_cli_runs_the_shipped_example_scene_file(tmp_path):
    out = tmp_path / "r.md"
    saved = tmp_path / "again.json"
    rc = main(["eval", "--scenes", str(EXAMPLE), "--rigs", "ego", "--methods", "act,straight,hold",
               "--modes", "open", "--report", str(out), "--save-scenes", str(saved), "--quiet"])
    assert rc == 0
    text = out.read_text()
    assert "scenes 3" in text and "### scenes: external scene file" in text
    assert len(re.findall(r"^\| (ego|-) \| [^|]+ \| 3 \| ", text, flags=re.M)) == 3  # act, straight, hold
    import json

    assert json.loads(saved.read_text())["sequences"] == json.loads(EXAMPLE.read_text())["sequences"]


def test_cli_refuses_bad_input_with_exit_2(tmp_path, capsys):
    assert main(["eval", "--scenes", str(tmp_path / "none.json"), "--rigs", "ego", "--quiet"]) == 2
    assert "no such scene file" in capsys.readouterr().err
    assert main(["eval", "--families", "cave", "--quiet"]) == 2
    assert main(["eval", "--ego-model", str(tmp_path / "m.onnx"), "--quiet"]) == 2


def test_test_split_is_rebuilt_deterministically():
    a_idx, a = regenerate(0, 2)
    b_idx, b = regenerate(0, 2)
    assert list(a_idx) == list(b_idx) and list(a["scene"]) == list(b["scene"])
    assert (a["qpos"] == b["qpos"]).all()
