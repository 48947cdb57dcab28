"""Stub of the Rust extension `applenbv._core` (hand-written; checked by mypy.stubtest)."""

__all__ = [
    "NbvError",
    "__version__",
]

__version__: str

class NbvError(ValueError):
    """Raised for invalid arguments, exceeded limits and malformed files; a ValueError."""
