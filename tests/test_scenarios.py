import pytest
import torch

from torchrl_crowd import scenarios
from torchrl_crowd.scenarios import CircleCross, OpenRoom, Replay, Room, SquareCross


def _min_gap(points):
    d = torch.cdist(points, points) + torch.eye(points.shape[1]) * 1e3
    return d.min().item()


@pytest.mark.parametrize("name", ["circle_cross", "square_cross", "open_room"])
@pytest.mark.parametrize("robot", [True, False])
def test_starts_and_goals_keep_clearance_at_capacity(name, robot):
    scenario = scenarios.get(name)
    gen = torch.Generator().manual_seed(1)
    n_humans = scenario.capacity(robot)
    eps = scenario.sample(256, n_humans, robot, gen, "cpu")
    n_agents = n_humans + int(robot)
    assert eps.start.shape == eps.goal.shape == (256, n_agents, 2)
    assert _min_gap(eps.start) > 0.6 + 0.1
    humans_goals = eps.goal[:, :n_humans]
    assert _min_gap(humans_goals) > 0.6 - 1e-3
    if eps.walls.shape[1]:
        from torchrl_crowd.sim import point_segment_distance

        assert point_segment_distance(eps.start, eps.walls).min() > 0.3


def test_circle_cross_goals_are_opposite():
    eps = CircleCross().sample(64, 5, True, torch.Generator().manual_seed(0), "cpu")
    cos = torch.nn.functional.cosine_similarity(eps.start, eps.goal, dim=-1)
    assert torch.all(cos < -0.99)
    assert eps.walls.shape == (64, 4, 2, 2)


def test_circle_cross_south_start_is_crowdnavs_fixed_crossing():
    generator = torch.Generator().manual_seed(0)
    eps = CircleCross(robot_start="south").sample(256, 5, True, generator, "cpu")
    robot_start, robot_goal = eps.start[:, 5], eps.goal[:, 5]
    assert torch.allclose(robot_start, torch.tensor([0.0, -3.2]).expand(256, 2), atol=1e-5)
    assert torch.allclose(robot_goal, torch.tensor([0.0, 3.2]).expand(256, 2), atol=1e-5)
    # the humans keep distinct slots away from the robot (the scenario's start clearance holds)
    separation, _ = CircleCross().start_clearance(True)
    distance = torch.cdist(eps.start, eps.start) + torch.eye(6) * 100
    assert distance.min() >= separation - 1e-5
    assert eps.start[:, :5].std(0).min() > 1.0  # the humans still start anywhere on the circle
    # without a robot, or with "random", the robot is drawn like a human (the default, unchanged)
    default = CircleCross().sample(256, 5, True, torch.Generator().manual_seed(0), "cpu")
    again = CircleCross(robot_start="random").sample(256, 5, True, torch.Generator().manual_seed(0), "cpu")
    assert torch.equal(default.start, again.start) and default.start[:, 5, 1].max() > 0
    no_robot = CircleCross(robot_start="south").sample(8, 5, False, torch.Generator().manual_seed(0), "cpu")
    assert torch.equal(no_robot.start, CircleCross().sample(8, 5, False, torch.Generator().manual_seed(0), "cpu").start)
    with pytest.raises(ValueError, match="unknown robot_start 'north'.*south"):
        CircleCross(robot_start="north")


def test_square_cross_humans_come_from_four_sides_and_robot_from_bottom_left():
    sc = SquareCross()
    eps = sc.sample(128, 4, True, torch.Generator().manual_seed(0), "cpu")
    humans = eps.start[:, :4]
    side = torch.where(humans[..., 1] < -2.0, 0, torch.where(humans[..., 1] > 2.0, 2, torch.where(humans[..., 0] > 1.0, 1, 3)))
    assert all(len(set(row.tolist())) == 4 for row in side)
    robot = eps.start[:, 4]
    assert (robot[:, 0] < -1.0).all() and (robot[:, 1] < -2.0).all()
    assert (eps.goal[:, 4, 1] > 2.0).all()


