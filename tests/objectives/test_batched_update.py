"""BatchedMADDPGUpdate: one stacked pass equals N sequential per-agent steps (weights, Adam states, losses).

In float32 to ``TOL`` (the products run in another order), in float64 to ``TOL64``: the same math, not a close one.
"""

from __future__ import annotations

import copy
import warnings

import pytest
import torch
from tensordict import TensorDict
from torch import nn
from torchrl.data import Bounded

from flock_torchrl.modules import make_maddpg_actor, make_maddpg_critic
from flock_torchrl.objectives import BatchedMADDPGUpdate, ForeachSoftUpdate, MADDPGLoss, MADDPGOptimizers

N, OBS, ACT, K = 3, 5, 2, 32
ROUNDS = 4
TOL = {"atol": 1e-5, "rtol": 1e-4}
TOL64 = {"atol": 1e-12, "rtol": 1e-10}


@pytest.fixture(autouse=True)
def _no_updater_warning():
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="No target network updater")
        yield


def make_parts(*, fused: bool = False, symmetric: bool = True, share: bool = False, max_grad_norm: float | None = 0.5,
               activation: type[nn.Module] = nn.ReLU, regularization: float = 0.01):
    torch.manual_seed(0)
    low, high = (-torch.ones(N, ACT), torch.ones(N, ACT)) if symmetric else (torch.zeros(N, ACT), torch.ones(N, ACT))
    actor = make_maddpg_actor(Bounded(low, high, shape=(N, ACT)), OBS, num_cells=16, share_params=share,
                              activation_class=activation)
    critic = make_maddpg_critic(N, OBS, ACT, num_cells=16, share_params=share, activation_class=activation)
    loss = MADDPGLoss(actor, critic, gamma=0.9, actor_regularization=regularization)
    optimizers = MADDPGOptimizers(loss, actor_lr=0.01, critic_lr=0.02, max_grad_norm=max_grad_norm, fused=fused)
    return loss, optimizers, ForeachSoftUpdate(loss, tau=0.1)


def make_batch(seed: int, *, per_agent_terminated: bool = False) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    terminated = torch.rand(K, *((N,) if per_agent_terminated else ()), 1, generator=g) < 0.25
    return TensorDict(
        {
            ("agents", "observation"): torch.randn(K, N, OBS, generator=g),
            ("agents", "action"): torch.rand(K, N, ACT, generator=g) * 2 - 1,
            ("next", "agents", "observation"): torch.randn(K, N, OBS, generator=g),
            ("next", "agents", "reward"): torch.randn(K, N, 1, generator=g),
            ("next", "terminated"): terminated,
            "priority_weight": torch.rand(K, generator=g).to(torch.get_default_dtype()),
        },
        [K],
    )


def sequential_round(loss: MADDPGLoss, optimizers: MADDPGOptimizers, batches: list[TensorDict]) -> dict:
    """Algorithm 1 agent by agent, the reference."""
    out = {name: [] for name in ("value_loss", "actor_loss", "abs_td_error", "critic_grad_norm", "actor_grad_norm")}
    for agent, batch in enumerate(batches):
        value_loss, abs_td_error = loss.value_loss(batch, agent=agent)
        out["critic_grad_norm"].append(optimizers.step_critic(agent, value_loss))
        actor_loss = loss.actor_loss(batch, agent=agent)
        out["actor_grad_norm"].append(optimizers.step_actor(agent, actor_loss))
        out["value_loss"].append(value_loss.detach())
        out["actor_loss"].append(actor_loss.detach())
        out["abs_td_error"].append(abs_td_error)
    return {name: torch.stack(values) for name, values in out.items()}


def assert_same_state(a: tuple, b: tuple, tol: dict = TOL) -> None:
    loss_a, opt_a, _ = a
    loss_b, opt_b, _ = b
    state_a, state_b = loss_a.state_dict(), loss_b.state_dict()
    assert state_a.keys() == state_b.keys()
    for key in state_a:  # parameters and target parameters
        torch.testing.assert_close(state_a[key], state_b[key], **tol, msg=key)
    for name in ("actor", "critic"):
        for agent in range(N):
            for p_a, p_b in zip(getattr(opt_a, f"{name}_params")[agent], getattr(opt_b, f"{name}_params")[agent]):
                s_a, s_b = getattr(opt_a, name)[agent].state[p_a], getattr(opt_b, name)[agent].state[p_b]
                assert float(s_a["step"]) == float(s_b["step"])
                torch.testing.assert_close(s_a["exp_avg"], s_b["exp_avg"], **tol)
                torch.testing.assert_close(s_a["exp_avg_sq"], s_b["exp_avg_sq"], **tol)


