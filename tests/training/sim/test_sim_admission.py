"""Generator v5's promise, measured by the runtime itself: the expert chunks the data teach are the
ones the runtime's own perception and ranker would execute from the rows' stored images, and the
straight line, which the blockers cross, mostly is not (armor_train.admission)."""

import json

import h5py
import numpy as np
import pytest

from armor_runtime.robot import clearance
from armor_train.cli import main as cli_main
from armor_train.datagen import DatagenConfig, add_exo, run
from armor_train.dataset import DatasetReader
from armor_train.sim.experts import NOISE_ALLOWANCE_M
from armor_train.stats import dataset_stats
from armor_train.strategies import AVOIDANCE


@pytest.fixture(scope="module")
def v5_set(tmp_path_factory):
    """A small seeded v5 run (the same bytes on every machine), ToF only, avoidance-heavy."""
    out = tmp_path_factory.mktemp("v5")
    run(out, 150, 31, DatagenConfig(mix=(0.8, 0.2, 0.0)), workers=2, progress=False)
    return out


def test_the_runtime_admits_v5_experts_and_refuses_the_straight_line(v5_set):
    st = dataset_stats(v5_set)
    adm = st["admission"]["tof"]
    assert adm["rows"] >= 100
    assert adm["expert_admitted"] >= 0.95  # issue #26's target on a fresh v5 run
    assert adm["straight_admitted"] <= 0.30
    # the allowance the generator keeps covers the perceived points' p95 distance from the surface
    assert adm["point_error_m"]["p95"] <= NOISE_ALLOWANCE_M
    avoid = st["per_strategy"]["avoidance"]
    assert avoid["straight_line_collides"] >= 0.70 and avoid["multimodal_scenes"] >= 0.30
    # clear by margin + allowance, still tight: within 3 cm beyond that
    assert avoid["clearance_m"]["p0"] >= clearance.MARGIN_M + NOISE_ALLOWANCE_M - 1e-6
    assert avoid["clearance_m"]["p50"] <= clearance.MARGIN_M + NOISE_ALLOWANCE_M + 0.03


def test_stats_prints_the_admitted_shares(v5_set, tmp_path, capsys):
    js = tmp_path / "s.json"
    assert cli_main(["stats", str(v5_set), "--png", str(tmp_path / "s.png"), "--json", str(js),
                     "--admission-rows", "40", "--ambiguity-rows", "12"]) == 0
    out = capsys.readouterr().out
    assert "runtime admission (tof, 40 avoidance rows" in out and "straight line admitted" in out
    got = json.loads(js.read_text())
    assert got["admission"]["tof"]["rows"] == 40
    # the bounds on what looking could win, on real v5 rows: a real seen cloud clears some detours, not all
    amb = got["ambiguity"]
    assert amb["observations"] == 12 and amb["rows"] >= 12 and "what looking could win (tof, 12 avoidance" in out
    assert 0 < amb["library_clear_share"] < 1
    assert amb["l1_best"] <= amb["l1_best_clear"] <= amb["l1_smallest_clear"] + 1e-12
    assert amb["l1_mode_median"] < amb["l1_straight"]
    assert cli_main(["stats", str(v5_set), "--admission-rows", "-1"]) == 2
    assert cli_main(["stats", str(v5_set), "--ambiguity-rows", "-1"]) == 2


def test_add_exo_renders_the_same_images_as_inline_exo_and_resumes(tmp_path):
    """``datagen --add-exo`` after a ToF-only run stores exactly what ``--exo`` stores inline, and an
    interrupted pass (partial images, ``exo_written``) continues where it stopped."""
    inline, later = tmp_path / "inline", tmp_path / "later"
    run(inline, 12, 4, DatagenConfig(exo=True), workers=1, progress=False)
    run(later, 12, 4, DatagenConfig(), workers=1, progress=False)
    with DatasetReader(later) as ds:
        assert "exo_depth" not in ds._h5[0]
    shard = next(later.glob("*.h5"))
    add_exo(later, workers=1, block=4, progress=False)
    with h5py.File(shard, "r+") as f:  # undo the last rows as an interrupted pass would have left them
        f.move("exo_depth", "exo_depth.partial")
        f.move("exo_valid", "exo_valid.partial")
        f["exo_depth.partial"][8:] = 0
        f.attrs["exo_written"] = 8
    assert cli_main(["datagen", "--add-exo", str(later), "--workers", "1", "--no-progress"]) == 0
    with DatasetReader(inline) as a, DatasetReader(later) as b:
        n = len(a)
        rows = np.arange(n)
        ra, rb = a.read(["exo_depth", "exo_valid", "tof_depth"], rows), b.read(["exo_depth", "exo_valid", "tof_depth"],
                                                                               rows)
        for k in ra:
            np.testing.assert_array_equal(ra[k], rb[k])
    with h5py.File(shard) as f:
        assert list(f.attrs["exo_size"]) == [80, 45] and "exo_written" not in f.attrs
    assert cli_main(["datagen", "--add-exo", str(tmp_path / "nothing")]) == 2
    assert cli_main(["datagen", "--seed", "1"]) == 2  # neither --count/--out nor --add-exo


def test_avoidance_rows_exist(v5_set):
    with DatasetReader(v5_set) as ds:
        assert (ds.column("strategy") == AVOIDANCE).sum() >= 100