def test_square_cross_line_goals_span_the_top_goal_line_and_keep_the_rest():
    generator = lambda: torch.Generator().manual_seed(0)  # noqa: E731
    paper = SquareCross().sample(512, 4, True, generator(), "cpu")
    line = SquareCross(robot_goals="line").sample(512, 4, True, generator(), "cpu")
    # the paper's two goals; the line's goals anywhere from the top-left to the top-right corner
    assert set(paper.goal[:, 4, 0].tolist()) == {0.0, 1.350000023841858}
    goal_x, goal_y = line.goal[:, 4, 0], line.goal[:, 4, 1]
    assert torch.allclose(goal_y, torch.full_like(goal_y, 2.3))
    assert goal_x.min() > -1.35 and goal_x.max() < 1.35 and goal_x.min() < -1.2 and goal_x.max() > 1.2
    assert goal_x.unique().numel() == 512
    bearing = torch.atan2(line.goal[:, 4, 1] - line.start[:, 4, 1], line.goal[:, 4, 0] - line.start[:, 4, 0])
    assert bearing.max() - bearing.min() > torch.deg2rad(torch.tensor(28.0))
    # the humans, the robot's start and the walls are the paper's
    assert torch.equal(line.start, paper.start) and torch.equal(line.goal[:, :4], paper.goal[:, :4])
    assert torch.equal(line.walls, paper.walls)
    assert "robot_goals='line'" in repr(SquareCross(robot_goals="line")) and "robot_goals" not in repr(SquareCross())
    with pytest.raises(ValueError, match="unknown robot_goals 'corner'.*line"):
        SquareCross(robot_goals="corner")


def test_square_cross_dealt_robot_neighbours_start_humans_beside_the_robot():
    kept, dealt = SquareCross(), SquareCross(robot_neighbours="dealt")
    assert (kept.capacity(True), dealt.capacity(True)) == (9, 11)
    # the left side's lower slot: 1.3 m in front of the robot's start, crossing its way to the east
    beside = lambda eps: ((eps.start[:, :4, 0] < -1.0) & (eps.start[:, :4, 1] < -0.5)).any(-1)  # noqa: E731
    at_start = lambda eps: (eps.goal[:, :4] - eps.start[:, 4:]).norm(dim=-1).amin(-1)          # noqa: E731
    kept_eps = kept.sample(512, 4, True, torch.Generator().manual_seed(0), "cpu")
    dealt_eps = dealt.sample(512, 4, True, torch.Generator().manual_seed(0), "cpu")
    # kept free: no human there, none walking to the robot's start
    assert not beside(kept_eps).any() and at_start(kept_eps).min() > 1.0
    # dealt: each in about a third of the episodes (one of the left and top sides' three slots)
    assert 0.2 < beside(dealt_eps).float().mean() < 0.45
    assert 0.2 < (at_start(dealt_eps) < 0.6).float().mean() < 0.45
    assert (dealt_eps.start[:, :4] - dealt_eps.start[:, 4:]).norm(dim=-1).min() > 0.6 + 0.1
    # still four sides, the robot's own start and goals unchanged
    assert torch.equal(dealt_eps.start[:, 4], kept_eps.start[:, 4]) and torch.equal(dealt_eps.goal[:, 4], kept_eps.goal[:, 4])
    scenarios.get("square_cross", robot_neighbours="dealt").check_humans(11, True)
    assert "robot_neighbours='dealt'" in repr(dealt) and "robot_neighbours" not in repr(kept)
    with pytest.raises(ValueError, match="unknown robot_neighbours 'near'.*dealt"):
        SquareCross(robot_neighbours="near")


def test_get_unknown_scenario_names_the_choices():
    with pytest.raises(ValueError, match="unknown scenario 'nope'.*circle_cross"):
        scenarios.get("nope")


