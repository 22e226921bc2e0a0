import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Composite, Unbounded

from flock_torchrl.policies import RandomPolicy


def _spec(b=4, n=3, force=2.0):
    return Composite(
        agents=Composite(action=Bounded(low=-force, high=force, shape=(b, n, 2)), shape=(b, n)), shape=(b,)
    )


def test_actions_inside_bounds_and_cover_them():
    policy = RandomPolicy(_spec(b=256), generator=torch.Generator().manual_seed(0))
    action = policy(TensorDict({}, batch_size=[256]))["agents", "action"]
    assert action.shape == (256, 3, 2)
    assert action.min() >= -2.0 and action.max() <= 2.0
    assert action.min() < -1.9 and action.max() > 1.9  # uniform over the whole box
    assert abs(float(action.mean())) < 0.05


def test_seeded_generators_reproduce():
    a = RandomPolicy(_spec(), generator=torch.Generator().manual_seed(7))(TensorDict({}, batch_size=[4]))
    b = RandomPolicy(_spec(), generator=torch.Generator().manual_seed(7))(TensorDict({}, batch_size=[4]))
    c = RandomPolicy(_spec(), generator=torch.Generator().manual_seed(8))(TensorDict({}, batch_size=[4]))
    torch.testing.assert_close(a["agents", "action"], b["agents", "action"])
    assert not torch.equal(a["agents", "action"], c["agents", "action"])


def test_global_rng_untouched():
    torch.manual_seed(3)
    expected = torch.rand(1)
    torch.manual_seed(3)
    RandomPolicy(_spec(), generator=torch.Generator().manual_seed(0))(TensorDict({}, batch_size=[4]))
    torch.testing.assert_close(torch.rand(1), expected)


def test_bare_leaf_spec_and_errors():
    leaf = Bounded(low=-1.0, high=1.0, shape=(2, 3, 2))
    policy = RandomPolicy(leaf)
    assert policy.out_keys == [("agents", "action")]
    with pytest.raises(TypeError, match="Bounded"):
        RandomPolicy(Unbounded(shape=(2, 2)))
    with pytest.raises(ValueError, match="does not fit"):
        policy(TensorDict({}, batch_size=[5]))
    with pytest.raises(TypeError, match="Generator"):
        RandomPolicy(leaf, generator=0)


def test_single_env_spec_serves_a_larger_batch():
    policy = RandomPolicy(_spec(b=1), generator=torch.Generator().manual_seed(0))
    action = policy(TensorDict({}, batch_size=[64]))["agents", "action"]
    assert action.shape == (64, 3, 2)
    assert action.std(0).min() > 0.5  # every env draws its own action
