"""Thesis-style figures (matplotlib, Agg): each is a function of one or two telemetry records.

Layouts follow the thesis: stacked panels sharing the time axis, one titled panel per signal,
x/y/z in blue/green/red as the thesis's, the truth dashed in black.  Every function returns a
``matplotlib.figure.Figure``; ``save`` writes it as a small PNG (100 dpi).
"""

from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.ticker import ScalarFormatter  # noqa: E402

AXIS_COLORS = ("tab:blue", "tab:green", "tab:red")
PRODUCT_COLORS = ("tab:purple", "tab:orange", "tab:brown")
TRUTH = dict(color="black", linestyle="--", linewidth=0.9)
DPI = 100
WIDTH = 7.5  # inches


MAX_POINTS = 4000  # per line; longer series are drawn as their min/max envelope (peaks kept, PNG small)


def thin(t, y, max_points: int = MAX_POINTS):
    """At most ``max_points`` points: per bucket, its minimum and maximum in time order."""
    n = len(t)
    if n <= max_points:
        return list(t), list(y)
    buckets = max_points // 2
    out_t, out_y = [], []
    for b in range(buckets):
        lo, hi = b * n // buckets, (b + 1) * n // buckets
        if hi <= lo:
            continue
        seg = range(lo, hi)
        i_min = min(seg, key=lambda i: y[i])
        i_max = max(seg, key=lambda i: y[i])
        for i in sorted({i_min, i_max}):
            out_t.append(t[i])
            out_y.append(y[i])
    return out_t, out_y


def plot(ax, t, y, **style):
    return ax.plot(*thin(t, y), **style)


def save(fig, path) -> None:
    """A PNG at 100 dpi, quantised to a 256-colour palette (Pillow comes with matplotlib): about a
    third of the size of the RGBA file, indistinguishable for line plots."""
    import io

    from PIL import Image

    buffer = io.BytesIO()
    fig.savefig(buffer, dpi=DPI, format="png")
    plt.close(fig)
    buffer.seek(0)
    with Image.open(buffer) as image:
        image.convert("RGB").quantize(colors=256, method=Image.Quantize.MEDIANCUT).save(path, optimize=True)


def stacked(n: int, suptitle: str, sharex: bool = True, height: float | None = None):
    fig, axes = plt.subplots(n, 1, figsize=(WIDTH, height or 1.0 + 1.9 * n), sharex=sharex, squeeze=False)
    axes = list(axes[:, 0])
    fig.suptitle(suptitle, fontsize=10)
    return fig, axes


def finish(fig, axes, xlabel="Time t [s]", note: str | None = None):
    for ax in axes:
        ax.grid(True, linewidth=0.3, alpha=0.6)
        ax.tick_params(labelsize=8)
        ax.tick_params(labelbottom=True)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5), frameon=False,
                      handlelength=1.5)
        if not ax.get_xlabel():
            ax.set_xlabel(xlabel, fontsize=8)
    if note:
        fig.text(0.01, 0.005, note, fontsize=7, color="dimgray", ha="left", va="bottom")
    fig.tight_layout(rect=(0, 0.02 if note else 0, 1, 0.97))
    return fig


def _sci(ax):
    fmt = ScalarFormatter(useMathText=True)
    fmt.set_powerlimits((-2, 2))
    ax.yaxis.set_major_formatter(fmt)


def _title(ax, text, ylabel):
    ax.set_title(text, fontsize=9)
    ax.set_ylabel(ylabel, fontsize=8)


# ---- panels ------------------------------------------------------------------------------------

def panel_desired_rate(ax, tel, xlim=None):
    t = tel.rate_t
    for i, name in enumerate(("p", "q", "r")):
        plot(ax, t, [row[0][i] for row in tel.rate_rows], color=AXIS_COLORS[i], linewidth=0.9,
                label=f"${name}_{{des}}$")
    _title(ax, r"Desired angular velocity $\omega_{des}$", r"$\omega_{des}$ [rad/s]")
    if xlim:
        ax.set_xlim(*xlim)


def panel_tracking_error(ax, tel, title=r"Tracking error $\tilde\omega = \omega - \omega_{ref}$", dead_zone=None):
    t = tel.rate_t
    for i, name in enumerate(("p", "q", "r")):
        plot(ax, t, [e[i] for e in tel.rate_errors], color=AXIS_COLORS[i], linewidth=0.7,
                label=rf"$\tilde {name}$")
    if dead_zone:
        ax.axhline(dead_zone, color="gray", linestyle=":", linewidth=1.0, label=r"$\pm\Delta_{DZ}$")
        ax.axhline(-dead_zone, color="gray", linestyle=":", linewidth=1.0)
    _title(ax, title, r"$\tilde\omega$ [rad/s]")


