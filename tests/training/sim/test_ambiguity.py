"""The bounds on what looking could win (armor_train.ambiguity), on rows built by hand: an expert made from
the library itself, a second mode beside it, and images that show nothing or a wall on the line."""

import numpy as np
import pytest

from armor_runtime.robot.model import RobotModel
from armor_train.ambiguity import ambiguity, format_ambiguity, observation_groups
from armor_train.dataview import straight_line
from armor_train.sim.experts import ExpertConfig, detour_library, detour_profile
from armor_train.sim.scene import Obstacle, Scene
from armor_train.strategies import AVOIDANCE, FREE


class Rows:
    """A stand-in for an open DatasetReader: ``read(names, rows)`` over in-memory columns."""

    def __init__(self, **cols):
        self.cols = cols

    def read(self, names, rows):
        return {n: self.cols[n][rows] for n in names}


@pytest.fixture(scope="module")
def robot():
    return RobotModel.load()


EMPTY = Scene()


def rows_from(experts, q, goal, valid=False, scene=EMPTY):
    """One observation (start ``q``, ``goal``) with the given expert chunks as its modes, blind images."""
    n = len(experts)
    return Rows(qpos=np.repeat(q[None], n, 0), goal=np.repeat(goal[None], n, 0), actions=np.stack(experts),
                tof_depth=np.full((n, 40, 8, 8), 1.0, np.float32), tof_valid=np.full((n, 40, 8, 8), valid),
                scene=np.array([scene.to_json()] * n))


def test_the_library_is_the_generators_detour_family():
    lib = detour_library(30, (0.3, 0.8))
    assert lib.shape == (30, 14)
    np.testing.assert_array_equal(lib, detour_library(30, (0.3, 0.8)))  # seeded: every run measures the same
    for i, d in enumerate(lib):
        arms = ([0], [1], [0, 1])[i % 3]
        for arm in (0, 1):
            size = np.linalg.norm(d[7 * arm: 7 * arm + 4])
            assert (0.3 - 1e-9 <= size <= 0.8 + 1e-9) if arm in arms else size == 0
            assert not d[7 * arm + 4: 7 * arm + 7].any()  # wrists stay on the line
    p = detour_profile(16)  # an even chunk has a pose at mid-chunk
    assert p[0, 0] == 0 and p[-1, 0] == 0 and p.max() == pytest.approx(1.0)  # start and goal stay put


def test_rows_group_by_seed():
    seed = np.array([5, 3, 5, 9, 3, 5])
    groups = observation_groups(seed, np.array([0, 1, 2, 4, 5]))
    assert sorted(map(sorted, map(list, groups))) == [[0, 2, 5], [1, 4]]
    assert observation_groups(seed, np.array([], int)) == []


def test_an_expert_from_the_library_is_found_and_blind_images_rank_nothing(robot):
    q = np.zeros(14)
    q[[1, 8]] = 0.3, -0.3  # arms a little out from the body
    goal = q.copy()
    goal[[0, 3]] += 0.5, -0.4
    k = ExpertConfig().chunk
    line = straight_line(q, goal, k)
    lib = detour_library(12, ExpertConfig().detour)
    bump = detour_profile(k)[1:]
    expert = line + bump * lib[4]
    other = line + bump * lib[7]
    ds = rows_from([expert, other], q, goal)
    a = ambiguity(ds, np.array([AVOIDANCE, AVOIDANCE]), np.array([1, 1]), robot, library=12)
    assert a["observations"] == 1 and a["rows"] == 2 and a["multimodal_observations"] == 1
    assert a["l1_best"] == pytest.approx(0.0, abs=1e-12)  # each expert is one of the library's detours
    # nothing seen: every path is clear, so the runtime's clearance cannot say which the expert took
    assert a["library_clear_share"] == 1.0 and a["straight_clear"] == 1.0
    assert a["l1_best_clear"] == pytest.approx(0.0, abs=1e-12)
    assert a["l1_smallest_clear"] == pytest.approx(a["l1_straight"])  # the line moves least
    two = np.abs(expert - other).mean()
    assert a["l1_mode_median"] == pytest.approx(two / 2)  # the median of two modes is their mean
    assert a["ratio_mode_median"] == pytest.approx(a["l1_mode_median"] / a["l1_straight"])
    text = "\n".join(format_ambiguity(a))
    assert "1 avoidance observations, 2 rows, 1 with several experts" in text and "100.0% clear" in text


def test_only_avoidance_rows_count_and_the_bounds_order(robot):
    q = np.zeros(14)
    goal = q + 0.2
    k = ExpertConfig().chunk
    expert = straight_line(q, goal, k) + 0.05
    ds = rows_from([expert, expert], q, goal, valid=True)  # every zone at 1 m: something seen
    assert ambiguity(ds, np.array([FREE, FREE]), np.array([1, 2]), robot) == {}
    a = ambiguity(ds, np.array([AVOIDANCE, FREE]), np.array([1, 2]), robot, library=24)
    assert a["rows"] == 1 and a["l1_mode_median"] == 0.0  # one expert: the z = 0 chunk can be it
    assert a["l1_best"] <= a["l1_best_clear"] <= a["l1_smallest_clear"] + 1e-12
    assert a["l1_best"] <= a["l1_straight"] and 0 <= a["library_clear_share"] <= 1


def test_the_true_scene_check_refuses_the_blocked_line_and_passes_a_detour_round_it(robot):
    from armor_train.ambiguity import true_clear

    q = np.zeros(14)
    q[[1, 8]] = 0.3, -0.3
    goal = q.copy()
    goal[[0, 3]] += 1.0, -0.8  # the left hand travels 30 cm
    k = ExpertConfig().chunk
    line = straight_line(q, goal, k)
    from armor_runtime.robot import clearance as rule

    def ball(c):
        return Obstacle("sphere", tuple(float(v) for v in c), (1.0, 0.0, 0.0, 0.0), (0.02,))

    # a small ball on a sphere of the arm at mid-reach, the one farthest from the start and goal poses
    ends = np.stack([q, goal])
    at = max(robot.sphere_centers(line[k // 2]),
             key=lambda c: rule.sphere_gaps(robot, ends, [ball(c).signed_distance]).min())
    scene = Scene((ball(at),))
    lib = detour_library(48, ExpertConfig().detour)
    cands = np.concatenate([line[None], line[None] + detour_profile(k)[1:][None] * lib[:, None, :]])
    clear = true_clear(robot, q, cands, scene.to_json())
    assert not clear[0] and clear[1:].any() and not clear[1:].all()
    assert true_clear(robot, q, cands, Scene().to_json()).all()  # nothing there: everything passes
    expert = cands[1 + np.flatnonzero(clear[1:])[0]]
    a = ambiguity(rows_from([expert], q, goal, scene=scene), np.array([AVOIDANCE]), np.array([1]), robot, library=48)
    assert a["straight_clear_true"] == 0.0 and a["l1_best_clear_true"] == pytest.approx(0.0, abs=1e-12)
    assert a["library_clear_share_true"] == pytest.approx(clear[1:].mean())
    assert "on the true obstacles" in "\n".join(format_ambiguity(a))
