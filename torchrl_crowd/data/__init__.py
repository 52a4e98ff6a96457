"""torchrl_crowd.data"""
from torchrl_crowd.data.interactions import (
    REJECTION_RULES,
    ExtractionReport,
    InteractionEpisodes,
    extract_interactions,
    validate_interaction_options,
)
from torchrl_crowd.data.trajectories import Trajectories, load_trajectories, validate_loader_options

__all__ = ["Trajectories", "load_trajectories", "validate_loader_options", "InteractionEpisodes", "ExtractionReport",
           "extract_interactions", "validate_interaction_options", "REJECTION_RULES"]
