"""Where the depth-scan network's training frames come from (anl_ti/train/depth_scan.py), per env kind.

A source holds one batched environment and, on `draw(rng)`, resets it on new worlds and returns
it: its `worlds`, `scenes` (the map: the occupancy the true scans are cast on) and
`observed_scenes` (as the frames are lit). Each kind's spec names its sources by split
(`EnvSpec.scan_worlds`):

- "train": the frames the network learns from, lit at random (the paper's own suggestion for
  robustness to the light);
- "validation": the frames that choose the best network;
- "held-out": a condition reported beside the validation and never used to choose (Maze3D: the
  unseen textures; the office: lights off).

Maze3D draws worlds on a split of the designs (`DesignWorlds`), a share of them furnished at random
(anl_ti/world/furniture.py) where the training asks for it; the office is one floor plan, furniture
and all, so its sources differ only in their lighting (`PlanWorlds`).
"""
import numpy as np

from anl_ti.datasets import load_maze3d_designs
from anl_ti.envs.maze3d import Maze3D, Maze3DConfig
from anl_ti.world.furniture import furnish
from anl_ti.world.maze_world import LANDMARK_COUNTS


class DesignWorlds:
    """Maze3D worlds on a split of the designs, their textures of `textures`, a landmark count drawn per draw;
    each world furnished with chance `furnished`."""

    def __init__(self, designs: str, textures: str, lights: str, count: int, furnished: float = 0.0):
        self.designs = load_maze3d_designs(designs).designs
        self.textures = textures
        self.furnished = furnished
        self.envs = [Maze3D(Maze3DConfig(landmarks=landmarks, lights=lights, textures=textures), count)
                     for landmarks in LANDMARK_COUNTS]
        self.env = self.envs[0]  # any one: they share the texture bank and the camera

    def draw(self, rng: np.random.Generator) -> Maze3D:
        env = self.envs[rng.integers(len(self.envs))]
        designs = self.designs[rng.integers(len(self.designs), size=env.batch_size)]
        env.reset(seed=int(rng.integers(2**62)), designs=designs)
        if self.furnished > 0:
            chosen = rng.random(env.batch_size) < self.furnished
            worlds = [furnish(world, env.bank, self.textures, rng) if pick else world
                      for world, pick in zip(env.worlds, chosen)]
            env.reset(worlds=worlds)  # the generators go on: fresh starts where the agent still fits
        return env


class PlanWorlds:
    """An environment on one floor plan (its reset takes no designs), lit as its config says."""

    def __init__(self, env: Maze3D):
        self.env = env

    def draw(self, rng: np.random.Generator) -> Maze3D:
        self.env.reset(seed=int(rng.integers(2**62)))
        return self.env
