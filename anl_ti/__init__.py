"""anl-ti: Active Neural Localization with a Taichi simulator and PyTorch models."""
import os

# Taichi prints a banner on import; results go to stdout, so keep it quiet.
os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "False")
