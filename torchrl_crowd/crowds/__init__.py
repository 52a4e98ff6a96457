"""torchrl_crowd.crowds"""
from torchrl_crowd.crowds.base import CrowdModel, EnvMismatchError
from torchrl_crowd.crowds.constant_velocity import ConstantVelocity
from torchrl_crowd.crowds.orca import ORCA
from torchrl_crowd.crowds.pt_orca import PTORCA
from torchrl_crowd.crowds.social_force import SocialForce, sfm_a, sfm_c
from torchrl_crowd.crowds.spdiff import SPDiff

_BUILDERS = {"sfm_a": sfm_a, "sfm_c": sfm_c, "orca": ORCA, "pt_orca": PTORCA, "constant_velocity": ConstantVelocity}
#: names :func:`get` builds
RULE_BASED = tuple(_BUILDERS)


def get(name: str, **kwargs) -> CrowdModel:
    """Builds a rule-based crowd model by name.

    Args:
        name: ``"sfm_a"``, ``"sfm_c"``, ``"orca"``, ``"pt_orca"`` or ``"constant_velocity"``.
        **kwargs: passed to the model's constructor (e.g. ``kinematics="holonomic"``).

    Returns:
        The crowd model.

    Raises:
        ValueError: for an unknown name.
    """
    if name not in _BUILDERS:
        raise ValueError(f"unknown crowd model {name!r}; choose from {sorted(_BUILDERS)}")
    return _BUILDERS[name](**kwargs)
from .learned import LearnedCrowd
from .zoo import list_zoo


def __getattr__(name: str):
    # writing the zoo needs checkpoints, recipes and eval (torchrl_crowd.zoo_export): imported on first use
    if name == "export_to_zoo":
        from torchrl_crowd.zoo_export import export_to_zoo

        return export_to_zoo
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
