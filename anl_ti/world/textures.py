"""A procedural, seeded bank of 64x64 RGB textures for Maze3D and the office.

Every surface of a world takes its texture from the bank: the common wall, the
floor, the ceiling and the landmarks. Each surface has its own families with
random palettes and sizes:

- wall: bricks, plaster, wood panelling, concrete, stone blocks, wallpaper;
- floor: tiles, checkered tiles, carpet, wood planks, concrete, terrazzo;
- ceiling: acoustic tiles, plaster, wood slats, concrete, coffers;
- landmark: bricks, tiles, stripes, noise, panels, glyphs, colours, checkers,
  dots, waves (brighter, more saturated palettes: a landmark stands out).

Within a surface the textures cycle through its families, and each family's
textures alternate between the `seen` split (training) and the `unseen` split
(tests), so every family is in both splits and the k-th seen and the k-th
unseen texture of a surface belong to the same family. Every texture tiles
seamlessly (periods divide 64) and differs from every other one in the bank by
at least `MIN_BLOCK_DIFFERENCE` grey levels in the mean of 8x8 blocks, so that
no two look alike at a distance.
"""
import functools
from dataclasses import dataclass
from typing import Callable

import cv2
import numpy as np

from anl_ti.errors import AnlError

TEXTURE_SIZE = 64
SURFACES = ("wall", "floor", "ceiling", "landmark")
SPLITS = ("seen", "unseen")
LANDMARK_TEXTURES = 240
TEXTURE_SEED = 0  # the bank every shipped world and checkpoint was made with
# Wall, floor and ceiling textures per family: half seen, half unseen.
SURFACE_TEXTURES_PER_FAMILY = 6
# Distinctness: mean absolute difference of the 8x8-block means, in grey levels.
BLOCK = 8
MIN_BLOCK_DIFFERENCE = 12.0
# Periods that divide the texture size, so that textures tile without seams.
PERIODS = (8, 16, 32, 64)
GLYPHS = "ABCDEFGHJKLMNPQRSTUVWXYZ2345679#@%&"
MAX_DRAWS_PER_TEXTURE = 50
HUE_RANGE = (0.0, 180.0)  # OpenCV's 8-bit hue scale


@dataclass(frozen=True)
class TextureBank:
    images: np.ndarray  # (N, 64, 64, 3) uint8
    surfaces: np.ndarray  # (N,) int64 index into SURFACES
    splits: np.ndarray  # (N,) int64 index into SPLITS
    families: tuple[str, ...]  # (N,) family name of every texture

    def pool(self, surface: str, split: str) -> np.ndarray:
        """(P,) int64 indices of the surface's textures in the split, in bank order."""
        if surface not in SURFACES:
            raise AnlError(f"unknown surface '{surface}' (choose from {', '.join(SURFACES)})")
        if split not in SPLITS:
            raise AnlError(f"unknown texture split '{split}' (choose from {', '.join(SPLITS)})")
        chosen = (self.surfaces == SURFACES.index(surface)) & (self.splits == SPLITS.index(split))
        return np.nonzero(chosen)[0].astype(np.int64)


def _random_colour(rng: np.random.Generator, value=(0.25, 1.0), saturation=(0.25, 1.0), hue=HUE_RANGE) -> np.ndarray:
    """One RGB colour (3,) float, drawn in HSV so that hues are spread evenly (ranges as shares of full scale)."""
    hsv = np.array(
        [[[rng.uniform(*hue), rng.uniform(*saturation) * 255, rng.uniform(*value) * 255]]], dtype=np.float32
    )
    return cv2.cvtColor(hsv.astype(np.uint8), cv2.COLOR_HSV2RGB)[0, 0].astype(np.float32)


def _blend(mask: np.ndarray, background: np.ndarray, foreground: np.ndarray) -> np.ndarray:
    """(64, 64) weights in [0, 1] -> (64, 64, 3) float image."""
    return background * (1 - mask[..., None]) + foreground * mask[..., None]


def _shade(colour: np.ndarray, factor: np.ndarray) -> np.ndarray:
    """A colour (3,) scaled by a (64, 64) brightness map -> (64, 64, 3)."""
    return colour[None, None] * factor[..., None]


