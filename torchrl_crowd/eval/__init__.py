"""torchrl_crowd.eval"""
from torchrl_crowd.eval.metrics import (
    ade_fde_k,
    count_collisions,
    displacement_errors,
    goal_heading_error,
    histogram_intersection,
    min_separation,
    pairwise_winding_angles,
    walking_speed,
    wasserstein_1d,
    winding_angle,
)
from torchrl_crowd.eval.replay import ReplayResult, replay_episodes
from torchrl_crowd.eval.robot import NavigationSummary, proportion_ztest, success_rate, success_rate_std, summarize_navigation
from torchrl_crowd.eval.runner import CrowdEvaluation, evaluate_crowd, evaluate_robot, real_features

__all__ = [
    "ade_fde_k", "displacement_errors", "count_collisions", "min_separation", "winding_angle", "pairwise_winding_angles",
    "walking_speed", "goal_heading_error",
    "wasserstein_1d", "histogram_intersection",
    "success_rate", "success_rate_std", "summarize_navigation", "NavigationSummary", "proportion_ztest",
    "replay_episodes", "ReplayResult", "evaluate_crowd", "evaluate_robot", "CrowdEvaluation", "real_features",
]
from torchrl_crowd.eval.learned_crowd import (
    condition_kind,
    crowd_success,
    default_conditions,
    head_on_diversity,
    latent_identifiability,
)

__all__ += ["crowd_success", "latent_identifiability", "head_on_diversity", "default_conditions", "condition_kind"]
# the figures (fig4, plot_head_on, …) live in torchrl_crowd.eval.figures: importing it selects matplotlib's Agg backend
