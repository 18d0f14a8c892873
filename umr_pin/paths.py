"""Where umr-pin keeps its own caches (never inside site-packages, never in ../shared)."""

from __future__ import annotations

import os
from pathlib import Path


def cache_dir() -> Path:
    """Root of umr-pin's caches: ``$UMR_PIN_CACHE``, else ``$XDG_CACHE_HOME/umr-pin``, else ``~/.cache/umr-pin``."""
    env = os.environ.get("UMR_PIN_CACHE")
    if env:
        root = Path(env)
    else:
        xdg = os.environ.get("XDG_CACHE_HOME")
        root = (Path(xdg) if xdg else Path.home() / ".cache") / "umr-pin"
    root.mkdir(parents=True, exist_ok=True)
    return root


def repo_root() -> Path:
    """The folder that holds ``robots/`` (the source checkout, or the installed package's parent)."""
    return Path(__file__).resolve().parent.parent
