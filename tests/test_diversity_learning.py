"""The codes of a trained crowd must differ in where people walk, not only in the model's own features.

A tiny recipe (open_room, 2 humans, 2 codes, λ fixed) trained for a small frame budget with the
onlooker's-view discriminator (``model.discriminator_input=motion``): in the head-on crossing of
:func:`torchrl_crowd.eval.head_on_diversity` (positions only) the two codes walk on clearly
different sides of the straight line between start and goal, where the untrained policy's codes
do not. Fails when the codes stop mattering in positions.
"""

import torch

from torchrl_crowd.crowds import LearnedCrowd
from torchrl_crowd.eval import head_on_diversity
from torchrl_crowd.recipes import load_recipe
from torchrl_crowd.train import train

from _tiny_recipe import RECIPES

TINY_DIVERSE = [
    "run.threads=1", "run.target_success=null", "run.max_iterations=20", "env.num_envs=16", "env.n_rays=64",
    "env.compile_raycast=false", "model.pool_bins=16", "model.channels=[8,8]", "model.scan_out_dim=32",
    "model.hidden_size=32", "model.actor_hidden=[32]", "model.critic_hidden=[64]", "model.discriminator_hidden=[32]",
    "collector.rollout_steps=32", "optim.sequence_length=8", "logging.progress_bar=false", "latent.n_codes=2",
    "lagrangian.mode=fixed", "lagrangian.lambda_init=0.2", "model.discriminator_input=motion",
    "optim.discriminator_lr=1e-3",
]


def lateral_offset_per_code(crowd) -> list[float]:
    """Mean signed offset (m) of human 0 from its start→goal line (the x axis), per code, over walking steps."""
    result = head_on_diversity(crowd, samples=16, seed=0, trajectories=True)
    offsets = []
    for label in ("z=0", "z=1"):
        run = result["trajectories"][label]
        lateral, walking = run["position"][..., 0, 1], run["walking"][..., 0].to(torch.float32)
        offsets.append(float((lateral * walking).sum() / walking.sum()))
    return offsets


def test_trained_codes_walk_on_different_sides(tmp_path):
    recipe = load_recipe(RECIPES / "smoke.yaml", TINY_DIVERSE)
    untrained = load_recipe(RECIPES / "smoke.yaml", [*TINY_DIVERSE, "run.max_iterations=1", "optim.actor_lr=1e-12"])
    train(untrained, tmp_path / "untrained", echo=lambda *_: None)
    train(recipe, tmp_path / "trained", echo=lambda *_: None)
    before = lateral_offset_per_code(LearnedCrowd.load(tmp_path / "untrained", seed=0, sample=False))
    after = lateral_offset_per_code(LearnedCrowd.load(tmp_path / "trained", seed=0, sample=False))
    gap_before, gap_after = abs(before[0] - before[1]), abs(after[0] - after[1])
    assert gap_after >= 0.5, f"codes walk {after} m off the straight line: no position-level difference"
    assert gap_after >= gap_before + 0.4, f"untrained gap {gap_before:.2f} m, trained {gap_after:.2f} m"
