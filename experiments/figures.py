"""Figures of the comparison (matplotlib, Agg): trajectories (Figure 5 style), association and
power over time (Figure 4 style), gap per method, solver time against decision latency."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from env import Plan  # noqa: E402


def plot_trajectories(
    plans: dict[str, Plan], area: float, path: str | Path, title: str = ""
) -> Path:
    """Side-by-side UAV trajectories, GUs marked, starts (o) and ends (x) shown."""
    fig, axes = plt.subplots(1, len(plans), figsize=(4.2 * len(plans), 4.2), squeeze=False)
    for ax, (name, plan) in zip(axes[0], plans.items(), strict=True):
        ax.scatter(*plan.user_xy.T, marker="^", s=70, c="k", label="GU", zorder=3)
        for m, (x, y) in enumerate(plan.user_xy):
            ax.annotate(f"GU{m + 1}", (x, y), textcoords="offset points", xytext=(4, 4), fontsize=7)
        for u in range(plan.num_uavs):
            path_xy = np.vstack([plan.uav_start[u], plan.uav_xy[:, u]])
            (line,) = ax.plot(*path_xy.T, lw=1.4, label=f"UAV{u + 1}")
            ax.plot(*plan.uav_start[u], "o", color=line.get_color())
            ax.plot(*plan.uav_xy[-1, u], "x", color=line.get_color(), ms=8, mew=2)
        ax.set(
            xlim=(0, area),
            ylim=(0, area),
            aspect="equal",
            title=name,
            xlabel="x (m)",
            ylabel="y (m)",
        )
    axes[0][0].legend(fontsize=7, loc="upper left")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def plot_association_power(plans: dict[str, Plan], p_max: float, path: str | Path) -> Path:
    """Per method, the UAV each GU asks for (top) and its power (bottom) over the slots."""
    fig, axes = plt.subplots(2, len(plans), figsize=(4.6 * len(plans), 5.2), squeeze=False)
    for col, (name, plan) in enumerate(plans.items()):
        t = np.arange(1, plan.horizon + 1)
        for m in range(plan.num_users):
            axes[0][col].step(
                t, plan.association[:, m] + 0.06 * m, where="mid", lw=1, label=f"GU{m + 1}"
            )
            axes[1][col].step(t, plan.power[:, m] / p_max + 0.015 * m, where="mid", lw=1)
        axes[0][col].set(
            title=name, ylabel="associated UAV (0 = none)", yticks=range(plan.num_uavs + 1)
        )
        axes[1][col].set(xlabel="slot", ylabel="power / Pmax")
    axes[0][0].legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def plot_gaps(summary: dict[str, dict], path: str | Path) -> Path:
    """Mean gap to the solver and to the upper bound per method, with the spread over seeds."""
    names = list(summary)
    x = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(1.3 * len(names) + 2, 3.6))
    for offset, key, label in (
        (-0.2, "gap_to_solver", "gap to BCD/SCA"),
        (0.2, "gap_to_bound", "gap to upper bound"),
    ):
        means = [summary[n][key]["mean"] for n in names]
        stds = [summary[n][key]["std"] for n in names]
        ax.bar(x + offset, means, 0.4, yerr=stds, capsize=3, label=label)
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xticks(x, names, rotation=20, ha="right")
    ax.set_ylabel("1 - Gamma_f / reference")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def plot_timing(timing: dict[str, float], path: str | Path) -> Path:
    """Solver wall time per scenario against MARL decision latency, on a log axis (seconds)."""
    names = list(timing)
    fig, ax = plt.subplots(figsize=(6, 3.2))
    ax.barh(
        names,
        [timing[n] for n in names],
        color=["tab:red" if "solver" in n else "tab:blue" for n in names],
    )
    ax.set_xscale("log")
    ax.set_xlabel("seconds (log)")
    for i, n in enumerate(names):
        ax.text(timing[n], i, f" {timing[n]:.3g} s", va="center", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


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
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
