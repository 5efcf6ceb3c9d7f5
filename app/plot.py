"""SVGs (matplotlib, Agg): a plan (speed, elevation and grade, power, SOC; stops and signals), a trade-off curve."""

from __future__ import annotations

import io
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

__all__ = ["describe_request", "plan_svg", "tradeoff_svg"]


def _stops_km(s_m: list[float]) -> list[float]:
    """Stops of a profile: a stop appears twice (arrival and departure) at the same position."""
    return [s_m[i] / 1000 for i in range(1, len(s_m)) if s_m[i] == s_m[i - 1]]


def describe_request(req: dict[str, Any]) -> str:
    """``vehicle on route`` of a plan request, for a plot's title."""
    veh = req.get("vehicle")
    vname = veh if isinstance(veh, str) else (veh or {}).get("name", "inline vehicle")
    route = req.get("route") or {}
    if route.get("cycle"):
        rname = f"cycle {route['cycle']}"
    elif route.get("name"):
        rname = f"route {route['name']}"
    elif route.get("segments"):
        length = sum(float(sg.get("length_m", 0)) for sg in route["segments"])
        rname = f"{len(route['segments'])} segments, {length / 1000:.2f} km"
    else:
        rname = next((k for k in ("trace", "points", "geojson", "centerline") if route.get(k)), "route")
    return f"{vname} on {rname}"


def plan_svg(plan: dict[str, Any], title: str | None = None) -> bytes:
    """A Plan response as SVG bytes: speed against distance with the limit and the baseline, the
    elevation (integrated from the grade) with the grade, battery power (fuel rate for a conventional
    vehicle), SOC (fuel used); stops and signals marked on every panel; ``title`` (vehicle and
    route, :func:`describe_request`) above the totals."""
    p = plan["profile"]
    s_km = [x / 1000 for x in p["s_m"]]
    fig, axes = plt.subplots(4, 1, figsize=(9, 10), sharex=True, constrained_layout=True)
    try:
        ax = axes[0]
        lim = [x if x is not None else float("nan") for x in p["speed_limit_kmh"]]
        ax.step(s_km, lim, where="post", color="0.5", lw=1, label="speed limit")
        base = plan.get("baseline_profile")
        if base:
            ax.plot([x / 1000 for x in base["s_m"]], base["speed_kmh"], color="tab:orange", lw=1, label="baseline")
        ax.plot(s_km, p["speed_kmh"], color="tab:blue", lw=1.5, label=f"plan ({plan.get('planner', '')})")
        ax.set_ylabel("speed (km/h)")
        summ = plan.get("summary", {})
        head = f"{summ.get('energy_kwh', float('nan')):.3f} kWh, {summ.get('trip_time_s', float('nan')):.0f} s"
        if summ.get("baseline"):
            head += f"; savings {summ['baseline']['savings_pct']:.1f} % vs baseline"
        ax.set_title(f"{title}\n{head}" if title else head, fontsize=10)
        grade = [g if g is not None else 0.0 for g in p.get("grade_pct", [0.0] * len(s_km))]
        z = [0.0]
        for i in range(1, len(s_km)):
            z.append(z[-1] + (p["s_m"][i] - p["s_m"][i - 1]) * grade[i - 1] / 100)
        axes[1].plot(s_km, z, color="tab:brown", lw=1.2)
        axes[1].set_ylabel("elevation (m)")
        twin = axes[1].twinx()
        twin.step(s_km, grade, where="post", color="0.6", lw=0.8)
        twin.set_ylabel("grade (%)")
        power = p.get("battery_power_kw")
        if power and any(v is not None for v in power):
            axes[2].step(s_km, [v if v is not None else float("nan") for v in power], where="post", color="tab:red",
                         lw=1)
            axes[2].set_ylabel("battery power (kW)")
            axes[3].plot(s_km, [100 * v if v is not None else float("nan") for v in p["soc"]], color="tab:green",
                         lw=1.2)
            axes[3].set_ylabel("SOC (%)")
        else:
            fuel = p.get("fuel_rate_g_per_s") or [float("nan")] * len(s_km)
            axes[2].step(s_km, [v if v is not None else float("nan") for v in fuel], where="post", color="tab:red",
                         lw=1)
            axes[2].set_ylabel("fuel rate (g/s)")
            used = p.get("fuel_l") or [float("nan")] * len(s_km)
            axes[3].plot(s_km, [v if v is not None else float("nan") for v in used], color="tab:green", lw=1.2)
            axes[3].set_ylabel("fuel used (l)")
        axes[2].axhline(0, color="0.7", lw=0.8)
        axes[3].set_xlabel("distance (km)")
        stops = _stops_km(p["s_m"])
        signals = [float(sg["s_m"]) / 1000 for sg in summ.get("signals") or [] if sg.get("s_m") is not None]
        for k, a in enumerate(axes):
            for x in stops:
                a.axvline(x, color="k", lw=0.8, ls="--", label="stop" if k == 0 and x == stops[0] else None)
            for x in signals:
                a.axvline(x, color="tab:purple", lw=0.8, ls=":",
                          label="signal" if k == 0 and x == signals[0] else None)
        ax.legend(loc="lower right", fontsize=8)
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
