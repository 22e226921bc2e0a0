"""Times one MADDPG update round through flock_torchrl vs a bare-torch reference of the same math.

A round (Algorithm 1): for each agent i, critic i forward/backward + grad clip + Adam step, then actor i
forward/backward + grad clip + Adam step; then a soft update of all targets.

* flock_torchrl: ``MADDPGLoss.value_loss`` / ``actor_loss`` on a TensorDict batch, ``MADDPGOptimizers``, and
  either ``torchrl.objectives.SoftUpdate`` or ``flock_torchrl.objectives.ForeachSoftUpdate``.
* flock_torchrl batched: ``BatchedMADDPGUpdate`` (every agent's critic and actor steps in one stacked pass, the
  same math) and ``ForeachSoftUpdate``: ``algorithm.update_mode=batched``, the trainer's default.
* reference: plain ``nn.Linear`` MLPs, plain tensors, ``torch._foreach_lerp_`` for the soft update.

Adam runs either with PyTorch's default (for-loop on CPU) or ``fused=True``, the same on both sides.

Two sampling modes: ``per_agent`` (a fresh batch per agent, as PER does: target actions recomputed for each
agent) and ``shared`` (one batch per round: target actions computed once per round). Both sides do exactly
the same arithmetic; the ratio is the framework overhead. Threads pinned, implementations interleaved in
short blocks of rounds, medians. With one thread the clock is the process CPU time (``time.process_time``: other
jobs on a shared machine do not inflate it by descheduling us), else wall time.

Usage: ``python benchmarks/bench_maddpg_update.py [--rounds 300] [--block-size 5] [--threads 1 2]``

``--pieces`` times instead the batched round against itself with one hand-written piece replaced by the autograd
form it stands for (each kept only where it is worth >= 1.2x, see ``objectives/batched_update.py``), same run,
interleaved, medians: ``autograd_networks`` (autograd through the same ``bmm`` products instead of
``StackedMLP``'s written-out backward), ``with_own_action`` (the actor's critic on the joint input with ``a_i``
replaced, as the sequential path builds it, instead of through the first layer's own-action columns),
``autograd_product`` (autograd's gradient of those columns' product), ``per_agent_steps`` (each agent's optimizer
stepped in turn instead of one call over all agents): ``python benchmarks/bench_maddpg_update.py --pieces
--rounds 200 --threads 1 --adam fused --sampling per_agent``.
"""

from __future__ import annotations

import argparse
import copy
import json
import statistics
import time
from contextlib import contextmanager
from pathlib import Path

import torch
from tensordict import TensorDict
from torch import nn
from torch.nn import functional as F
from torchrl.data import Bounded
from torchrl.objectives import SoftUpdate

from flock_torchrl.modules import make_maddpg_actor, make_maddpg_critic
from flock_torchrl.objectives import BatchedMADDPGUpdate, ForeachSoftUpdate, MADDPGLoss, MADDPGOptimizers
from flock_torchrl.objectives import batched_update
from flock_torchrl.objectives.functional import actor_loss, with_own_action
from flock_torchrl.objectives.stacked_mlp import StackedMLP, linear

RESULTS = Path(__file__).parent / "results" / "maddpg_update.json"


def mlp(in_features: int, out_features: int, width: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Linear(in_features, width), nn.ReLU(), nn.Linear(width, width), nn.ReLU(), nn.Linear(width, out_features)
    )


def detached_forward(net: nn.Sequential, x: torch.Tensor) -> torch.Tensor:
    """``net(x)`` with detached weights: gradient reaches ``x`` only."""
    for layer in net:
        x = F.linear(x, layer.weight.detach(), layer.bias.detach()) if isinstance(layer, nn.Linear) else layer(x)
    return x


