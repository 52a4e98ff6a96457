"""How straight a learned crowd walks when it is alone: the largest distance from the start-goal line.

One human in an open workspace (no walls, no one else), starting at the origin facing its goal
``--distance`` m away, in ``--directions`` directions; deterministic actions (the policy's mode), the
crowd's training sensing and kinematics (as in the Table I replay). A walk straight at its goal
scores 0 m; a policy that arcs around an imagined encounter scores its bulge. Printed per model (per code for a crowd with codes): the
largest lateral offset from the line (m, the maximum over directions) and its value 1 s in.

Usage::

    python benchmarks/solo_walk.py runs/crowd/optimal_tp2-open_room-3h runs/crowd/optimal_tp2_detour10-open_room-3h
"""

from __future__ import annotations

import argparse
import math

import torch


def lateral_offsets(model_path: str, distance: float = 3.0, directions: int = 8, seconds: float = 3.0,
                    v_pref: float = 1.25, z: int | None = None) -> tuple[torch.Tensor, float]:
    """``[directions, T+1]`` signed distance (m, left positive) of the lone walker from its start-goal line
    at every env step, and the env step (s). ``z``: the code of a crowd with latent codes (``None``: one
    drawn per direction, as the crowd draws them)."""
    from torchrl_crowd.crowds import LearnedCrowd
    from torchrl_crowd.envs import CrowdEnv
    from torchrl_crowd.eval.replay import _model_env_options, _next_step
    from torchrl_crowd.scenarios import Replay

    crowd = LearnedCrowd.load(model_path, sample=False, z=z)
    angle = torch.arange(directions) * (2 * math.pi / directions)
    unit = torch.stack([angle.cos(), angle.sin()], -1)  # [D, 2]
    dt = float(crowd.recipe["env"]["dt"])
    scenario = Replay(torch.zeros(directions, 1, 2), (distance * unit).unsqueeze(1), angle.unsqueeze(1),
                      torch.full((directions, 1), v_pref), torch.full((directions, 1), 0.3), walls=None,
                      robot=False, velocities=(v_pref * unit).unsqueeze(1))
    env = CrowdEnv(scenario, num_envs=directions, n_humans=1, robot=False, dt=dt, time_limit=seconds + dt,
                   scans=True, goal_tolerance=0.1, **_model_env_options(crowd, dt))
    state_keys = list(getattr(crowd, "state_keys", ()))
    with torch.inference_mode():
        td = env.reset()
        reset = crowd.reset(td, torch.ones(directions, dtype=torch.bool))
        td = td if reset is None else reset
        positions = [td.get(("world", "position"))[:, 0].clone()]
        for _ in range(int(round(seconds / dt))):
            td = env.step(crowd(td))
            td = _next_step(td, state_keys)
            positions.append(td.get(("world", "position"))[:, 0].clone())
    path = torch.stack(positions, 1)  # [D, T+1, 2]
    return path[..., 1] * unit[:, None, 0] - path[..., 0] * unit[:, None, 1], dt


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("models", nargs="+", help="run directories, checkpoints or zoo names")
    parser.add_argument("--distance", type=float, default=3.0, help="start-to-goal distance (m)")
    parser.add_argument("--directions", type=int, default=8)
    args = parser.parse_args(argv)
    print("| model | largest offset from the line [m] | offset after 1 s [m] |\n|---|---|---|")
    from torchrl_crowd.crowds import LearnedCrowd

    for model in args.models:
        n_codes = LearnedCrowd.load(model).n_codes
        for z in range(n_codes) if n_codes else [None]:  # a crowd with codes: one row per code
            offsets, dt = lateral_offsets(model, args.distance, args.directions, z=z)
            after_1s = offsets[:, min(int(round(1.0 / dt)), offsets.shape[1] - 1)].abs().max()
            label = model if z is None else f"{model} z={z}"
            print(f"| {label} | {offsets.abs().max():.3f} | {after_1s:.3f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
