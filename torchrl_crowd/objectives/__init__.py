"""torchrl_crowd.objectives"""

from torchrl_crowd.objectives.discriminator_loss import DiscriminatorLoss
from torchrl_crowd.objectives.gae import multiagent_gae
from torchrl_crowd.objectives.happo import HAPPOLoss, TrainingDiverged
