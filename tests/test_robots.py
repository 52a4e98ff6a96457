"""Robot policies: the robot env, loading, the exported actor (TorchScript / ONNX) and the robot demo."""
from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from _scripts import load_script
from torchrl.envs.utils import check_env_specs

from torchrl_crowd.crowds import ORCA
from torchrl_crowd.recipes import load_recipe
from torchrl_crowd.robots import CrowdMismatchError, RobotPolicy, make_robot_env
from torchrl_crowd.robots.export import exportable, export_actor, max_export_error
from torchrl_crowd.train import train

RECIPE = Path(__file__).resolve().parent.parent / "recipes" / "robot" / "dmca_sfm_c.yaml"
TINY = ["run.threads=1", "run.max_iterations=1", "env.num_envs=2", "env.n_rays=64", "collector.rollout_steps=8",
        "optim.ppo_epochs=1", "optim.num_minibatches=1", "logging.progress_bar=false"]


@pytest.fixture(scope="module")
def robot_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("robot_run")
    train(load_recipe(RECIPE, TINY), out, echo=lambda *_: None)
    return out


def test_robot_env_has_only_the_robot_and_casts_only_its_scans():
    env = make_robot_env("square_cross", "sfm_c", n_humans=4, num_envs=3, n_rays=32)
    check_env_specs(env)
    td = env.reset()
    assert list(env.action_spec.keys()) == ["robot"]
    assert td.get(("robot", "observation", "scan_stack")).shape == (3, 1, 3, 32)
    assert env.base_env.scan_groups == ("robot",)  # a rule-based crowd reads "world", not scans
    drl_vo = make_robot_env("square_cross", ORCA(), n_humans=2, num_envs=2, network="drl_vo", n_rays=80)
    assert drl_vo.reset().get(("robot", "observation", "kinematic_map")).shape == (2, 1, 2, 80, 80)


def test_robot_env_refuses_a_mismatched_crowd_naming_both_values():
    with pytest.raises(CrowdMismatchError, match=r"'holonomic'.*'unicycle'"):
        make_robot_env("square_cross", ORCA(kinematics="holonomic"), n_humans=2, num_envs=1, n_rays=32)
    with pytest.raises(CrowdMismatchError, match=r"max_range=6.0.*max_range=4.0"):
        make_robot_env("open_room", "proposed_3c/open_room", n_humans=2, num_envs=1, max_range=4.0)
    with pytest.raises(ValueError, match="unknown network"):
        make_robot_env(network="dmca2")
    with pytest.raises(ValueError, match="n_humans=0.*at least one human"):
        make_robot_env("square_cross", "sfm_c", n_humans=0, num_envs=1, n_rays=32)


def test_robot_policy_loads_acts_and_refuses_a_crowd_checkpoint(robot_run):
    policy = RobotPolicy.load(robot_run)
    assert policy.network == "dmca" and policy.recipe.crowd.name == "sfm_c"
    env = policy.make_env(scenario="circle_cross", crowd="sfm_a", num_envs=2)
    action = env.rollout(4, policy).get(("robot", "action"))
    assert action.shape == (2, 4, 1, 2)
    assert bool((action[..., 0] >= 0).all() and (action[..., 0] <= 1).all() and (action[..., 1].abs() <= 1).all())
    with pytest.raises(ValueError, match="LearnedCrowd"):
        RobotPolicy.load("proposed_3c/open_room")
    with pytest.raises(FileNotFoundError, match="robot zoo"):
        RobotPolicy.load("dmca/nothing_here")


def test_a_goal_line_robot_keeps_its_line_at_home_and_is_tested_in_other_rooms_as_they_are(tmp_path):
    """``env.kwargs.scenario_kwargs`` are the recipe scenario's own: its training and default envs use them,
    an env in another scenario (Table II's cells, demos) is built without them."""
    train(load_recipe(RECIPE.with_name("dmca_sfm_c_goal_line.yaml"), TINY), tmp_path, echo=lambda *_: None)
    policy = RobotPolicy.load(tmp_path)
    home = policy.make_env(num_envs=64).base_env.scenario
    assert home.robot_goals == "line"
    elsewhere = policy.make_env(scenario="circle_cross", crowd="sfm_a", num_envs=2)
    assert elsewhere.base_env.scenario.name == "circle_cross"
    assert policy.make_env(scenario="square_cross", num_envs=2).base_env.scenario.robot_goals == "paper"
    demo = policy.make_demo_env(scenario="circle_cross")
    assert demo.base_env.scenario.name == "circle_cross"
    assert policy.make_demo_env().base_env.scenario.robot_goals == "line"


