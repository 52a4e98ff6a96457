"""Multi-agent PPO on ``CrowdEnv`` with stock TorchRL parts, laid out like TorchRL's multi-agent PPO tutorial.

The crowd is the only learning group (``robot=False``): ``H`` humans walk to their goals in the
``circle_cross`` room, each reading its flat observation ``(humans, observation)`` ``[B, H, 6 + R]``
(internal state, then the depth scan). Every part is TorchRL's own: a shared-parameter
``MultiAgentMLP`` policy behind a ``TanhNormal`` ``ProbabilisticActor``, a centralised
``MultiAgentMLP`` critic (MAPPO; ``--ippo`` for a decentralised one), a ``Collector``, a
``ReplayBuffer`` over the batch, ``ClipPPOLoss`` and GAE.

One difference from the tutorial, on purpose: the tutorial copies the root ``done`` onto every
agent because VMAS has no per-agent ending. ``CrowdEnv`` has one (an agent is done from the step
it reaches its goal or collides), so GAE reads ``(humans, done)`` / ``(humans, terminated)`` as
they are; ``docs/interop.md`` says what the copy would do instead.

Run (the defaults are the tutorial's batch and PPO settings with a 90-ray scan; minutes per
iteration on a laptop CPU)::

    python examples/multiagent_ppo_crowd.py --iterations 5
    python examples/multiagent_ppo_crowd.py --iterations 2 --num-envs 4 --steps 20 --epochs 2 --minibatch 40 --n-rays 16
"""
from __future__ import annotations

import argparse
import math

import torch
from tensordict.nn import TensorDictModule, set_composite_lp_aggregate
from tensordict.nn.distributions import NormalParamExtractor
from torchrl.collectors import Collector
from torchrl.data.replay_buffers import ReplayBuffer
from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
from torchrl.data.replay_buffers.storages import LazyTensorStorage
from torchrl.envs import RewardSum, TransformedEnv
from torchrl.envs.utils import check_env_specs
from torchrl.modules import MultiAgentMLP, ProbabilisticActor, TanhNormal
from torchrl.objectives import ClipPPOLoss, ValueEstimators

from torchrl_crowd.envs import CrowdEnv

