"""Shared fixtures."""
import pytest
import torch


@pytest.fixture
def one_thread():
    """Run a test with one intra-op thread (robust timings and results on a shared 2-core machine)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture
def step_side_by_side():
    """``step(envs, tds, generator)``: the same seeded uniform random actions (``[-1, 1]``) into each env's
    TensorDict, one ``env.step`` each; returns the stepped TensorDicts (``"next"`` inside), in order."""

    def step(envs, tds, generator):
        env = envs[0]
        actions = {group: torch.rand(env.num_envs, env._slices[group].stop - env._slices[group].start, 2,
                                     generator=generator) * 2 - 1 for group in env.group_names}
        for td in tds:
            for group, action in actions.items():
                td[group, "action"] = action.clone()
        return [env.step(td) for env, td in zip(envs, tds)]

    return step
