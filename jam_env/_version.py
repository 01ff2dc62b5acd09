"""The package version (read by ``pyproject.toml`` and keyed into the kernel cache)."""

__version__ = "0.3.0"
