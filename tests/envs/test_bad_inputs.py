"""Bad input to FlockingEnv and its PettingZoo view ends in one clear error naming the value, or in valid behaviour.

Also the keywords stock TorchRL code passes to a ``VmasEnv``-like constructor (``n_agents``, ``group_map``,
``categorical_actions``) and the Gymnasium-style ``reset(seed=...)``.
"""
import warnings

import numpy as np
import pytest
import torch
from pettingzoo.test import render_test
from pettingzoo.utils.conversions import parallel_to_aec
from tensordict import TensorDict
from torchrl.envs import StepCounter, TransformedEnv
from torchrl.envs.utils import MarlGroupMapType, check_env_specs

from flock_torchrl.envs import FlockingConfig, FlockingEnv, FlockingParallelEnv, RewardConfig

BAD_SEEDS = [
    ("a", TypeError, "got 'a' of type str"),
    (1.5, TypeError, "got 1.5 of type float"),
    (True, TypeError, "got True of type bool"),
    (torch.tensor(5), TypeError, r"got tensor\(5\) of type Tensor"),
    (-1, ValueError, r"in \[0, 2\*\*64\), got -1"),
    (2**70, ValueError, f"got {2**70}"),
]


def _targets(env: FlockingEnv, **reset_kwargs) -> torch.Tensor:
    return env.reset(**reset_kwargs)["state", "target_pos"].clone()


def _env(num_envs: int = 2, **kwargs) -> FlockingEnv:
    env = FlockingEnv(num_envs=num_envs, scenario=kwargs.pop("scenario", "free"), seed=0, **kwargs)
    env.reset()
    return env


def _step(env: FlockingEnv, action) -> TensorDict:
    td = env.set_state()
    td["agents", "action"] = action
    return env.step(td)["next"]


# ------------------------------------------------------------------ seeding
def test_reset_seed_is_set_seed_then_reset():
    env = FlockingEnv(num_envs=3, scenario="static", seed=0)
    first, second = _targets(env, seed=5), _targets(env, seed=5)
    assert torch.equal(first, second)
    env.set_seed(5)
    assert torch.equal(_targets(env), first)
    assert not torch.equal(_targets(env, seed=6), first)
    assert not torch.equal(_targets(env), _targets(env))  # without a seed, resets still draw new episodes


def test_reset_seed_passes_through_a_transformed_env():
    env = TransformedEnv(FlockingEnv(num_envs=2, scenario="static", seed=0), StepCounter())
    assert torch.equal(_targets(env, seed=3), _targets(env, seed=3))


@pytest.mark.parametrize("seed", [np.int64(7), 2**64 - 1, 0])
def test_numpy_and_extreme_seeds_are_accepted(seed):
    env = FlockingEnv(num_envs=1, scenario="static", seed=seed)
    assert torch.equal(_targets(env, seed=seed), _targets(env, seed=seed))


@pytest.mark.parametrize("seed, error, match", BAD_SEEDS)
def test_bad_seeds_are_named_everywhere(seed, error, match):
    env = FlockingEnv(num_envs=1, scenario="free", seed=0)
    with pytest.raises(error, match=match):
        env.set_seed(seed)
    with pytest.raises(error, match=match):
        env.reset(seed=seed)
    with pytest.raises(error, match=match):
        FlockingEnv(num_envs=1, seed=seed)
    with pytest.raises(error, match=match):
        FlockingParallelEnv(seed=0).reset(seed=seed)
    with pytest.raises(error, match=match):
        FlockingParallelEnv(seed=seed)


def test_a_bad_seed_leaves_the_generator_untouched():
    env = FlockingEnv(num_envs=1, scenario="static", seed=0)
    state = env.rng.get_state()
    with pytest.raises(TypeError):
        env.set_seed(1.5)  # int(1.5) = 1 used to be applied before TorchRL's own seed_generator raised
    assert torch.equal(env.rng.get_state(), state)


def test_unknown_reset_keyword_is_named():
    env = FlockingEnv(num_envs=1, scenario="free", seed=0)
    with pytest.raises(TypeError, match=r"unexpected keyword argument\(s\) \['sede'\]"):
        env.reset(sede=5)


