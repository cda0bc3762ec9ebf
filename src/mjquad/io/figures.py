"""PNG figures of runs (matplotlib, an optional dependency: ``pip install "mjquad[figures]"``)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from mjquad.io.result import Result


class MissingDependencyError(RuntimeError):
    """An optional dependency that the requested output needs is not installed."""


def _pyplot():
    try:
        import matplotlib
    except ImportError:
        raise MissingDependencyError(
            'figures need matplotlib: pip install "mjquad[figures]"') from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def step_responses(results: Sequence[Result], path: str | Path, *, drone: int = 0) -> Path:
    """Altitude responses and rotor speeds of several runs side by side, one column per run.

    Args:
        results: Runs to compare (e.g. the same scenario with two controllers).
        path: PNG file to write.
        drone: Which drone to plot.
    """
    plt = _pyplot()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(2, len(results), figsize=(5.5 * len(results), 6.5), sharex=True,
                             squeeze=False)
    for col, r in enumerate(results):
        tr = r.trajectory
        t = tr.t_s
        alt = r.metrics["drones"][drone]["altitude"]
        ax = axes[0, col]
        ax.plot(t, tr.p_ref_W[:, drone, 2], "k--", lw=1, label="reference")
        ax.plot(t, tr.p_W[:, drone, 2], lw=1.8, label="z")
        ax.set_title(f"{r.scenario}: {r.controller}")
        ax.set_ylabel("altitude z [m]")

        def fmt(v, unit):
            return "n/a" if v is None else f"{v:.2f}{unit}"

        ax.text(0.98, 0.05, f"rise {fmt(alt['rise_time_s'], ' s')}\n"
                f"overshoot {fmt(alt['overshoot_pct'], ' %')}\n"
                f"settling {fmt(alt['settling_time_s'], ' s')}",
                transform=ax.transAxes, ha="right", va="bottom", fontsize=9,
                bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "0.8"})
        ax.legend(loc="upper right", fontsize=8)
        ax.grid(alpha=0.3)
        ax = axes[1, col]
        for k in range(4):
            ax.plot(t, tr.rotor_speed_rpm[:, drone, k], lw=1.2, label=f"rotor {k + 1}")
        ax.plot(t, tr.rotor_cmd_rpm[:, drone, 0], "k:", lw=0.8, label="command, rotor 1")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("rotor speed [RPM]")
        ax.legend(loc="upper right", fontsize=8)
        ax.grid(alpha=0.3)
    lo = min(np.nanmin(r.trajectory.p_W[:, drone, 2]) for r in results)
    hi = max(np.nanmax(r.trajectory.p_W[:, drone, 2]) for r in results)
    for ax in axes[0]:
        ax.set_ylim(min(lo, 0.0) - 0.2, hi * 1.1 + 0.2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
