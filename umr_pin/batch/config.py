"""Solver settings of a batch from ``--config FILE.toml`` (the same file ``umr-pin retarget`` takes).

The file is read with :mod:`tomllib` into a plain dict that travels with every clip and enters the
settings hash (so editing any value re-runs the clips).  Checking the keys against the solver's
documented settings is the solver configuration's job; this module only checks that the file exists
and is valid TOML.
"""

from __future__ import annotations

import os
import tomllib
from pathlib import Path
from typing import Any

from umr_pin.errors import ConfigError


def load_settings(path: str | os.PathLike | None) -> dict[str, Any]:
    """The TOML tables of ``path`` as a dict (``{}`` for ``None``); ConfigError when missing or malformed."""
    if path is None:
        return {}
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"--config {path} does not exist; expected a TOML file of solver settings")
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"--config {path} is not valid TOML ({exc})") from None