# ------------------------------------------------------------------ actions
@pytest.mark.parametrize("dtype", [torch.bool, torch.complex64])
def test_bool_and_complex_actions_are_refused(dtype):
    env = _env()
    with pytest.raises(TypeError, match=f"real forces .*got {dtype}"):
        _step(env, torch.ones(2, 3, 2, dtype=dtype))


@pytest.mark.parametrize("validate", [True, False])
def test_meta_action_is_refused_naming_the_device(validate):
    env = _env(validate_actions=validate)
    td = env.set_state().clone()
    td.clear_device_()  # a deviceless tensordict keeps the meta tensor as it is
    td["agents", "action"] = torch.ones(2, 3, 2, device="meta")
    with pytest.raises(ValueError, match="on device meta; this FlockingEnv runs on cpu"):
        env.step(td)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_action_on_another_device_is_refused():
    env = _env(device="cuda")
    td = env.set_state().clone()
    td.clear_device_()
    td["agents", "action"] = torch.ones(2, 3, 2)
    with pytest.raises(ValueError, match="on device cpu; this FlockingEnv runs on cuda"):
        env.step(td)


def test_missing_action_key_is_named():
    env = _env()
    with pytest.raises(KeyError, match=r"needs the action \('agents', 'action'\)"):
        env.step(env.set_state())


@pytest.mark.parametrize("dtype", [torch.float64, torch.float16, torch.bfloat16, torch.int64, torch.uint8])
def test_real_actions_of_any_dtype_are_forces(dtype):
    env = _env(n_robots=1)
    out = _step(env, torch.ones(2, 1, 2, dtype=dtype))
    torch.testing.assert_close(out["state", "robot_vel"][:, 0], torch.full((2, 2), 0.1))


