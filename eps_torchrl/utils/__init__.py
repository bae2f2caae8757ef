"""Small helpers shared across the package."""

from eps_torchrl.utils.atomic import atomic_write

__all__ = ["atomic_write"]
