"""The package version (one place; read by the run files' metadata)."""

__version__ = "0.1.0"
