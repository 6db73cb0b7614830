"""How much of the expert's deviation from the straight line could a policy that looks explain?

Issue #28's gate A asks the policy's z = 0 chunk to imitate 25 % better seeing than blinded. Blinded
(every image invalid) the policy sees an empty scene, whose expert is the straight line, so the gate
asks for a chunk about 20 % closer to the expert than the straight line. Two bounds on that, measured
on a dataset's avoidance rows with no policy at all (``armor-train stats DATA --ambiguity-rows N``):

- **Modes.** An observation with several experts gets one z = 0 chunk. The best single chunk under
  L1 is the per-element median of that observation's experts: ``l1_mode_median`` is its error, the
  least any z = 0 chunk can reach, seeing perfectly.
- **Detour library.** ``library`` smooth detours off the straight line (the generator's own detour
  family, :func:`.sim.experts.detour_profile` times :func:`.sim.experts.detour_offset`, on the left,
  the right or both arms), each checked by the runtime's own perception and ranker on the row's
  stored images (:class:`.admission.Admitter`): what the runtime's clearance on the seen cloud can
  tell about where the expert went. ``l1_smallest_clear``: the clear detour that moves least (what
  a planner that bends the line only as far as it must would pick); ``l1_clear_mean``: the mean of
  the clear detours; ``l1_best_clear``: the clear detour nearest the expert, chosen knowing the
  expert (the most that seen clearance plus a perfect choice among these detours reaches);
  ``l1_best``: the nearest detour whether clear or not. The ``*_true`` figures make the same picks
  with the detours checked by the generator's own rule on the row's true obstacles
  (:func:`true_clear`): what a sensor that saw everything could tell.

Every L1 is the mean absolute joint error (rad) against the row's expert chunk, with its ratio to
the straight line's. The library skips the joint-limit and self-collision checks the generator
makes, so it holds detours no expert could take: its bounds are if anything optimistic.
"""

from __future__ import annotations

import numpy as np

from .admission import Admitter, rig_constellation
from .dataview import straight_line
from .sim.experts import ExpertConfig, detour_library, detour_profile
from .strategies import AVOIDANCE

AMBIGUITY_ROWS = 300  # avoidance observations measured by default (evenly spaced)
LIBRARY = 192  # detours in the library (a third per arm choice)


def observation_groups(seed: np.ndarray, rows: np.ndarray) -> list[np.ndarray]:
    """``rows`` grouped by observation: the rows of one seed are the modes of one scene."""
    if not len(rows):
        return []
    order = rows[np.argsort(seed[rows], kind="stable")]
    cuts = np.flatnonzero(np.diff(seed[order])) + 1
    return np.split(order, cuts)


PICKS = ("smallest_clear", "clear_mean", "best_clear")


def _picks(cands: np.ndarray, clear: np.ndarray, size: np.ndarray, expert: np.ndarray, l1: np.ndarray) -> dict:
    """The L1 of each pick among the clear candidates (the line's where none is clear: the runtime holds)."""
    if not clear.any():
        return dict.fromkeys(PICKS, l1[0])
    return {"smallest_clear": l1[np.flatnonzero(clear)[np.argmin(size[clear])]],
            "clear_mean": np.abs(cands[clear].mean(0) - expert).mean(), "best_clear": l1[clear].min()}


def true_clear(robot, q: np.ndarray, cands: np.ndarray, scene_json: str) -> np.ndarray:
    """Which candidates ``(L, k, J)`` from ``q`` the generator's own rule passes on the row's true
    obstacles (every sphere, densified poses, clear by :data:`.sim.experts.CLEARANCE_MIN_M`, the bar
    every expert meets): the scene as the data know it, not as a sensor sees it."""
    from armor_runtime.robot import clearance as rule

    from .sim.experts import CLEARANCE_MIN_M, swept_gaps
    from .sim.scene import Scene

    obstacles = Scene.from_json(scene_json).obstacles
    if not obstacles:
        return np.ones(len(cands), bool)
    paths = np.concatenate([np.broadcast_to(q, (len(cands), 1, q.shape[-1])), cands], axis=1)  # start pose first
    return rule.is_clear(swept_gaps(robot, obstacles, paths, rule.SUBSTEPS).min((1, 2)), CLEARANCE_MIN_M)


