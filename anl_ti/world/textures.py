"""A procedural, seeded bank of 64x64 RGB textures for Maze3D and the office.

Indices 0, 1, 2 are the common wall, the floor and the ceiling; they are fixed
designs, the same for every seed. The rest are landmark textures from ten
families (bricks, tiles, stripes, noise, panels, glyphs, colours, checkers,
dots, waves) with random palettes and sizes. Every texture tiles seamlessly
(periods divide 64) and differs from every other one by at least
`MIN_BLOCK_DIFFERENCE` grey levels in the mean of 8x8 blocks, so that no two
look alike at a distance. Landmark textures alternate between the `seen` split
(training) and the `unseen` split (tests), so each family is in both.
"""
import functools
from dataclasses import dataclass

import cv2
import numpy as np

from anl_ti.errors import AnlError

TEXTURE_SIZE = 64
BASE_TEXTURES = 3  # wall, floor, ceiling
LANDMARK_TEXTURES = 240
SPLITS = ("seen", "unseen")
# Distinctness: mean absolute difference of the 8x8-block means, in grey levels.
BLOCK = 8
MIN_BLOCK_DIFFERENCE = 12.0
# Periods that divide the texture size, so that textures tile without seams.
PERIODS = (8, 16, 32, 64)
GLYPHS = "ABCDEFGHJKLMNPQRSTUVWXYZ2345679#@%&"
MAX_DRAWS_PER_TEXTURE = 50
FAMILY_COUNT = 10  # the makers in _random_texture


@dataclass(frozen=True)
class TextureBank:
    images: np.ndarray  # (N, 64, 64, 3) uint8
    seen: np.ndarray  # (S,) int64 indices of landmark textures for training
    unseen: np.ndarray  # (U,) int64 indices of landmark textures for tests
    wall: int = 0
    floor: int = 1
    ceiling: int = 2

    def split(self, name: str) -> np.ndarray:
        if name not in SPLITS:
            raise AnlError(f"unknown texture split '{name}' (choose from {', '.join(SPLITS)})")
        return self.seen if name == "seen" else self.unseen


def _random_colour(rng: np.random.Generator, value_range=(0.25, 1.0)) -> np.ndarray:
    """One RGB colour (3,) float, drawn in HSV so that hues are spread evenly."""
    hsv = np.array(
        [[[rng.uniform(0, 180), rng.uniform(0.25, 1.0) * 255, rng.uniform(*value_range) * 255]]], dtype=np.float32
    )
    return cv2.cvtColor(hsv.astype(np.uint8), cv2.COLOR_HSV2RGB)[0, 0].astype(np.float32)


def _blend(mask: np.ndarray, background: np.ndarray, foreground: np.ndarray) -> np.ndarray:
    """(64, 64) weights in [0, 1] -> (64, 64, 3) float image."""
    return background * (1 - mask[..., None]) + foreground * mask[..., None]


def _coordinates() -> tuple[np.ndarray, np.ndarray]:
    return np.mgrid[0:TEXTURE_SIZE, 0:TEXTURE_SIZE].astype(np.float32)


def _periodic_noise(rng: np.random.Generator, cells: int) -> np.ndarray:
    """Smooth noise in [0, 1] that tiles: a small random grid, upsampled with wrap-around."""
    small = rng.random((cells, cells)).astype(np.float32)
    tiled = np.tile(small, (3, 3))
    big = cv2.resize(tiled, (3 * TEXTURE_SIZE, 3 * TEXTURE_SIZE), interpolation=cv2.INTER_CUBIC)
    noise = big[TEXTURE_SIZE : 2 * TEXTURE_SIZE, TEXTURE_SIZE : 2 * TEXTURE_SIZE]
    return np.clip((noise - noise.min()) / max(float(np.ptp(noise)), 1e-6), 0, 1)


