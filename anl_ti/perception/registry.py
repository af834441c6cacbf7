"""Perceptual models by name: `build_perception(name, **options)`."""
from anl_ti.errors import AnlError
from anl_ti.perception.base import Perception
from anl_ti.perception.hog import HogPerception
from anl_ti.perception.learned import LearnedPerception
from anl_ti.perception.render import ContrastRenderPerception, RenderPerception
from anl_ti.perception.scan import ScanPerception

PERCEPTIONS = {"scan": ScanPerception, "learned": LearnedPerception, "hog": HogPerception, "render": RenderPerception,
               "render-lcn": ContrastRenderPerception}  # the names of anl_ti/conventions.py PERCEPTIONS


def build_perception(name: str, **options) -> Perception:
    """`scan` (model=DepthScanCNN, sharpness, std_floor), `learned` (model=PerceptionCNN or None for a fresh one), `hog` (sharpness=k), `render` and `render-lcn`
    (sharpness=k)."""
    if name not in PERCEPTIONS:
        raise AnlError(f"unknown perception '{name}' (choose from {', '.join(PERCEPTIONS)})")
    try:
        return PERCEPTIONS[name](**options)
    except TypeError as exc:
        raise AnlError(f"perception '{name}': {exc}") from None
