"""3D worlds: the grid drawn from a maze design, the texture bank, landmarks and lights, the fixed test worlds."""
