"""The refilter report: recorded vs refiltered command per joint."""
from __future__ import annotations

import os

from .common import BagError, error_line
from .refilter import RefilterResult

def plot_report(res: RefilterResult, path: str | os.PathLike, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(res.joint_names)
    fig, axes = plt.subplots(n, 2, figsize=(12, 1.7 * n + 1), sharex=True, squeeze=False)
    d = res.refiltered - res.recorded
    for j, name in enumerate(res.joint_names):
        ax = axes[j][0]
        ax.plot(res.times, res.recorded[:, j], label="recorded", lw=1.6)
        ax.plot(res.times, res.refiltered[:, j], "--", label="refiltered", lw=1.0)
        ax.set_ylabel(f"{name}\n[rad/s]", fontsize=8)
        ax.grid(alpha=0.3)
        ax2 = axes[j][1]
        ax2.plot(res.times, d[:, j], color="C3", lw=1.0)
        ax2.axhline(res.tolerance, color="k", lw=0.5, ls=":")
        ax2.axhline(-res.tolerance, color="k", lw=0.5, ls=":")
        ax2.set_ylabel("refiltered −\nrecorded", fontsize=8)
        ax2.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8, loc="upper right")
    axes[0][0].set_title("filtered command per joint")
    axes[0][1].set_title(f"difference (dotted: ±tolerance {res.tolerance:g} rad/s)")
    for ax in axes[-1]:
        ax.set_xlabel("time since the first message [s]")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=90)
    except OSError as exc:
        raise BagError(f"{path}: cannot write the report: {exc.strerror or error_line(exc)}") from None
    finally:
        plt.close(fig)
