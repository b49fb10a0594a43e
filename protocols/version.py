"""The installed springlike's version, for `springlike --version` and every fit's provenance."""

from __future__ import annotations

from importlib import metadata

__all__ = ["SPRINGLIKE_VERSION"]

try:
    SPRINGLIKE_VERSION = metadata.version("springlike")
except metadata.PackageNotFoundError:  # run from a source tree that was never installed
    SPRINGLIKE_VERSION = "0+unknown"
