import pytest
import torch
from tensordict import TensorDict

from torchrl_crowd.modules import CentralCritic


def td_with(feature, mask=None):
    group = TensorDict({"feature": feature}, batch_size=feature.shape[:-1])
    if mask is not None:
        group["mask"] = mask
    return TensorDict({"humans": group}, batch_size=feature.shape[:-2])


def test_shapes_two_heads_per_agent():
    critic = CentralCritic(feature_dim=6, n_agents=4, hidden=(16, 16))
    td = critic(td_with(torch.randn(3, 7, 4, 6)))
    assert td["humans", "state_value_main"].shape == (3, 7, 4, 1)
    assert td["humans", "state_value_aux"].shape == (3, 7, 4, 1)
    assert not torch.allclose(td["humans", "state_value_main"], td["humans", "state_value_aux"])


def test_centralised_values_depend_on_other_agents_and_per_agent_do_not():
    torch.manual_seed(0)
    feature = torch.randn(5, 3, 6)
    changed = feature.clone()
    changed[:, 2] += 1.0  # only agent 2 changes
    central = CentralCritic(feature_dim=6, n_agents=3, hidden=(16,))
    local = CentralCritic(feature_dim=6, n_agents=3, hidden=(16,), centralised=False)
    v, v_changed = central.values(feature)[0], central.values(changed)[0]
    assert not torch.allclose(v[:, 0], v_changed[:, 0])
    v, v_changed = local.values(feature)[0], local.values(changed)[0]
    assert torch.allclose(v[:, 0], v_changed[:, 0]) and not torch.allclose(v[:, 2], v_changed[:, 2])


def test_split_first_layer_equals_a_layer_on_the_concatenation():
    torch.manual_seed(0)
    critic = CentralCritic(feature_dim=4, n_agents=3, hidden=(8,))
    feature = torch.randn(2, 3, 4)
    # the paper's input: [f_share, f_i] through one linear layer
    weight = torch.cat([critic.share_proj.weight, critic.own_proj.weight], dim=1)
    f_share = feature.flatten(-2).unsqueeze(-2).expand(2, 3, 12)
    pre = torch.cat([f_share, feature], -1) @ weight.T + critic.own_proj.bias
    expected = critic.trunk(pre)
    v_main, v_aux = critic.values(feature)
    assert torch.allclose(torch.cat([v_main, v_aux], -1), expected, atol=1e-6)


def test_mask_hides_absent_agents_and_zeroes_their_values():
    torch.manual_seed(0)
    critic = CentralCritic(feature_dim=6, n_agents=3, hidden=(16,))
    feature = torch.randn(4, 3, 6)
    mask = torch.tensor([True, True, False]).view(1, 3, 1).expand(4, 3, 1)
    other = feature.clone()
    other[:, 2] = torch.randn(4, 6) * 10  # the absent agent's garbage feature
    v = critic(td_with(feature, mask))["humans", "state_value_main"]
    v_other = critic(td_with(other, mask))["humans", "state_value_main"]
    assert torch.allclose(v, v_other)
    assert torch.all(v[:, 2] == 0)


def test_wrong_agent_count_raises():
    critic = CentralCritic(feature_dim=6, n_agents=3)
    with pytest.raises(ValueError, match="n_agents=3"):
        critic.values(torch.randn(2, 4, 6))
    with pytest.raises(ValueError):
        CentralCritic(feature_dim=6, n_agents=0)


def test_latent_conditioned_critic_reads_the_code_and_refuses_a_missing_one():
    torch.manual_seed(0)
    critic = CentralCritic(feature_dim=6, n_agents=2, hidden=(16,), condition_dim=3)
    feature = torch.randn(4, 2, 6)
    codes = torch.nn.functional.one_hot(torch.tensor([0, 1]), 3).float().expand(4, 2, 3)
    other = torch.nn.functional.one_hot(torch.tensor([2, 1]), 3).float().expand(4, 2, 3)
    v_aux = critic.values(feature, condition=codes)[1]
    v_aux_other = critic.values(feature, condition=other)[1]
    assert not torch.allclose(v_aux[:, 0], v_aux_other[:, 0])
    td = td_with(feature)
    with pytest.raises(KeyError, match="latent"):
        critic(td)
    td["humans", "observation", "latent"] = codes
    assert torch.allclose(critic(td)["humans", "state_value_aux"], v_aux)
    with pytest.raises(ValueError, match="condition_dim=3"):
        critic.values(feature)
