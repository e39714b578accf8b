"""PNG plots of a run directory: z, s, g and the outputs over time (matplotlib, Agg backend)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .runtime.results import read_results

__all__ = ["PLOT_FILES", "plot_run"]

#: the files :func:`plot_run` writes into a run directory
PLOT_FILES = ("z.png", "s.png", "g.png", "outputs.png")


def plot_run(run_dir: Path) -> list[Path]:
    """Draw ``z.png``, ``s.png``, ``g.png`` and ``outputs.png`` from ``run_dir/results.csv``.

    s and g get a second panel with log10 |value|, where convergence to round-off is visible.
    Returns the files written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    header, rows = read_results(run_dir / "results.csv")
    data = np.array(rows, dtype=float).reshape(-1, len(header))
    t = data[:, 0]
    groups = {
        "z": ("boundary variables z", [i for i, h in enumerate(header) if h.startswith("z.")], False),
        "s": ("sliding variables s", [i for i, h in enumerate(header) if h.startswith("s.")], True),
        "g": ("constraints g", [i for i, h in enumerate(header) if h.startswith("g.")], True),
        "outputs": ("subsystem outputs y",
                    [i for i, h in enumerate(header)
                     if "." in h and not h.startswith(("z.", "s.", "g."))], False),
    }
    written = []
    for name, (title, cols, log) in groups.items():
        fig, axes = plt.subplots(2 if log else 1, 1, figsize=(7, 5.5 if log else 3.8), sharex=True,
                                 squeeze=False)
        ax = axes[0, 0]
        for c in cols:
            ax.plot(t, data[:, c], label=header[c], lw=1.2)
        ax.set_title(f"{title} — {run_dir.name}")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
        if log:
            ax2 = axes[1, 0]
            for c in cols:
                with np.errstate(divide="ignore"):
                    ax2.plot(t, np.log10(np.maximum(np.abs(data[:, c]), 1e-17)), label=header[c], lw=1.0)
            ax2.set_ylabel("log10 |value|")
            ax2.grid(True, alpha=0.3)
        axes[-1, 0].set_xlabel("t [s]")
        fig.tight_layout()
        path = run_dir / f"{name}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written