def test_exported_actor_matches_pytorch_and_the_env_policy(robot_run, tmp_path):
    pytest.importorskip("onnx")
    policy = RobotPolicy.load(robot_run)
    paths = export_actor(policy, tmp_path)
    errors = max_export_error(policy, paths, samples=1000)
    assert errors["torchscript"] <= 1e-5
    if "onnx" in errors:  # onnxruntime is optional
        assert errors["onnx"] <= 1e-5
    # physical units: the exported command is the env policy's normalized action times (v_pref, ω_max)
    env = policy.make_env(num_envs=3)
    td = policy(env.reset())
    state = td.get(("robot", "observation", "state"))[:, 0]
    command = torch.jit.load(str(paths["torchscript"]))(
        td.get(("robot", "observation", "scan_stack"))[:, 0], state[:, 0:2], state[:, 2:4])
    scale = torch.tensor([policy.recipe.robot.v_pref, torch.pi])
    torch.testing.assert_close(command, td.get(("robot", "action"))[:, 0] * scale)
    assert exportable(policy).scale.tolist() == pytest.approx(scale.tolist())


def test_robot_demo_writes_a_gif_and_metrics(robot_run, tmp_path):
    from torchrl_crowd.cli import main

    assert main(["demo", "--robot", str(robot_run), "--scenario", "square_cross", "--n-humans", "2",
                 "--humans", "sfm_c", "--max-steps", "5", "--out", str(tmp_path)]) == 0
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["robot_policy"] == str(robot_run) and metrics["n_rays"] == 64
    assert (tmp_path / "episode.gif").is_file() and (tmp_path / "episode.png").is_file()
    assert main(["demo", "--robot", "dmca/none", "--out", str(tmp_path / "x")]) == 2
    assert main(["export", str(robot_run), "--out", str(tmp_path / "exp"), "--format", "torchscript"]) == 0
    assert (tmp_path / "exp" / "actor.pt").is_file()


def test_robot_zoo_export_writes_a_measured_card(robot_run, tmp_path):
    from torchrl_crowd.crowds.zoo import read_card
    from torchrl_crowd.robots.zoo import export_robot_to_zoo

    path = export_robot_to_zoo(robot_run, "dmca/tiny", episodes=4, directory=tmp_path)
    card = read_card("dmca/tiny", tmp_path)
    assert card["learner"] == "robot" and card["crowd"] == "sfm_c"
    assert card["evaluation"]["training_scenario"]["episodes"] == 4
    assert RobotPolicy.load(path).network == "dmca"
    with pytest.raises(ValueError, match="not a robot"):
        export_robot_to_zoo(Path(__file__).resolve().parent.parent / "torchrl_crowd" / "zoo" / "optimal" / "open_room.pt",
                            "dmca/crowd", directory=tmp_path, evaluate=False)
    assert not (tmp_path / "dmca" / "crowd.pt").exists()


def test_the_robot_zoo_ships_the_documented_policies():
    from torchrl_crowd.robots import list_robot_zoo

    assert {"dmca/sfm_c", "dmca/proposed_3c", "dmca/proposed_3c_neighbours"} <= set(list_robot_zoo())


@pytest.mark.parametrize("name", __import__("torchrl_crowd.robots", fromlist=["x"]).list_robot_zoo())
def test_every_shipped_robot_loads_by_name_and_navigates(name):
    policy = RobotPolicy.load(name)
    env = policy.make_env(num_envs=4, seed=0)
    rollout = env.rollout(10, policy)
    assert bool(torch.isfinite(rollout.get(("robot", "action"))).all())


def test_robot_env_rollout_breaks_when_all_done():
    """TorchRL's stop-early rollout through CrowdDriver and the robot's transforms."""
    env = make_robot_env("square_cross", "orca", n_humans=3, num_envs=3, n_rays=32)
    rollout = env.rollout(300, break_when_all_done=True, break_when_any_done=False)
    assert bool(rollout["next", "done"][:, -1].all()) and rollout.shape[1] < 300
    assert ("robot", "_neg_step") not in rollout.keys(True)


def test_a_robot_env_runs_among_the_shipped_spdiff_crowd():
    """The data-driven zoo crowd is a crowd name like any other (Table II's scenarios may use it)."""
    from torchrl_crowd.robots import make_robot_env

    env = make_robot_env(scenario="square_cross", crowd="spdiff/ucy", n_humans=4, num_envs=2, seed=0,
                         compile_raycast=False)
    rollout = env.rollout(5, break_when_any_done=False)
    assert rollout["robot", "observation", "state"].shape == (2, 5, 1, 6)
    assert rollout["next", "robot", "reward"].isfinite().all()


