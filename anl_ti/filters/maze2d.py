"""The Maze2D Bayes filter: exact grid transition and correction.

`Maze2DFilter` is the filter on its own (any likelihood, an
`anl_ti.pipeline.Filter`); with `anl_ti.perception.depth.DepthPerception`
it makes the generic perception + filter pair. `FusedDepthFilter` is the fast
path of that pair (an `anl_ti.pipeline.BeliefUpdater`): one launch of
`kernels.filter2d.filter_step` per step for all B beliefs, visiting only the
states of the observed depth; it gives the same beliefs.
"""
import torch

from anl_ti.conventions import FREE, NUM_ORIENTATIONS
from anl_ti.perception.known_map import Setting
from anl_ti.pipeline import BeliefPeaks, Environment, belief_peaks
from kernels import filter2d


def uniform_prior(designs: torch.Tensor) -> torch.Tensor:
    """Uniform belief over the free cells, all orientations."""
    free = (designs == FREE).to(torch.float32)  # (B, H, W)
    prior = free.unsqueeze(1).expand(-1, NUM_ORIENTATIONS, -1, -1).contiguous()  # (B, O, H, W)
    return prior / prior.sum(dim=(1, 2, 3), keepdim=True)


class Maze2DFilter:
    """Turns roll the orientation planes; FORWARD shifts each plane one cell in its own
    direction (mass blocked by a wall stays); then Bel = Bel_bar * Lik / Z with the fall-backs."""

    def reset(self, env: Environment, likelihood: torch.Tensor) -> torch.Tensor:
        return self._correct(uniform_prior(env.maps), likelihood, env)

    def step(self, belief: torch.Tensor, actions: torch.Tensor, likelihood: torch.Tensor, env: Environment) -> torch.Tensor:
        batch, _, height, width = belief.shape
        actions = torch.as_tensor(actions, dtype=torch.int32).contiguous()  # (B,)
        belief_bar = torch.empty_like(belief)  # (B, O, H, W)
        filter2d.transition(env.maps.view(-1), belief.contiguous().view(-1), actions, belief_bar.view(-1), batch, height, width)
        return self._correct(belief_bar, likelihood, env)

    @staticmethod
    def _correct(belief_bar: torch.Tensor, likelihood: torch.Tensor, env: Environment) -> torch.Tensor:
        batch, _, height, width = belief_bar.shape
        belief = torch.empty_like(belief_bar)  # (B, O, H, W)
        belief_max = torch.empty(batch)  # (B,)
        filter2d.correction(
            belief_bar.view(-1), likelihood.contiguous().view(-1), env.maps.view(-1), belief.view(-1), belief_max,
            height * width,
        )
        return belief


class FusedDepthFilter:
    """DepthPerception + Maze2DFilter in one launch per step, for a Maze2D environment.

    The belief it returns is one of its two buffers: it stays valid until the
    step after next; clone it to keep it longer, and never write into it (the
    kernel clears only the states a buffer's last use may have set).
    """

    setting = Setting.PAPER  # the depth maps of the map designs

    def __init__(self):
        self._shape = None  # (B, H, W) the buffers are for

    def reset(self, env: Environment, observation: torch.Tensor) -> torch.Tensor:
        batch, height, width = env.maps.shape
        if self._shape != (batch, height, width):
            self._allocate(batch, height, width)
        filter2d.depth_index(
            env.depths.view(-1), self._order.view(-1), self._offsets.view(-1), self._order.shape[1], self._offsets.shape[1],
        )
        prior = self._beliefs[1 - self._current]
        prior.copy_(uniform_prior(env.maps))
        for stale in self._stale_depths:
            stale.fill_(filter2d.UNKNOWN_SUPPORT)
        no_action = torch.zeros(batch, dtype=torch.int32)
        self._update(prior, no_action, observation, env, move=False)
        return self.belief

    def step(self, belief: torch.Tensor, actions: torch.Tensor, observation: torch.Tensor, env: Environment) -> torch.Tensor:
        actions = torch.as_tensor(actions, dtype=torch.int32).contiguous()  # (B,)
        self._current = 1 - self._current
        if belief.data_ptr() == self.belief.data_ptr():  # an older belief of ours: its buffer is about to be written
            belief = belief.clone()
        self._update(belief.contiguous(), actions, observation, env, move=True)
        return self.belief

    def peaks(self, belief: torch.Tensor) -> BeliefPeaks:
        """The kernel's max and argmax for the latest belief (valid until the next step); others computed."""
        if belief.data_ptr() == self.belief.data_ptr():
            return BeliefPeaks(self._belief_max, self._belief_argmax)
        return belief_peaks(belief)

    def refresh(self, env) -> None:
        """The depth perception is fixed: nothing to recompute."""

    @property
    def belief(self) -> torch.Tensor:
        return self._beliefs[self._current]  # (B, O, H, W)

    def _allocate(self, batch: int, height: int, width: int) -> None:
        states = NUM_ORIENTATIONS * height * width
        # Each environment's states sorted by (depth, orientation), for the fused step.
        self._order = torch.zeros(batch, states, dtype=torch.int32)
        self._offsets = torch.zeros(batch, filter2d.depth_index_slots(height, width), dtype=torch.int32)
        self._beliefs = [torch.zeros(batch, NUM_ORIENTATIONS, height, width) for _ in range(2)]  # 2 x (B, O, H, W)
        self._current = 0
        # Per buffer: the depth whose states alone may be non-zero in it (see filter_step).
        self._stale_depths = [torch.full((batch,), filter2d.UNKNOWN_SUPPORT, dtype=torch.int32) for _ in range(2)]
        self._belief_max = torch.zeros(batch)  # (B,)
        self._belief_argmax = torch.zeros(batch, dtype=torch.int32)  # (B,) flat state index
        self._shape = (batch, height, width)

    def _update(self, previous: torch.Tensor, actions: torch.Tensor, observation: torch.Tensor, env: Environment,
                move: bool) -> None:
        _, height, width = self._shape
        filter2d.filter_step(
            self._order.view(-1), self._offsets.view(-1), previous.view(-1), actions, observation,
            self.belief.view(-1), self._belief_max, self._belief_argmax, self._stale_depths[self._current], height, width,
            move,
        )
