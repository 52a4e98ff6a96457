"""Renders: episode pictures and animations from rollout TensorDicts, feature histograms."""
from torchrl_crowd.render.animation import animate_episode
from torchrl_crowd.render.distributions import plot_feature_distributions
from torchrl_crowd.render.episode_plot import plot_episode, render_frame

__all__ = ["plot_episode", "render_frame", "animate_episode", "plot_feature_distributions"]
