"""--out DIR: summary.md and, where matplotlib is installed, the plots (file writing only)."""

from __future__ import annotations

import json
import os

import numpy as np

__all__ = ["write_out"]


def write_out(directory: str, ident, text: str) -> list[str]:
    """Write summary.md (the text report and the JSON) and the PNG plots; the files written."""
    written = []
    summary = os.path.join(directory, "summary.md")
    with open(summary, "w") as f:
        f.write("# arc-identify\n\n```\n" + text + "\n```\n\n## Result\n\n```json\n"
                + json.dumps(ident.result, indent=1, default=str) + "\n```\n")
    written.append(summary)
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return written                     # plots need matplotlib (the report extra)
    for fit, name, unit in ((ident.rates, "angular_acceleration_heldout.png", "per unit command"),
                            (ident.inertia_fit, "inertia_heldout.png", "per N m (the torque of the motor outputs)")):
        if fit is not None:
            written.append(_heldout_plot(plt, fit, os.path.join(directory, name), unit))
    hover = ident.hover
    if hover is not None:
        fig, ax = plt.subplots(figsize=(9, 3))
        ax.plot(hover.series_t, hover.series_value, lw=0.8, label="hover thrust (RLS, running)")
        ax.axhline(hover.value, color="k", lw=0.6, ls="--", label=f"final {hover.value:.4g}")
        est = ident.result.get("autopilot_estimate")
        if est:
            ax.axhline(est["hover_thrust"], color="r", lw=0.6, ls=":", label=f"autopilot {est['hover_thrust']:.4g}")
        ax.set_xlabel("time, s")
        ax.legend(fontsize=7)
        path = os.path.join(directory, "hover_thrust.png")
        fig.tight_layout()
        fig.savefig(path, dpi=90)
        plt.close(fig)
        written.append(path)
    return written


def _heldout_plot(plt, fit, path: str, unit: str) -> str:
    """Per axis the measured s F w and the other half's prediction, R^2 (where the axis moves, and
    over every airborne sample) and the fit's effectiveness and lag in the title."""
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    t = fit.series["t"]
    held = fit.series["mask_first"] | fit.series["mask_second"]
    for a, ax in enumerate(axes):
        meas = np.where(held, fit.series["measured"][a], np.nan)
        pred = np.where(held, fit.series["predicted"][a], np.nan)
        ax.plot(t, meas, lw=0.7, label="measured s F w")
        ax.plot(t, pred, lw=0.7, label="predicted from the other half")
        r2 = fit.r2_heldout[a]
        r2_all = fit.r2_heldout_all[a] if fit.r2_heldout_all else (float("nan"),) * 2
        f = fit.full[a]
        eff = 1.0 / f.inertia if f.inertia else float("nan")
        ax.set_ylabel(f"{('roll', 'pitch', 'yaw')[a]} rad/s^2")
        ax.set_title(f"held-out R2 {r2[0]:.2f} / {r2[1]:.2f} where it moves, {r2_all[0]:.2f} / {r2_all[1]:.2f} "
                     f"overall; {eff:.4g} rad/s^2 {unit}, lag {1000 * f.time_constant_s:.1f} ms", fontsize=8)
    axes[0].legend(fontsize=7)
    axes[-1].set_xlabel("time, s")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