def bricks(rng, mortar, brick, brick_width=16, brick_height=8, jitter=0.15):
    rows, cols = _coordinates()
    course = (rows // brick_height).astype(int)
    shifted = cols + (course % 2) * (brick_width // 2)
    in_mortar = (rows % brick_height < 1) | (shifted % brick_width < 1)
    per_course = TEXTURE_SIZE // brick_width
    brick_id = course * per_course + (shifted // brick_width).astype(int) % per_course
    shade = 1 + jitter * (rng.random(brick_id.max() + 1) * 2 - 1)[brick_id]
    image = brick[None, None] * shade[..., None]
    image[in_mortar] = mortar
    return image


def tiles(rng, grout, tile_a, tile_b, period=16):
    rows, cols = _coordinates()
    parity = ((rows // period) + (cols // period)) % 2
    image = _blend(parity, tile_a, tile_b)
    image[(rows % period < 2) | (cols % period < 2)] = grout
    return image


def stripes(rng, colour_a, colour_b, period=16, vertical=False, diagonal=False):
    rows, cols = _coordinates()
    position = cols if vertical else rows
    if diagonal:
        position = rows + cols
    return _blend((position % period < period / 2).astype(np.float32), colour_a, colour_b)


def noise(rng, colour_a, colour_b, cells=8):
    return _blend(_periodic_noise(rng, cells), colour_a, colour_b)


def panels(rng, base, period=32, bevel=3):
    rows, cols = _coordinates()
    local_row, local_col = rows % period, cols % period
    light = (local_row < bevel) | (local_col < bevel)
    dark = (local_row >= period - bevel) | (local_col >= period - bevel)
    image = np.repeat(np.repeat(base[None, None], TEXTURE_SIZE, 0), TEXTURE_SIZE, 1)
    image[light] = np.minimum(base * 1.5 + 30, 255)
    image[dark] = base * 0.5
    return image


def glyph(rng, background, ink, character="A", scale=1.8, thickness=4):
    image = np.zeros((TEXTURE_SIZE, TEXTURE_SIZE), dtype=np.uint8)
    font = cv2.FONT_HERSHEY_SIMPLEX
    (width, height), _ = cv2.getTextSize(character, font, scale, thickness)
    origin = ((TEXTURE_SIZE - width) // 2, (TEXTURE_SIZE + height) // 2)
    cv2.putText(image, character, origin, font, scale, 255, thickness, cv2.LINE_AA)
    return _blend(image.astype(np.float32) / 255, background, ink)


def colours(rng, colour, grain=0.08):
    grain_map = 1 + grain * (_periodic_noise(rng, 32) * 2 - 1)
    return colour[None, None] * grain_map[..., None]


def checkers(rng, colour_a, colour_b, period=16):
    rows, cols = _coordinates()
    return _blend((((rows // (period / 2)) + (cols // (period / 2))) % 2).astype(np.float32), colour_a, colour_b)


def dots(rng, background, ink, period=16, radius_share=0.3):
    rows, cols = _coordinates()
    centre = period / 2
    distance = np.hypot(rows % period - centre, cols % period - centre)
    return _blend((distance < radius_share * period).astype(np.float32), background, ink)


def waves(rng, colour_a, colour_b, period=32, amplitude=6.0, wavelength=64):
    rows, cols = _coordinates()
    phase = rows + amplitude * np.sin(2 * np.pi * cols / wavelength)
    return _blend(0.5 + 0.5 * np.sin(2 * np.pi * phase / period), colour_a, colour_b)


def _random_texture(family: int, rng: np.random.Generator) -> np.ndarray:
    """One landmark texture of the given family with random colours and sizes."""
    a, b = _random_colour(rng), _random_colour(rng)
    period = int(rng.choice(PERIODS[:3]))
    makers = (
        lambda: bricks(rng, a * 0.4 + 40, b, int(rng.choice((8, 16, 32))), int(rng.choice((4, 8, 16)))),
        lambda: tiles(rng, a * 0.3, a, b, period),
        lambda: stripes(rng, a, b, period, vertical=bool(rng.random() < 0.5), diagonal=bool(rng.random() < 0.3)),
        lambda: noise(rng, a, b, int(rng.choice((4, 8, 16)))),
        lambda: panels(rng, a, int(rng.choice((16, 32, 64)))),
        lambda: glyph(rng, a, b, str(rng.choice(list(GLYPHS))), thickness=int(rng.integers(3, 7))),
        lambda: colours(rng, a),
        lambda: checkers(rng, a, b, period),
        lambda: dots(rng, a, b, period, rng.uniform(0.2, 0.4)),
        lambda: waves(rng, a, b, int(rng.choice((16, 32))), rng.uniform(3, 10)),
    )
    return makers[family % len(makers)]()



def _base_textures() -> list[np.ndarray]:
    """The fixed common wall (grey bricks), floor (dark tiles) and ceiling (pale panels)."""
    rng = np.random.default_rng(0)
    wall = bricks(rng, np.array([95, 95, 90.0]), np.array([150, 145, 135.0]), 16, 8, jitter=0.08)
    floor = tiles(rng, np.array([35, 35, 35.0]), np.array([85, 80, 75.0]), np.array([70, 66, 62.0]), 32)
    ceiling = panels(rng, np.array([185, 185, 175.0]), 32, bevel=2)
    return [wall, floor, ceiling]


def _block_means(image: np.ndarray) -> np.ndarray:
    """(..., 64, 64, 3) -> (..., 8, 8, 3) float means of 8x8 blocks."""
    blocks = TEXTURE_SIZE // BLOCK
    shape = image.shape[:-3] + (blocks, BLOCK, blocks, BLOCK, 3)
    return image.reshape(shape).astype(np.float32).mean(axis=(-4, -2))


def block_differences(images: np.ndarray, candidate: np.ndarray) -> np.ndarray:
    """(N,) mean absolute difference between the candidate's and each image's block means."""
    return np.abs(_block_means(images) - _block_means(candidate)[None]).mean(axis=(1, 2, 3))


@functools.lru_cache(maxsize=4)
def make_texture_bank(seed: int = 0, landmark_textures: int = LANDMARK_TEXTURES) -> TextureBank:
    """The seeded bank: base textures, then landmark textures that are all distinct."""
    rng = np.random.default_rng(seed)
    images = [np.clip(t, 0, 255).round().astype(np.uint8) for t in _base_textures()]
    for index in range(landmark_textures):
        for _ in range(MAX_DRAWS_PER_TEXTURE):
            candidate = np.clip(_random_texture(index % FAMILY_COUNT, rng), 0, 255).round().astype(np.uint8)
            if block_differences(np.stack(images), candidate).min() >= MIN_BLOCK_DIFFERENCE:
                break
        else:
            raise RuntimeError(f"texture {index}: no distinct texture in {MAX_DRAWS_PER_TEXTURE} draws")
        images.append(candidate)
    landmark_indices = np.arange(BASE_TEXTURES, BASE_TEXTURES + landmark_textures)
    return TextureBank(images=np.stack(images), seen=landmark_indices[0::2], unseen=landmark_indices[1::2])
