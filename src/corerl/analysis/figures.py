"""Writing the analyses' matplotlib figures: one size and one place for it."""

from __future__ import annotations

from pathlib import Path

DPI = 110
"""Resolution of every PNG corerl writes."""


def save_figure(fig, path: Path | str) -> Path:
    """Write ``fig`` to ``path`` as a PNG (its folder created), close it, and return the path."""
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path
