"""Neural models (policies, the perceptual model) and the checkpoint format."""
