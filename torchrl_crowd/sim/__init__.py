"""Pure tensor functions on ``[B, A, …]``: geometry (ray casts, distances, overlaps, swept contacts) and kinematics."""
from .geometry import (
    cast_rays,
    disc_overlaps,
    disc_segment_overlap,
    pairwise_surface_distance,
    point_segment_distance,
    ray_offsets,
    segment_segment_distance,
    swept_disc_contacts,
    swept_disc_segment_contact,
    swept_pairwise_surface_distance,
    wrap_angle,
)
from .kinematics import holonomic_step, unicycle_step

__all__ = [
    "cast_rays",
    "disc_overlaps",
    "disc_segment_overlap",
    "pairwise_surface_distance",
    "point_segment_distance",
    "ray_offsets",
    "segment_segment_distance",
    "swept_disc_contacts",
    "swept_disc_segment_contact",
    "swept_pairwise_surface_distance",
    "wrap_angle",
    "holonomic_step",
    "unicycle_step",
]
