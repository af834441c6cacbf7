"""Explore then turn: a scripted 3D strategy on the belief, `--method explore` and the 3D imitation teacher.

Turning in place sharpens the belief within a cell (four views of one spot,
no motion noise) but leaves other places that look alike; moving tells those
places apart but blurs the cell. So the episode has two parts:

- exploration, all but the last `final_turns` actions: cycles of
  `cycle_turns` TURN_LEFTs and `cycle_forwards` FORWARD steps, each FORWARD
  taken only where the map is free `look_ahead` cells ahead of the belief's
  most likely state (so the agent walks along corridors instead of into
  walls) and a TURN_LEFT instead where it is not;
- the last `final_turns` actions turn in place.

Every decision reads only what the policy sees (belief, map, time step), so a
policy can learn it (`anl train maze3d --teacher explore`).
"""
from dataclasses import dataclass

import torch

from anl_ti.conventions import FREE, ORIENTATION_STEP, Action
from anl_ti.perception.known_map import Setting


@dataclass(frozen=True)
class ExploreConfig:
    cycle_turns: int = 3
    cycle_forwards: int = 3
    final_turns: int = 6
    look_ahead: int = 3  # cells ahead of the most likely state that must be free for a FORWARD


def explore_actions(
    belief: torch.Tensor,  # (B, 4, H, W)
    maps: torch.Tensor,  # (B, H, W) uint8, 1 = wall
    step_count: int,  # actions taken so far
    episode_length: int,
    config: ExploreConfig = ExploreConfig(),
) -> torch.Tensor:
    """(B,) int32 actions of the explore-then-turn strategy."""
    batch, _, height, width = belief.shape
    turn = torch.full((batch,), int(Action.TURN_LEFT), dtype=torch.int32)
    in_cycle = step_count % (config.cycle_turns + config.cycle_forwards)
    if step_count >= episode_length - config.final_turns or in_cycle < config.cycle_turns:
        return turn
    state = belief.reshape(batch, -1).argmax(dim=1)  # (B,) flat o * H * W + row * W + col
    orientation = state // (height * width)
    row, col = (state % (height * width)) // width, state % width
    step = torch.tensor(ORIENTATION_STEP)[orientation]  # (B, 2)
    ahead_row = (row + config.look_ahead * step[:, 0]).clamp(0, height - 1)
    ahead_col = (col + config.look_ahead * step[:, 1]).clamp(0, width - 1)
    free = maps[torch.arange(batch), ahead_row, ahead_col] == FREE
    return torch.where(free, torch.tensor(int(Action.FORWARD), dtype=torch.int32), turn)


class ExploreThenTurn:
    """`explore_actions` as a Method of the evaluator."""

    name = "explore"
    setting = Setting.PAPER  # reads only what the policy sees

    def __init__(self, config: ExploreConfig = ExploreConfig()):
        self.config = config

    def begin(self, env, episode_ids, seed: int) -> None:
        """Deterministic: nothing to draw."""

    def act(self, env, observation, belief: torch.Tensor, info: dict) -> torch.Tensor:
        return explore_actions(belief, env.maps, env.step_count, env.config.episode_length, self.config)
