"""Figures of the comparison (matplotlib, Agg): trajectories (Figure 5 style), association and
power over time (Figure 4 style), gap per method, solver time against decision latency, and
learning curves. Each says what it shows in its title, axes and legend."""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import ListedColormap  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

from env import Plan  # noqa: E402


def label(method: str) -> str:
    """A readable name for a method of the comparison (its internal name otherwise)."""
    fixed = {
        "bcd_sca": "BCD/SCA (centralized)",
        "bcd_sca_agents": "BCD/SCA in the agents' actions",
        "hover_centres": "hover at k-means centres",
        "hover_start": "hover at the starts",
        "local_rule": "local rule",
        "local_rule_full_sensing": "local rule, full sensing",
    }
    if method in fixed:
        return fixed[method]
    text = method.replace("hc_qmix_", "HC-QMIX ").replace("_paper", "")
    for scheme in ("fdma_tac", "tapc", "tpc", "tc"):
        text = text.replace(scheme, scheme.upper().replace("_", "-"))
    text = text.replace("_fc", ", paper method").replace("_full_sensing", ", full sensing")
    return text.replace("_ensemble", ", seed ensemble").replace("_distilled", ", distilled")


def _save(fig, path: str | Path) -> Path:
    """Write the figure whole or not at all (a temporary file renamed over the name)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    fig.savefig(tmp, dpi=110, format=path.suffix.lstrip(".") or "png")
    plt.close(fig)
    os.replace(tmp, path)
    return path


def _microseconds(us: float) -> str:
    if us >= 1e6:
        return f"{us / 1e6:.2g} s"
    if us >= 1e3:
        return f"{us / 1e3:.3g} ms"
    return f"{us:.3g} us"


def plot_trajectories(
    plans: dict[str, Plan], area: float, path: str | Path, title: str = ""
) -> Path:
    """One panel per plan: GUs (triangles, numbered), each UAV's path from its start (circle)
    to its end (cross)."""
    fig, axes = plt.subplots(1, len(plans), figsize=(4.4 * len(plans), 4.8), squeeze=False)
    for ax, (name, plan) in zip(axes[0], plans.items(), strict=True):
        ax.scatter(*plan.user_xy.T, marker="^", s=90, c="k", zorder=3)
        for m, (x, y) in enumerate(plan.user_xy):
            ax.annotate(str(m + 1), (x, y), textcoords="offset points", xytext=(5, -10), fontsize=8)
        for u in range(plan.num_uavs):
            path_xy = np.vstack([plan.uav_start[u], plan.uav_xy[:, u]])
            (line,) = ax.plot(*path_xy.T, lw=1.4, label=f"UAV {u + 1}")
            ax.plot(*plan.uav_start[u], "o", color=line.get_color(), ms=6)
            ax.plot(*plan.uav_xy[-1, u], "x", color=line.get_color(), ms=8, mew=2)
        ax.set(xlim=(0, area), ylim=(0, area), aspect="equal", title=name, xlabel="x (m)")
        ax.set_ylabel("y (m)")
    markers = [
        Line2D([], [], marker="^", ls="", color="k", label="GU (number)"),
        Line2D([], [], marker="o", ls="", color="gray", label="UAV start"),
        Line2D([], [], marker="x", ls="", color="gray", mew=2, label="UAV end"),
    ]
    handles, _ = axes[0][0].get_legend_handles_labels()
    entries = handles + markers
    columns = min(len(entries), 4 * len(plans))
    rows = -(-len(entries) // columns)
    fig.legend(handles=entries, loc="lower center", ncol=columns, fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout(rect=(0, 0.045 * rows + 0.02 / len(plans), 1, 1))
    return _save(fig, path)


def plot_association_power(plans: dict[str, Plan], p_max: float, path: str | Path) -> Path:
    """Per plan, two maps over GUs (rows) and slots (columns): the UAV each GU asks for (one
    colour per UAV, white = none) and its power as a share of Pmax."""
    fig, axes = plt.subplots(
        2, len(plans), figsize=(4.8 * len(plans), 4.6), squeeze=False, constrained_layout=True
    )
    for col, (name, plan) in enumerate(plans.items()):
        u, m = plan.num_uavs, plan.num_users
        colours = ListedColormap(["white", *plt.get_cmap("tab10").colors[:u]])
        extent = (0.5, plan.horizon + 0.5, m + 0.5, 0.5)
        image = axes[0][col].imshow(
            plan.association.T, aspect="auto", cmap=colours, vmin=-0.5, vmax=u + 0.5,
            interpolation="nearest", extent=extent,
        )  # fmt: skip
        axes[0][col].set(title=name, ylabel="GU", yticks=range(1, m + 1))
        bar = fig.colorbar(image, ax=axes[0][col], ticks=range(u + 1))
        bar.set_label("asks UAV (0 = none)")
        power = axes[1][col].imshow(
            plan.power.T / p_max, aspect="auto", cmap="viridis", vmin=0, vmax=1,
            interpolation="nearest", extent=extent,
        )  # fmt: skip
        axes[1][col].set(xlabel="slot", ylabel="GU", yticks=range(1, m + 1))
        fig.colorbar(power, ax=axes[1][col]).set_label("power / Pmax")
    return _save(fig, path)


def plot_gaps(summary: dict[str, dict], path: str | Path, seeds: str = "") -> Path:
    """Per method, the mean gap of its Gamma_f to the solver's, to the solver's plan in the
    agents' action space and to the certified bound, with the spread over seeds; best first."""
    names = sorted(summary, key=lambda n: summary[n]["gap_to_solver"]["mean"])
    y = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(7.5, 0.42 * len(names) + 2.0))
    for offset, key, text in (
        (-0.27, "gap_to_solver", "gap to BCD/SCA"),
        (0.0, "gap_to_agents", "gap to BCD/SCA in the agents' actions"),
        (0.27, "gap_to_bound", "gap to the certified upper bound"),
    ):
        means = [100 * summary[n][key]["mean"] for n in names]
        stds = [100 * summary[n][key]["std"] for n in names]
        ax.barh(y + offset, means, 0.27, xerr=stds, capsize=3, label=text)
    ax.axvline(0, color="k", lw=0.8)
    ax.set_yticks(y, [label(n) for n in names])
    ax.invert_yaxis()
    ax.set_xlabel("1 - Gamma_f / reference (%)")
    ax.set_title("Gap to the centralized plan" + (f", {seeds}" if seeds else ""))
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=1)
    fig.tight_layout()
    return _save(fig, path)


