"""An SVG of a plan (matplotlib, Agg): speed vs distance with limits and baseline, battery power, SOC."""

from __future__ import annotations

import io
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

__all__ = ["plan_svg", "tradeoff_svg"]


def plan_svg(plan: dict[str, Any]) -> bytes:
    """The three panels of a Plan response (``profile`` and ``baseline_profile``) as SVG bytes."""
    p = plan["profile"]
    s_km = [x / 1000 for x in p["s_m"]]
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True, constrained_layout=True)
    try:
        ax = axes[0]
        lim = [x if x is not None else float("nan") for x in p["speed_limit_kmh"]]
        ax.step(s_km, lim, where="post", color="0.5", lw=1, label="speed limit")
        base = plan.get("baseline_profile")
        if base:
            ax.plot([x / 1000 for x in base["s_m"]], base["speed_kmh"], color="tab:orange", lw=1, label="baseline")
        ax.plot(s_km, p["speed_kmh"], color="tab:blue", lw=1.5, label=f"plan ({plan.get('planner', '')})")
        ax.set_ylabel("speed (km/h)")
        ax.legend(loc="lower right", fontsize=8)
        summ = plan.get("summary", {})
        title = f"{summ.get('energy_kwh', float('nan')):.3f} kWh, {summ.get('trip_time_s', float('nan')):.0f} s"
        if summ.get("baseline"):
            title += f"; savings {summ['baseline']['savings_pct']:.1f} % vs baseline"
        ax.set_title(title, fontsize=10)
        axes[1].step(s_km, p["battery_power_kw"], where="post", color="tab:red", lw=1)
        axes[1].axhline(0, color="0.7", lw=0.8)
        axes[1].set_ylabel("battery power (kW)")
        axes[2].plot(s_km, [100 * x for x in p["soc"]], color="tab:green", lw=1.2)
        axes[2].set_ylabel("SOC (%)")
        axes[2].set_xlabel("distance (km)")
        buf = io.BytesIO()
        fig.savefig(buf, format="svg")
        return buf.getvalue()
    finally:
        plt.close(fig)


def tradeoff_svg(front: dict[str, Any]) -> bytes:
    """Energy (kWh) against trip time (s) of a TradeoffResponse, the baseline marked, flagged points hollow."""
    pts = [p for p in front.get("points", []) if p.get("trip_time_s") is not None and p.get("energy_kwh") is not None]
    fig, ax = plt.subplots(figsize=(8, 5), constrained_layout=True)
    try:
        ok = [p for p in pts if not p.get("rises")]
        ax.plot([p["trip_time_s"] for p in ok], [p["energy_kwh"] for p in ok], "o-", color="tab:blue", lw=1.5,
                label=f"energy-optimal plans ({front.get('planner', '')})")
        bad = [p for p in pts if p.get("rises")]
        if bad:
            ax.plot([p["trip_time_s"] for p in bad], [p["energy_kwh"] for p in bad], "o", mfc="none",
                    color="tab:red", label="rises (planner resolution)")
        base = front.get("baseline") or {}
        if base.get("trip_time_s") is not None:
            ax.plot([base["trip_time_s"]], [base["energy_kwh"]], "s", color="tab:orange", ms=9, label="baseline")
            ax.axvline(base["trip_time_s"], color="tab:orange", lw=0.8, ls=":")
        ax.set_xlabel("trip time (s)")
        ax.set_ylabel("energy (kWh)")
        ax.set_title(f"Energy against trip time; fastest {front.get('fastest_trip_time_s', float('nan')):.1f} s",
                     fontsize=10)
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        buf = io.BytesIO()
        fig.savefig(buf, format="svg")
        return buf.getvalue()
    finally:
        plt.close(fig)
