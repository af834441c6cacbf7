"""Shared test helpers: random designs and beliefs, a stand-in for a table's evaluations."""
import numpy as np
import torch

from anl_ti.conventions import FREE, NUM_ORIENTATIONS, WALL
from anl_ti.maze import random_design


def random_designs(count, size, rng, open_share=None):
    """Mazes from both generators, or (with open_share) random open grids with a wall border."""
    designs = []
    for k in range(count):
        if open_share is None:
            designs.append(random_design(size, ("eller", "kruskal")[k % 2], rng))
        else:
            design = np.where(rng.random((size, size)) < open_share, FREE, WALL).astype(np.uint8)
            design[0, :] = design[-1, :] = design[:, 0] = design[:, -1] = WALL
            design[1, 1] = FREE
            designs.append(design)
    return np.stack(designs)


def random_free_poses(designs, rng):
    poses = []
    for design in designs:
        rows, cols = np.nonzero(design == FREE)
        k = rng.integers(len(rows))
        poses.append((rows[k], cols[k], rng.integers(NUM_ORIENTATIONS)))
    return np.array(poses, dtype=np.int32)


def random_beliefs(designs, rng, sparsity=0.5):
    """Random normalised beliefs, zero on walls, some states zero."""
    count, height, width = designs.shape
    belief = rng.random((count, NUM_ORIENTATIONS, height, width)).astype(np.float32)
    belief *= rng.random(belief.shape) > sparsity
    belief *= (designs == FREE)[:, None]
    belief[:, 0, 1, 1] += (designs[:, 1, 1] == FREE)  # never all zero
    return belief / belief.sum(axis=(1, 2, 3), keepdims=True)


def flat(array, dtype):
    return torch.from_numpy(np.ascontiguousarray(array)).to(dtype).reshape(-1)


def recording_run_eval(module, monkeypatch) -> list:
    """`module.run_eval` stood in for (a table module's): each request is kept in the returned list, and answered
    with figures that name its episodes, perception and that perception's declared information setting (no world
    is built)."""
    from anl_ti.perception.registry import PERCEPTIONS

    requests = []

    def fake_run_eval(request):
        requests.append(request)
        perception = dict(request.env_options)["perception"]
        return {"env": request.env, "method": request.method, "perception": perception,
                "setting": str(PERCEPTIONS[perception].setting), "episodes": request.episodes, "acc": 0.5,
                "acc_within1": 0.75, "mean_entropy_final": 1.0, "seconds": 2.0, "steps_per_second": 1.0}

    monkeypatch.setattr(module, "run_eval", fake_run_eval)
    return requests
