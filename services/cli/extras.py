"""Optional parts of the CLI and the extra that installs each (pyproject's optional
dependencies): a command that needs one says so and exits, instead of a bare ImportError."""

from __future__ import annotations

#: the modules of each extra that a command imports when it runs
EXTRAS: dict[str, tuple[str, ...]] = {"tune": ("optuna", "ray")}


def require(extra: str, what: str) -> None:
    """Exit with a clear message when `extra`'s modules are not installed (`what` names the
    command that needs them). `make setup` installs every extra; `pip install stereonav`
    only the core."""
    import importlib.util

    missing = [m for m in EXTRAS[extra] if importlib.util.find_spec(m) is None]
    if missing:
        raise SystemExit(f"stereonav: {what} needs the '{extra}' extra ({', '.join(missing)} "
                         f"not installed): pip install 'stereonav[{extra}]'")
