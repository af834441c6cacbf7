"""Perceptual models: a first-person frame -> a likelihood (B, 4, H, W) over every state (Perception interface)."""
