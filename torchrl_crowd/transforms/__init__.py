"""torchrl_crowd.transforms"""

from torchrl_crowd.transforms.discriminator_reward import DiscriminatorReward
from torchrl_crowd.transforms.latent_code import LatentCode
from torchrl_crowd.transforms.motion_feature import MOTION_FEATURES, MotionFeature, motion_features
from torchrl_crowd.transforms.scan_stack import ScanStack
from torchrl_crowd.transforms.crowd_driver import CrowdDriver
from torchrl_crowd.transforms.kinematic_map import KinematicMap, pedestrian_kinematic_map
from torchrl_crowd.transforms.drl_vo_reward import DRLVOReward, vo_free_direction
from torchrl_crowd.transforms.condition import (
    CONDITION,
    Condition,
    ConditionSpace,
    PreferredSpeed,
    PreferredSpeedReward,
    RewardWeights,
    UniformBox,
    condition_key,
)