def _coordinates() -> tuple[np.ndarray, np.ndarray]:
    return np.mgrid[0:TEXTURE_SIZE, 0:TEXTURE_SIZE].astype(np.float32)


def _periodic_noise(rng: np.random.Generator, cells: int, cells_across: int | None = None) -> np.ndarray:
    """Smooth noise in [0, 1] that tiles: a small random grid (rows x columns), upsampled with
    wrap-around; fewer rows than columns stretch it vertically (wood grain)."""
    small = rng.random((cells, cells_across or cells)).astype(np.float32)
    tiled = np.tile(small, (3, 3))
    big = cv2.resize(tiled, (3 * TEXTURE_SIZE, 3 * TEXTURE_SIZE), interpolation=cv2.INTER_CUBIC)
    noise = big[TEXTURE_SIZE : 2 * TEXTURE_SIZE, TEXTURE_SIZE : 2 * TEXTURE_SIZE]
    return np.clip((noise - noise.min()) / max(float(np.ptp(noise)), 1e-6), 0, 1)


def _grain(rng: np.random.Generator, strength: float, cells: int = 32) -> np.ndarray:
    """(64, 64) brightness factor around 1: fine periodic noise of the given strength."""
    return 1 + strength * (_periodic_noise(rng, cells) * 2 - 1)


def _speckles(rng: np.random.Generator, density: float) -> np.ndarray:
    """(64, 64) bool: isolated random texels (tile trivially)."""
    return rng.random((TEXTURE_SIZE, TEXTURE_SIZE)) < density


# Landmark and shared pattern makers. Each returns a (64, 64, 3) float image.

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
    return _shade(colour, _grain(rng, grain))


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


# Wall, floor and ceiling makers: plainer, lower-contrast architectural materials.

def plaster(rng, colour, roughness=0.06):
    """A painted, slightly uneven surface: broad blotches plus fine grain."""
    return _shade(colour, _grain(rng, roughness, cells=4) * _grain(rng, roughness / 2, cells=32))