def test_action_that_requires_grad_steps_without_a_warning():
    env = _env()
    action = torch.full((2, 3, 2), 0.5, requires_grad=True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = _step(env, action)
    reference = _step(_env(), torch.full((2, 3, 2), 0.5))
    assert torch.equal(out["state", "robot_vel"], reference["state", "robot_vel"])


# ------------------------------------------------------------------ episode length
def test_step_past_max_steps_without_a_reset_names_the_env():
    env = FlockingEnv(num_envs=2, scenario="free", seed=0, max_steps=3)
    td = env.reset()
    for _ in range(3):
        td = _step(env, torch.zeros(2, 3, 2))
    assert bool(td["truncated"].all())
    with pytest.raises(RuntimeError, match=r"env\(s\) \[0, 1\] already ran max_steps=3 steps"):
        _step(env, torch.zeros(2, 3, 2))
    env.reset(TensorDict({"_reset": torch.tensor([[True], [False]])}, batch_size=[2]))
    with pytest.raises(RuntimeError, match=r"env\(s\) \[1\] already ran"):
        _step(env, torch.zeros(2, 3, 2))
    env.reset(TensorDict({"_reset": torch.tensor([[False], [True]])}, batch_size=[2]))
    assert _step(env, torch.zeros(2, 3, 2))["state", "step_count"].squeeze(-1).tolist() == [1, 1]


def test_step_count_set_by_hand_or_restored_is_checked_too():
    env = FlockingEnv(num_envs=2, scenario="free", seed=0, max_steps=5)
    env.reset()
    env.set_state(step_count=torch.tensor([[5], [2]]))
    with pytest.raises(RuntimeError, match=r"env\(s\) \[0\] already ran max_steps=5"):
        _step(env, torch.zeros(2, 3, 2))
    twin = FlockingEnv(num_envs=2, scenario="free", seed=1, max_steps=5)
    twin.reset()
    twin.load_state_dict(env.state_dict())
    with pytest.raises(RuntimeError, match=r"env\(s\) \[0\] already ran"):
        _step(twin, torch.zeros(2, 3, 2))
    env.set_state(step_count=torch.tensor([[4], [2]]))
    assert _step(env, torch.zeros(2, 3, 2))["truncated"].squeeze(-1).tolist() == [True, False]


@pytest.mark.parametrize("bad", [-1, 6, 2.5])
def test_set_state_step_count_outside_the_episode_is_named(bad):
    env = FlockingEnv(num_envs=1, scenario="free", seed=0, max_steps=5)
    env.reset()
    with pytest.raises(ValueError, match=rf"step_count' must hold whole numbers in \[0, max_steps=5\], got {bad}"):
        env.set_state(step_count=torch.tensor([[bad]]))


def test_rollouts_still_reset_ended_episodes_themselves():
    env = FlockingEnv(num_envs=2, scenario="free", seed=0, max_steps=4)
    td = env.rollout(11, break_when_any_done=False)
    assert td["state", "step_count"][0, :, 0].tolist() == [0, 1, 2, 3, 0, 1, 2, 3, 0, 1, 2]
    td = env.reset()
    for _ in range(9):
        td["agents", "action"] = torch.zeros(2, 3, 2)
        _, td = env.step_and_maybe_reset(td)


# ------------------------------------------------------------------ the constructor
def test_vmas_keywords_of_stock_torchrl_code_are_accepted():
    env = FlockingEnv(scenario="free", num_envs=2, continuous_actions=True, categorical_actions=True, max_steps=60,
                      device="cpu", seed=0, n_agents=4, group_map=MarlGroupMapType.ALL_IN_ONE_GROUP)
    assert env.n_agents == env.n_robots == 4
    assert env.group_map == {"agents": ["robot_0", "robot_1", "robot_2", "robot_3"]}
    check_env_specs(env)
    assert FlockingEnv(num_envs=1, n_agents=2, n_robots=2).n_robots == 2
    assert FlockingEnv(num_envs=1, categorical_actions=False).n_agents == 3  # ignored: the actions are continuous
    same = FlockingEnv(num_envs=1, n_robots=2, group_map={"agents": ("robot_0", "robot_1")})
    assert same.group_map == {"agents": ["robot_0", "robot_1"]}


@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        ({"n_agents": 4, "n_robots": 3}, ValueError, "n_agents=4 and n_robots=3 conflict"),
        ({"n_agents": 0}, ValueError, "n_agents .* must be an int >= 1, got 0"),
        ({"n_agents": 2.0}, ValueError, "n_agents .* got 2.0"),
        ({"group_map": MarlGroupMapType.ONE_GROUP_PER_AGENT}, ValueError, "unsupported group_map .*ONE_GROUP_PER"),
        ({"group_map": {"robots": ["robot_0", "robot_1", "robot_2"]}}, ValueError, "unsupported group_map"),
        ({"group_map": {"agents": ["robot_0"]}}, ValueError, "unsupported group_map"),
        ({"group_map": "agents"}, ValueError, "unsupported group_map 'agents'"),
        ({"categorical_actions": "yes"}, TypeError, "categorical_actions must be a bool, got 'yes'"),
        ({"num_envs": True}, ValueError, "num_envs must be an int >= 1, got True"),
        ({"validate_actions": "no"}, TypeError, "validate_actions must be a bool, got 'no'"),
        ({"compile_kernel": "yes"}, TypeError, "compile_kernel must be a bool or None, got 'yes'"),
        ({"config": {"n_robots": 3}}, TypeError, "config must be a FlockingConfig or None"),
        ({"auto_compile": 5}, TypeError, "auto_compile must be an AutoCompile or None, got 5"),
        ({"dt": True}, ValueError, "dt must be a finite number > 0, got True"),
        ({"start_center": (float("nan"), 0.0)}, ValueError, r"start_center must be 2 finite numbers .* got \(nan"),
        ({"start_center": (0.0, 0.0, 0.0)}, ValueError, "start_center must be 2 finite numbers"),
        ({"wall_zero_velocity": "no"}, ValueError, "wall_zero_velocity must be a bool, got 'no'"),
        ({"reward": {"w_goal": 1.0}}, ValueError, "reward must be a RewardConfig"),
        ({"reward": RewardConfig(w_goal=True)}, ValueError, "reward.w_goal must be finite .* got True"),
    ],
)
def test_bad_constructor_arguments_are_named(kwargs, error, match):
    kwargs = {"num_envs": 1, **kwargs}
    with pytest.raises(error, match=match):
        FlockingEnv(**kwargs)


def test_meta_device_env_is_refused():
    with pytest.raises(ValueError, match="cannot run on the meta device"):
        FlockingEnv(num_envs=1, device="meta")


def test_non_bool_reset_mask_is_named():
    env = _env()
    with pytest.raises(TypeError, match=r"'_reset' mask must be a bool tensor of shape \[2, 1\], got torch.float32"):
        env.reset(TensorDict({"_reset": torch.tensor([[1.0], [0.0]])}, batch_size=[2]))