def run_both(seq: tuple, bat: tuple, rounds: int = ROUNDS, tol: dict = TOL, seed: int = 0, **batch_kwargs) -> int:
    """``rounds`` rounds of both paths on the same batches, compared after every round; the rounds that clipped."""
    update = BatchedMADDPGUpdate(bat[0], bat[1])
    clipped = 0
    for round_ in range(rounds):
        if round_ == 2:  # a learning-rate schedule reaches both paths through the per-agent optimizers
            seq[1].set_lr_scale(0.5)
            bat[1].set_lr_scale(0.5)
        batches = [make_batch(seed + 10 * round_ + agent, **batch_kwargs) for agent in range(N)]
        expected = sequential_round(seq[0], seq[1], batches)
        seq[2].step()
        result = update.step(batches)
        bat[2].step()
        for name, value in expected.items():
            assert getattr(result, name).shape == value.shape, name
            torch.testing.assert_close(getattr(result, name), value, **tol, msg=name)
        clipped += int((expected["critic_grad_norm"] > 0.5).sum() + (expected["actor_grad_norm"] > 0.5).sum())
        assert_same_state(seq, bat, tol)
    return clipped


@pytest.mark.parametrize("fused", [False, True])
@pytest.mark.parametrize("symmetric", [True, False])
def test_batched_rounds_equal_sequential_rounds(fused: bool, symmetric: bool) -> None:
    clipped = run_both(make_parts(fused=fused, symmetric=symmetric), make_parts(fused=fused, symmetric=symmetric))
    assert clipped > 0  # the clipping branch was exercised


@pytest.mark.parametrize("variant", ["tanh", "elu", "unclipped", "unregularized", "per_agent_terminated"])
def test_batched_rounds_equal_sequential_rounds_in_every_variant(variant: str) -> None:
    """Tanh's derivative is written out, ELU's is autograd's; no clipping, no regularizer, terminal flags per agent."""
    kwargs = {"tanh": {"activation": nn.Tanh}, "elu": {"activation": nn.ELU}, "unclipped": {"max_grad_norm": None},
              "unregularized": {"regularization": 0.0}}.get(variant, {})
    batch_kwargs = {"per_agent_terminated": True} if variant == "per_agent_terminated" else {}
    run_both(make_parts(**kwargs), make_parts(**kwargs), **batch_kwargs)


@pytest.mark.parametrize("fused", [False, True])
def test_in_float64_the_two_paths_agree_to_rounding(fused: bool) -> None:
    """In float32 a tolerance could hide a small error in the math; in float64 the paths agree to ~1e-13."""
    default = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)
    try:
        assert run_both(make_parts(fused=fused), make_parts(fused=fused), tol=TOL64, seed=300) > 0
    finally:
        torch.set_default_dtype(default)


def test_per_agent_tensors_stay_the_only_state_through_reloads_and_sequential_rounds() -> None:
    """Nothing is swapped into the loss's parameters or the optimizers' states: a reload (as a resumed run does) and
    sequential rounds between batched ones need no resync."""
    seq, bat = make_parts(), make_parts()
    update = BatchedMADDPGUpdate(bat[0], bat[1])
    params = [p for agent in (*bat[1].actor_params, *bat[1].critic_params) for p in agent]
    before = [(p, p.data_ptr()) for p in params]
    for round_ in range(ROUNDS + 2):
        batches = [make_batch(100 + 10 * round_ + agent) for agent in range(N)]
        sequential_round(seq[0], seq[1], batches)
        if round_ == 1:
            sequential_round(bat[0], bat[1], batches)
        else:
            update.step(batches)
        seq[2].step()
        bat[2].step()
        if round_ == 2:  # load_state_dict replaces the optimizer state tensors
            for parts in (seq, bat):
                parts[1].load_state_dict(copy.deepcopy(parts[1].state_dict()))
        assert_same_state(seq, bat)
    after = [p for agent in (*bat[1].actor_params, *bat[1].critic_params) for p in agent]
    assert all(p is q and p.data_ptr() == ptr for (p, ptr), q in zip(before, after))
    assert all(p.grad is None for p in after)