def plot_timing(solver_s: float, latency: dict[str, dict[str, float]], path: str | Path) -> Path:
    """Per distributed policy, one agent's decision and a whole team's slot (each agent's
    `act` on board, `policies.play`), against one BCD/SCA solve's wall time (a vertical line),
    on a log axis."""
    names = list(latency)
    y = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(8, 0.5 * len(names) + 2.4))
    kinds = (("agent_us", "one agent", "o"), ("team_slot_us", "team slot", "s"))
    for key, text, marker in kinds:
        ax.scatter([latency[n][key] for n in names], y, marker=marker, label=text, zorder=3)
    solver_us = solver_s * 1e6
    ax.axvline(
        solver_us, color="tab:red", lw=2, label=f"one BCD/SCA solve ({_microseconds(solver_us)})"
    )
    ax.set_xscale("log")
    ax.set_yticks(y, [label(n) for n in names])
    ax.invert_yaxis()
    ticks = [10.0**k for k in range(1, 8, 2)]
    ax.set_xticks(ticks, [_microseconds(t) for t in ticks])
    ax.grid(axis="x", alpha=0.3)
    ax.set_xlabel("time per decision (batch 1, one CPU thread; log scale)")
    ax.set_title("Decision time against one centralized solve")
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=2)
    fig.tight_layout()
    return _save(fig, path)


def plot_curves(
    curves: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]], path: str | Path, title: str = ""
) -> Path:
    """Learning curves: evaluation Gamma_f against episodes, mean and band over seeds."""
    fig, ax = plt.subplots(figsize=(6, 4))
    for name, (episodes, mean, std) in curves.items():
        ax.plot(episodes, mean, label=name)
        ax.fill_between(episodes, mean - std, mean + std, alpha=0.2)
    ax.set(xlabel="training episodes", ylabel="fairness-weighted throughput (Gbit)", title=title)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


SCHEME_COLOURS = {"tapc": "C0", "tpc": "C1", "tc": "C2", "fdma_tac": "C3"}
# MARL solid, the solver dashed, the rule dotted, hover dash-dot.
METHOD_STYLES = {"marl": "-", "solver": "--", "rule": ":", "hover": "-."}
METHOD_NAMES = {
    "marl": "HC-QMIX (MARL)",
    "solver": "BCD/SCA (centralized)",
    "rule": "local rule",
    "hover": "hover at centres",
}
SWEEP_PANELS = (
    ("total_gbit", "total throughput (Gbit)"),
    ("final_jain", "Jain fairness index (final slot)"),
    ("fairness_weighted_gbit", "fairness-weighted throughput (Gbit)"),
    ("gap_to_solver", "gap to the solver (%)"),
)


def plot_sweep(rows: list[dict], xlabel: str, path: str | Path, title: str) -> Path:
    """Figures 6-8 style: total throughput, Jain and Gamma_f against the swept value, one
    colour per scheme and one line style per method, error bars one standard deviation over
    layouts; and a fourth panel the paper lacks, each method's gap to the solver."""
    fig, axes = plt.subplots(1, 4, figsize=(19, 4.4))
    for ax, (metric, ylabel) in zip(axes, SWEEP_PANELS, strict=True):
        for scheme, colour in SCHEME_COLOURS.items():
            for method, style in METHOD_STYLES.items():
                gap = metric == "gap_to_solver"
                if gap and method == "solver":
                    continue  # zero by definition
                line = sorted(
                    (
                        r
                        for r in rows
                        if r["scheme"] == scheme
                        and r["method"] == method
                        and not (gap and r["gap_to_solver"] is None)
                    ),
                    key=lambda r: r["value"],
                )
                if not line:
                    continue
                x = [r["value"] for r in line]
                if gap:
                    y = [100 * r["gap_to_solver"] for r in line]
                    ax.plot(x, y, style, color=colour, marker=".")
                else:
                    ax.errorbar(
                        x, [r[f"{metric}_mean"] for r in line],
                        yerr=[r[f"{metric}_std"] for r in line],
                        fmt=style, color=colour, marker=".", capsize=3, lw=1.4,
                    )  # fmt: skip
        ax.set(xlabel=xlabel, ylabel=ylabel)
        ax.set_xticks(sorted({r["value"] for r in rows}))  # the swept values, not 1.5 UAVs
        ax.grid(alpha=0.3)
    schemes = sorted({r["scheme"] for r in rows}, key=list(SCHEME_COLOURS).index)
    methods = sorted({r["method"] for r in rows}, key=list(METHOD_STYLES).index)
    handles = [
        Line2D([], [], color=SCHEME_COLOURS[s], lw=6, label=s.upper().replace("_", "-"))
        for s in schemes
    ] + [Line2D([], [], color="k", ls=METHOD_STYLES[m], label=METHOD_NAMES[m]) for m in methods]
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=9, frameon=False)
    fig.suptitle(title)
    fig.tight_layout(rect=(0, 0.08, 1, 0.95))
    return _save(fig, path)
