"""The policy learns: it overfits a tiny dataset, the KL term carries exactly the
information the observation lacks, and z selects between modes of bimodal data."""

import torch
from policy_fixtures import fit, write_dataset

from armor_train.policy.data import PolicyDataset
from armor_train.policy.quality import candidate_quality

# A normalised target is ~N(0, 1), so predicting its mean scores L1 = E|x| ~ 0.8. Below
# 0.2 the model has fitted 3/4 of the spread, which needs the qpos, goal AND depth inputs
# (the reach expert's gain is set by sensor 0's depth).
OVERFIT_L1 = 0.2


def _l1(policy, b, z):
    with torch.no_grad():
        pred = policy.predict_normalised(b["qpos"], b["goal"], b["depth"], b["valid"], z)
        return float((pred - policy.normalise_actions(b["actions"], b["qpos"])).abs().mean())


def test_tiny_model_overfits_tiny_dataset(tmp_path):
    write_dataset(tmp_path, 48, kind="reach")
    policy, b, terms = fit(tmp_path, 250, kl_weight=0.1)
    z0 = torch.zeros(len(b["qpos"]), 32)
    assert _l1(policy, b, z0) < OVERFIT_L1
    # Unimodal data: the observation says everything, so the posterior collapses onto the
    # prior (KL -> 0) and z = 0 is as good as the posterior mean.
    mu, logvar = policy.encode_behaviour(b["qpos"], b["actions"])
    assert terms["kl"] < 0.05
    assert abs(_l1(policy, b, mu.detach()) - _l1(policy, b, z0)) < 0.02


def _bimodal_checks(directory, seed: int) -> dict[str, bool]:
    """What a latent that carries the mode gives, for one training seed."""
    policy, b, terms = fit(directory, 250, seed=seed, kl_weight=0.01)
    with torch.no_grad():
        mu, _ = policy.encode_behaviour(b["qpos"], b["actions"])
    direction = torch.linspace(-1, 1, 14)
    with torch.no_grad():
        chunks = policy(b["qpos"][:1], b["goal"][:1], b["depth"][:1], b["valid"][:1],
                        torch.randn(64, 32, generator=torch.Generator().manual_seed(1)))
    side = ((chunks - b["qpos"][:1, None]).mean(1) * direction).sum(-1)  # + mode > 0, - mode < 0
    q = candidate_quality(policy, PolicyDataset(directory, "train"), n=32)
    return {
        # the mode is not in the observation: the posterior must carry it (KL well above 0) and
        # reconstruct far better than the prior mean, which can only hedge between modes
        "kl": terms["kl"] > 0.5,
        "posterior": _l1(policy, b, mu) < 0.7 * _l1(policy, b, torch.zeros_like(mu)),
        # different z from the prior give different chunks, and both modes appear
        "both_modes": 0.05 < float((side > 0).float().mean()) < 0.95,
        "apart": float(side.max() - side.min()) > 1.0,  # the modes are +-1.6 apart on this axis
        # so the best of 32 candidates is much closer to the expert than the z = 0 chunk
        "best_of_n": q["mae_best_of_n"] < 0.7 * q["mae_z0"] and q["spread"] > 0.05,
    }


def test_z_selects_the_mode_of_bimodal_data(tmp_path):
    """Whether 250 steps place both modes under the prior depends on the seed and on the CPU's
    float arithmetic (seed 0 did on one machine and not on another): the recipe must give
    every property in at least two of three seeds."""
    write_dataset(tmp_path, 48, kind="bimodal")
    runs = {seed: _bimodal_checks(tmp_path, seed) for seed in (0, 1, 2)}
    assert sum(all(r.values()) for r in runs.values()) >= 2, runs