def test_an_untrained_robot_with_the_steering_prior_turns_round_to_its_goal():
    """Position level: started facing up to 90° away from its goal, the prior alone brings the robot there."""
    import math

    from torchrl_crowd.scenarios import HeadingJitter, get

    outcomes = {}
    for gain in (0.0, 1.0):
        policy = RobotPolicy.untrained(load_recipe(RECIPE, ["env.n_rays=64", f"robot.goal_steer={gain}"]))
        env = make_robot_env(HeadingJitter(get("square_cross"), math.pi / 2, agents="robot"), "orca", n_humans=1,
                             num_envs=16, n_rays=64, seed=0)
        with torch.no_grad():
            rollout = env.rollout(200, policy, break_when_any_done=False)
        reached = rollout["next", "robot", "info", "reached_goal"][..., 0, 0].any(-1)
        outcomes[gain] = float(reached.float().mean())
    assert outcomes[1.0] >= 0.8 and outcomes[1.0] >= outcomes[0.0] + 0.3, outcomes


def test_goal_sensitivity_probe_measures_the_turn_response_to_the_goal_direction(robot_run):
    probe = load_script("benchmarks/robot_goal_sensitivity.py")
    trained = RobotPolicy.load(robot_run)

    class GoalSeeker:
        """Turns at 0.5 per radian of goal heading, whatever the scans say: the probe must read +0.5."""

        def make_env(self, **kwargs):
            return trained.make_env(**kwargs)

        def __call__(self, td):
            h_goal = td.get(("robot", "observation", "state"))[..., 1]
            td.set(("robot", "action"), torch.stack((torch.full_like(h_goal, 0.5), 0.5 * h_goal), dim=-1))
            return td

    seeker = probe.sensitivity(GoalSeeker(), "square_cross", states=4)
    assert seeker["slope_mean"] == pytest.approx(0.5) and seeker["slope_std"] == pytest.approx(0.0, abs=1e-6)
    measured = probe.sensitivity(trained, "square_cross", states=4)
    assert set(measured) == {"slope_mean", "slope_std", "omega_mean"} and abs(measured["slope_mean"]) <= 1.0


def test_collision_breakdown_tells_walls_from_humans(tmp_path):
    """Four hand-made episodes: at the goal, into a human, into the west wall, still going."""
    from tensordict import TensorDict

    probe = load_script("benchmarks/robot_collision_breakdown.py")
    B, T = 4, 3
    half = 4.0  # a square room of side 8 m
    corners = torch.tensor([[-half, -half], [half, -half], [half, half], [-half, half]])
    walls = torch.stack((corners, corners.roll(-1, 0)), 1)                 # [4, 2, 2]: S, E, N, W
    position = torch.zeros(B, T, 2, 2)                                     # one human, then the robot
    position[..., 0, :] = torch.tensor([0.0, 2.0])                         # the human
    position[1, :, 1] = torch.tensor([0.0, 1.45])                          # robot touching the human
    position[2, :, 1] = torch.tensor([-half + 0.3, -2.8])                  # robot touching the west wall
    reached, collided = torch.zeros(B, T, 1, 1, dtype=torch.bool), torch.zeros(B, T, 1, 1, dtype=torch.bool)
    reached[0, 1:] = True
    collided[1, 2], collided[2, 1:] = True, True
    rollout = TensorDict({"next": {
        "robot": {"info": {"reached_goal": reached, "collided": collided}},
        "world": {"position": position, "radius": torch.full((B, T, 2), 0.3), "walls": walls.expand(B, T, 4, 2, 2)},
    }}, batch_size=[B, T])
    ending = probe.classify_endings(rollout, touch=0.02)
    assert ending["outcome"].tolist() == [probe.GOAL, probe.HUMAN, probe.WALL, probe.TIMEOUT]
    assert ending["step"].tolist() == [1, 2, 1, T - 1]
    assert ending["side"].tolist() == [-1, -1, probe.SIDES.index("W"), -1]
    assert torch.allclose(ending["position"][2], torch.tensor([-half + 0.3, -2.8]))
    # the largest distance from the start-goal line, up to each ending: a robot that went 3 m west and back
    start, goal = torch.tensor([0.0, -3.0]), torch.tensor([0.0, 3.0])
    path = torch.tensor([[0.0, -2.0], [-3.0, 0.0], [0.0, 2.0]]).expand(B, T, 2)
    rollout["world"] = TensorDict({"position": start.expand(B, T, 1, 2), "goal": goal.expand(B, T, 1, 2)}, [B, T])
    rollout["next", "world", "position"] = path.unsqueeze(2)
    offset = probe.route_offset(rollout, torch.tensor([0, 1, 2, 2]))
    assert torch.allclose(offset, torch.tensor([0.0, 3.0, 3.0, 3.0]))
    # who closed in: env 1's robot (0, 1.45) stands while the human above it (0, 2) walks down at 0.8 m/s;
    # in env 0 the robot drives up at 0.5 m/s towards a standing human
    velocity = torch.zeros(B, T, 2, 2)
    velocity[1, :, 0] = torch.tensor([0.0, -0.8])
    velocity[0, :, 1] = torch.tensor([0.0, 0.5])
    rollout["next", "world", "position"] = position
    rollout["next", "world", "velocity"] = velocity
    robot, human = probe.closing_speeds(rollout, torch.tensor([0, 2, 1, 2]))
    assert torch.allclose(robot[:2], torch.tensor([0.5, 0.0])) and torch.allclose(human[:2], torch.tensor([0.0, 0.8]))
    # where the hit human came from: it starts at (0, 2); the robot from (0, -3) to (0, 3) has it on its line,
    # from (1, -3) to (1, 3) on its left, from (-1, -3) to (-1, 3) on its right
    rollout["world", "position"] = torch.stack((torch.tensor([0.0, 2.0]).expand(B, T, 2),
                                                torch.tensor([[1.0, -3.0], [-1.0, -3.0], [1.0, -3.0], [1.0, -3.0]]).unsqueeze(1).expand(B, T, 2)), 2)
    rollout["world", "goal"] = rollout["world", "position"] + torch.tensor([0.0, 6.0])
    start = probe.hit_human_start(rollout, torch.tensor([0, 2, 1, 2]))
    assert start["left"].tolist() == [True, False, True, True]
    assert torch.allclose(start["start_distance"], torch.tensor([26.0, 26.0, 26.0, 26.0]).sqrt())
    assert torch.allclose(start["speed"], torch.tensor([0.0, 0.8, 0.0, 0.0]))
    # the figure: the episodes where the first robot hit a human (env 1 only), one row per robot
    for world in (rollout["world"], rollout["next", "world"]):
        world.update({"radius": torch.full((B, T, 2), 0.3), "walls": walls.expand(B, T, 4, 2, 2),
                      "active": torch.ones(B, T, 2, dtype=torch.bool),
                      "is_robot": torch.tensor([False, True]).expand(B, T, 2)})
    rollout["world", "position"] = position
    rollout["next", "world", "goal"] = rollout["world", "goal"]
    assert probe.short_label("runs/robot/dmca_x-s0/checkpoints/iter_000060.pt") == "dmca_x-s0@iter_000060"
    assert probe.short_label("dmca/sfm_c") == "dmca/sfm_c"
    assert probe.plot_episode_grid({"one": (rollout, 0.1), "two": (rollout, 0.1)}, 0.02, 3, tmp_path / "grid.png") == [1]
    assert (tmp_path / "grid.png").stat().st_size > 10_000
    rollout["next", "robot", "info", "collided"] = torch.zeros_like(collided)
    with pytest.raises(SystemExit, match="hit no human"):
        probe.plot_episode_grid({"one": (rollout, 0.1)}, 0.02, 3, tmp_path / "none.png")


