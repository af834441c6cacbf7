"""anl-ti: Active Neural Localization with a Taichi simulator and PyTorch models."""
