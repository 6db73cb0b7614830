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
  ``l1_best``: the nearest detour whether clear or not.

Every L1 is the mean absolute joint error (rad) against the row's expert chunk, with its ratio to
the straight line's. The library skips the joint-limit and self-collision checks the generator
makes, so it holds detours no expert could take: its bounds are if anything optimistic.
"""

from __future__ import annotations

import numpy as np

from .admission import Admitter, rig_constellation
from .dataview import straight_line
from .sim.experts import ExpertConfig, detour_offset, detour_profile
from .strategies import AVOIDANCE

AMBIGUITY_ROWS = 300  # avoidance observations measured by default (evenly spaced)
LIBRARY = 192  # detours in the library (a third per arm choice)


def detour_library(n: int, size: tuple[float, float], seed: int = 0, n_joints: int = 14) -> np.ndarray:
    """``(n, n_joints)`` mid-chunk offsets: a third on the left arm, a third on the right, a third on both."""
    rng = np.random.default_rng(seed)
    choices = ([0], [1], [0, 1])
    return np.stack([detour_offset(choices[i % 3], size, rng, n_joints) for i in range(n)])


def observation_groups(seed: np.ndarray, rows: np.ndarray) -> list[np.ndarray]:
    """``rows`` grouped by observation: the rows of one seed are the modes of one scene."""
    if not len(rows):
        return []
    order = rows[np.argsort(seed[rows], kind="stable")]
    cuts = np.flatnonzero(np.diff(seed[order])) + 1
    return np.split(order, cuts)


def ambiguity(ds, strategy: np.ndarray, seed: np.ndarray, robot, observations: int = AMBIGUITY_ROWS,
              library: int = LIBRARY, rig: str = "tof") -> dict:
    """The two bounds on up to ``observations`` avoidance observations of the open ``DatasetReader``
    ``ds`` (evenly spaced, all their modes), or ``{}`` without avoidance rows."""
    groups = observation_groups(seed, np.flatnonzero(strategy == AVOIDANCE))
    if not groups:
        return {}
    if len(groups) > observations:
        groups = [groups[i] for i in np.linspace(0, len(groups) - 1, observations).astype(int)]
    rows = np.concatenate(groups)
    img = "tof" if rig == "tof" else "exo"
    got = ds.read(["qpos", "goal", "actions", f"{img}_depth", f"{img}_valid"], rows)
    at = {r: i for i, r in enumerate(rows)}
    adm = Admitter(robot, rig_constellation(robot, rig, got[f"{img}_depth"].shape[-2:]))
    k = got["actions"].shape[1]
    bumps = detour_profile(k)[1:][None] * detour_library(library, ExpertConfig().detour)[:, None, :]  # (L, k, J)
    names = ("straight", "mode_median", "smallest_clear", "clear_mean", "best_clear", "best")
    err = {n: [] for n in names}
    clear_share, line_clear = [], []
    size = np.r_[0.0, np.abs(bumps).sum((1, 2))]
    for g in groups:
        idx = [at[r] for r in g]
        median = np.median(got["actions"][idx], axis=0)
        q = np.asarray(got["qpos"][idx[0]], float)
        line = straight_line(q, np.asarray(got["goal"][idx[0]], float), k)
        cands = np.concatenate([line[None], line[None] + bumps])
        cloud = adm.cloud(q, got[f"{img}_depth"][idx[0]], got[f"{img}_valid"][idx[0]])
        clear = adm.ranker.is_clear(adm.ranker.min_sdf(cands, cloud, q))
        clear_share.append(clear[1:].mean())
        line_clear.append(clear[0])
        for i in idx:
            l1 = np.abs(cands - got["actions"][i][None]).mean((1, 2))
            err["straight"].append(l1[0])
            err["mode_median"].append(np.abs(median - got["actions"][i]).mean())
            err["best"].append(l1.min())
            if clear.any():
                err["smallest_clear"].append(l1[np.flatnonzero(clear)[np.argmin(size[clear])]])
                err["clear_mean"].append(np.abs(cands[clear].mean(0) - got["actions"][i]).mean())
                err["best_clear"].append(l1[clear].min())
            else:  # nothing clear: the runtime would hold; the line stands for it
                for n in ("smallest_clear", "clear_mean", "best_clear"):
                    err[n].append(l1[0])
    mean = {n: float(np.mean(v)) for n, v in err.items()}
    return {"rig": rig, "observations": len(groups), "rows": int(rows.size), "library": int(library),
            "multimodal_observations": int(sum(len(g) > 1 for g in groups)),
            "library_clear_share": float(np.mean(clear_share)), "straight_clear": float(np.mean(line_clear)),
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
            f"expert, {r('best_clear')}; nearest of all {r('best')}"]
