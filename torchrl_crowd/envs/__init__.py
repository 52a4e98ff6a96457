"""Environments: :class:`CrowdEnv` (TorchRL ``EnvBase``) and adapters for other ecosystems."""
from .crowd_env import HUMAN_REWARD, ROBOT_REWARD, CrowdEnv, RewardParams

__all__ = ["CrowdEnv", "RewardParams", "HUMAN_REWARD", "ROBOT_REWARD"]

# Adapters for other ecosystems, imported on first use so pettingzoo and vmas stay optional.
_ADAPTERS = {"CrowdParallelEnv": ".pettingzoo_env", "CircleCrossVmas": ".vmas_scenario"}
__all__ += list(_ADAPTERS)


try:  # the gymnasium id torchrl_crowd/RobotNav-v0: gymnasium costs ~0.07 s once torch is loaded
    import gymnasium  # noqa: F401
except ImportError:
    pass
else:
    from torchrl_crowd import _register_gymnasium

    _register_gymnasium()


def __getattr__(name):
    if name in _ADAPTERS:
        import importlib

        return getattr(importlib.import_module(_ADAPTERS[name], __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
