"""The PER-MADDPG / MADDPG training loop (paper Algorithm 1), readable top to bottom.

One iteration = one batched env step (``env.num_envs`` transitions into the central buffer), then as many
update rounds as are due (one per ``algorithm.update_every`` transitions, after ``learning_starts``).
An update round follows Algorithm 1: for each robot i, sample a batch, weighted critic step (eq. 11),
priority update with ``|δ_i|``, actor step; then soft target updates. What a checkpoint holds for an exact resume
is :mod:`~flock_torchrl.trainers.resume_state`; which evaluation becomes ``best.pt`` is
:mod:`~flock_torchrl.trainers.selection`.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from tensordict.nn import TensorDictSequential
from torchrl.data.replay_buffers.samplers import PrioritizedSampler
from torchrl.envs.utils import ExplorationType, set_exploration_type

from flock_torchrl.build import (
    TRANSITION_KEYS,
    lr_scale,
    make_batched_update,
    make_beta_scheduler,
    make_env,
    make_loss,
    make_noise,
    make_optimizers,
    make_replay,
    seed_everything,
    set_threads,
)
from flock_torchrl.checkpoint import save_checkpoint
from flock_torchrl.envs import REWARD_TERM_KEYS
from flock_torchrl.metrics import episode_metrics
from flock_torchrl.objectives import ForeachSoftUpdate, JointSharedUpdate
from flock_torchrl.replay import sample_per_agent
from flock_torchrl.trainers.resume_state import restore_trainer, trainer_state
from flock_torchrl.trainers.run_logger import RunLogger
from flock_torchrl.trainers.selection import BestCheckpointRule
from flock_torchrl.trainers.stop import StopRequest
from flock_torchrl.trainers.timing import PhaseTimer

ROUND_STATS = ("loss_critic", "loss_actor", "td_error_mean", "td_error_max", "grad_norm_critic", "grad_norm_actor")


class TrainingInterrupted(Exception):
    """The loop stopped on a signal after writing ``checkpoint`` (a resume continues from it exactly)."""

    def __init__(self, signal_name: str, episodes: int, checkpoint: Path) -> None:
        super().__init__(f"stopped by {signal_name} at episode {episodes}; saved {str(checkpoint)!r}")
        self.signal_name, self.episodes, self.checkpoint = signal_name, episodes, checkpoint


@dataclass
class Counters:
    """Progress of a run; saved in checkpoints so that a resumed run continues them."""

    transitions: int = 0
    episodes: int = 0
    update_rounds: int = 0
    env_steps: int = 0
    updates_due_at: int = 0
    evaluations: int = 0
    best_eval_return: float = float("-inf")
    best_eval_score: tuple[float, ...] = ()  # BestCheckpointRule's score of best.pt's evaluation; empty before any


class MADDPGTrainer:
    """Builds every component from ``cfg`` and runs (or resumes) training in ``run_dir``.

    ``resume`` is a checkpoint payload of ``run_dir`` (``checkpoints/last.pt``): the trainer then continues that
    run exactly where the checkpoint left it. A run killed at any moment (SIGKILL included) and resumed ends
    bit-identical to the uninterrupted run of the same seed: weights, optimizer states, counters, replay data,
    sampler state and every logged scalar except the ``perf/*`` ones (wall-clock timings). Scalars and CSV rows
    that the interrupted process logged after the checkpoint's episode are dropped (:class:`RunLogger`'s
    ``resume_step``; ``purge_logs`` drops all of an earlier attempt that never checkpointed). Resuming with more
    ``train.episodes`` re-targets the schedules (exploration noise, learning rates, ``beta``) to the new total
    from the checkpoint on, since each is a function of progress over the total.

    Examples:
        >>> from flock_torchrl.checkpoint import load_checkpoint
        >>> # trainer = MADDPGTrainer(cfg, run_dir, resume=load_checkpoint(run_dir / "checkpoints" / "last.pt"))
    """

    def __init__(self, cfg: DictConfig, run_dir: str | Path, resume: dict[str, Any] | None = None,
                 purge_logs: bool = False) -> None:
        self.cfg, self.run_dir, self.resumed = cfg, Path(run_dir), resume is not None
        set_threads(cfg.num_threads)
        seed_everything(cfg.seed)
        self.env = make_env(cfg.env, num_envs=cfg.env.num_envs, seed=cfg.seed, device=cfg.device)
        self.eval_env = make_env(cfg.env, num_envs=cfg.train.eval_episodes, seed=cfg.train.eval_seed, device=cfg.device)
        self.loss = make_loss(cfg, self.env)
        self.optimizers = make_optimizers(cfg, self.loss)
        self.batched_update = make_batched_update(cfg, self.loss, self.optimizers)
        self.target_updater = ForeachSoftUpdate(self.loss, tau=cfg.algorithm.tau)
        self.noise = make_noise(cfg, self.env)
        self.policy = TensorDictSequential(self.loss.actor_network, self.noise)
        self.buffer = make_replay(cfg, cfg.device)
        self.prioritized = isinstance(self.buffer.sampler, PrioritizedSampler)  # TorchRL's own test for it
        self.beta_scheduler = make_beta_scheduler(cfg, self.buffer)
        self.best_rule = BestCheckpointRule(cfg, self.eval_env)
        resume_step = (0 if purge_logs else None) if resume is None else int(resume["counters"]["episodes"])
        self.logger = RunLogger(cfg.logger.backend, self.run_dir, resume_step=resume_step)
        self.counters = Counters(updates_due_at=cfg.algorithm.learning_starts)
        self.observation: TensorDictBase = self.env.reset() if resume is None else None  # what the loop acts on
        self.episode_sums = self._zero_episode_sums()
        self.round_stats: list[torch.Tensor] = []  # [N, len(ROUND_STATS)] per round since the last log
        self.last_eval: dict[str, float] = {}
        self.timer = PhaseTimer()
        self._clock = (time.perf_counter(), 0)
        self._transitions_per_s = 0.0
        if resume is not None:
            restore_trainer(self, resume)

    # ------------------------------------------------------------------ the loop
    def train(self, progress: Any = None, stop: StopRequest | None = None) -> dict[str, float]:
        """Runs until ``train.episodes``; returns the last evaluation's metrics.

        Raises:
            TrainingInterrupted: ``stop`` was requested (SIGINT, SIGTERM); ``last.pt`` was written first.
        """
        cfg = self.cfg.train
        if not self.resumed:
            self.logger.log_hparams(self.cfg)
            self._write_config()
        while self.counters.episodes < cfg.episodes:
            if stop is not None and stop.requested:
                raise TrainingInterrupted(str(stop.signal_name), self.counters.episodes, self.save_last())
            finished = self.collect_step()
            while self.updates_due():
                self.update_round()
            if not finished:
                continue
            episodes, last = self.counters.episodes, self.counters.episodes >= cfg.episodes
            if _crossed(episodes, finished, cfg.eval_every) or last:
                self.evaluate(with_figure=_crossed(episodes, finished, cfg.figure_every) or last)
            if _crossed(episodes, finished, cfg.checkpoint_every) or last:
                self.save()
            if progress is not None:
                progress.update(min(finished, cfg.episodes - progress.n))
                progress.set_postfix(self._progress_fields(), refresh=False)
        self.logger.flush()
        return self.last_eval

    # ------------------------------------------------------------------ collection
    def collect_step(self) -> int:
        """One batched env step with exploration; stores the transitions. Returns the episodes finished."""
        with self.timer("env"), torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
            self.observation = self.policy(self.observation)
            step_td, self.observation = self.env.step_and_maybe_reset(self.observation)
        with self.timer("replay_write"):
            self.buffer.extend(step_td.select(*TRANSITION_KEYS))
        self.noise.step(self.env.num_envs)
        self.counters.transitions += self.env.num_envs
        self.counters.env_steps += 1
        self._accumulate_episode(step_td["next"])
        done = step_td["next", "done"].squeeze(-1)
        finished = int(done.sum())
        if finished:
            self._finish_episodes(done, finished)
        return finished

    def _zero_episode_sums(self) -> dict[str, torch.Tensor]:
        return {key: torch.zeros(self.env.num_envs, device=self.env.device) for key in ("return", *REWARD_TERM_KEYS)}

    def _accumulate_episode(self, nxt: TensorDictBase) -> None:
        self.episode_sums["return"] += nxt["agents", "reward"].mean((-2, -1))
        for key in REWARD_TERM_KEYS:
            self.episode_sums[key] += nxt["agents", "info", key].mean((-2, -1))

    def _finish_episodes(self, done: torch.Tensor, finished: int) -> None:
        self.counters.episodes += finished
        means = {f"train/episode_{key}": float(value[done].mean()) for key, value in self.episode_sums.items()}
        for value in self.episode_sums.values():
            value.masked_fill_(done, 0.0)
        now, transitions = time.perf_counter(), self.counters.transitions
        self._transitions_per_s = (transitions - self._clock[1]) / max(now - self._clock[0], 1e-9)
        self._clock = (now, transitions)
        means["perf/transitions_per_s"] = self._transitions_per_s
        means["train/exploration_sigma"] = float(self.noise.sigma)
        means.update(self._drain_round_stats())
        means.update({f"perf/share_{phase}": share for phase, share in self.timer.shares().items()})
        with self.timer("logging"):
            self.logger.log_scalars(means, step=self.counters.episodes)

    # ------------------------------------------------------------------ updates
    def updates_due(self) -> bool:
        return self.counters.transitions >= self.counters.updates_due_at and len(self.buffer) >= self.cfg.algorithm.batch_size

    def update_round(self) -> None:
        """Algorithm 1, lines 10-21: per robot sample, critic step, priority update, actor step; soft update.

        ``algorithm.update_mode=sequential`` runs the robots one after another, as written. ``batched`` draws the N
        batches first, steps every robot's critic and then every actor in one stacked pass (the same math per
        robot), then updates the priorities robot by robot: robot i + 1's batch is drawn before robot i's
        priority update instead of after it. ``joint`` (shared set networks) steps the one critic and the one actor
        once on every robot's rows of one batch.
        """
        if self.cfg.algorithm.lr_final_fraction < 1.0:
            self.optimizers.set_lr_scale(lr_scale(self.cfg, self.counters.update_rounds))
        if self.batched_update is None:
            stats = self._sequential_agent_updates()
        elif isinstance(self.batched_update, JointSharedUpdate):
            stats = self._joint_agent_updates()
        else:
            stats = self._batched_agent_updates()
        with self.timer("update"):
            self.target_updater.step()
        if self.beta_scheduler is not None:
            self.beta_scheduler.step()
        self.round_stats.append(stats)
        self.counters.update_rounds += 1
        self.counters.updates_due_at += self.cfg.algorithm.update_every

    def _sequential_agent_updates(self) -> torch.Tensor:
        """Robot by robot: sample, critic loss, priority update, critic step, actor step. Stats ``[N, 6]``."""
        batch, next_action, stats = None, None, []
        for agent in range(self.loss.n_agents):
            if batch is None or self.cfg.algorithm.sample_per_agent:
                with self.timer("replay_sample"):
                    batch = self.buffer.sample()
                if not self.cfg.algorithm.sample_per_agent:  # one batch: its target actions serve every robot
                    with self.timer("update"):  # (the target actor changes only at the round's soft update)
                        next_action = self.loss.target_next_action(batch)
            with self.timer("update"):
                value_loss, abs_td_error = self.loss.value_loss(batch, agent=agent, next_action=next_action)
            self._update_priorities(batch["index"], abs_td_error)
            with self.timer("update"):
                critic_grad = self.optimizers.step_critic(agent, value_loss)
                actor_loss = self.loss.actor_loss(batch, agent=agent)
                actor_grad = self.optimizers.step_actor(agent, actor_loss)
            stats.append(torch.stack([value_loss.detach(), actor_loss.detach(), abs_td_error.mean(),
                                      abs_td_error.max(), critic_grad.detach(), actor_grad.detach()]))
        return torch.stack(stats)

    def _batched_agent_updates(self) -> torch.Tensor:
        """All N batches, one stacked critic and actor pass, then the N priority updates. Stats ``[N, 6]``."""
        with self.timer("replay_sample"):
            batches, indices = self._sample_round()
        with self.timer("update"):
            result = self.batched_update.step(batches)
        for index, abs_td_error in zip(indices, result.abs_td_error, strict=True):
            self._update_priorities(index, abs_td_error)
        td = result.abs_td_error
        return torch.stack([result.value_loss, result.actor_loss, td.mean(-1), td.amax(-1),
                            result.critic_grad_norm, result.actor_grad_norm], dim=-1)

    def _joint_agent_updates(self) -> torch.Tensor:
        """One batch, one step of the shared critic and actor on all robots' rows, one priority update. ``[N, 6]``."""
        with self.timer("replay_sample"):
            batch = self.buffer.sample()
        with self.timer("update"):
            result = self.batched_update.step(batch)
        self._update_priorities(batch["index"], result.priority)
        n = result.value_loss.shape[0]
        td = result.abs_td_error
        return torch.stack([result.value_loss, result.actor_loss, td.mean(0), td.amax(0),
                            result.critic_grad_norm.expand(n), result.actor_grad_norm.expand(n)], dim=-1)

    def _sample_round(self) -> tuple[TensorDictBase | list[TensorDictBase], list[torch.Tensor]]:
        """The batched round's N batches and their storage indices, all drawn before any priority update."""
        n = self.loss.n_agents
        if not self.cfg.algorithm.sample_per_agent:
            batch = self.buffer.sample()
            return [batch] * n, [batch["index"]] * n
        if hasattr(self.buffer.sampler, "sample_per_agent"):  # the rank sampler: one call, one storage gather
            batches = sample_per_agent(self.buffer, n)
            return batches, list(batches["index"].unbind(0))
        batches = [self.buffer.sample() for _ in range(n)]
        return batches, [batch["index"] for batch in batches]

    def _update_priorities(self, index: torch.Tensor, abs_td_error: torch.Tensor) -> None:
        if self.prioritized:
            with self.timer("replay_priority"):
                self.buffer.update_priority(index, abs_td_error)

    def _drain_round_stats(self) -> dict[str, float]:
        if not self.round_stats:
            return {}
        mean = torch.stack(self.round_stats).mean(0)  # [N, 6]
        self.round_stats.clear()
        out = {f"train/{name}/robot_{agent}": float(mean[agent, j])
               for agent in range(mean.shape[0]) for j, name in enumerate(ROUND_STATS)}
        if self.prioritized:
            out["train/beta"] = float(self.buffer.sampler.beta)
        out["train/update_rounds"] = float(self.counters.update_rounds)
        return out

    # ------------------------------------------------------------------ evaluation
    def evaluate(self, with_figure: bool) -> dict[str, float]:
        """Deterministic policy on ``train.eval_episodes`` fresh episodes (the same ones at every evaluation)."""
        with self.timer("evaluation"):
            self.eval_env.set_seed(self.cfg.train.eval_seed)
            with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
                rollout = self.eval_env.rollout(self.cfg.env.max_steps, self.loss.actor_network)
            metrics = episode_metrics(rollout, self.eval_env.config)
            self.logger.log_scalars({f"eval/{k}": v for k, v in metrics.items() if isinstance(v, (int, float))},
                                    step=self.counters.episodes)
            if with_figure:
                self._log_trajectory(rollout)
            self.counters.evaluations += 1
            self.last_eval = metrics
            if self.cfg.train.save_best:
                self._keep_if_best(metrics)
        return metrics

    def _log_trajectory(self, rollout: TensorDictBase) -> None:
        import matplotlib.pyplot as plt

        from flock_torchrl.plotting import plot_trajectories

        figure = plot_trajectories(rollout, self.eval_env.config, env_index=0)
        self.logger.log_figure("eval/trajectory", figure, step=self.counters.episodes)
        plt.close(figure)

    def _keep_if_best(self, metrics: dict[str, float]) -> None:
        """Writes ``best.pt`` when this evaluation's score beats every earlier one (:class:`BestCheckpointRule`)."""
        score = self.best_rule.score(metrics)
        self.logger.log_scalars(self.best_rule.scalars(score), step=self.counters.episodes)
        if score > tuple(self.counters.best_eval_score):
            self.counters.best_eval_score = score
            self.counters.best_eval_return = metrics["episode_return"]
            save_checkpoint(trainer_state(self, with_buffer=False), self.run_dir / "checkpoints" / "best.pt")

    # ------------------------------------------------------------------ checkpoints
    def save(self) -> Path:
        """``checkpoints/last.pt`` (with the buffer unless ``train.save_buffer=false``, or ``train.final_buffer=false``
        at the end) and a periodic copy."""
        with self.timer("checkpoint"):
            # The scalars of this episode reach the disk before the checkpoint that includes them; the periodic
            # copy is written before last.pt, so a kill between the two leaves nothing a resume does not rewrite.
            self.logger.flush()
            directory = self.run_dir / "checkpoints"
            save_checkpoint(trainer_state(self, with_buffer=False), directory / f"episode_{self.counters.episodes:07d}.pt")
            path = save_checkpoint(trainer_state(self, with_buffer=self._buffer_in_last()), directory / "last.pt")
            periodic = sorted(directory.glob("episode_*.pt"))
            for old in periodic[: max(0, len(periodic) - self.cfg.train.keep_checkpoints)]:
                old.unlink()
        return path

    def _buffer_in_last(self) -> bool:
        """Whether ``last.pt`` holds the buffer now: ``train.save_buffer``, and, once the run is finished,
        ``train.final_buffer`` (a finished run needs its buffer only to be extended exactly)."""
        finished = self.counters.episodes >= self.cfg.train.episodes
        return self.cfg.train.save_buffer and (self.cfg.train.final_buffer or not finished)

    def save_last(self) -> Path:
        """``checkpoints/last.pt`` alone, at the top of the loop (where a periodic checkpoint leaves it): a stop."""
        with self.timer("checkpoint"):
            self.logger.flush()
            return save_checkpoint(trainer_state(self, with_buffer=self._buffer_in_last()),
                                   self.run_dir / "checkpoints" / "last.pt")

    def _progress_fields(self) -> dict[str, str]:
        return {
            "env_steps/s": f"{self._transitions_per_s:,.0f}",
            "eval_success": f"{self.last_eval.get('success', float('nan')):.2f}",
            "eval_return": f"{self.last_eval.get('episode_return', float('nan')):.1f}",
        }

    def _write_config(self) -> None:
        """Runs started from Python (not the CLI) get the ``.hydra/config.yaml`` that Hydra writes for CLI runs."""
        path = self.run_dir / ".hydra" / "config.yaml"
        if not path.exists():
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(OmegaConf.to_yaml(self.cfg, resolve=True))


def _crossed(count: int, increment: int, every: int) -> bool:
    """True when ``count - increment < k * every <= count`` for some integer k."""
    return count // every > (count - increment) // every