def panel_inertia(ax, tel, truth=None, truth_rows=None, n: int = 3, title=r"Inertia estimate $\hat J$"):
    t = tel.inertia_t
    names = ("xx", "yy", "zz", "yz", "xz", "xy")
    colors = AXIS_COLORS + PRODUCT_COLORS
    for i in range(n):
        plot(ax, t, [h[i] for h in tel.inertia], color=colors[i], linewidth=1.0, label=rf"$\hat J_{{{names[i]}}}$")
    if truth_rows and any(row["inertia"][:n] != truth_rows[0]["inertia"][:n] for row in truth_rows):
        # time-varying truth (payload events): draw it as recorded by the simulator
        tt = [row["t"] for row in truth_rows]
        for i in range(n):
            plot(ax, tt, [row["inertia"][i] for row in truth_rows], label="$J$" if i == 0 else None, **TRUTH)
    elif truth:
        for i, value in enumerate(truth[:n]):
            ax.axhline(value, label="$J$" if i == 0 else None, **TRUTH)
    _title(ax, title, r"$\hat J,\ J$ [kg m$^2$]" if (truth or truth_rows) else r"$\hat J$ [kg m$^2$]")
    _sci(ax)


def panel_roll_window(ax, tel, window):
    t0, t1 = window
    idx = [k for k, t in enumerate(tel.rate_t) if t0 <= t <= t1]
    t = [tel.rate_t[k] for k in idx]
    for j, (label, style) in enumerate(((r"$p_{des}$", dict(color="tab:blue", linewidth=1.0)),
                                        (r"$p_{ref}$", dict(color="tab:green", linewidth=2.4, alpha=0.55)),
                                        (r"$p$", dict(color="tab:red", linewidth=0.8)))):
        plot(ax, t, [tel.rate_rows[k][j][0] for k in idx], label=label, **style)
    _title(ax, r"Angular velocity: desired $p_{des}$, reference model $p_{ref}$, measured $p$",
           r"$p_{des}, p_{ref}, p$ [rad/s]")
    if t:
        ax.set_xlim(t0, t1)


def panel_mass(ax, tel, label=r"$\hat m$", color="tab:blue", truth=None, truth_rows=None, decorate=True):
    plot(ax, tel.mass_t, [row[0] for row in tel.mass], color=color, linewidth=1.0, label=label)
    if truth_rows:
        plot(ax, [row["t"] for row in truth_rows], [row["mass"] for row in truth_rows], label="$m$", **TRUTH)
    elif truth is not None:
        ax.axhline(truth, label="$m$", **TRUTH)
    if decorate:
        _title(ax, r"Mass estimate $\hat m$",
               r"$\hat m,\ m$ [kg]" if (truth or truth_rows) else r"$\hat m$ [kg]")


def panel_mass_variance(ax, tel, label="P", color="tab:blue"):
    values = [row[1] for row in tel.mass]
    t = [tt for tt, v in zip(tel.mass_t, values) if math.isfinite(v) and v > 0]
    v = [v for v in values if math.isfinite(v) and v > 0]
    if v:
        ax.semilogy(*thin(t, v), color=color, linewidth=1.0, label=label)
    else:
        ax.text(0.5, 0.5, "no variance in the log", transform=ax.transAxes, ha="center", color="dimgray")
    _title(ax, "Variance P of the mass estimate (log scale)", r"P [kg$^2$]")


def panel_thrust(ax, tel):
    if tel.mass_thrust:
        plot(ax, tel.mass_t, tel.mass_thrust, color="tab:blue", linewidth=0.9, label="T")
    elif tel.rate_thrust:
        plot(ax, tel.rate_t, tel.rate_thrust, color="tab:blue", linewidth=0.9, label="T")
    _title(ax, "Thrust T (total, used by the mass estimator)", "T [N]")


def panel_attitude(ax, tel):
    for i, name in enumerate((r"$\phi$", r"$\theta$", r"$\psi$")):
        plot(ax, tel.attitude_t, [a[i] for a in tel.attitude], color=AXIS_COLORS[i], linewidth=0.9, label=name)
    _title(ax, r"Attitude $\phi, \theta, \psi$", r"$\phi, \theta, \psi$ [rad]")


def panel_altitude(ax, truth_rows):
    plot(ax, [row["t"] for row in truth_rows], [-row["pos"][2] for row in truth_rows], color="tab:blue",
            linewidth=1.0, label="h (truth)")
    _title(ax, "Altitude h = -z (simulator truth)", "h [m]")


