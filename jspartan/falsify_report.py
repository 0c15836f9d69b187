"""The outputs of ``jspartan falsify``: its JSON summary, ``report.md`` and ``distance.png``."""

from __future__ import annotations

import numpy as np

__all__ = ["summary", "markdown", "plot_distance"]

_KIND_TEXT = {
    "distance": "come below d_s along a tick's path, not excused (surgeon within v_bar, arm not pinned)",
    "below_d_s": "come below d_s along a tick's path (any tick)",
    "velocity": "command |u| above alpha * u_max (a controller bug)",
    "state": "end with the running automaton in another state than the task's",
}


def summary(results: dict, nom: dict, cl, args, worst, wall_s: float, device: str) -> dict:
    """Top-level keys over every method run; per-method dicts under their names."""
    r = list(results.values())
    out = {
        "min_distance_m": min(x["min_distance_m"] for x in r),
        "distance_violations": sum(x["distance_violations"] for x in r),
        "below_d_s": sum(x["below_d_s"] for x in r),
        "velocity_violations": sum(x["velocity_violations"] for x in r),
        "state_findings": sum(x["state_findings"] for x in r),
        "scenarios_saved": sum(x["scenarios_saved"] for x in r),
        "evaluations": sum(x["evaluations"] for x in r),
        "nominal_min_distance_m": float(np.min(nom["min_distance_m"])),
        "nominal_distance_violations": int(np.sum(nom["distance_violations"] > 0)),
        "nominal_below_d_s": int(np.sum(nom["distance_violations_raw"] > 0)),
        "d_s_m": float(cl.mpc.d_s),
        "episodes": args.episodes,
        "steps": args.steps,
        "budget": args.budget,
        "perception": args.perception,
        "physics": args.physics,
        "episode_s": cl.n_ticks * cl.ctrl_dt,
        "seed": args.seed,
        "worst_episode": worst[1],
        "worst_scenario": worst[3],
        "wall_s": round(wall_s, 1),
        "device": device,
    }
    out.update(results)
    if "gradient" in results and "random" in results:
        g, rd = results["gradient"], results["random"]
        out["ratio_distance_violations"] = (
            g["distance_violations"] / rd["distance_violations"]
            if rd["distance_violations"]
            else None
        )
        out["ratio_below_d_s"] = g["below_d_s"] / rd["below_d_s"] if rd["below_d_s"] else None
    return out


def markdown(out: dict, confirmed: dict) -> str:
    """``report.md``: what was searched, what was found, where the scenarios are."""
    mm = lambda v: f"{v * 1e3:.2f} mm"
    methods = [m for m in ("gradient", "random") if m in out]
    lines = [
        "# Falsification report",
        "",
        f"{out['episodes']} episodes x {out['steps']} search steps per method, "
        f"{out['perception']} perception, {out['physics']} physics, {out['episode_s']:.0f} s "
        f"episodes, seed {out['seed']}, safety distance d_s = {mm(out['d_s_m'])}.",
        "Searched, per episode: the surgeon's tip path offset (within 2 cm) and the perceived",
        "confidence offset (within +-0.3, label unchanged); see `jspartan falsify --help`.",
        "",
        "| | " + " | ".join(methods) + " | nominal |",
        "|---|" + "---|" * (len(methods) + 1),
    ]
    rows = (
        ("lowest instrument distance", lambda m: mm(out[m]["min_distance_m"]), mm(out["nominal_min_distance_m"])),
        ("episodes below d_s, not excused", lambda m: str(out[m]["distance_violations"]),
         str(out["nominal_distance_violations"])),
        ("episodes below d_s at any tick", lambda m: str(out[m]["below_d_s"]),
         str(out["nominal_below_d_s"])),
        ("episodes above the velocity bound", lambda m: str(out[m]["velocity_violations"]), ""),
        ("episodes ending in a wrong automaton state", lambda m: str(out[m]["state_findings"]), ""),
        ("closed-loop episode evaluations", lambda m: str(out[m]["evaluations"]), str(out["episodes"])),
        ("scenarios saved", lambda m: str(out[m]["scenarios_saved"]), ""),
        ("wall time", lambda m: f"{out[m]['wall_s']:.0f} s", ""),
    )  # fmt: skip
    for name, f, nominal in rows:
        lines.append(f"| {name} | " + " | ".join(f(m) for m in methods) + f" | {nominal} |")
    lines += ["", "![distance over time](distance.png)", ""]
    lines.append(
        f"The plot shows the instrument distance of episode {out['worst_episode']}: its worst case "
        "found against its nominal run."
    )
    lines += ["", "## Scenarios", ""]
    if not out["scenarios_saved"]:
        lines.append("None: no evaluation broke an invariant.")
    for m in methods:
        for kind, names in confirmed[m].items():
            if names:
                lines.append(f"* {m}, {len(names)} that {_KIND_TEXT[kind]}: "
                             + ", ".join(f"`scenarios/{n}`" for n in names[:10])
                             + (" ..." if len(names) > 10 else ""))  # fmt: skip
    lines += [
        "",
        "Replay one with `jspartan closed-loop --scenario FILE --no-video`: it reruns the episode",
        "and checks its summary against the saved one bit for bit.",
        "",
    ]
    return "\n".join(lines)


def plot_distance(worst, nominal, ctrl_dt: float, d_s: float, name, path: str) -> None:
    """Distance over time: worst case against the nominal episode of the same seed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.arange(len(nominal)) * ctrl_dt
    fig, ax = plt.subplots(figsize=(9, 3.5))
    ax.plot(t, np.asarray(nominal) * 1e3, color="0.5", lw=1.2, label="nominal")
    ax.plot(
        t,
        np.asarray(worst) * 1e3,
        color="C3",
        lw=1.2,
        label=f"worst found ({name or 'none saved'})",
    )
    ax.axhline(d_s * 1e3, color="k", ls=":", lw=0.9, label="d_s")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("instrument distance [mm]")
    ax.set_ylim(bottom=min(0.0, float(np.min(worst)) * 1e3))
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
