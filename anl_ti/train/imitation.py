"""Imitation of a teacher (DAgger), the first phase of `anl train --teacher NAME`.

Each round rolls out the student on a batch of training worlds, labels every
belief it visits with the teacher's actions (`anl_ti.train.teachers`: the
exact planner on Maze2D, the scripted explore-then-turn strategy in 3D), adds
the samples to a bounded dataset, and trains the policy on that growing set
with cross-entropy. In the first rounds the teacher's own action is taken with
probability `teacher_share` (decaying each round), so that early rollouts see
the beliefs a good policy reaches; later rounds follow the student, whose
mistakes the labels then correct.

The planner's target is the set of optimal actions, not the one its tie rule
picks: a third of the beliefs have two or three, and the loss (minus the log
of the probability the policy gives the set) leaves the student free to pick
any of them instead of learning the planner's search order. A second such
loss, weighted by `safe_weight`, is on the safe actions: those after which the
steps left still suffice. A scripted teacher's sets are its one action.

The environment, its filter and the policy's inputs come from the env spec.
The critic learns the returns with A3C's value loss (`anl_ti.train.objectives`).
"""
from dataclasses import dataclass

import numpy as np
import torch

from anl_ti.conventions import NUM_ACTIONS, NUM_ORIENTATIONS
from anl_ti.envs.specs import EnvSpec
from anl_ti.pipeline import (
    HISTORY, BeliefUpdater, Environment, Policy, PolicyInputs, policy_inputs, push_history, run_policy, start_history,
)
from anl_ti.train.objectives import take_step, value_loss
from anl_ti.train.shared_adam import hand_gradients
from anl_ti.train.teachers import build_teacher


@dataclass(frozen=True)
class ImitationConfig:
    rollout_envs: int = 128
    dataset_capacity: int = 200_000
    dataset_bytes: int = 1 << 30  # and at most this much memory: a 3D sample's belief alone is 39 KB
    minibatch: int = 256
    updates_per_round: int = 64
    learning_rate: float = 1e-3
    teacher_share: float = 0.5  # chance of the teacher's action in round 0
    teacher_decay: float = 0.7  # the share shrinks by this factor each round
    safe_weight: float = 1.0  # of the loss on the safe actions, beside the one on the optimal actions
    planner_cache: int = 2000  # designs whose Python planners (the fallback) keep their memos


class ImitationDataset:
    """A ring buffer of (policy inputs, optimal actions, safe actions, return) samples; the observation
    is kept only for a policy that reads it (Maze2D's depth), else the samples give None."""

    def __init__(self, capacity: int, size: int, keeps_observation: bool = True):
        self.capacity = capacity
        self.keeps_observation = keeps_observation
        self.beliefs = torch.zeros(capacity, NUM_ORIENTATIONS, size, size, dtype=torch.float16)  # (N, O, H, W)
        self.designs = torch.zeros(capacity, size, size, dtype=torch.uint8)  # (N, H, W)
        self.histories = torch.zeros(capacity, HISTORY, dtype=torch.long)  # (N, 5)
        self.depths = torch.zeros(capacity, dtype=torch.long)  # (N,)
        self.time_steps = torch.zeros(capacity, dtype=torch.long)  # (N,)
        self.optimal = torch.zeros(capacity, NUM_ACTIONS, dtype=torch.bool)  # (N, A)
        self.safe = torch.zeros(capacity, NUM_ACTIONS, dtype=torch.bool)  # (N, A)
        self.returns = torch.zeros(capacity)  # (N,) discounted return from the sample on, for the critic
        self.count = 0
        self._next = 0

    def add(self, inputs: PolicyInputs, optimal: torch.Tensor, safe: torch.Tensor, returns: torch.Tensor) -> None:
        for start in range(0, len(returns), self.capacity):
            chunk = slice(start, min(start + self.capacity, len(returns)))
            count = chunk.stop - chunk.start
            index = (self._next + torch.arange(count)) % self.capacity
            self.beliefs[index] = inputs.belief[chunk].to(torch.float16)
            self.designs[index] = inputs.maps[chunk]
            self.histories[index] = inputs.history[chunk]
            if self.keeps_observation:
                self.depths[index] = inputs.observation[chunk].long()
            self.time_steps[index] = inputs.time_step[chunk]
            self.optimal[index] = optimal[chunk]
            self.safe[index] = safe[chunk]
            self.returns[index] = returns[chunk]
            self._next = (self._next + count) % self.capacity
            self.count = min(self.count + count, self.capacity)

    def sample(self, count: int, generator: torch.Generator) -> tuple[PolicyInputs, torch.Tensor, torch.Tensor, torch.Tensor]:
        """(policy inputs, (n, A) optimal, (n, A) safe, (n,) returns) of `count` samples drawn with replacement."""
        index = torch.randint(self.count, (count,), generator=generator)
        inputs = PolicyInputs(
            self.beliefs[index].to(torch.float32), self.designs[index], self.histories[index],
            self.depths[index] if self.keeps_observation else None, self.time_steps[index],
        )
        return inputs, self.optimal[index], self.safe[index], self.returns[index]


