"""What a perceptual model predicts every state of a world looks like, for planners (AML in 3D).

The prediction is the model's own description of the view rendered at the centre
of every free cell in all 4 orientations (`anl_ti.perception.render.state_views`):
a perfect world model, as the paper gives its AML baselines, seen through the
perceptual model. It renders the world's textured views, so it is of the known-world
setting (anl_ti/perception/known_map.py) whatever the perception: a planner that uses it
gives known-world results. `log_likelihood` is the model's map from the cosine similarity
of two descriptions to a (log) likelihood, so a planner scores hypotheses as the
filter would.
"""
from dataclasses import dataclass
from typing import Callable, Protocol, runtime_checkable

import torch

from anl_ti.perception.known_map import KnownWorld, PaperMap, Setting
from anl_ti.perception.render import state_views

SETTING = Setting.KNOWN_WORLD  # what a planner on these features knows


@dataclass(frozen=True)
class StateFeatures:
    """What a perceptual model predicts every state of every world looks like."""

    features: torch.Tensor  # (W, R, D) float32 unit rows: the views of world w
    row: torch.Tensor  # (W, S) int64: the row of `features` of every flat state o*H*W + row*W + col
    world: torch.Tensor  # (B,) int64: the world each environment is in
    log_likelihood: Callable[[torch.Tensor], torch.Tensor]  # cosine similarity -> log likelihood, elementwise
    # (..., K, D) features -> (..., K, K) log likelihood of seeing each one's at each other's; None: the
    # cosine of the unit rows through `log_likelihood`.
    pair_log_likelihood: Callable[[torch.Tensor], torch.Tensor] | None = None

    def pairs(self, seen: torch.Tensor) -> torch.Tensor:
        """(..., K, D) features of K states -> (..., K, K): the log likelihood that state j's view is seen where
        state i's is expected."""
        if self.pair_log_likelihood is not None:
            return self.pair_log_likelihood(seen)
        return self.log_likelihood(seen @ seen.transpose(-1, -2))

    def of_states(self, env_rows: torch.Tensor, states: torch.Tensor) -> torch.Tensor:
        """(P,) environments, (P, X) flat states -> (P, X, D) their features."""
        world = self.world[env_rows].unsqueeze(1)  # (P, 1)
        return self.features[world, self.row[world, states]]


@runtime_checkable
class MapStateFeatures(Protocol):
    """A perception that predicts what each state looks like from the map design alone (`scan`: the
    ray-cast scans), so that a planner on its features stays in the paper's setting."""

    def state_features(self, known: PaperMap) -> StateFeatures:
        ...


@dataclass(frozen=True)
class StateFeatureSource:
    """How a planner gets its features: `build(known)` from the known map of `setting`."""

    setting: Setting
    build: Callable[[PaperMap], StateFeatures]


def state_feature_source(perception) -> StateFeatureSource:
    """The map design's own prediction where the perception has one (paper setting), else the views rendered
    at every state seen through the perception (known world)."""
    if isinstance(perception, MapStateFeatures):
        return StateFeatureSource(Setting.PAPER, perception.state_features)
    return StateFeatureSource(SETTING, lambda known: state_features(perception, known))


def state_features(perception, known: KnownWorld) -> StateFeatures:
    """The StateFeatures of the known world's current worlds under `perception` (anything with
    `describe(frames) -> (N, D)` unit rows and `log_likelihood(cosine)`)."""
    with torch.no_grad():
        views = state_views(known, perception.describe)
    return StateFeatures(views.views[:, 0], views.row, views.world, perception.log_likelihood)  # the centre views