# ---- whole figures -------------------------------------------------------------------------------

def fig_rates_estimate(tel, title, truth=None, truth_rows=None, n=3, dead_zone=None, des_window=None, note=None):
    """Thesis figs. 5.3/5.4/5.6/5.8/5.9/5.10: desired rate, tracking error, inertia estimate."""
    fig, axes = stacked(3, title, sharex=des_window is None)
    panel_desired_rate(axes[0], tel, xlim=des_window)
    panel_tracking_error(axes[1], tel, dead_zone=dead_zone)
    panel_inertia(axes[2], tel, truth=truth, truth_rows=truth_rows, n=n)
    return finish(fig, axes, note=note)


def fig_in_flight(tel, title, window, truth=None, note=None):
    """Thesis fig. 5.14: inertia estimate in flight; desired, reference and measured roll rate."""
    fig, axes = stacked(2, title, sharex=False, height=5.0)
    panel_inertia(axes[0], tel, truth=truth)
    panel_roll_window(axes[1], tel, window)
    return finish(fig, axes, note=note)


def fig_mrac_vs_composite(tel_mrac, tel_composite, title, note=None):
    """Thesis fig. 5.12: tracking error of MRAC and of composite adaptation on the same inputs."""
    fig, axes = stacked(2, title, height=5.0)
    if tel_mrac is not None:
        panel_tracking_error(axes[0], tel_mrac, title=r"Model reference adaptive control: tracking error $\tilde\omega$")
    else:
        axes[0].set_title("MRAC run not in the scenario result", fontsize=9)
    panel_tracking_error(axes[1], tel_composite, title=r"Composite adaptation: tracking error $\tilde\omega$")
    if tel_mrac is not None:
        lo = min(axes[0].get_ylim()[0], axes[1].get_ylim()[0])
        hi = max(axes[0].get_ylim()[1], axes[1].get_ylim()[1])
        for ax in axes:
            ax.set_ylim(lo, hi)
    return finish(fig, axes, note=note)


def fig_mass_simulation(tel, title, truth, tel_wrong=None, note=None):
    """Thesis fig. 6.2: desired rate, thrust (the thesis: motor speeds), mass estimate, variance."""
    fig, axes = stacked(4, title)
    panel_desired_rate(axes[0], tel)
    panel_thrust(axes[1], tel)
    panel_mass(axes[2], tel, label=r"$\hat m$, kn right", truth=truth)
    panel_mass_variance(axes[3], tel, label="P, kn right")
    if tel_wrong is not None and tel_wrong.mass:
        panel_mass(axes[2], tel_wrong, label=r"$\hat m$, kn wrong", color="tab:green", decorate=False)
        panel_mass_variance(axes[3], tel_wrong, label="P, kn wrong", color="tab:green")
    return finish(fig, axes, note=note)


def fig_mass_flight(tel, title, truth=None, zoom=None, note=None):
    """Thesis fig. 6.4: attitude, thrust, mass estimate and its variance in a hover flight.

    ``zoom``: limit the mass axis to truth * (1 +- zoom), as the thesis's 0.26-0.34 kg axis."""
    fig, axes = stacked(4, title)
    panel_attitude(axes[0], tel)
    panel_thrust(axes[1], tel)
    panel_mass(axes[2], tel, truth=truth)
    if zoom and truth:
        axes[2].set_ylim(truth * (1.0 - zoom), truth * (1.0 + zoom))
    panel_mass_variance(axes[3], tel)
    return finish(fig, axes, note=note)


def fig_payload(tel, title, truth_rows, truth_inertia=None, note=None):
    """Thesis fig. 7.3 (outlook): mass estimate through a pick-up and a drop, altitude, inertia."""
    fig, axes = stacked(3, title)
    panel_mass(axes[0], tel, truth_rows=truth_rows)
    panel_altitude(axes[1], truth_rows)
    panel_inertia(axes[2], tel, truth=truth_inertia, truth_rows=truth_rows)
    return finish(fig, axes, note=note)


def fig_tlog_mass(tel, title, note=None):
    """A recorded flight's mass estimate, thrust and variance (fig. 6.4 without the truth)."""
    have_attitude = bool(tel.attitude)
    fig, axes = stacked(4 if have_attitude else 3, title)
    k = 0
    if have_attitude:
        panel_attitude(axes[0], tel)
        k = 1
    panel_thrust(axes[k], tel)
    panel_mass(axes[k + 1], tel)
    panel_mass_variance(axes[k + 2], tel)
    return finish(fig, axes, note=note)
