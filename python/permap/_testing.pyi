"""Type stubs of permap._testing (hooks for permap's own tests)."""

def panic() -> None:
    """Panics inside the guard of every call: raises permap.InternalError."""
