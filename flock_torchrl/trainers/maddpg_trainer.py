"""The PER-MADDPG / MADDPG training loop (paper Algorithm 1), readable top to bottom.

One iteration = one batched env step (``env.num_envs`` transitions into the central buffer), then as many
update rounds as are due (one per ``algorithm.update_every`` transitions, after ``learning_starts``).
An update round follows Algorithm 1: for each robot i, sample a batch, weighted critic step (eq. 11),
priority update with ``|δ_i|``, actor step; then soft target updates.
"""
from __future__ import annotations

import logging
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from tensordict.nn import TensorDictSequential
from torchrl.envs.utils import ExplorationType, set_exploration_type

from flock_torchrl.envs import REWARD_TERM_KEYS
from flock_torchrl.metrics import QualityBar, episode_metrics
from flock_torchrl.objectives import ForeachSoftUpdate
from flock_torchrl.replay import RankBasedSampler, sample_per_agent
from flock_torchrl.trainers.builders import (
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
from flock_torchrl.trainers.checkpoint import (
    env_state,
    load_env_state,
    load_replay_state,
    replay_state,
    save_checkpoint,
    tensordict_from_state,
    tensordict_state,
)
from flock_torchrl.trainers.run_logger import RunLogger
from flock_torchrl.trainers.stop import StopRequest
from flock_torchrl.trainers.timing import PhaseTimer

logger = logging.getLogger(__name__)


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
    # train.best_by=bar: (criteria met, -shortfall, margin, return) of best.pt's evaluation; empty before any
    best_eval_score: tuple[float, ...] = ()


class MADDPGTrainer:
    """Builds every component from ``cfg`` and runs (or resumes) training in ``run_dir``.

    ``resume`` is a checkpoint payload of ``run_dir`` (``checkpoints/last.pt``): the trainer then continues that
    run exactly where the checkpoint left it. A run killed at any moment (SIGKILL included) and resumed ends
    bit-identical to the uninterrupted run of the same seed: weights, optimizer states, counters, replay data,
    sampler state and every logged scalar except the ``perf/*`` ones (``perf/transitions_per_s`` and
    ``perf/share_*`` measure wall-clock time). For that a checkpoint holds, besides the learned state, the
    training env's full state and generator, the observation the loop acts on next, the torch RNG, the
    per-episode running sums, the update-round statistics not yet logged, the last evaluation and the
    controller reference of the quality bar; scalars and CSV rows that the interrupted process logged after
    the checkpoint's episode are dropped (:class:`RunLogger`'s ``resume_step``). Resuming with more
    ``train.episodes`` re-targets the schedules (exploration noise, learning rates, ``beta``) to the new total
    from the checkpoint on, since each is a function of progress over the total.

    Examples:
        >>> from flock_torchrl.trainers.checkpoint import load_checkpoint
        >>> # trainer = MADDPGTrainer(cfg, run_dir, resume=load_checkpoint(run_dir / "checkpoints" / "last.pt"))
    """

    def __init__(self, cfg: DictConfig, run_dir: str | Path, resume: dict[str, Any] | None = None,
                 purge_logs: bool = False) -> None:
        self.cfg = cfg
        self.run_dir = Path(run_dir)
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
        self.beta_scheduler = make_beta_scheduler(cfg, self.buffer)
        # purge_logs: a fresh start in a directory whose earlier attempt logged scalars but never checkpointed
        resume_step = (0 if purge_logs else None) if resume is None else int(resume["counters"]["episodes"])
        self.logger = RunLogger(cfg.logger.backend, self.run_dir, resume_step=resume_step)
        self.counters = Counters(updates_due_at=cfg.algorithm.learning_starts)
        self._td = self.env.reset() if resume is None else None
        self._episode_sums = self._zero_episode_sums()
        self._round_stats: list[torch.Tensor] = []
        self._last_eval: dict[str, float] = {}
        self._reference: dict[str, float] | None = None
        self._transitions_per_s = 0.0
        self._clock = (time.perf_counter(), 0)
        self.timer = PhaseTimer()
        self.resumed = resume is not None
        if resume is not None:
            self.load_state(resume)

    # ------------------------------------------------------------------ collection
    def collect_step(self) -> int:
        """One batched env step with exploration; stores the transitions. Returns the episodes finished."""
        with self.timer("env"), torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
            self._td = self.policy(self._td)
            step_td, self._td = self.env.step_and_maybe_reset(self._td)
        with self.timer("replay_write"):
            self.buffer.extend(step_td.select(*TRANSITION_KEYS))
        batch = self.env.num_envs
        self.noise.step(batch)
        self.counters.transitions += batch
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
        self._episode_sums["return"] += nxt["agents", "reward"].mean((-2, -1))
        for key in REWARD_TERM_KEYS:
            self._episode_sums[key] += nxt["agents", "info", key].mean((-2, -1))

    def _finish_episodes(self, done: torch.Tensor, finished: int) -> None:
        self.counters.episodes += finished
        means = {f"train/episode_{key}": float(value[done].mean()) for key, value in self._episode_sums.items()}
        for value in self._episode_sums.values():
            value.masked_fill_(done, 0.0)
        now, transitions = time.perf_counter(), self.counters.transitions
        elapsed = now - self._clock[0]
        means["perf/transitions_per_s"] = (transitions - self._clock[1]) / max(elapsed, 1e-9)
        self._transitions_per_s = means["perf/transitions_per_s"]
        self._clock = (now, transitions)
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
        priority update instead of after it.
        """
        if self.cfg.algorithm.lr_final_fraction < 1.0:
            self.optimizers.set_lr_scale(lr_scale(self.cfg, self.counters.update_rounds))
        if self.batched_update is None:
            stats = self._sequential_agent_updates()
        else:
            stats = self._batched_agent_updates()
        with self.timer("update"):
            self.target_updater.step()
        if self.beta_scheduler is not None:
            self.beta_scheduler.step()
        self._round_stats.append(stats)
        self.counters.update_rounds += 1
        self.counters.updates_due_at += self.cfg.algorithm.update_every

    def _sequential_agent_updates(self) -> torch.Tensor:
        """Robot by robot: sample, critic loss, priority update, critic step, actor step. Stats ``[N, 6]``."""
        batch, stats = None, []
        for agent in range(self.loss.n_agents):
            if batch is None or self.cfg.algorithm.sample_per_agent:
                with self.timer("replay_sample"):
                    batch = self.buffer.sample()
            with self.timer("update"):
                value_loss, abs_td_error = self.loss.value_loss(batch, agent=agent)
            if self.cfg.replay.prioritized:
                with self.timer("replay_priority"):
                    self.buffer.update_priority(batch["index"], abs_td_error)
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
        if self.cfg.replay.prioritized:
            with self.timer("replay_priority"):
                for index, abs_td_error in zip(indices, result.abs_td_error, strict=True):
                    self.buffer.update_priority(index, abs_td_error)
        td = result.abs_td_error
        return torch.stack([result.value_loss, result.actor_loss, td.mean(-1), td.amax(-1),
                            result.critic_grad_norm, result.actor_grad_norm], dim=-1)

    def _sample_round(self) -> tuple[TensorDictBase | list[TensorDictBase], list[torch.Tensor]]:
        """The batched round's N batches and their storage indices, all drawn before any priority update.

        A rank-based sampler draws them in one call (:func:`~flock_torchrl.replay.sample_per_agent`, one gather
        of the storage for the N batches): row i is what the round's i-th ``buffer.sample()`` returns, since no
        priority changes in between either way. Other samplers are called once per robot.
        """
        n = self.loss.n_agents
        if not self.cfg.algorithm.sample_per_agent:
            batch = self.buffer.sample()
            return [batch] * n, [batch["index"]] * n
        if isinstance(self.buffer.sampler, RankBasedSampler):
            batches = sample_per_agent(self.buffer, n)
            return batches, list(batches["index"].unbind(0))
        batches = [self.buffer.sample() for _ in range(n)]
        return batches, [batch["index"] for batch in batches]

    def _drain_round_stats(self) -> dict[str, float]:
        if not self._round_stats:
            return {}
        mean = torch.stack(self._round_stats).mean(0)  # [N, 6]
        self._round_stats.clear()
        names = ("loss_critic", "loss_actor", "td_error_mean", "td_error_max", "grad_norm_critic", "grad_norm_actor")
        out = {}
        for agent in range(mean.shape[0]):
            for j, name in enumerate(names):
                out[f"train/{name}/robot_{agent}"] = float(mean[agent, j])
        if self.cfg.replay.prioritized:
            out["train/beta"] = float(self.buffer.sampler.beta)
        out["train/update_rounds"] = float(self.counters.update_rounds)
        return out

    # ------------------------------------------------------------------ evaluation
    def evaluate(self, with_figure: bool) -> dict[str, float]:
        """Deterministic policy on ``train.eval_episodes`` fresh episodes (the same ones at every evaluation)."""
        with self.timer("evaluation"):
            return self._evaluate(with_figure)

    def _evaluate(self, with_figure: bool) -> dict[str, float]:
        self.eval_env.set_seed(self.cfg.train.eval_seed)
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            rollout = self.eval_env.rollout(self.cfg.env.max_steps, self.loss.actor_network)
        metrics = episode_metrics(rollout, self.eval_env.config)
        scalars = {f"eval/{k}": v for k, v in metrics.items() if isinstance(v, (int, float))}
        self.logger.log_scalars(scalars, step=self.counters.episodes)
        if with_figure:
            from flock_torchrl.plotting import plot_trajectories

            figure = plot_trajectories(rollout, self.eval_env.config, env_index=0)
            self.logger.log_figure("eval/trajectory", figure, step=self.counters.episodes)
            import matplotlib.pyplot as plt

            plt.close(figure)
        self.counters.evaluations += 1
        self._last_eval = metrics
        if self.cfg.train.save_best:
            self._keep_if_best(metrics)
        return metrics

    def _keep_if_best(self, metrics: dict[str, float]) -> None:
        """Writes ``best.pt`` when this evaluation beats every earlier one: by the quality bar's criteria, then
        its shortfall and margin, then the return (``train.best_by=bar``), or by the return alone."""
        score = (*self._bar_score(metrics), metrics["episode_return"])
        if score > tuple(self.counters.best_eval_score):
            self.counters.best_eval_score = score
            self.counters.best_eval_return = metrics["episode_return"]
            save_checkpoint(self.state(with_buffer=False), self.run_dir / "checkpoints" / "best.pt")

    def _bar_score(self, metrics: dict[str, float]) -> tuple[float, ...]:
        if self.cfg.train.best_by == "return":
            return ()
        if self._reference is None:  # the controller on the same evaluation episodes, computed once
            from flock_torchrl.policies import OlfatiSaberController

            self.eval_env.set_seed(self.cfg.train.eval_seed)
            with torch.no_grad():
                rollout = self.eval_env.rollout(self.cfg.env.max_steps, OlfatiSaberController(self.eval_env.config))
            self._reference = episode_metrics(rollout, self.eval_env.config)
        score = QualityBar.for_flock(self.cfg.env.n_robots).score(metrics, self._reference, self.cfg.env.scenario)
        self.logger.log_scalars({"eval/bar_criteria_met": float(score[0]), "eval/bar_margin": score[2]},
                                step=self.counters.episodes)
        return score

    # ------------------------------------------------------------------ checkpoints
    def state(self, with_buffer: bool) -> dict[str, Any]:
        """Everything the loop reads next, as a ``torch.load(weights_only=True)``-safe payload."""
        rng = {"torch": torch.get_rng_state(), "env": self.env.rng.get_state()}
        if torch.device(self.cfg.device).type == "cuda":
            rng["cuda"] = torch.cuda.get_rng_state_all()
        return {
            "config": OmegaConf.to_container(self.cfg, resolve=True),
            "counters": asdict(self.counters),
            "loss": self.loss.state_dict(),
            "optimizers": self.optimizers.state_dict(),
            "noise": self.noise.state_dict(),
            "beta": float(self.buffer.sampler.beta) if self.cfg.replay.prioritized else None,
            "rng": rng,
            "replay": replay_state(self.buffer) if with_buffer else None,
            "loop": {
                "env": env_state(self.env),
                "observation": tensordict_state(self._td),
                "episode_sums": dict(self._episode_sums),
                "round_stats": list(self._round_stats),
                "last_eval": dict(self._last_eval),
                "reference": self._reference,
            },
        }

    def load_state(self, payload: dict[str, Any]) -> None:
        """Restores :meth:`state` (with the replay buffer) into this freshly built trainer; never resets the env."""
        self.counters = Counters(**payload["counters"])
        self.counters.best_eval_score = tuple(self.counters.best_eval_score)
        self.loss.load_state_dict(payload["loss"])
        self.optimizers.load_state_dict(payload["optimizers"])
        self.noise.load_state_dict(payload["noise"])
        torch.set_rng_state(payload["rng"]["torch"].cpu())
        if "cuda" in payload["rng"] and torch.cuda.is_available():
            torch.cuda.set_rng_state_all([state.cpu() for state in payload["rng"]["cuda"]])
        if payload["replay"] is not None:
            load_replay_state(self.buffer, payload["replay"])
        if payload["beta"] is not None:
            self.buffer.sampler.beta = payload["beta"]
            if self.beta_scheduler is not None:
                # Only the step count: LinearScheduler has no public setter for it, and its load_state_dict would
                # bring back the saved run's num_steps, which a resume with more train.episodes re-targets.
                self.beta_scheduler._step_cnt = self.counters.update_rounds
        self._load_loop_state(payload)

    def _load_loop_state(self, payload: dict[str, Any]) -> None:
        loop = payload.get("loop")
        if loop is None:  # a checkpoint written before the loop state was saved: the episodes in flight restart
            logger.warning("checkpoint holds no env state; the episodes in flight are redrawn (inexact resume)")
            self.env.rng.set_state(payload["rng"]["env"].cpu())
            self._td = self.env.reset()
            self._episode_sums = self._zero_episode_sums()
            return
        load_env_state(self.env, loop["env"])
        self._td = tensordict_from_state(loop["observation"], device=self.env.device)
        self._episode_sums = {key: value.to(self.env.device) for key, value in loop["episode_sums"].items()}
        self._round_stats = [stats.to(self.env.device) for stats in loop["round_stats"]]
        self._last_eval = dict(loop["last_eval"])
        self._reference = None if loop["reference"] is None else dict(loop["reference"])

    def save(self) -> Path:
        """``checkpoints/last.pt`` (with the buffer unless ``train.save_buffer=false``) and a periodic copy."""
        with self.timer("checkpoint"):
            return self._save()

    def _save(self) -> Path:
        # The scalars of this episode reach the disk before the checkpoint that includes them; the periodic copy
        # is written before last.pt, so a kill between the two leaves nothing that a resume does not rewrite.
        self.logger.flush()
        directory = self.run_dir / "checkpoints"
        save_checkpoint(self.state(with_buffer=False), directory / f"episode_{self.counters.episodes:07d}.pt")
        path = save_checkpoint(self.state(with_buffer=self.cfg.train.save_buffer), directory / "last.pt")
        periodic = sorted(directory.glob("episode_*.pt"))
        for old in periodic[: max(0, len(periodic) - self.cfg.train.keep_checkpoints)]:
            old.unlink()
        return path

    def save_last(self) -> Path:
        """``checkpoints/last.pt`` alone, at the top of the loop (where a periodic checkpoint leaves it): a stop."""
        with self.timer("checkpoint"):
            self.logger.flush()
            return save_checkpoint(self.state(with_buffer=self.cfg.train.save_buffer),
                                   self.run_dir / "checkpoints" / "last.pt")

    def _progress_fields(self) -> dict[str, str]:
        return {
            "env_steps/s": f"{self._transitions_per_s:,.0f}",
            "eval_success": f"{self._last_eval.get('success', float('nan')):.2f}",
            "eval_return": f"{self._last_eval.get('episode_return', float('nan')):.1f}",
        }

    def _write_config(self) -> None:
        """Runs started from Python (not the CLI) get the ``.hydra/config.yaml`` that Hydra writes for CLI runs."""
        path = self.run_dir / ".hydra" / "config.yaml"
        if not path.exists():
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(OmegaConf.to_yaml(self.cfg, resolve=True))

    # ------------------------------------------------------------------ main loop
    def train(self, progress: Any = None, stop: StopRequest | None = None) -> dict[str, float]:
        """Runs until ``train.episodes``; returns the last evaluation's metrics.

        Raises:
            TrainingInterrupted: ``stop`` was requested (SIGINT, SIGTERM); ``last.pt`` was written first.
        """
        cfg = self.cfg.train
        total = cfg.episodes
        if not self.resumed:
            self.logger.log_hparams(self.cfg)
            self._write_config()
        while self.counters.episodes < total:
            if stop is not None and stop.requested:
                raise TrainingInterrupted(str(stop.signal_name), self.counters.episodes, self.save_last())
            finished = self.collect_step()
            while self.updates_due():
                self.update_round()
            if not finished:
                continue
            episodes = self.counters.episodes
            if progress is not None:
                progress.update(min(finished, total - progress.n))
                progress.set_postfix(self._progress_fields(), refresh=False)
            if _crossed(episodes, finished, cfg.eval_every) or episodes >= total:
                self.evaluate(with_figure=_crossed(episodes, finished, cfg.figure_every) or episodes >= total)
                if progress is not None:
                    progress.set_postfix(self._progress_fields(), refresh=False)
            if _crossed(episodes, finished, cfg.checkpoint_every) or episodes >= total:
                self.save()
        self.logger.flush()
        return self._last_eval


def _crossed(count: int, increment: int, every: int) -> bool:
    """True when ``count - increment < k * every <= count`` for some integer k."""
    return count // every > (count - increment) // every
