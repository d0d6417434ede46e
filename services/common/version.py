"""This release's version, from the installed package's metadata (pyproject.toml's)."""

from __future__ import annotations

from importlib import metadata


def package_version() -> str:
    """``stereonav``'s version; ``0+unknown`` when run from a checkout never installed."""
    try:
        return metadata.version("stereonav")
    except metadata.PackageNotFoundError:
        return "0+unknown"
