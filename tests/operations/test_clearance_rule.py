"""One definition of "clear" (issue #26): only ``armor_runtime.robot.clearance.is_clear`` compares a
distance with a clearance margin; every user (generator, ranker, executor re-check, recovery,
evaluation, admission) calls it. This test fails when a module writes its own comparison again."""

import re
from pathlib import Path

import numpy as np

from armor_runtime.robot import clearance

ROOT = Path(__file__).resolve().parents[2]
SOURCES = [p for d in ("host/armor_runtime", "training/armor_train") for p in (ROOT / d).rglob("*.py")]
# a comparison of something called sdf/clearance/gap with a margin-like name or the margin constants
_DIST = r"(sdf|clearance|gap|gaps|worst|dist|clear)\w*(\[[^\]]*\])?(\.min\(\w*\))?"
_MARGIN = r"[\w.]*(clearance_m|clearance_min|estop_margin|margin|MARGIN_M|self\.clearance)\b"
COMPARE = re.compile(rf"{_DIST}\s*(>|>=|<|<=)\s*{_MARGIN}")


def test_only_the_clearance_module_compares_a_distance_with_the_margin():
    offenders = []
    for path in SOURCES:
        if path.name == "clearance.py":
            continue
        for n, line in enumerate(path.read_text().splitlines(), 1):
            code = line.split("#")[0]
            if COMPARE.search(code):
                offenders.append(f"{path.relative_to(ROOT)}:{n}: {line.strip()}")
    assert not offenders, "a second definition of clear:\n" + "\n".join(offenders)


def test_the_pattern_would_catch_a_second_definition():
    assert COMPARE.search("clear = min_sdf > self.clearance")
    assert COMPARE.search("ok = sdf > margin")
    assert COMPARE.search("keep = worst >= cfg.clearance_min")
    assert COMPARE.search("bad = dist < cfg.estop_margin")
    assert not COMPARE.search("clear = is_clear(min_sdf, self.clearance)")


def test_users_import_the_rule():
    users = ["host/armor_runtime/planning/ranker.py", "host/armor_runtime/planning/recovery.py",
             "training/armor_train/sim/experts.py", "training/armor_train/admission.py"]
    for u in users:
        text = (ROOT / u).read_text()
        assert "clearance" in text and ("robot import clearance" in text or "robot.clearance import" in text
                                        or "planning.ranker import" in text), u


def test_densified_poses_cover_the_segment_from_the_current_pose():
    q_now = np.zeros(3)
    chunk = np.array([[1.0, 0, 0], [2.0, 0, 0]])
    np.testing.assert_allclose(clearance.driven(q_now, chunk, 2)[:, 0], [0.5, 1.0, 1.5, 2.0])
    np.testing.assert_allclose(clearance.intermediate(q_now, chunk, 2)[:, 0], [0.5, 1.5])
    np.testing.assert_allclose(clearance.driven(None, chunk, 2)[:, 0], [1.0, 1.5, 2.0])
    assert clearance.is_clear(0.0201, 0.02) and not clearance.is_clear(0.02, 0.02)
