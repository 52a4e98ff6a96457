"""torchrl_crowd.robots: robot navigation policies trained among any crowd (DMCA, DRL-VO), their env and export."""
from torchrl_crowd.robots.env import NETWORK_STACK, CrowdMismatchError, check_crowd_compatible, make_robot_env, resolve_crowd
from torchrl_crowd.robots.networks import RobotNetworks
from torchrl_crowd.robots.policy import ROBOT_ZOO, RobotPolicy, initialize_from, list_robot_zoo

__all__ = ["NETWORK_STACK", "CrowdMismatchError", "check_crowd_compatible", "make_robot_env", "resolve_crowd",
           "RobotNetworks", "RobotPolicy", "ROBOT_ZOO", "list_robot_zoo", "initialize_from"]