@pytest.mark.parametrize("fused", [False, True])
def test_step_stacked_is_each_agents_own_optimizer_step_bit_for_bit(fused: bool) -> None:
    """One optimizer over the stacked parameters (the agents' states stacked) equals N per-agent steps exactly:
    torch's default per-tensor Adam against its multi-tensor form on the stacks, and fused Adam."""
    grads_of = {}
    for name in ("joint", "per_agent"):
        loss, optimizers, _ = make_parts(fused=fused, max_grad_norm=None)
        torch.manual_seed(1)
        for step in range(3):
            grads = [torch.randn(N, *p.shape) for p in optimizers.critic_params[0]]
            if name == "joint":
                optimizers.step_stacked("critic", grads)
            else:
                for agent in range(N):
                    for p, g in zip(optimizers.critic_params[agent], grads):
                        p.grad = g[agent].clone()
                    optimizers.critic[agent].step()
            if step == 1:  # a reload between steps: the joint step relinks the agents' new states
                optimizers.load_state_dict(copy.deepcopy(optimizers.state_dict()))
        grads_of[name] = (loss.state_dict(), optimizers.state_dict())
    (params_a, states_a), (params_b, states_b) = grads_of["joint"], grads_of["per_agent"]
    for key in params_a:
        assert torch.equal(params_a[key], params_b[key]), key
    for state_a, state_b in zip(states_a["critic"], states_b["critic"]):
        for index in state_a["state"]:
            for key in ("step", "exp_avg", "exp_avg_sq"):
                assert torch.equal(state_a["state"][index][key], state_b["state"][index][key])


def test_rejects_shared_parameters_and_wrong_batch_count() -> None:
    loss, optimizers, _ = make_parts(share=True)
    with pytest.raises(ValueError, match="separate"):
        BatchedMADDPGUpdate(loss, optimizers)
    loss, optimizers, _ = make_parts()
    with pytest.raises(ValueError, match="one batch per agent"):
        BatchedMADDPGUpdate(loss, optimizers).step([make_batch(0)])


def test_trainer_batched_and_sequential_updates_agree_with_uniform_replay(tmp_path) -> None:
    """With uniform replay the N samples of a round draw the same indices either way: same training."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from flock_torchrl.hydra_app import CONFIG_PATH, setup
    from flock_torchrl.trainers.maddpg_trainer import MADDPGTrainer

    setup()
    trainers = {}
    for mode in ("sequential", "batched"):
        GlobalHydra.instance().clear()
        with initialize_config_dir(config_dir=CONFIG_PATH, version_base="1.3"):
            cfg = compose(config_name="config", overrides=[
                "experiment=smoke", "algorithm=maddpg", f"algorithm.update_mode={mode}", "logger=none",
                "algorithm.learning_starts=200", "num_threads=1",
            ])
        GlobalHydra.instance().clear()
        trainer = MADDPGTrainer(cfg, tmp_path / mode)
        while trainer.counters.update_rounds < 3:
            trainer.collect_step()
            while trainer.updates_due():
                trainer.update_round()
        trainers[mode] = trainer
    state_seq, state_bat = trainers["sequential"].loss.state_dict(), trainers["batched"].loss.state_dict()
    for key in state_seq:
        torch.testing.assert_close(state_seq[key], state_bat[key], **TOL, msg=key)
    assert trainers["batched"].batched_update is not None and trainers["sequential"].batched_update is None


def test_stacked_batches_and_a_shared_batch_equal_sequential_rounds() -> None:
    """One [N, K] TensorDict (as sample_per_agent returns) is N batches; N times the same batch is a shared sample."""
    references = {"stacked": make_parts(), "shared": make_parts()}
    parts = {"stacked": make_parts(), "shared": make_parts()}
    updates = {name: BatchedMADDPGUpdate(p[0], p[1]) for name, p in parts.items()}
    for round_ in range(ROUNDS):
        batches = [make_batch(200 + 10 * round_ + agent) for agent in range(N)]
        inputs = {"stacked": (batches, torch.stack(batches)), "shared": ([batches[0]] * N, [batches[0]] * N)}
        for name, (sequential_batches, batched_input) in inputs.items():
            expected = sequential_round(references[name][0], references[name][1], sequential_batches)
            result = updates[name].step(batched_input)
            for key, value in expected.items():
                torch.testing.assert_close(getattr(result, key), value, **TOL, msg=f"{name} {key}")
            references[name][2].step()
            parts[name][2].step()
            assert_same_state(references[name], parts[name])
