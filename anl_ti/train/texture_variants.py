"""Variants of the seen textures for training the depth-scan network: the same textures at half
scale and recoloured.

Where a near wall fills the frame's column, the network can read the depth from the size of the
wall's texture features, and a network trained on a few textures learns their sizes: on a texture
of another size (the unseen split has its own) it reads a wrong depth. Training on the seen
textures at half their scale too (a bug at 2 cells looks like the original at 4) and in other
colours takes that shortcut away and leaves the cues that hold for every texture: the blockiness
of the texels, the blur of the mip levels, the perspective of a slanted wall, the walls' ends.
The scale left over is a constant in log depth per texture, which the scan perception's
calibration on the memory images removes (anl_ti/perception/scan.py).

Every variant is still a seen texture: no unseen texture is ever used to train.
"""
import numpy as np

from anl_ti.world.textures import TEXTURE_SIZE
from kernels.raycast import mip_chain

VARIANTS = ("original", "half scale", "recoloured", "half scale, recoloured")
GAIN_RANGE = (0.6, 1.4)  # per-channel gain of a recoloured texture
INVERT_SHARE = 0.25  # recoloured textures whose grey levels are inverted
PIXEL_MAX = 255


def half_scale(images: np.ndarray) -> np.ndarray:
    """(N, T, T, 3) uint8 -> the same textures at half scale: 2 x 2 tiles of their first mip level, the
    rounded 2 x 2 means (seamless, as the originals tile)."""
    return np.tile(mip_chain(images)[1], (1, 2, 2, 1))


def recoloured(images: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(N, T, T, 3) uint8 -> each texture with its channels permuted, scaled by random gains and, for
    INVERT_SHARE of them, inverted."""
    out = np.empty_like(images)
    for n, image in enumerate(images):
        colour = image[..., rng.permutation(3)].astype(np.float32) * rng.uniform(*GAIN_RANGE, size=3)
        if rng.random() < INVERT_SHARE:
            colour = PIXEL_MAX - colour
        out[n] = np.clip(colour, 0, PIXEL_MAX).astype(np.uint8)
    return out


def texture_variants(images: np.ndarray, seed: int) -> np.ndarray:
    """(N, T, T, 3) -> (len(VARIANTS) * N, T, T, 3): variant v of texture n at index v * N + n."""
    if images.shape[1:3] != (TEXTURE_SIZE, TEXTURE_SIZE):
        raise ValueError(f"textures must be {TEXTURE_SIZE} x {TEXTURE_SIZE}, got {images.shape}")
    rng = np.random.default_rng(seed)
    half = half_scale(images)
    return np.concatenate([images, half, recoloured(images, rng), recoloured(half, rng)])


def with_variants(scenes, variant: np.ndarray, texture_count: int):
    """The scenes (Scenes, Bw worlds) with every texture of world w replaced by its variant `variant[w]`."""
    offset = (np.asarray(variant, dtype=np.int32) * texture_count)  # (Bw,)
    return scenes._replace(
        face_texture=np.asarray(scenes.face_texture) + offset[:, None, None, None],
        floor_texture=np.asarray(scenes.floor_texture) + offset[:, None, None],
        ceiling_texture=np.asarray(scenes.ceiling_texture) + offset[:, None, None],
    )