def test_capacity_errors():
    with pytest.raises(ValueError, match="at most 11 humans"):
        CircleCross().check_humans(12, True)
    with pytest.raises(ValueError, match=">= 0"):
        OpenRoom().check_humans(-1, False)


def test_room_samples_inside_regions_away_from_walls():
    room = Room(walls=[[[-3, -1], [3, -1]], [[-3, 1], [3, 1]]],
                start_regions=[[-2.8, -0.6, -2.2, 0.6], [2.2, -0.6, 2.8, 0.6]],
                goal_regions=[[2.2, -0.6, 2.8, 0.6], [-2.8, -0.6, -2.2, 0.6]])
    eps = room.sample(32, 2, False, torch.Generator().manual_seed(0), "cpu")
    assert (eps.start[..., 0].abs() >= 2.2 - 1e-6).all()
    assert torch.all(torch.sign(eps.start[..., 0]) == -torch.sign(eps.goal[..., 0]))


def test_room_rejects_malformed_regions():
    with pytest.raises(ValueError, match="x_min, y_min, x_max, y_max"):
        Room(walls=[], start_regions=[[1, 1, 0, 0]], goal_regions=[[0, 0, 1, 1]])
    with pytest.raises(ValueError, match="shape"):
        Room(walls=[[0, 0, 1]], start_regions=[[0, 0, 1, 1]], goal_regions=[[0, 0, 1, 1]])


def _replay_tensors(e=2, a=3):
    return dict(starts=torch.zeros(e, a, 2) + torch.arange(a).view(1, a, 1), goals=torch.ones(e, a, 2) * 3,
                headings=torch.zeros(e, a), v_pref=torch.ones(e, a), radii=torch.full((e, a), 0.3))


def test_replay_validates_shapes_and_values():
    ok = _replay_tensors()
    Replay(**ok)
    bad = dict(ok, goals=torch.zeros(2, 4, 2))
    with pytest.raises(ValueError, match="goals must be"):
        Replay(**bad)
    nan = dict(ok, starts=ok["starts"].clone())
    nan["starts"][0, 0, 0] = float("nan")
    with pytest.raises(ValueError, match="NaN"):
        Replay(**nan)
    with pytest.raises(ValueError, match="v_pref and radii"):
        Replay(**dict(ok, v_pref=torch.zeros(2, 3)))
    with pytest.raises(ValueError, match="walls must be"):
        Replay(**ok, walls=torch.zeros(3, 1, 2, 2))


def test_replay_initial_velocities_reach_the_env():
    from torchrl_crowd.envs import CrowdEnv

    tensors = _replay_tensors(e=1, a=2)
    vel = torch.tensor([[[0.5, 0.0], [0.0, -1.0]]])
    env = CrowdEnv(Replay(**tensors, velocities=vel), num_envs=1, n_humans=2, robot=False, n_rays=8, seed=0)
    td = env.reset()
    assert torch.allclose(td["world", "velocity"], vel)
    with pytest.raises(ValueError, match="velocities must be"):
        Replay(**tensors, velocities=torch.zeros(1, 3, 2))


def test_room_jitter_moves_each_wall_outward_within_the_shift_and_keeps_starts():
    base = SquareCross()
    jitter = scenarios.RoomJitter(base, max_shift=1.5)
    eps = jitter.sample(256, 4, True, torch.Generator().manual_seed(3), "cpu")
    plain = base.sample(256, 4, True, torch.Generator().manual_seed(3), "cpu")
    # the same generator draws the same starts and goals first: the wrapped scenario's episodes are kept
    assert torch.equal(eps.start, plain.start) and torch.equal(eps.goal, plain.goal)
    points = eps.walls.flatten(1, 2)
    lo, hi = points.amin(1), points.amax(1)
    half = torch.tensor([base.width / 2, base.height / 2])
    out_lo, out_hi = -half - lo, hi - half  # [B, 2] outward moves of left/bottom and right/top walls
    moves = torch.cat((out_lo, out_hi), dim=1)
    assert moves.min() >= 0 and moves.max() <= 1.5 + 1e-5
    assert moves.std() > 0.3  # drawn per wall and episode, not one shift for all
    assert torch.allclose(eps.walls[:, :, 1], eps.walls.roll(-1, dims=1)[:, :, 0])  # the walls still close the room