def ambiguity(ds, strategy: np.ndarray, seed: np.ndarray, robot, observations: int = AMBIGUITY_ROWS,
              library: int = LIBRARY, rig: str = "tof") -> dict:
    """The bounds on up to ``observations`` avoidance observations of the open ``DatasetReader``
    ``ds`` (evenly spaced, all their modes), or ``{}`` without avoidance rows."""
    groups = observation_groups(seed, np.flatnonzero(strategy == AVOIDANCE))
    if not groups:
        return {}
    if len(groups) > observations:
        groups = [groups[i] for i in np.linspace(0, len(groups) - 1, observations).astype(int)]
    rows = np.concatenate(groups)
    img = "tof" if rig == "tof" else "exo"
    got = ds.read(["qpos", "goal", "actions", f"{img}_depth", f"{img}_valid", "scene"], rows)
    at = {r: i for i, r in enumerate(rows)}
    adm = Admitter(robot, rig_constellation(robot, rig, got[f"{img}_depth"].shape[-2:]))
    k = got["actions"].shape[1]
    bumps = detour_profile(k)[1:][None] * detour_library(library, ExpertConfig().detour)[:, None, :]  # (L, k, J)
    err = {n: [] for n in ("straight", "mode_median", "best", *PICKS, *(f"{p}_true" for p in PICKS))}
    shares = {"seen": [], "true": [], "line_seen": [], "line_true": []}
    size = np.r_[0.0, np.abs(bumps).sum((1, 2))]
    for g in groups:
        idx = [at[r] for r in g]
        first = idx[0]
        median = np.median(got["actions"][idx], axis=0)
        q = np.asarray(got["qpos"][first], float)
        line = straight_line(q, np.asarray(got["goal"][first], float), k)
        cands = np.concatenate([line[None], line[None] + bumps])
        cloud = adm.cloud(q, got[f"{img}_depth"][first], got[f"{img}_valid"][first])
        seen = adm.ranker.is_clear(adm.ranker.min_sdf(cands, cloud, q))
        true = true_clear(robot, q, cands, got["scene"][first])
        for key, clear in (("seen", seen), ("true", true)):
            shares[key].append(clear[1:].mean())
            shares[f"line_{key}"].append(clear[0])
        for i in idx:
            expert = got["actions"][i]
            l1 = np.abs(cands - expert[None]).mean((1, 2))
            err["straight"].append(l1[0])
            err["mode_median"].append(np.abs(median - expert).mean())
            err["best"].append(l1.min())
            for suffix, clear in (("", seen), ("_true", true)):
                for p, v in _picks(cands, clear, size, expert, l1).items():
                    err[p + suffix].append(v)
    mean = {n: float(np.mean(v)) for n, v in err.items()}
    return {"rig": rig, "observations": len(groups), "rows": int(rows.size), "library": int(library),
            "multimodal_observations": int(sum(len(g) > 1 for g in groups)),
            "library_clear_share": float(np.mean(shares["seen"])),
            "straight_clear": float(np.mean(shares["line_seen"])),
            "library_clear_share_true": float(np.mean(shares["true"])),
            "straight_clear_true": float(np.mean(shares["line_true"])),
            **{f"l1_{n}": v for n, v in mean.items()},
            **{f"ratio_{n}": v / max(mean["straight"], 1e-12) for n, v in mean.items() if n != "straight"}}


def format_ambiguity(a: dict) -> list[str]:
    """The report's lines (``armor-train stats``)."""
    r = lambda n: f"{a[f'l1_{n}']:.4f} rad ({a[f'ratio_{n}']:.2f} x the line)"  # noqa: E731
    return [f"what looking could win ({a['rig']}, {a['observations']} avoidance observations, {a['rows']} rows, "
            f"{a['multimodal_observations']} with several experts; mean joint L1 to the expert): straight line "
            f"{a['l1_straight']:.4f} rad; best single z = 0 chunk (median of the observation's experts) "
            f"{r('mode_median')}",
            f"  {a['library']} smooth detours checked by the runtime on the stored images: "
            f"{a['library_clear_share']:.1%} clear (straight line {a['straight_clear']:.1%}); smallest clear one "
            f"{r('smallest_clear')}; mean of the clear ones {r('clear_mean')}; nearest clear one, knowing the "
            f"expert, {r('best_clear')}; nearest of all {r('best')}",
            f"  the same detours checked by the generator's rule on the true obstacles: "
            f"{a['library_clear_share_true']:.1%} clear (straight line {a['straight_clear_true']:.1%}); smallest "
            f"clear one {r('smallest_clear_true')}; mean of the clear ones {r('clear_mean_true')}; nearest clear "
            f"one, knowing the expert, {r('best_clear_true')}"]