def planks(rng, colour, plank_width=16, plank_length=64, vertical=False, jitter=0.2, grain=0.15):
    """Boards of random shades with a grain along them and dark seams; staggered when shorter than 64."""
    rows, cols = _coordinates()
    across, along = (cols, rows) if vertical else (rows, cols)
    board = (across // plank_width).astype(int)
    shifted = along + (board % 2) * (plank_length // 2)
    per_line = TEXTURE_SIZE // plank_length
    board_id = board * per_line + (shifted // plank_length).astype(int) % per_line
    shade = 1 + jitter * (rng.random(board_id.max() + 1) * 2 - 1)[board_id]
    stretched = _periodic_noise(rng, 4, 32) if vertical else _periodic_noise(rng, 32, 4)
    fibres = 1 + grain * (np.sin(2 * np.pi * 4 * stretched) * 0.5)
    seam = (across % plank_width < 1) | ((shifted % plank_length < 1) & (plank_length < TEXTURE_SIZE))
    image = _shade(colour, shade * fibres)
    image[seam] = colour * 0.45
    return image


def concrete(rng, colour, mottle=0.12, speckle_density=0.04, form_period=32):
    """Grey mottled cast concrete with dark pores and the joints and tie holes of its formwork."""
    rows, cols = _coordinates()
    image = _shade(colour, _grain(rng, mottle, cells=4) * _grain(rng, mottle / 4, cells=32))
    image[_speckles(rng, speckle_density)] *= 0.6
    if form_period < TEXTURE_SIZE:
        image[(rows % form_period < 1) | (cols % form_period < 1)] *= 0.75
        centre = form_period / 2
        holes = np.hypot(rows % form_period - centre, cols % form_period - centre) < 1.5
        image[holes] *= 0.4
    return image


def wallpaper(rng, base, motif, period=16, stripe_share=0.5, dot_share=0.2):
    """Vertical stripes of two close tones with a small repeating motif."""
    rows, cols = _coordinates()
    image = _blend((cols % period < stripe_share * period).astype(np.float32), base, base * 0.88)
    centre = period / 2
    dot = np.hypot(rows % period - centre, (cols + period / 4) % period - centre) < dot_share * period
    image[dot] = motif
    return image


def carpet(rng, colour, pile=0.25, pattern_period=0):
    """Fine high-frequency fibres, optionally with a faint square pattern woven in."""
    rows, cols = _coordinates()
    image = _shade(colour, 1 + pile * (rng.random((TEXTURE_SIZE, TEXTURE_SIZE)) * 2 - 1))
    if pattern_period:
        woven = ((rows // pattern_period) + (cols // pattern_period)) % 2
        image *= (1 - 0.15 * woven)[..., None]
    return image


def terrazzo(rng, base, chip_colours, chip_density=0.08, chip_size=2):
    """A pale binder with coloured stone chips."""
    small = TEXTURE_SIZE // chip_size
    chips = rng.random((small, small)) < chip_density
    kinds = rng.integers(len(chip_colours), size=(small, small))
    chips = np.kron(chips, np.ones((chip_size, chip_size), dtype=bool))
    kinds = np.kron(kinds, np.ones((chip_size, chip_size), dtype=np.int64))
    image = _shade(base, _grain(rng, 0.05))
    image[chips] = np.asarray(chip_colours)[kinds[chips]]
    return image


def acoustic_tiles(rng, colour, period=32, frame=1, pore_density=0.12):
    """Suspended ceiling tiles: a light metal grid around perforated tiles."""
    rows, cols = _coordinates()
    image = _shade(colour, _grain(rng, 0.04))
    image[_speckles(rng, pore_density)] *= 0.8
    grid = (rows % period < frame) | (cols % period < frame)
    image[grid] = np.minimum(colour * 1.15 + 20, 255)
    image[(rows % period == frame) | (cols % period == frame)] *= 0.7  # the shadow beside the grid
    return image


def coffers(rng, colour, period=32, rim=4):
    """Recessed square coffers: a bright rim, a shaded recess."""
    rows, cols = _coordinates()
    local_row, local_col = rows % period, cols % period
    rim_mask = (local_row < rim) | (local_col < rim)
    image = _shade(colour, np.where(rim_mask, 1.0, 0.8) * _grain(rng, 0.03))
    image[(local_row == rim) | (local_col == rim)] = colour * 0.6
    return image


# The families of every surface: (name, maker(rng) -> (64, 64, 3) float).

Maker = Callable[[np.random.Generator], np.ndarray]


def _wall_families() -> tuple[tuple[str, Maker], ...]:
    def brick_wall(rng):
        brick = _random_colour(rng, value=(0.3, 0.8), saturation=(0.1, 0.7))
        mortar = _random_colour(rng, value=(0.35, 0.8), saturation=(0.0, 0.15))
        return bricks(rng, mortar, brick, int(rng.choice((16, 32))), int(rng.choice((8, 16))), rng.uniform(0.05, 0.2))

    def stone(rng):
        stone_colour = _random_colour(rng, value=(0.3, 0.8), saturation=(0.0, 0.35))
        return bricks(rng, stone_colour * 0.5, stone_colour, 32, int(rng.choice((16, 32))), 0.25) * _grain(
            rng, 0.1, cells=16)[..., None]

    return (
        ("brick", brick_wall),
        ("plaster", lambda rng: plaster(rng, _random_colour(rng, value=(0.45, 0.95), saturation=(0.0, 0.5)),
                                        rng.uniform(0.03, 0.1))),
        ("wood panelling", lambda rng: planks(rng, _random_colour(rng, (0.3, 0.75), (0.3, 0.8), (5, 25)),
                                              int(rng.choice((8, 16))), 64, vertical=True)),
        ("concrete", lambda rng: concrete(rng, _random_colour(rng, (0.35, 0.8), (0.0, 0.2)), rng.uniform(0.15, 0.3),
                                          rng.uniform(0.02, 0.06), int(rng.choice((32, 64))))),
        ("stone", stone),
        ("wallpaper", lambda rng: wallpaper(rng, _random_colour(rng, (0.45, 0.95), (0.1, 0.6)),
                                            _random_colour(rng, (0.3, 0.9)), int(rng.choice((16, 32))),
                                            rng.uniform(0.3, 0.7), rng.uniform(0.1, 0.25))),
    )


def _floor_families() -> tuple[tuple[str, Maker], ...]:
    def floor_tiles(rng):
        tile = _random_colour(rng, (0.25, 0.85), (0.0, 0.5))
        return tiles(rng, tile * 0.5, tile, tile * rng.uniform(0.85, 1.0), int(rng.choice((16, 32)))) * _grain(
            rng, 0.05)[..., None]

    def checkered(rng):
        light = _random_colour(rng, (0.6, 0.95), (0.0, 0.3))
        dark = _random_colour(rng, (0.1, 0.45), (0.0, 0.6))
        return checkers(rng, light, dark, int(rng.choice((16, 32, 64))))

    def chips(rng):
        return [_random_colour(rng, (0.2, 0.9), (0.0, 0.7)) for _ in range(3)]

    return (
        ("tiles", floor_tiles),
        ("checkered tiles", checkered),
        ("carpet", lambda rng: carpet(rng, _random_colour(rng, (0.2, 0.7), (0.2, 0.9)), rng.uniform(0.15, 0.35),
                                      int(rng.choice((0, 8, 16))))),
        ("wood planks", lambda rng: planks(rng, _random_colour(rng, (0.25, 0.75), (0.3, 0.85), (5, 25)),
                                           int(rng.choice((8, 16))), int(rng.choice((32, 64))))),
        ("concrete", lambda rng: concrete(rng, _random_colour(rng, (0.25, 0.65), (0.0, 0.2)), rng.uniform(0.15, 0.3),
                                          rng.uniform(0.03, 0.08), TEXTURE_SIZE)),
        ("terrazzo", lambda rng: terrazzo(rng, _random_colour(rng, (0.5, 0.9), (0.0, 0.3)), chips(rng),
                                          rng.uniform(0.05, 0.15), int(rng.choice((1, 2))))),
    )


def _ceiling_families() -> tuple[tuple[str, Maker], ...]:
    return (
        ("acoustic tiles", lambda rng: acoustic_tiles(rng, _random_colour(rng, (0.55, 0.95), (0.0, 0.25)),
                                                      int(rng.choice((16, 32))), 1, rng.uniform(0.05, 0.2))),
        ("plaster", lambda rng: plaster(rng, _random_colour(rng, (0.55, 1.0), (0.0, 0.3)), rng.uniform(0.02, 0.06))),
        ("wood slats", lambda rng: planks(rng, _random_colour(rng, (0.3, 0.8), (0.3, 0.8), (5, 25)),
                                          int(rng.choice((4, 8))), 64, vertical=bool(rng.random() < 0.5))),
        ("concrete", lambda rng: concrete(rng, _random_colour(rng, (0.4, 0.85), (0.0, 0.2)), rng.uniform(0.15, 0.3),
                                          rng.uniform(0.01, 0.04), int(rng.choice((32, 64))))),
        ("coffers", lambda rng: coffers(rng, _random_colour(rng, (0.5, 0.95), (0.0, 0.4)), int(rng.choice((16, 32))),
                                        int(rng.choice((2, 3, 4))))),
    )


def _landmark_families() -> tuple[tuple[str, Maker], ...]:
    def two_colours(rng):
        return _random_colour(rng), _random_colour(rng)

    def with_colours(make):
        return lambda rng: make(rng, *two_colours(rng))

    return (
        ("bricks", with_colours(lambda rng, a, b: bricks(rng, a * 0.4 + 40, b, int(rng.choice((8, 16, 32))),
                                                          int(rng.choice((4, 8, 16)))))),
        ("tiles", with_colours(lambda rng, a, b: tiles(rng, a * 0.3, a, b, int(rng.choice(PERIODS[:3]))))),
        ("stripes", with_colours(lambda rng, a, b: stripes(rng, a, b, int(rng.choice(PERIODS[:3])),
                                                            vertical=bool(rng.random() < 0.5),
                                                            diagonal=bool(rng.random() < 0.3)))),
        ("noise", with_colours(lambda rng, a, b: noise(rng, a, b, int(rng.choice((4, 8, 16)))))),
        ("panels", lambda rng: panels(rng, _random_colour(rng), int(rng.choice((16, 32, 64))))),
        ("glyphs", with_colours(lambda rng, a, b: glyph(rng, a, b, str(rng.choice(list(GLYPHS))),
                                                         thickness=int(rng.integers(3, 7))))),
        ("colours", lambda rng: colours(rng, _random_colour(rng))),
        ("checkers", with_colours(lambda rng, a, b: checkers(rng, a, b, int(rng.choice(PERIODS[:3]))))),
        ("dots", with_colours(lambda rng, a, b: dots(rng, a, b, int(rng.choice(PERIODS[:3])), rng.uniform(0.2, 0.4)))),
        ("waves", with_colours(lambda rng, a, b: waves(rng, a, b, int(rng.choice((16, 32))), rng.uniform(3, 10)))),
    )


SURFACE_FAMILIES = {
    "wall": _wall_families(),
    "floor": _floor_families(),
    "ceiling": _ceiling_families(),
    "landmark": _landmark_families(),
}


def _block_means(image: np.ndarray) -> np.ndarray:
    """(..., 64, 64, 3) -> (..., 8, 8, 3) float means of 8x8 blocks."""
    blocks = TEXTURE_SIZE // BLOCK
    shape = image.shape[:-3] + (blocks, BLOCK, blocks, BLOCK, 3)
    return image.reshape(shape).astype(np.float32).mean(axis=(-4, -2))


def block_differences(images: np.ndarray, candidate: np.ndarray) -> np.ndarray:
    """(N,) mean absolute difference between the candidate's and each image's block means."""
    return np.abs(_block_means(images) - _block_means(candidate)[None]).mean(axis=(1, 2, 3))


def surface_texture_count(surface: str, landmark_textures: int = LANDMARK_TEXTURES) -> int:
    """How many textures of a surface the bank holds."""
    if surface == "landmark":
        return landmark_textures
    return SURFACE_TEXTURES_PER_FAMILY * len(SURFACE_FAMILIES[surface])


@functools.lru_cache(maxsize=4)
def make_texture_bank(seed: int = TEXTURE_SEED, landmark_textures: int = LANDMARK_TEXTURES) -> TextureBank:
    """The seeded bank: each surface's textures in turn, every one distinct from all before it."""
    families_needed = len(SURFACE_FAMILIES["landmark"]) * len(SPLITS)
    if landmark_textures < families_needed or landmark_textures % families_needed:
        raise AnlError(f"landmark textures must be a positive multiple of {families_needed}, got {landmark_textures}")
    rng = np.random.default_rng(seed)
    total = sum(surface_texture_count(surface, landmark_textures) for surface in SURFACES)
    images = np.empty((total, TEXTURE_SIZE, TEXTURE_SIZE, 3), dtype=np.uint8)
    block_means = np.empty((total, TEXTURE_SIZE // BLOCK, TEXTURE_SIZE // BLOCK, 3), dtype=np.float32)
    surfaces, splits, families = [], [], []
    for surface_index, surface in enumerate(SURFACES):
        surface_families = SURFACE_FAMILIES[surface]
        for number in range(surface_texture_count(surface, landmark_textures)):
            family_name, make = surface_families[number % len(surface_families)]
            index = len(families)
            for _ in range(MAX_DRAWS_PER_TEXTURE):
                candidate = np.clip(make(rng), 0, 255).round().astype(np.uint8)
                candidate_means = _block_means(candidate)
                differences = np.abs(block_means[:index] - candidate_means[None]).mean(axis=(1, 2, 3))
                if index == 0 or differences.min() >= MIN_BLOCK_DIFFERENCE:
                    break
            else:
                raise RuntimeError(f"{surface} texture {number}: no distinct texture in {MAX_DRAWS_PER_TEXTURE} draws")
            images[index], block_means[index] = candidate, candidate_means
            surfaces.append(surface_index)
            # The family's textures alternate between the splits.
            splits.append((number // len(surface_families)) % len(SPLITS))
            families.append(f"{surface}/{family_name}")
    return TextureBank(
        images=images,
        surfaces=np.array(surfaces, dtype=np.int64),
        splits=np.array(splits, dtype=np.int64),
        families=tuple(families),
    )
