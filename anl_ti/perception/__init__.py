"""Perceptual models: an observation -> a likelihood over every state, behind `anl_ti.pipeline.Perception`."""
