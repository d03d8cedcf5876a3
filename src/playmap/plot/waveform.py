"""Bridge-force and stick/slip traces of one run, from plain arrays."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from playmap.plot import style


def plot_waveform(
    bridge_force_n: np.ndarray,
    sample_rate_hz: float,
    *,
    stuck: np.ndarray | None = None,
    t0_s: float = 0.0,
    window_s: tuple[float, float] | None = None,
    title: str = "",
    out: str | Path | None = None,
) -> Any:
    """Bridge force (N) against time (ms), with the stick/slip state underneath if given.

    Parameters
    ----------
    bridge_force_n
        Bridge force samples, N.
    sample_rate_hz
        Sampling rate, Hz.
    stuck
        Optional bool array (same length): True while the string sticks to the bow.
    t0_s
        Time of the first sample, s.
    window_s
        ``(start, stop)`` in seconds to show only part of the run.
    title
        Figure title.
    out
        Where to save the figure (format from the suffix); not saved when None.

    Returns
    -------
    matplotlib.figure.Figure
        The figure (Agg canvas).
    """
    from playmap.plot import check_format, save_figure

    force = np.asarray(bridge_force_n, dtype=np.float64)
    t_ms = (t0_s + np.arange(force.size) / sample_rate_hz) * 1e3
    sel = np.ones(force.size, dtype=bool)
    if window_s is not None:
        sel = (t_ms >= window_s[0] * 1e3) & (t_ms <= window_s[1] * 1e3)
    fig = style.new_figure(1, width_in=7.0, height_in=4.0 if stuck is not None else 3.0)
    if stuck is not None:
        ax_f, ax_s = fig.subplots(2, 1, sharex=True, height_ratios=[3, 1])
    else:
        ax_f, ax_s = fig.subplots(1, 1), None
    ax_f.plot(t_ms[sel], force[sel], color=style.REGIME_COLORS["double_slip"], lw=0.8)
    ax_f.set_ylabel("bridge force (N)")
    ax_f.grid(True, lw=0.3, color="0.85")
    if ax_s is not None and stuck is not None:
        s = np.asarray(stuck, dtype=np.float64)
        ax_s.fill_between(
            t_ms[sel], s[sel], step="post", color=style.REGIME_COLORS["helmholtz"], lw=0
        )
        ax_s.set_yticks([0, 1], ["slip", "stick"])
        ax_s.set_ylim(-0.1, 1.1)
        ax_s.set_xlabel("time (ms)")
    else:
        ax_f.set_xlabel("time (ms)")
    if title:
        fig.suptitle(title, fontsize=10)
    if out is not None:
        path = check_format(out)
        path.parent.mkdir(parents=True, exist_ok=True)
        save_figure(fig, path, dpi=150)
    return fig