class BareMADDPG:
    """Textbook MADDPG in plain torch, the reference for the timing."""

    def __init__(
        self,
        n: int,
        obs_dim: int,
        act_dim: int,
        width: int,
        max_force: float,
        args: argparse.Namespace,
        fused_adam: bool,
    ) -> None:
        self.n, self.max_force, self.gamma, self.tau, self.reg = n, max_force, args.gamma, args.tau, 1e-3
        self.actors = [mlp(obs_dim, act_dim, width) for _ in range(n)]
        self.critics = [mlp(n * (obs_dim + act_dim), 1, width) for _ in range(n)]
        self.target_actors = [copy.deepcopy(m).requires_grad_(False) for m in self.actors]
        self.target_critics = [copy.deepcopy(m).requires_grad_(False) for m in self.critics]
        adam = {"fused": True} if fused_adam else {}
        self.actor_opts = [torch.optim.Adam(m.parameters(), lr=args.lr, **adam) for m in self.actors]
        self.critic_opts = [torch.optim.Adam(m.parameters(), lr=args.lr, **adam) for m in self.critics]
        self.sources = [p for m in (*self.actors, *self.critics) for p in m.parameters()]
        self.targets = [p for m in (*self.target_actors, *self.target_critics) for p in m.parameters()]

    def target_actions(self, next_obs: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return torch.stack(
                [self.max_force * torch.tanh(self.target_actors[j](next_obs[:, j])) for j in range(self.n)], 1
            )

    def update_agent(self, i: int, batch: dict[str, torch.Tensor], next_action: torch.Tensor | None) -> None:
        obs, act, next_obs = batch["obs"], batch["act"], batch["next_obs"]
        with torch.no_grad():
            if next_action is None:
                next_action = self.target_actions(next_obs)
            next_q = self.target_critics[i](torch.cat([next_obs, next_action], -1).flatten(1))
            y = batch["rew"][:, i] + self.gamma * next_q.masked_fill(batch["term"], 0.0)
        q = self.critics[i](torch.cat([obs, act], -1).flatten(1))
        critic_loss = (q - y).squeeze(-1).square().mul(batch["weight"]).mean()
        self.critic_opts[i].zero_grad(set_to_none=True)
        critic_loss.backward()
        nn.utils.clip_grad_norm_(self.critics[i].parameters(), 0.5)
        self.critic_opts[i].step()

        param = self.actors[i](obs[:, i])
        a_i = self.max_force * torch.tanh(param)
        joint = torch.cat([act[:, :i], a_i.unsqueeze(1), act[:, i + 1 :]], 1)
        actor_loss = -detached_forward(self.critics[i], torch.cat([obs, joint], -1).flatten(1)).mean()
        actor_loss = actor_loss + self.reg * param.square().mean()
        self.actor_opts[i].zero_grad(set_to_none=True)
        actor_loss.backward()
        nn.utils.clip_grad_norm_(self.actors[i].parameters(), 0.5)
        self.actor_opts[i].step()

    def round(self, batches: list[dict[str, torch.Tensor]], shared: bool) -> None:
        next_action = self.target_actions(batches[0]["next_obs"]) if shared else None
        for i in range(self.n):
            self.update_agent(i, batches[0] if shared else batches[i], next_action)
        with torch.no_grad():
            torch._foreach_lerp_(self.targets, self.sources, self.tau)


class TorchRLMADDPG:
    """The same round through flock_torchrl's modules, loss and optimizers, and a TorchRL target updater."""

    def __init__(
        self,
        n: int,
        obs_dim: int,
        act_dim: int,
        width: int,
        max_force: float,
        args: argparse.Namespace,
        fused_adam: bool,
        updater_class: type[SoftUpdate],
        batched: bool = False,
    ) -> None:
        spec = Bounded(-max_force, max_force, shape=(n, act_dim))
        actor = make_maddpg_actor(spec, obs_dim, num_cells=width)
        critic = make_maddpg_critic(n, obs_dim, act_dim, num_cells=width)
        self.loss = MADDPGLoss(actor, critic, gamma=args.gamma, actor_regularization=1e-3)
        self.updater = updater_class(self.loss, tau=args.tau)
        adam = {"fused": True} if fused_adam else {}
        self.optimizers = MADDPGOptimizers(
            self.loss, actor_lr=args.lr, critic_lr=args.lr, max_grad_norm=0.5, **adam
        )
        self.n = n
        self.batched = BatchedMADDPGUpdate(self.loss, self.optimizers) if batched else None

    def round(self, batches: list[TensorDict], shared: bool) -> None:
        if self.batched is not None:
            self.batched.step([batches[0]] * self.n if shared else batches)
            self.updater.step()
            return
        next_action = self.loss.target_next_action(batches[0]) if shared else None
        for i in range(self.n):
            batch = batches[0] if shared else batches[i]
            value_loss, _ = self.loss.value_loss(batch, i, next_action=next_action)
            self.optimizers.step_critic(i, value_loss)
            self.optimizers.step_actor(i, self.loss.actor_loss(batch, i))
        self.updater.step()


def make_batches(n: int, obs_dim: int, act_dim: int, k: int, max_force: float, count: int) -> list[TensorDict]:
    batches = []
    for _ in range(count):
        batches.append(
            TensorDict(
                {
                    ("agents", "observation"): torch.randn(k, n, obs_dim),
                    ("agents", "action"): (torch.rand(k, n, act_dim) * 2 - 1) * max_force,
                    ("next", "agents", "observation"): torch.randn(k, n, obs_dim),
                    ("next", "agents", "reward"): torch.randn(k, n, 1),
                    ("next", "terminated"): torch.rand(k, 1) < 0.05,
                    ("next", "truncated"): torch.zeros(k, 1, dtype=torch.bool),
                    ("next", "done"): torch.zeros(k, 1, dtype=torch.bool),
                    "priority_weight": torch.rand(k),
                    "index": torch.arange(k),
                },
                [k],
            )
        )
    return batches


def as_plain(batch: TensorDict) -> dict[str, torch.Tensor]:
    return {
        "obs": batch["agents", "observation"],
        "act": batch["agents", "action"],
        "next_obs": batch["next", "agents", "observation"],
        "rew": batch["next", "agents", "reward"],
        "term": batch["next", "terminated"],
        "weight": batch["priority_weight"],
    }


def time_rounds(impl: BareMADDPG | TorchRLMADDPG, batches: list, shared: bool, rounds: int) -> list[float]:
    clock = time.process_time if torch.get_num_threads() == 1 else time.perf_counter
    times = []
    for _ in range(rounds):
        start = clock()
        impl.round(batches, shared)
        times.append(clock() - start)
    return times


def measure(
    args: argparse.Namespace, n: int, obs_dim: int, act_dim: int, threads: int, mode: str, adam: str
) -> dict:
    """Median round time of the three implementations, timed in alternating blocks on the same batches."""
    torch.manual_seed(0)
    batches = make_batches(n, obs_dim, act_dim, args.batch, args.max_force, n)
    plain = [as_plain(b) for b in batches]
    fused = adam == "fused"
    impls = {
        "bare_torch": (BareMADDPG(n, obs_dim, act_dim, args.width, args.max_force, args, fused), plain),
        "softupdate": (
            TorchRLMADDPG(n, obs_dim, act_dim, args.width, args.max_force, args, fused, SoftUpdate),
            batches,
        ),
        "foreach_softupdate": (
            TorchRLMADDPG(n, obs_dim, act_dim, args.width, args.max_force, args, fused, ForeachSoftUpdate),
            batches,
        ),
        "batched": (
            TorchRLMADDPG(n, obs_dim, act_dim, args.width, args.max_force, args, fused, ForeachSoftUpdate, True),
            batches,
        ),
    }
    shared = mode == "shared"
    times: dict[str, list[float]] = {name: [] for name in impls}
    for impl, data in impls.values():
        time_rounds(impl, data, shared, args.warmup)
    names = list(impls)
    for block in range(args.rounds // args.block_size):
        # short blocks in rotating order: load from other processes hits every implementation alike
        for name in names[block % len(names) :] + names[: block % len(names)]:
            impl, data = impls[name]
            times[name] += time_rounds(impl, data, shared, args.block_size)
    medians = {name: statistics.median(t) * 1e3 for name, t in times.items()}
    bare = medians["bare_torch"]
    return {
        "threads": threads,
        "adam": adam,
        "sampling": mode,
        "bare_torch_ms": round(bare, 3),
        "softupdate_ms": round(medians["softupdate"], 3),
        "softupdate_ratio": round(medians["softupdate"] / bare, 3),
        "foreach_softupdate_ms": round(medians["foreach_softupdate"], 3),
        "foreach_softupdate_ratio": round(medians["foreach_softupdate"] / bare, 3),
        "batched_ms": round(medians["batched"], 3),
        "batched_ratio": round(medians["batched"] / bare, 3),
        "clock": "cpu" if threads == 1 else "wall",
        "rounds": len(times["bare_torch"]),
    }


# ----------------------------------------------------------------------------- the hand-written pieces
def _autograd_network(mlp: StackedMLP, inputs, params, *, first_layer_output=None, workspace=None, name=""):
    """StackedMLP's forward through the same products, differentiated by autograd (no buffers, no in-place)."""
    index, out, layers = 0, inputs, mlp.layers
    if first_layer_output is not None:
        index, out, layers = mlp.first_layer_size, first_layer_output, layers[1:]
    for layer in layers:
        if isinstance(layer, nn.Linear):
            bias = params[index + 1] if layer.bias is not None else None
            out = linear(out, params[index], bias)
            index += 1 if bias is None else 2
        else:
            out = layer(out)
    return out


def _actor_loss_with_own_action(self, data, params):
    """The actor loss of BatchedMADDPGUpdate through the whole joint input with a_i replaced (with_own_action)."""
    param = self.actor_mlp(data["own_observation"], params, workspace=self._workspace, name="actor")
    own_action = self.actor.squash(param.transpose(0, 1)).transpose(0, 1)
    critics = self._stacked("critic", self.optimizers.critic_params)
    n = self.n_agents
    own = torch.eye(n, dtype=torch.bool).unsqueeze(-1).expand(n, n, 1)  # agent i's one-hot, for batch i
    observation, action = data["observation"], data["action"]
    if data["shared"]:
        observation, action = observation.expand(n, *observation.shape), action.expand(n, *action.shape)
    joint_action = with_own_action(action, own_action, own.unsqueeze(1))  # [N, K, N, act]
    joint = self.critic.joint_input(observation, joint_action)
    value = self.critic_mlp(joint, critics, workspace=self._workspace, name="actor_critic")
    return actor_loss(value, param, self.loss.actor_regularization, dim=(1, 2))


class _AutogradProduct:
    @staticmethod
    def apply(out, x, w):
        return out.baddbmm_(x, w.transpose(1, 2))


PIECES = {
    "autograd_networks": (StackedMLP, "__call__", _autograd_network),
    "with_own_action": (BatchedMADDPGUpdate, "_actor_loss", _actor_loss_with_own_action),
    "autograd_product": (batched_update, "_AddProduct", _AutogradProduct),
    "per_agent_steps": (MADDPGOptimizers, "_joint_optimizer", lambda self, network: None),
}


@contextmanager
def replaced(piece: str | None):
    if piece is None:
        yield
        return
    owner, attribute, replacement = PIECES[piece]
    original = getattr(owner, attribute)
    setattr(owner, attribute, replacement)
    try:
        yield
    finally:
        setattr(owner, attribute, original)


def measure_pieces(args: argparse.Namespace, n: int, obs_dim: int, act_dim: int, mode: str, adam: str) -> dict:
    """Median batched round of the shipped update and of each variant with one piece replaced, interleaved."""
    torch.manual_seed(0)
    batches = make_batches(n, obs_dim, act_dim, args.batch, args.max_force, n)
    variants = [None, *PIECES]
    impls = {piece: TorchRLMADDPG(n, obs_dim, act_dim, args.width, args.max_force, args, adam == "fused",
                                  ForeachSoftUpdate, True) for piece in variants}
    shared = mode == "shared"
    for piece, impl in impls.items():
        with replaced(piece):
            time_rounds(impl, batches, shared, args.warmup)
    times: dict[str | None, list[float]] = {piece: [] for piece in variants}
    parts: dict[str | None, dict[str, list[float]]] = {piece: {part: [] for part in PARTS} for piece in variants}
    for block in range(args.rounds // args.block_size):
        for piece in variants[block % len(variants):] + variants[:block % len(variants)]:
            with replaced(piece), timed_parts(parts[piece]):
                times[piece] += time_rounds(impls[piece], batches, shared, args.block_size)
    medians = {piece: statistics.median(t) * 1e3 for piece, t in times.items()}
    part_medians = {piece: {part: statistics.median(t) * 1e3 for part, t in by_part.items()}
                    for piece, by_part in parts.items()}
    shipped = medians[None]
    row = {"adam": adam, "sampling": mode, "shipped_ms": round(shipped, 3), "rounds": len(times[None]),
           "shipped_parts_ms": {part: round(t, 3) for part, t in part_medians[None].items()}}
    for piece in PIECES:
        row[f"{piece}_ms"] = round(medians[piece], 3)
        row[f"{piece}_ratio"] = round(medians[piece] / shipped, 3)
        row[f"{piece}_parts_ratio"] = {part: round(t / part_medians[None][part], 3)
                                       for part, t in part_medians[piece].items()}
    return row


# the parts of a batched round timed apart: its critic and actor losses with their gradients, the optimizer steps
PARTS = {"critic_gradients": (BatchedMADDPGUpdate, "_critic_gradients"),
         "actor_gradients": (BatchedMADDPGUpdate, "_actor_gradients"),
         "steps": (MADDPGOptimizers, "step_stacked")}


@contextmanager
def timed_parts(record: dict[str, list[float]]):
    clock = time.process_time if torch.get_num_threads() == 1 else time.perf_counter
    originals = {part: getattr(owner, attribute) for part, (owner, attribute) in PARTS.items()}

    def timed(part, function):
        def call(*args, **kwargs):
            start = clock()
            out = function(*args, **kwargs)
            record[part].append(clock() - start)
            return out
        return call

    for part, (owner, attribute) in PARTS.items():
        setattr(owner, attribute, timed(part, originals[part]))
    try:
        yield
    finally:
        for part, (owner, attribute) in PARTS.items():
            setattr(owner, attribute, originals[part])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-agents", type=int, default=3)
    parser.add_argument("--obs-dim", type=int, default=39, help="3 robots, 5 obstacles (the paper's static scenario)")
    parser.add_argument("--batch", type=int, default=1024)
    parser.add_argument("--adam", nargs="+", choices=("default", "fused"), default=["default", "fused"])
    parser.add_argument("--sampling", nargs="+", choices=("per_agent", "shared"), default=["per_agent", "shared"])
    parser.add_argument("--width", type=int, default=64)
    parser.add_argument("--rounds", type=int, default=300, help="timed rounds per implementation")
    parser.add_argument("--block-size", type=int, default=5, help="consecutive rounds of one implementation")
    parser.add_argument("--warmup", type=int, default=20)
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--gamma", type=float, default=0.95)
    parser.add_argument("--tau", type=float, default=0.01)
    parser.add_argument("--lr", type=float, default=0.01)
    parser.add_argument("--max-force", type=float, default=1.0)
    parser.add_argument("--output", type=Path, default=RESULTS)
    parser.add_argument("--pieces", action="store_true",
                        help="time the batched round with each hand-written piece replaced by its autograd form")
    args = parser.parse_args()

    n, obs_dim, act_dim = args.n_agents, args.obs_dim, 2
    if args.pieces:
        torch.set_num_threads(args.threads[0])
        print("| Adam | sampling | piece replaced | round (ms) | x shipped | critic gradients | actor gradients "
              "| optimizer steps (each x shipped) |")
        print("|---|---|---|---|---|---|---|---|")
        rows = []
        for adam in args.adam:
            for mode in args.sampling:
                rows.append(row := measure_pieces(args, n, obs_dim, act_dim, mode, adam))
                shipped = row["shipped_parts_ms"]
                print(f"| {adam} | {mode} | none (shipped) | {row['shipped_ms']:.2f} | 1 | "
                      + " | ".join(f"{shipped[p]:.2f} ms" for p in PARTS) + " |")
                for piece in PIECES:
                    ratios = row[f"{piece}_parts_ratio"]
                    print(f"| | | {piece} | {row[f'{piece}_ms']:.2f} | {row[f'{piece}_ratio']:.3f}x | "
                          + " | ".join(f"{ratios[p]:.3f}x" for p in PARTS) + " |")
        if args.output != RESULTS:
            args.output.write_text(json.dumps({"benchmark": "batched_update_pieces", "torch": torch.__version__,
                                               "results": rows}, indent=2) + "\n")
        return
    rows = []
    for threads in args.threads:
        torch.set_num_threads(threads)
        for adam in args.adam:
            for mode in args.sampling:
                rows.append(measure(args, n, obs_dim, act_dim, threads, mode, adam))

    print(
        "| threads | Adam | sampling | bare torch (ms/round) | flock_torchrl + SoftUpdate (ms) | ratio "
        "| flock_torchrl + ForeachSoftUpdate (ms) | ratio | batched (ms) | ratio |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for row in rows:
        print(
            f"| {row['threads']} | {row['adam']} | {row['sampling']} | {row['bare_torch_ms']:.2f} "
            f"| {row['softupdate_ms']:.2f} | {row['softupdate_ratio']:.2f}x "
            f"| {row['foreach_softupdate_ms']:.2f} | {row['foreach_softupdate_ratio']:.2f}x "
            f"| {row['batched_ms']:.2f} | {row['batched_ratio']:.2f}x |"
        )
    args.output.parent.mkdir(parents=True, exist_ok=True)
    config = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}
    payload = {
        "benchmark": "maddpg_update_round",
        "torch": torch.__version__,
        "config": config,
        "results": rows,
    }
    args.output.write_text(json.dumps(payload, indent=2) + "\n")


if __name__ == "__main__":
    main()
