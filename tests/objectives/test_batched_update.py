"""BatchedMADDPGUpdate: one stacked pass equals N sequential per-agent steps (weights, Adam states, losses)."""

from __future__ import annotations

import copy
import warnings

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded

from flock_torchrl.modules import make_maddpg_actor, make_maddpg_critic
from flock_torchrl.objectives import BatchedMADDPGUpdate, ForeachSoftUpdate, MADDPGLoss, MADDPGOptimizers

N, OBS, ACT, K = 3, 5, 2, 32
ROUNDS = 4
TOL = {"atol": 1e-5, "rtol": 1e-4}


@pytest.fixture(autouse=True)
def _no_updater_warning():
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="No target network updater")
        yield


def make_parts(*, fused: bool = False, symmetric: bool = True, share: bool = False, max_grad_norm: float = 0.5):
    torch.manual_seed(0)
    low, high = (-torch.ones(N, ACT), torch.ones(N, ACT)) if symmetric else (torch.zeros(N, ACT), torch.ones(N, ACT))
    actor = make_maddpg_actor(Bounded(low, high, shape=(N, ACT)), OBS, num_cells=16, share_params=share)
    critic = make_maddpg_critic(N, OBS, ACT, num_cells=16, share_params=share)
    loss = MADDPGLoss(actor, critic, gamma=0.9, actor_regularization=0.01)
    optimizers = MADDPGOptimizers(loss, actor_lr=0.01, critic_lr=0.02, max_grad_norm=max_grad_norm, fused=fused)
    return loss, optimizers, ForeachSoftUpdate(loss, tau=0.1)


def make_batch(seed: int) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    terminated = torch.rand(K, 1, generator=g) < 0.25
    return TensorDict(
        {
            ("agents", "observation"): torch.randn(K, N, OBS, generator=g),
            ("agents", "action"): torch.rand(K, N, ACT, generator=g) * 2 - 1,
            ("next", "agents", "observation"): torch.randn(K, N, OBS, generator=g),
            ("next", "agents", "reward"): torch.randn(K, N, 1, generator=g),
            ("next", "terminated"): terminated,
            "priority_weight": torch.rand(K, generator=g),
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


def assert_same_state(a: tuple, b: tuple) -> None:
    loss_a, opt_a, _ = a
    loss_b, opt_b, _ = b
    state_a, state_b = loss_a.state_dict(), loss_b.state_dict()
    assert state_a.keys() == state_b.keys()
    for key in state_a:  # parameters and target parameters
        torch.testing.assert_close(state_a[key], state_b[key], **TOL, msg=key)
    for name in ("actor", "critic"):
        for agent in range(N):
            for p_a, p_b in zip(getattr(opt_a, f"{name}_params")[agent], getattr(opt_b, f"{name}_params")[agent]):
                s_a, s_b = getattr(opt_a, name)[agent].state[p_a], getattr(opt_b, name)[agent].state[p_b]
                assert float(s_a["step"]) == float(s_b["step"])
                torch.testing.assert_close(s_a["exp_avg"], s_b["exp_avg"], **TOL)
                torch.testing.assert_close(s_a["exp_avg_sq"], s_b["exp_avg_sq"], **TOL)


@pytest.mark.parametrize("fused", [False, True])
@pytest.mark.parametrize("symmetric", [True, False])
def test_batched_rounds_equal_sequential_rounds(fused: bool, symmetric: bool) -> None:
    seq, bat = make_parts(fused=fused, symmetric=symmetric), make_parts(fused=fused, symmetric=symmetric)
    update = BatchedMADDPGUpdate(bat[0], bat[1])
    clipped = 0
    for round_ in range(ROUNDS):
        if round_ == 2:  # a learning-rate schedule reaches both paths through the per-agent optimizers
            seq[1].set_lr_scale(0.5)
            bat[1].set_lr_scale(0.5)
        batches = [make_batch(10 * round_ + agent) for agent in range(N)]
        expected = sequential_round(seq[0], seq[1], batches)
        seq[2].step()
        result = update.step(batches)
        bat[2].step()
        for name, value in expected.items():
            torch.testing.assert_close(getattr(result, name), value, **TOL, msg=name)
        clipped += int((expected["critic_grad_norm"] > 0.5).sum())
        assert_same_state(seq, bat)
    assert clipped > 0  # the clipping branch was exercised


def test_views_survive_optimizer_reload_and_mixing_with_sequential_steps() -> None:
    seq, bat = make_parts(), make_parts()
    update = BatchedMADDPGUpdate(bat[0], bat[1])
    for round_ in range(ROUNDS):
        batches = [make_batch(100 + 10 * round_ + agent) for agent in range(N)]
        sequential_round(seq[0], seq[1], batches)
        if round_ == 1:
            sequential_round(bat[0], bat[1], batches)  # per-agent steps write into the stacked tensors too
        else:
            update.step(batches)
        seq[2].step()
        bat[2].step()
        if round_ == 2:  # as a resumed run does: load_state_dict replaces the optimizer state tensors
            for parts in (seq, bat):
                parts[1].load_state_dict(copy.deepcopy(parts[1].state_dict()))
            assert not update.critics.in_sync()
        assert_same_state(seq, bat)
    assert update.critics.in_sync() and update.actors.in_sync()


def test_per_agent_parameters_are_views_of_the_stacks() -> None:
    loss, optimizers, _ = make_parts()
    update = BatchedMADDPGUpdate(loss, optimizers)
    update.step([make_batch(agent) for agent in range(N)])
    weight = loss.critic_params(1)[0]
    with torch.no_grad():
        update.critics.params[0][1].add_(1.0)
    torch.testing.assert_close(weight, update.critics.params[0][1])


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