def test_room_jitter_open_episodes_put_every_wall_beyond_the_scan_range():
    from torchrl_crowd.envs import CrowdEnv

    env = CrowdEnv(scenario=scenarios.RoomJitter(CircleCross(), open_fraction=1.0), num_envs=4, n_humans=3, robot=True,
                   n_rays=90, max_range=6.0, seed=0)
    td = env.reset()
    ranges = td["robot", "observation", "scan"]
    human_free = ranges >= 6.0 - 1e-4
    assert human_free.float().mean() > 0.8  # only the 3 humans' discs return less than max_range
    plain = CrowdEnv(scenario="circle_cross", num_envs=4, n_humans=0, robot=True, n_rays=90, max_range=6.0, seed=0)
    assert (plain.reset()["robot", "observation", "scan"] < 6.0 - 1e-4).float().mean() > 0.5  # the 8 m room's walls


def test_room_jitter_refuses_bad_values_and_rooms_that_are_not_rectangles():
    with pytest.raises(ValueError, match="max_shift"):
        scenarios.RoomJitter(SquareCross(), max_shift=-1.0)
    with pytest.raises(ValueError, match="open_fraction"):
        scenarios.RoomJitter(SquareCross(), open_fraction=1.5)
    with pytest.raises(TypeError, match="Scenario"):
        scenarios.RoomJitter("square_cross")
    with pytest.raises(ValueError, match="4 walls"):
        scenarios.RoomJitter(OpenRoom(), max_shift=1.0).sample(2, 2, False, torch.Generator(), "cpu")
    slanted = torch.tensor([[[0.0, 0.0], [4.0, 1.0]], [[4.0, 1.0], [4.0, 4.0]], [[4.0, 4.0], [0.0, 4.0]], [[0.0, 4.0], [0.0, 0.0]]])
    room = Room(slanted, start_regions=[[1.0, 1.5, 3.0, 3.5]], goal_regions=[[1.0, 1.5, 3.0, 3.5]], clearance=0.3)
    with pytest.raises(ValueError, match="axis-aligned"):
        scenarios.RoomJitter(room, max_shift=1.0).sample(2, 1, False, torch.Generator(), "cpu")


def test_heading_jitter_turns_only_the_chosen_agents_within_the_angle():
    import math

    base = SquareCross()
    plain = base.sample(512, 4, True, torch.Generator().manual_seed(5), "cpu")
    facing = torch.atan2(*(plain.goal - plain.start).flip(-1).unbind(-1))  # the env's default: face the goal
    for agents, turned in (("robot", [False] * 4 + [True]), ("humans", [True] * 4 + [False]), ("all", [True] * 5)):
        eps = scenarios.HeadingJitter(base, max_angle=1.0, agents=agents).sample(512, 4, True,
                                                                                 torch.Generator().manual_seed(5), "cpu")
        assert torch.equal(eps.start, plain.start) and torch.equal(eps.goal, plain.goal)
        turn = torch.remainder(eps.heading - facing + math.pi, 2 * math.pi) - math.pi  # [B, A]
        moved = turn.abs().amax(0) > 1e-5
        assert moved.tolist() == turned, agents
        assert turn.abs().max() <= 1.0 + 1e-5 and turn[:, moved].std() > 0.4  # ~U(-1, 1): std 0.58
    anywhere = scenarios.HeadingJitter(base, max_angle=math.pi, agents="robot").sample(2000, 2, True, torch.Generator(), "cpu")
    assert anywhere.heading[:, -1].abs().max() <= math.pi and (anywhere.heading[:, -1].abs() > 3 * math.pi / 4).float().mean() > 0.15
    # without a robot, "robot" turns nobody and "humans" everybody
    no_robot = scenarios.HeadingJitter(base, max_angle=1.0, agents="robot").sample(8, 3, False, torch.Generator(), "cpu")
    delta = no_robot.goal - no_robot.start
    assert torch.allclose(no_robot.heading, torch.atan2(delta[..., 1], delta[..., 0]), atol=1e-6)
    with pytest.raises(ValueError, match="max_angle"):
        scenarios.HeadingJitter(base, max_angle=4.0)
    with pytest.raises(ValueError, match="agents"):
        scenarios.HeadingJitter(base, agents="robots")