def test_an_untrained_robot_loads_by_name_the_same_each_time_and_refuses_a_crowd_recipe():
    steer = Path(__file__).resolve().parent.parent / "recipes" / "robot" / "dmca_sfm_c_steer.yaml"
    torch.manual_seed(123)
    policy = RobotPolicy.load(f"untrained:{steer}")
    after = torch.rand(1)
    assert policy.networks.actor_net.goal_steer == 1.0 and policy.recipe.run.name == "dmca_sfm_c_steer"
    again = RobotPolicy.untrained(steer)
    assert all(torch.equal(a, b) for a, b in zip(policy.networks.state_dict().values(), again.networks.state_dict().values()))
    # the caller's random stream is left where it was: its next draw is the one it would have made
    torch.manual_seed(123)
    assert torch.equal(after, torch.rand(1))
    crowd = Path(__file__).resolve().parent.parent / "recipes" / "crowd" / "smoke.yaml"
    with pytest.raises(ValueError, match="trains the 'humans' group"):
        RobotPolicy.load(f"untrained:{crowd}")


def test_transfer_curve_cells_are_the_table2_cells():
    """The curve's cells are read from the Table II recipe, so circle_cross keeps CrowdNav's south start."""
    from torchrl_crowd.eval.table2 import cell_scenario
    from torchrl_crowd.scenarios import CircleCross, RoomJitter

    probe = load_script("benchmarks/robot_transfer_curve.py")
    cells = probe.table2_cells()
    assert {"sc_proposed", "cc_proposed", "cc_sfm_a", "cc_any_sfm_a", probe.VALIDATION_CELL} <= set(cells)
    south, anywhere = cell_scenario(cells["cc_sfm_a"]), cell_scenario(cells["cc_any_sfm_a"])
    assert isinstance(south, CircleCross) and isinstance(anywhere, CircleCross)
    assert (south.robot_start, anywhere.robot_start) == ("south", "random")
    assert isinstance(cell_scenario(cells[probe.VALIDATION_CELL]), RoomJitter)
    assert cells["cc_proposed"]["crowd"] == "proposed_3c/circle_cross" and cells["cc_proposed"]["n_humans"] == 4
