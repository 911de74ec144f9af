"""The comparison's figures: the largest slot error over time, per mission, condition and controller."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from swarmctl.study.compare.flights import CONDITIONS, FlightMetrics

__all__ = ["plot_comparison"]


def plot_comparison(results: Sequence[FlightMetrics], out: Path | str) -> list[Path]:
    """Per mission, the largest true slot error over time, one panel per condition, one line per controller."""
    from matplotlib.figure import Figure

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    colors = {"adrc": "tab:red", "p": "tab:blue", "pid": "tab:green"}
    written = []
    for mission in dict.fromkeys(r.mission for r in results):
        rows = [r for r in results if r.mission == mission]
        conditions = list(dict.fromkeys(r.condition for r in rows))
        fig = Figure(figsize=(10.0, 2.3 * len(conditions) + 0.6), layout="constrained")
        axes = fig.subplots(len(conditions), 1, sharex=True, squeeze=False)[:, 0]
        for ax, condition in zip(axes, conditions):
            for r in (r for r in rows if r.condition == condition):
                ax.plot(
                    r.series_t,
                    np.maximum(r.series_error, 1e-3),
                    lw=1.2,
                    color=colors.get(r.controller),
                    label=r.controller,
                )
            ax.set_ylabel("max slot\nerror (m)")
            ax.set_title(CONDITIONS[condition].description, fontsize=9)
            ax.set_yscale("log")
            ax.set_ylim(1e-3, None)
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=8, loc="upper right")
        axes[-1].set_xlabel("time (s)")
        fig.suptitle(
            f"{mission}: largest slot error with ADRC, P and PID (true positions, until the landing)"
        )
        for fmt in ("png", "svg"):
            path = out / f"compare-{mission}.{fmt}"
            fig.savefig(path, format=fmt)
            written.append(path)
    return written
