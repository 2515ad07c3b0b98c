"""The picture of a drift map: rate of theta_bar against theta_bar, fixed orbits marked.

matplotlib without a display, as in :mod:`capsule_fem.pictures.plots` (a ``Figure`` saved
through the Agg canvas; pyplot is never touched).
"""
from __future__ import annotations

from pathlib import Path

__all__ = ["plot_drift"]


def plot_drift(result: dict, path) -> Path:
    """Draw ``result`` (the drift.json dict) to ``path`` (PNG): each probe's rate with its
    error bar (2 sigma, the significance used for the fixed points), the fixed points on
    the zero line, stable filled, unstable open, with their position errors."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    k = float(result.get("significance", 2.0))
    fig = Figure(figsize=(6.4, 4.2), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    ax.axhline(0.0, color="0.6", lw=0.8)
    pts = [s for s in result["samples"] if s.get("rate_deg_per_time") is not None]
    if pts:
        x = [s["theta_bar_deg"] for s in pts]
        y = [s["rate_deg_per_time"] for s in pts]
        e = [k * s["rate_err"] if s.get("rate_err") is not None and s["rate_err"] == s["rate_err"]
             and s["rate_err"] != float("inf") else 0.0 for s in pts]
        ax.errorbar(x, y, yerr=e, fmt="s", ms=4, color="C0", ecolor="C0", capsize=3,
                    label=f"probes (rate ± {k:g}σ)")
        for s in pts:
            lab = f"{s['theta0_deg']:g}" if s.get("theta0_deg") is not None else "from run"
            ax.annotate(lab, (s["theta_bar_deg"], s["rate_deg_per_time"]), textcoords="offset points",
                        xytext=(4, 4), fontsize=7, color="0.35")
    for i, f in enumerate(result["fixed_points"]):
        stable = bool(f["stable"])
        ax.errorbar([f["theta_bar_deg"]], [0.0], xerr=[f.get("err_deg") or 0.0], fmt="o", ms=8,
                    mfc="C3" if stable else "white", mec="C3", ecolor="C3", capsize=3, zorder=5,
                    label=("stable orbit" if stable else "unstable orbit")
                    if not any(bool(g["stable"]) == stable for g in result["fixed_points"][:i]) else None)
    ax.set_xlim(-2, 92)
    ax.set_xlabel(r"$\bar\theta$ (deg)" if result.get("quantity", "theta") == "theta"
                  else r"atan $C$ (deg)")
    ax.set_ylabel(r"drift rate (deg per $1/\dot\gamma$)")
    sc = result.get("scene", {})
    ax.set_title(f"AR {sc.get('aspect_ratio', '?'):g}, kB {sc.get('bending_modulus', '?'):g}, "
                 f"λ {sc.get('viscosity_ratio', '?'):g}, Ca {sc.get('capillary_number', '?'):g}; "
                 f"probes to t = {result.get('t_probe', 0):g}", fontsize=9)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    fig.savefig(tmp, format="png")
    tmp.replace(path)
    return path
