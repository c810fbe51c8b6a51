"""The project's on-disk cache: one root for every stored computation (the economy tables of
:mod:`otd_gym.control.economy`, the dp solutions of ``baselines.dp``), and an atomic npz write."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np


def cache_root() -> Path:
    """``$OTD_GYM_CACHE`` when the variable is set, else ``~/.cache/otd_gym``."""
    root = os.environ.get("OTD_GYM_CACHE")
    return Path(root) if root else Path.home() / ".cache" / "otd_gym"


def save_npz_atomic(path: Path, **arrays: np.ndarray) -> None:
    """Write ``arrays`` to ``path`` through a temporary file beside it and a rename, so a
    concurrent reader sees the old file or the new one, never half of one. Raises OSError
    where the folder cannot be written."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.stem, suffix=".npz", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez(f, **arrays)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


__all__ = ["cache_root", "save_npz_atomic"]