def dataset_capacity(config: ImitationConfig, size: int) -> int:
    """The samples a dataset of `size` x `size` beliefs keeps: the configured count, or fewer where they
    would take more than `config.dataset_bytes`."""
    sample_bytes = NUM_ORIENTATIONS * size * size * 2 + size * size  # the float16 belief and the map
    return max(1, min(config.dataset_capacity, config.dataset_bytes // sample_bytes))


def _rollout(spec: EnvSpec, policy: Policy, env: Environment, updater: BeliefUpdater, mazes, teacher,
             teacher_share: float, gamma: float, rng: np.random.Generator, dataset: ImitationDataset) -> tuple[int, int]:
    """One batch of episodes: label every visited belief, act with the teacher or the student; returns the
    environment steps taken and the number of episodes that ended accurate."""
    observation = env.reset(worlds=mazes)
    belief = updater.reset(env, observation)
    history = start_history(env.batch_size)
    length = env.config.episode_length
    samples, rewards = [], []
    while env.step_count < length:
        labels = teacher.labels(env, belief)
        inputs = policy_inputs(env, belief, observation, history)
        kept = observation.long() if dataset.keeps_observation else None
        samples.append((PolicyInputs(belief.clone(), env.maps.clone(), history, kept, inputs.time_step),
                        torch.from_numpy(labels.optimal), torch.from_numpy(labels.safe)))
        with torch.no_grad():
            logits, _ = run_policy(policy, inputs)
        use_teacher = torch.from_numpy(rng.random(env.batch_size) < teacher_share)
        actions = torch.where(use_teacher, torch.from_numpy(labels.planned), logits.argmax(dim=1))
        history = push_history(history, actions)
        actions = actions.to(torch.int32)
        observation, belief, reward, accurate = take_step(spec, env, updater, belief, actions)
        rewards.append(reward)
    returns = torch.zeros(env.batch_size)
    for sample, reward in zip(reversed(samples), reversed(rewards)):
        returns = reward + gamma * returns
        dataset.add(*sample, returns)
    return env.batch_size * length, int(accurate.sum())


def set_cross_entropy(logits: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    """Mean of -log P(the policy picks one of the target actions): (B, A) logits, (B, A) bool targets with at
    least one set per row; with one target each it is F.cross_entropy."""
    in_set = logits.masked_fill(~targets, float("-inf"))
    return (torch.logsumexp(logits, dim=1) - torch.logsumexp(in_set, dim=1)).mean()


class Imitator:
    """DAgger rounds for one process: roll out `local`, label, and train on the dataset.

    Gradients are computed on `local` and handed to `shared` for `optimizer`'s
    step (the shared Adam in A3C workers); `local` is refreshed from `shared`
    before each round. In a single process both may be the same module.
    """

    def __init__(self, spec: EnvSpec, local: torch.nn.Module, shared: torch.nn.Module, optimizer: torch.optim.Optimizer,
                 training, config: ImitationConfig, episode_length: int, gamma: float, value_weight: float, seed: int,
                 teacher: str = "optimal"):
        self.spec, self.local, self.shared, self.optimizer = spec, local, shared, optimizer
        self.training, self.config = training, config
        self.gamma, self.value_weight = gamma, value_weight
        self.env = spec.make_env(local.size, episode_length, config.rollout_envs)
        self.updater = spec.updater_for(local)
        self.dataset = ImitationDataset(dataset_capacity(config, local.size), local.size, spec.policy_reads_observation)
        self.teacher = build_teacher(teacher, spec, config.planner_cache, seed)
        self.generator = torch.Generator().manual_seed(seed)
        self.rng = np.random.default_rng(seed)
        self.rounds = 0

    def round(self) -> tuple[int, int]:
        """One rollout and its updates; returns the environment steps rolled out and
        the number of its episodes that ended accurate."""
        config = self.config
        if self.local is not self.shared:
            self.local.load_state_dict(self.shared.state_dict())
        share = config.teacher_share * config.teacher_decay**self.rounds
        self.local.eval()
        steps, accurate = _rollout(self.spec, self.local, self.env, self.updater, self.training.draw(config.rollout_envs),
                                   self.teacher, share, self.gamma, self.rng, self.dataset)
        self.local.train()
        for _ in range(config.updates_per_round):
            inputs, optimal, safe, returns = self.dataset.sample(config.minibatch, self.generator)
            logits, value = run_policy(self.local, inputs)
            # The critic learns the returns too (A3C's value loss), so that A3C starts from a sensible baseline.
            loss = (set_cross_entropy(logits, optimal) + config.safe_weight * set_cross_entropy(logits, safe)
                    + self.value_weight * value_loss(value.squeeze(1), returns))
            self.optimizer.zero_grad()
            self.local.zero_grad()
            loss.backward()
            if self.local is not self.shared:
                hand_gradients(self.local, self.shared)
                self.optimizer.step()
                self.local.load_state_dict(self.shared.state_dict())
            else:
                self.optimizer.step()
        self.local.eval()
        self.rounds += 1
        return steps, accurate