def test_incomplete_saved_state_names_what_it_lacks():
    env = _env()
    state = env.state_dict()
    del state["_steps"], state["rng"]
    with pytest.raises(KeyError, match=r"saved env state lacks \['_steps', 'rng'\]"):
        env.load_state_dict(state)


def test_start_center_as_a_list_from_a_config_file_is_accepted():
    config = FlockingConfig.from_dict({"n_robots": 4, "start_center": [-0.5, 0.5]})
    assert FlockingEnv(num_envs=1, config=config, seed=0).reset()["state", "robot_pos"].isfinite().all()


@pytest.mark.parametrize("kwargs", [{"env_index": True}, {"agent_index_focus": False}])
def test_bool_render_indices_are_refused(kwargs):
    env = _env()
    with pytest.raises(ValueError, match="out of range"):
        env.render(**kwargs)


# ------------------------------------------------------------------ the PettingZoo view
def _pz(**kwargs) -> FlockingParallelEnv:
    pz = FlockingParallelEnv(scenario="free", seed=0, **kwargs)
    pz.reset()
    return pz


def _zeros(pz: FlockingParallelEnv) -> dict:
    return {agent: np.zeros(2, dtype=np.float32) for agent in pz.agents}


def test_unknown_agent_in_step_is_named():
    pz = _pz()
    with pytest.raises(ValueError, match=r"unknown agent\(s\) \['robot_9'\]"):
        pz.step({**_zeros(pz), "robot_9": np.zeros(2)})


def test_actions_that_are_not_a_dict_are_named():
    pz = _pz()
    with pytest.raises(TypeError, match="actions must be a dict .* got list"):
        pz.step([np.zeros(2)] * 3)


@pytest.mark.parametrize("action", [torch.tensor([1.0, 0.5], requires_grad=True), torch.tensor([1.0, 0.5],
                                    dtype=torch.bfloat16), [1.0, 0.5], (1, 0)])
def test_tensor_list_and_tuple_actions_are_forces(action):
    pz = _pz()
    pz.step({**_zeros(pz), "robot_0": action})
    expected = torch.as_tensor(action, dtype=torch.float32).detach() * 0.1
    torch.testing.assert_close(pz.state_tensors["robot_vel"][0], expected)


@pytest.mark.parametrize("action", [torch.ones(2, device="meta"), torch.ones(2, dtype=torch.bool), torch.ones(3)])
def test_bad_tensor_actions_name_the_agent(action):
    pz = _pz()
    with pytest.raises(ValueError, match="action of robot_1 must be 2 real numbers"):
        pz.step({**_zeros(pz), "robot_1": action})


def test_spaces_of_an_unknown_agent_are_refused():
    pz = FlockingParallelEnv(scenario="free", seed=0)
    for space in (pz.action_space, pz.observation_space):
        with pytest.raises(KeyError, match="unknown agent 'robot_9'"):
            space("robot_9")
    assert pz.action_space("robot_2").shape == (2,)


def test_pettingzoo_view_refuses_num_envs_and_bad_options():
    with pytest.raises(TypeError, match="drives one arena; num_envs=4"):
        FlockingParallelEnv(num_envs=4)
    with pytest.raises(TypeError, match="reset options must be a dict or None, got 3"):
        FlockingParallelEnv(seed=0).reset(options=3)
    assert sorted(FlockingParallelEnv(seed=0).reset(options={"anything": 1})[0]) == ["robot_0", "robot_1", "robot_2"]


def test_step_after_close_asks_for_a_reset():
    pz = _pz()
    pz.close()
    with pytest.raises(RuntimeError, match=r"without a running episode; call reset\(\)"):
        pz.step({agent: np.zeros(2) for agent in pz.possible_agents})
    pz.reset()
    pz.step(_zeros(pz))


def test_human_render_mode_is_refused_naming_the_supported_ones():
    with pytest.raises(ValueError, match=r"unsupported render_mode 'human'; expected None or one of \['rgb_array'\]"):
        FlockingParallelEnv(render_mode="human")


def test_pettingzoo_render_test_passes_for_the_supported_modes():
    # render_test builds a "human" env first and never renders it; there is no window, so that one is built
    # without a render mode, and every mode the metadata lists is checked.
    def make(render_mode=None):
        mode = None if render_mode == "human" else render_mode
        return parallel_to_aec(FlockingParallelEnv(scenario="static", seed=0, render_mode=mode))

    render_test(make)
