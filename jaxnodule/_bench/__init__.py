"""The plain NumPy/SciPy reference implementation of the model, shipped for ``jaxnodule bench``."""
