"""The learning-curve figure of one run: ``DIR/learning_curves.png``.

Left: the training episodes' return against the step count at their end
(``episodes.csv``); right: the periodic deterministic evaluation against OTD
(``evaluations.csv``), as the ratio to OTD's figure. Both files hold one run: rows past a
resumed checkpoint are dropped on resume (:func:`agents.training.callbacks.truncate_rows`).
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import numpy as np


def _rows(path: Path) -> list[dict[str, str]]:
    if not path.is_file():
        return []
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def plot_curves(out: Path, baselines: dict[str, dict[str, Any]], keys: tuple[str, ...] = ("energy_kJ",
                                                                                          "yaw_rate_rmse")) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    eps = _rows(out / "episodes.csv")
    if eps:
        steps = np.array([float(r["timesteps"]) for r in eps])
        ret = np.array([float(r["return"]) for r in eps])
        k = max(1, len(ret) // 50)
        axes[0].plot(steps[k - 1:], np.convolve(ret, np.ones(k) / k, mode="valid"))
    axes[0].set(xlabel="env steps", ylabel="episode return", title="training return")
    ev = _rows(out / "evaluations.csv")
    if ev:
        t = [float(r["timesteps"]) for r in ev]
        for key in keys:
            ref = float(baselines["otd"][key])
            if ref > 0:
                axes[1].plot(t, np.array([float(r[key]) for r in ev]) / ref, marker="o", label=f"{key} / OTD")
        axes[1].axhline(1.0, color="k", lw=0.8)
        if axes[1].get_legend_handles_labels()[0]:
            axes[1].legend()
    axes[1].set(xlabel="env steps", ylabel="ratio to OTD", title="deterministic evaluation")
    fig.tight_layout()
    path = out / "learning_curves.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
