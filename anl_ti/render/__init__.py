"""Pictures: the NumPy reference renderer and the render sheet."""