def test_mirror_reflects_whole_episodes_so_the_robot_starts_in_every_corner():
    import math

    base = SquareCross()
    plain = base.sample(2000, 4, True, torch.Generator().manual_seed(3), "cpu")
    mirrored = scenarios.Mirror(base, "xy").sample(2000, 4, True, torch.Generator().manual_seed(3), "cpu")
    sign = torch.sign(mirrored.start[:, -1] * plain.start[:, -1])  # [B, 2]: the reflection each episode drew
    assert torch.equal(mirrored.start, plain.start * sign.unsqueeze(1))
    assert torch.equal(mirrored.goal, plain.goal * sign.unsqueeze(1))
    corners, counts = torch.unique(torch.sign(mirrored.start[:, -1]), dim=0, return_counts=True)
    assert corners.shape[0] == 4 and counts.min() > 400  # each of the 4 with probability 1/4
    # the room is symmetric: every episode keeps its 4 walls (as a set of segments)
    assert torch.equal(mirrored.walls.flatten(1, 2).abs().amax(1), plain.walls.flatten(1, 2).abs().amax(1))
    only_x = scenarios.Mirror(base, "x").sample(500, 4, True, torch.Generator().manual_seed(3), "cpu")
    assert (only_x.start[:, -1, 1] < 0).all() and (only_x.start[:, -1, 0] > 0).any()
    # given headings and velocities reflect like vectors; the heading jitter outside turns from the reflected goal
    turned = scenarios.HeadingJitter(scenarios.Mirror(base), 0.5, agents="robot").sample(
        2000, 4, True, torch.Generator().manual_seed(1), "cpu")
    facing = torch.atan2(*(turned.goal - turned.start)[:, -1].flip(-1).unbind(-1))
    assert (torch.remainder(turned.heading[:, -1] - facing + math.pi, 2 * math.pi) - math.pi).abs().max() <= 0.5 + 1e-5
    from torchrl_crowd.scenarios import Episodes

    one = Episodes(start=torch.tensor([[[1.0, 2.0]]]).expand(64, 1, 2).clone(), goal=torch.zeros(64, 1, 2),
                   walls=torch.zeros(64, 0, 2, 2), heading=torch.full((64, 1), 0.3),
                   velocity=torch.tensor([[[0.5, 0.2]]]).expand(64, 1, 2).clone())

    class Fixed(scenarios.Scenario):
        name, max_humans, default_humans = "fixed", 1, 1

        def sample(self, num_envs, n_humans, robot, generator, device):
            return Episodes(**{k: v.clone() for k, v in vars(one).items() if v is not None})

    out = scenarios.Mirror(Fixed()).sample(64, 1, False, torch.Generator().manual_seed(0), "cpu")
    unit = torch.stack((torch.cos(out.heading), torch.sin(out.heading)), -1)  # [B, 1, 2]
    s = torch.sign(out.start / one.start)
    assert torch.allclose(unit, torch.stack((torch.cos(torch.tensor(0.3)), torch.sin(torch.tensor(0.3)))) * s, atol=1e-6)
    assert torch.allclose(out.velocity, one.velocity * s)
    with pytest.raises(ValueError, match="axes"):
        scenarios.Mirror(base, "z")