GROUP = "humans"


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--iterations", type=int, default=5, help="collection + optimisation rounds")
    parser.add_argument("--num-envs", type=int, default=60, help="batched scenes B")
    parser.add_argument("--steps", type=int, default=100, help="env steps per collection (frames per batch = B x steps)")
    parser.add_argument("--n-humans", type=int, default=3)
    parser.add_argument("--n-rays", type=int, default=90, help="rays per scan (the paper uses 720)")
    parser.add_argument("--time-limit", type=float, default=10.0, help="episode length, seconds (dt = 0.1 s)")
    parser.add_argument("--epochs", type=int, default=30, help="passes over each batch")
    parser.add_argument("--minibatch", type=int, default=400, help="minibatch size, in env steps")
    parser.add_argument("--lr", type=float, default=3e-4)
    parser.add_argument("--cells", type=int, default=256, help="width of the hidden layers")
    parser.add_argument("--ippo", action="store_true", help="decentralised critic (IPPO) instead of MAPPO")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    for name in ("iterations", "num_envs", "steps", "n_humans", "n_rays", "epochs", "minibatch", "cells"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if not (math.isfinite(args.time_limit) and args.time_limit > 0):
        parser.error(f"--time-limit must be a positive number of seconds, got {args.time_limit}")
    if args.minibatch > args.num_envs * args.steps:
        parser.error(f"--minibatch {args.minibatch} is larger than a batch ({args.num_envs} envs x {args.steps} steps)")
    return args


def main(argv: list[str] | None = None) -> list[dict[str, float]]:
    """Trains for ``--iterations`` rounds; returns one dict of metrics per round."""
    args = parse_args(argv)
    torch.manual_seed(args.seed)
    set_composite_lp_aggregate(False).set()
    device = torch.device(args.device)
    frames_per_batch = args.num_envs * args.steps

    # -- environment: the only line that differs from a VMAS set-up ------------------------------
    env = CrowdEnv("circle_cross", num_envs=args.num_envs, n_humans=args.n_humans, robot=False, device=device,
                   seed=args.seed, n_rays=args.n_rays, time_limit=args.time_limit, observation_mode="flat")
    env = TransformedEnv(env, RewardSum(in_keys=[env.reward_key], out_keys=[(GROUP, "episode_reward")]))
    check_env_specs(env)

    # -- policy: one MLP shared by the humans, (loc, scale) of a TanhNormal in the action bounds ----
    n_obs = env.observation_spec[GROUP, "observation"].shape[-1]
    n_act = env.full_action_spec[env.action_key].shape[-1]
    policy_net = torch.nn.Sequential(
        MultiAgentMLP(n_agent_inputs=n_obs, n_agent_outputs=2 * n_act, n_agents=env.n_agents, centralised=False,
                      share_params=True, device=device, depth=2, num_cells=args.cells, activation_class=torch.nn.Tanh),
        NormalParamExtractor(),
    )
    policy_module = TensorDictModule(policy_net, in_keys=[(GROUP, "observation")],
                                     out_keys=[(GROUP, "loc"), (GROUP, "scale")])
    bounds = env.full_action_spec_unbatched[env.action_key].space
    policy = ProbabilisticActor(
        module=policy_module, spec=env.action_spec_unbatched, in_keys=[(GROUP, "loc"), (GROUP, "scale")],
        out_keys=[env.action_key], distribution_class=TanhNormal,
        distribution_kwargs={"low": bounds.low, "high": bounds.high}, return_log_prob=True,
    )

    # -- critic: one value per human, from every human's observation (MAPPO) or its own (IPPO) -----
    critic_net = MultiAgentMLP(n_agent_inputs=n_obs, n_agent_outputs=1, n_agents=env.n_agents,
                               centralised=not args.ippo, share_params=True, device=device, depth=2,
                               num_cells=args.cells, activation_class=torch.nn.Tanh)
    critic = TensorDictModule(critic_net, in_keys=[(GROUP, "observation")], out_keys=[(GROUP, "state_value")])

    # -- data: a collector of B x steps frames, a buffer holding one batch --------------------------
    collector = Collector(env, policy, device=device, storing_device=device, frames_per_batch=frames_per_batch,
                          total_frames=frames_per_batch * args.iterations, auto_register_policy_transforms=False)
    replay_buffer = ReplayBuffer(storage=LazyTensorStorage(frames_per_batch, device=device),
                                 sampler=SamplerWithoutReplacement(), batch_size=args.minibatch)

    # -- loss: clipped PPO, GAE on the per-agent reward and per-agent endings ------------------------
    loss_module = ClipPPOLoss(actor_network=policy, critic_network=critic, clip_epsilon=0.2, entropy_coeff=1e-4,
                              normalize_advantage=False)  # no normalising across the agent dimension
    loss_module.set_keys(reward=env.reward_key, action=env.action_key, value=(GROUP, "state_value"),
                         done=(GROUP, "done"), terminated=(GROUP, "terminated"))
    loss_module.make_value_estimator(ValueEstimators.GAE, gamma=0.99, lmbda=0.9)
    gae = loss_module.value_estimator
    optim = torch.optim.Adam(loss_module.parameters(), args.lr)

    history = []
    for iteration, batch in enumerate(collector):  # batch: [B, steps]
        with torch.no_grad():
            gae(batch, params=loss_module.critic_network_params, target_params=loss_module.target_critic_network_params)
        replay_buffer.extend(batch.reshape(-1))
        for _ in range(args.epochs):
            for _ in range(frames_per_batch // args.minibatch):
                losses = loss_module(replay_buffer.sample())
                loss = losses["loss_objective"] + losses["loss_critic"] + losses["loss_entropy"]
                loss.backward()
                torch.nn.utils.clip_grad_norm_(loss_module.parameters(), 1.0)
                optim.step()
                optim.zero_grad()
        collector.update_policy_weights_()

        # an episode's return is read where the whole scene ends (root done), once per human
        ended = batch["next", "done"].squeeze(-1)  # [B, steps]
        returns = batch["next", GROUP, "episode_reward"][ended]  # [episodes, H, 1]
        reached = batch["next", GROUP, "info", "reached_goal"].float().sum() / (args.num_envs * args.n_humans)
        metrics = {
            "iteration": iteration,
            "episodes": int(ended.sum()),
            "episode_reward_mean": float(returns.mean()) if returns.numel() else float("nan"),
            "goals_per_human": float(reached),
            "loss_objective": float(losses["loss_objective"].detach()),
            "loss_critic": float(losses["loss_critic"].detach()),
        }
        history.append(metrics)
        print(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in metrics.items()), flush=True)
    collector.shutdown()
    return history


if __name__ == "__main__":
    main()
