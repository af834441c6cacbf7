"""The texture variants the depth-scan network trains on: half scale is the seamless 2 x 2 tiling of the
texture's 2 x 2 means, a recoloured texture keeps its pattern, every world of a chunk renders one variant
of its own textures, and a mirrored frame's scan is the original's reversed."""
import numpy as np
import pytest
import torch

from anl_ti.runtime import init_taichi
from anl_ti.train.depth_scan import ScanSampler, ScanTrainingConfig, scan_source
from anl_ti.train.texture_variants import VARIANTS, half_scale, recoloured, texture_variants, with_variants


@pytest.fixture(scope="module", autouse=True)
def taichi():
    init_taichi()


def _textures(count=3, size=64, seed=0):
    return np.random.default_rng(seed).integers(0, 256, (count, size, size, 3), dtype=np.uint8)


def test_half_scale_tiles_the_means_of_2x2_blocks():
    images = _textures()
    half = half_scale(images)
    assert half.shape == images.shape
    block = images[1, 10:12, 20:22, 2].astype(np.float64).mean()
    assert half[1, 5, 10, 2] == int(np.floor(block + 0.5))
    # Seamless: the texture repeats every 32 texels in both directions.
    assert np.array_equal(half[:, :32, :32], half[:, 32:, 32:])


def test_recoloured_keeps_the_pattern():
    images = np.zeros((40, 64, 64, 3), dtype=np.uint8)
    images[:, :, 32:] = 200  # a vertical edge
    out = recoloured(images, np.random.default_rng(0))
    left, right = out[:, :, :32].astype(int), out[:, :, 32:].astype(int)
    # Each half stays one colour, and the edge stays where it was (inverted or not).
    assert np.all(left == left[:, :1, :1]) and np.all(right == right[:, :1, :1])
    assert np.all(np.abs(left[:, 0, 0] - right[:, 0, 0]).sum(axis=1) > 0)
    assert not np.array_equal(out, images)


def test_texture_variants_index_layout():
    images = _textures()
    variants = texture_variants(images, seed=0)
    assert variants.shape == (len(VARIANTS) * 3, 64, 64, 3)
    assert np.array_equal(variants[:3], images) and np.array_equal(variants[3:6], half_scale(images))
    assert np.array_equal(texture_variants(images, seed=0), variants)  # fixed by its seed
    with pytest.raises(ValueError):
        texture_variants(_textures(size=32), seed=0)


def test_with_variants_offsets_each_worlds_textures():
    from anl_ti.envs.maze3d import Maze3D, Maze3DConfig

    env = Maze3D(Maze3DConfig(), 2)
    env.reset(seed=0)
    scenes = env.observed_scenes
    count = len(env.bank.images)
    shifted = with_variants(scenes, np.array([0, 2]), count)
    assert np.array_equal(shifted.face_texture[0], scenes.face_texture[0])
    assert np.array_equal(shifted.face_texture[1], np.asarray(scenes.face_texture[1]) + 2 * count)
    assert np.array_equal(shifted.floor_texture[1], np.asarray(scenes.floor_texture[1]) + 2 * count)
    assert np.array_equal(shifted.occupancy, scenes.occupancy)


def test_augmented_chunk_mirrors_frames_with_their_scans(monkeypatch):
    import anl_ti.train.depth_scan as depth_scan

    config = ScanTrainingConfig(steps=1, worlds=2, frames_per_world=16, chunks_per_world=1)
    mirrored_chunk = ScanSampler(scan_source(config, "train"), config, 18, seed=4, augment=True).chunk()
    monkeypatch.setattr(depth_scan, "MIRRORED_SHARE", 0.0)  # the same draws, no frame mirrored
    plain = ScanSampler(scan_source(config, "train"), config, 18, seed=4, augment=True).chunk()
    flipped = torch.all(mirrored_chunk.log_depth == plain.log_depth.flip(1), dim=1)
    kept = torch.all(mirrored_chunk.log_depth == plain.log_depth, dim=1)
    assert torch.all(flipped | kept)
    mirrored = ~torch.all(mirrored_chunk.frames == plain.frames, dim=(1, 2, 3))
    assert 0 < int(mirrored.sum()) < len(plain.frames)
    assert torch.equal(mirrored_chunk.frames[mirrored], plain.frames[mirrored].flip(2))
    assert torch.equal(mirrored_chunk.log_depth[mirrored], plain.log_depth[mirrored].flip(1))
