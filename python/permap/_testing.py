"""Hooks for permap's own tests (a private module: ``permap`` does not export it)."""

from . import _permap

panic = _permap._testing.panic
