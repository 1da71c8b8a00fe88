"""Figures in the paper's style (matplotlib, Agg backend, PNG files written atomically)."""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from toolbox.analysis.modal import ModeTable  # noqa: E402
from toolbox.analysis.participation import GeneratorSelection  # noqa: E402
from toolbox.atomic import atomic_path  # noqa: E402

__all__ = ["GEN10_COLOUR", "GEN_COLOUR", "plot_mode_shape", "save_figure"]

#: Colour of generator 10 (the equivalent of the rest of the US/Canada grid) in every figure.
GEN10_COLOUR = "tab:red"
#: Colour of the other generators.
GEN_COLOUR = "tab:blue"


def save_figure(fig: Figure, path: str | os.PathLike[str], *, dpi: int = 150) -> Path:
    """Save ``fig`` as PNG at ``path`` atomically (temp file + rename) and close it."""
    target = Path(path)
    try:
        with atomic_path(target, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=dpi, bbox_inches="tight")
    finally:
        plt.close(fig)
    return target


def plot_mode_shape(table: ModeTable, selection: GeneratorSelection) -> Figure:
    """The paper's Fig. 2: speed mode shape (compass) and participation bars of a mode.

    Parameters
    ----------
    table : ModeTable
        Mode table holding the mode.
    selection : GeneratorSelection
        The ranking of the machines in that mode (its ``mode_index`` picks the row).

    Returns
    -------
    matplotlib.figure.Figure
    """
    row = table.frame.loc[table.frame["mode"] == selection.mode_index].iloc[0]
    machines = table.machines
    mag = np.array([row[f"shape_mag_g{k}"] for k in machines])
    ang = np.deg2rad([row[f"shape_deg_g{k}"] for k in machines])
    colours = [GEN10_COLOUR if k == 10 else GEN_COLOUR for k in machines]
    fig = plt.figure(figsize=(10, 4.2))
    ax0 = fig.add_subplot(1, 2, 1, projection="polar")
    for k, m, a, c in zip(machines, mag, ang, colours, strict=True):
        ax0.annotate(
            "", xy=(a, m), xytext=(0, 0), arrowprops={"arrowstyle": "->", "color": c, "lw": 1.5}
        )
        ax0.text(a, m * 1.08, f"G{k}", color=c, ha="center", va="center", fontsize=8)
    ax0.set_ylim(0, 1.15)
    ax0.set_title(
        f"Speed mode shape, {selection.freq_hz:.3f} Hz, $\\zeta$ = {selection.zeta:.4f}",
        fontsize=10,
    )
    ax1 = fig.add_subplot(1, 2, 2)
    x = np.arange(len(machines))
    bars = ax1.bar(x, selection.participation, color=colours)
    for i, k in enumerate(machines):
        if k in selection.selected:
            bars[i].set_edgecolor("black")
            bars[i].set_linewidth(2.0)
        if k in selection.paper_set:
            ax1.text(i, selection.participation[i] + 0.02, "paper", ha="center", fontsize=7)
    ax1.set_xticks(x, [f"G{k}" for k in machines])
    ax1.set_xlabel("generator")
    ax1.set_ylabel("participation factor (largest = 1)")
    ax1.set_ylim(0, 1.15)
    ax1.set_title(f"selected (bold): {', '.join(f'G{k}' for k in selection.selected)}", fontsize=10)
    fig.tight_layout()
    return fig
