"""Environment specs: everything the evaluator and the trainer take from an environment kind.

A spec names the builders of each stage (docs/architecture.md, "Environment
specs"), so that `anl_ti.evaluate` and `anl_ti.train` import no environment.
Specs are found by name in `anl_ti.envs.registry`.
"""
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import torch

from anl_ti.pipeline import BeliefPeaks, BeliefUpdater, Environment, Filter, Perception, PerceptionFilter

def no_options(given: dict) -> tuple:
    """A kind without options of its own for a command: none, whatever was given."""
    return ()


@dataclass(frozen=True)
class GymKind:
    """How the Gymnasium adapter (anl_ti/gym.py) offers a kind: its id, its factory, one observation's
    bounds and what a reset's options["worlds"] may be."""

    env_id: str  # e.g. "anl/Maze2D-v0"
    # The factory's keyword options, each with its default -> (the spec, the map side); bad input raises AnlError.
    make: Callable[..., tuple["EnvSpec", int]]
    # The map side -> (low, high, shape, dtype) of one observation (a depth, a frame).
    observation: Callable[[int], tuple[float, float, tuple[int, ...], Any]]
    is_worlds: Callable[[Any], bool]  # whether options["worlds"] is of the kind's type
    worlds_description: str  # that type, for the message


@dataclass(frozen=True)
class EnvSpec:
    """What differs between environment kinds. `worlds` are a sized, sliceable set (`len`, `[a:b]`)
    with a `size` (the map's side), one episode's world and start each."""

    name: str
    make_env: Callable[[int, int, int], Environment]  # (size, episode_length, batch_size)
    test_worlds: Callable[[int], Any]  # size -> the shipped test worlds
    load_worlds: Callable[[str, int], Any]  # (path, expected size) -> worlds
    make_perception: Callable[[], Perception]
    make_filter: Callable[[], Filter]
    architecture: str  # the policy's name in checkpoints (anl_ti.models.checkpoint.ARCHITECTURES)
    build_policy: Callable[[int, int], torch.nn.Module]  # (size, episode_length) -> a fresh Policy
    # (true states, belief, peaks) -> (B,) flags by name at an episode's end (anl_ti.metrics).
    metrics: Callable[[torch.Tensor, torch.Tensor, BeliefPeaks], dict[str, torch.Tensor]]
    reported_metrics: tuple[str, ...]  # the metrics' shares reported, "acc" (the judged one) first
    training_worlds: Callable[..., Any]  # (size, pool_size, validation_count, rng) -> has draw(count) -> worlds
    validation_worlds: Callable[[int, int], Any]  # (size, count) -> held-out worlds for model selection
    # (belief, peaks) -> (B,) bool: a belief that has settled (Maze2D: certain), whose first step gives
    # `mean_steps` over the accurate episodes; None: not reported. Asked every step, so it is cheap.
    settled: Callable[[torch.Tensor, BeliefPeaks], torch.Tensor] | None = None
    # A fused perception + filter (None: the two composed); it must give the composition's beliefs.
    make_updater: Callable[[], BeliefUpdater] | None = None
    # What AML's planner predicts each state looks like, for continuous observations
    # (None: the env kind plans on its own tables, as Maze2D's depth): () -> (env -> StateFeatures).
    make_state_features: Callable[[], Callable[[Environment], Any]] | None = None
    # The updater whose perception is the model being trained (3D: the CNN inside the ANL model), for
    # the A3C rollouts and the validation of that model (None: the spec's fixed perception).
    make_trained_updater: Callable[[torch.nn.Module], BeliefUpdater] | None = None
    # Figures averaged over episodes beside the metric flags, by name (e.g. the final belief's entropy):
    # belief (B, 4, H, W) -> (B,) float.
    figures: tuple[tuple[str, Callable[[torch.Tensor], torch.Tensor]], ...] = ()
    # Other env kinds whose checkpoints run here unchanged (the same grid, policy and perceptions):
    # the office runs Maze3D's.
    policy_envs: tuple[str, ...] = ()
    # (architecture, (size, episode_length) -> Policy) of every architecture a checkpoint of this kind may
    # name, so that evaluation builds what a file holds (Maze2D: the original layout and hypotheses2d);
    # empty: only `architecture`.
    policy_builders: tuple[tuple[str, Callable[[int, int], torch.nn.Module]], ...] = ()
    # The teachers `anl train --teacher NAME` may imitate here (anl_ti.train.teachers).
    teachers: tuple[str, ...] = ()
    # Whether the policy reads the observation (Maze2D: the depth); the 3D policy sees the frame only
    # through the belief, so imitation keeps no frames.
    policy_reads_observation: bool = True
    # Seen in first person through a perceptual model of a declared information setting
    # (anl_ti/perception/known_map.py), which every result of the kind names.
    first_person: bool = False
    # The result's fields the one-line output names after the env, before the method and figures.
    line_fields: tuple[str, ...] = ("m", "l")
    # What the commands take where nothing is given: the map side (the kind's own grid where `fixed_size`: -m
    # is refused unless it is that one) and the episode length.
    default_size: int = 7
    fixed_size: bool = False
    default_episode_length: int = 15
    # The flags of `anl eval` (`anl train`) the kind takes beyond the common ones, and what the given ones
    # (flag -> value, None where not given) mean as the kind's options, (name, value) pairs, defaults filled in.
    eval_flags: tuple[str, ...] = ()
    eval_options: Callable[[dict], tuple] = no_options
    train_flags: tuple[str, ...] = ()
    train_options: Callable[[dict], tuple] = no_options
    # TrainConfig fields (name, value) that `anl train` takes for the kind where they are not given.
    train_defaults: tuple[tuple[str, Any], ...] = ()
    # The perception `anl eval` and `anl train` take where --perception is not given: what a baseline sees
    # through, what `--method anl`'s shipped policy is picked by, what a policy is trained through (None: the
    # kind has no choice of perception).
    default_perception: str | None = None
    # (size, episode_length) -> the file name a policy of this spec is saved as (`anl train`'s default -o).
    policy_file: Callable[[int, int], str] | None = None
    # (size, episode_length) -> the shipped policy `--method anl` reads unless told, and why there is none
    # where it is missing (the start of a one-line message).
    shipped_policy: Callable[[int, int], Path] | None = None
    missing_policy: Callable[[int, int], str] | None = None
    # The module of `anl table ENV` (its table_config, run_table, write_table, cell_line, DEFAULT_OUTPUT,
    # COLUMN_FLAGS; anl_ti/results_table.py), named, not imported: it sits above the envs.
    table: str | None = None
    gym: GymKind | None = None
    # (split, worlds, furnished share) -> where the depth-scan network's frames of a split come from
    # (anl_ti/envs/scan_worlds.py; `anl train-perception ENV`); None: the kind trains none.
    scan_worlds: Callable[[str, int, float], Any] | None = None
    # The shipped depth-scan network (in checkpoints/) the kind's `scan` perception sees through unless told.
    scan_network: str | None = None

    def measure(self, env: Environment, updater: BeliefUpdater, belief: torch.Tensor) -> dict[str, torch.Tensor]:
        """The (B,) metric flags (and figures) of the current beliefs of `env`, which `updater` returned."""
        flags = self.metrics(env.true_states(), belief, updater.peaks(belief))
        return {**flags, **{name: figure(belief) for name, figure in self.figures}}

    @property
    def reported(self) -> tuple[str, ...]:
        """The names of what the evaluator reports, each a mean over episodes: metrics, then figures."""
        return self.reported_metrics + tuple(name for name, _ in self.figures)

    def updater(self) -> BeliefUpdater:
        if self.make_updater is not None:
            return self.make_updater()
        return PerceptionFilter(self.make_perception(), self.make_filter())

    def updater_for(self, model: torch.nn.Module) -> BeliefUpdater:
        """The updater to run `model` with: its own perception where it has one, else the spec's."""
        return self.make_trained_updater(model) if self.make_trained_updater is not None else self.updater()
