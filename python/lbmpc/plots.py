"""Figures (matplotlib, Agg, PNG). Each function takes results and a path and writes one figure."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from lbmpc._core import FlexibleArm
from lbmpc.plant import SimResult


def plot_open_loop(result: SimResult, arm: FlexibleArm, path: str | Path, title: str = "") -> Path:
    """Joint angles, modal coordinates, joint torques and the tip path of an open-loop simulation."""
    path = Path(path)
    n_modes = arm.nq - 2
    tip = np.array([arm.tip_position(x) for x in result.x])
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5), constrained_layout=True)
    ax = axes[0, 0]
    ax.plot(result.t, result.x[:, 0], label=r"$\theta_1$")
    ax.plot(result.t, result.x[:, 1], label=r"$\theta_2$")
    ax.set(xlabel="time [s]", ylabel="joint angle [rad]", title="joint angles")
    ax.legend()
    ax = axes[0, 1]
    for i in range(n_modes):
        ax.plot(result.t, 1e3 * result.x[:, 2 + i], label=rf"$\delta_{i + 1}$")
    ax.set(xlabel="time [s]", ylabel="modal tip deflection [mm]", title="flexible-link modes")
    ax.legend()
    ax = axes[1, 0]
    ax.plot(result.t[:-1], result.u[:, 0] + result.noise[:, 0], lw=0.5, alpha=0.5, label="joint 1 (with noise)")
    ax.plot(result.t[:-1], result.u[:, 1] + result.noise[:, 1], lw=0.5, alpha=0.5, label="joint 2 (with noise)")
    ax.plot(result.t[:-1], result.u[:, 0], "k", lw=1.0, label="commanded (both joints)")
    ax.set(xlabel="time [s]", ylabel="torque [N m]", title="joint torques")
    ax.legend(fontsize=8)
    ax = axes[1, 1]
    p = arm.params
    angle = np.linspace(0.0, 2.0 * np.pi, 400)
    for radius in (p.L2 - p.L1, p.L1 + p.L2):
        ax.plot(radius * np.cos(angle), radius * np.sin(angle), color="0.8", lw=1.0)
    ax.plot(tip[:, 0], tip[:, 1], lw=1.0, label="tip path")
    ax.plot(tip[0, 0], tip[0, 1], "o", label="start")
    ax.set(xlabel="x [m]", ylabel="y [m]", title="tip path (grey: reachable annulus)", aspect="equal")
    ax.legend(fontsize=8)
    if title:
        fig.suptitle(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_residual_fit(
    t: np.ndarray,
    actual: np.ndarray,
    predicted: np.ndarray,
    names: list[str],
    path: str | Path,
    title: str = "",
    noise_free: np.ndarray | None = None,
) -> Path:
    """The paper's Fig. 5: actual vs predicted one-step residual over time, joint angles and joint rates.

    Args:
        t: (m,) times of the residuals [s]; actual, predicted: (m, nx) residuals; names: nx state names;
        noise_free: optional (m, nx) residual without the torque noise (drawn as a thin line).
    """
    path = Path(path)
    nq = actual.shape[1] // 2
    joints = [0, 1, nq, nq + 1]  # theta1, theta2 and their rates
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True, constrained_layout=True)
    for ax, i in zip(axes.ravel(), joints, strict=True):
        ax.plot(t, actual[:, i], color="0.6", lw=0.6, label="actual residual")
        if noise_free is not None:
            ax.plot(t, noise_free[:, i], "C0", lw=0.8, label="noise-free residual")
        ax.plot(t, predicted[:, i], "C1", lw=0.8, alpha=0.85, label="LSTM prediction")
        unit = "rad" if i < nq else "rad/s"
        ax.set(ylabel=f"d{names[i]} [{unit}]", title=f"residual of {names[i]}")
        ax.ticklabel_format(axis="y", style="sci", scilimits=(-2, 3))
    for ax in axes[1]:
        ax.set_xlabel("time [s]")
    axes[0, 0].legend(fontsize=8)
    if title:
        fig.suptitle(title)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


CONTROLLER_STYLE = {
    "lbmpc": {"label": "LB-MPC", "color": "C0"},
    "mpc": {"label": "nominal MPC", "color": "C1"},
    "feedback": {"label": "feedback (FF + LQR)", "color": "C2"},
    "oracle": {"label": "oracle MPC (lower bound)", "color": "0.35", "linestyle": "--"},
}


def plot_tracking_errors(runs_by_level: dict, path: str | Path) -> Path:
    """Paper Fig. 6: x and y tip tracking error against time, one row per level, the three controllers."""
    path = Path(path)
    levels = list(runs_by_level)
    fig, axes = plt.subplots(len(levels), 2, figsize=(11, 3.2 * len(levels)), squeeze=False, constrained_layout=True)
    for row, level in enumerate(levels):
        for controller, result in runs_by_level[level].items():
            style = CONTROLLER_STYLE[controller]
            error = 1e3 * (result.tip - result.reference)
            for col in range(2):
                axes[row, col].plot(result.t, error[:, col], lw=0.9, **style)
        for col, axis_name in enumerate("xy"):
            axes[row, col].set(
                xlabel="time [s]", ylabel=f"tip error {axis_name} [mm]", title=f"uncertainty {level}: {axis_name} error"
            )
            axes[row, col].axhline(0.0, color="0.6", lw=0.6)
    axes[0, 0].legend(fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_torques(runs_by_level: dict, path: str | Path) -> Path:
    """Paper Fig. 7: both joint torques against time, one row per level, the three controllers."""
    path = Path(path)
    levels = list(runs_by_level)
    fig, axes = plt.subplots(len(levels), 2, figsize=(11, 3.2 * len(levels)), squeeze=False, constrained_layout=True)
    for row, level in enumerate(levels):
        for controller, result in runs_by_level[level].items():
            for col in range(2):
                axes[row, col].plot(result.t[:-1], result.u[:, col], lw=0.9, **CONTROLLER_STYLE[controller])
        for col in range(2):
            axes[row, col].set(
                xlabel="time [s]", ylabel=f"u{col + 1} [N m]", title=f"uncertainty {level}: joint {col + 1}"
            )
    axes[0, 0].legend(fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_rmse_levels(results: dict, path: str | Path) -> Path:
    """Paper Fig. 8: tip RMSE against the uncertainty level per controller (seed spread as min-max bars), the oracle
    as the lower bound, and LB-MPC's mean gap closure G written at each level."""
    path = Path(path)
    tables = [(key, title) for key, title in (("levels", "default trajectory"), ("heldout", "held-out trajectory"),
                                             ("validation", "validation paths")) if key in results]  # fmt: skip
    fig, axes = plt.subplots(1, len(tables), figsize=(5.5 * len(tables), 4.2), squeeze=False, constrained_layout=True)
    for ax, (key, title) in zip(axes[0], tables, strict=True):
        levels = sorted(results[key], key=float)
        x = np.array([float(level) for level in levels])
        for controller, style in CONTROLLER_STYLE.items():
            if any(controller not in results[key][level] for level in levels):
                continue  # no exact oracle for this plant family
            mean = np.array([1e3 * results[key][level][controller]["rmse"] for level in levels])
            seeds = [[1e3 * s["rmse"] for s in results[key][level][controller]["per_seed"]] for level in levels]
            low = mean - np.array([min(s) for s in seeds])
            high = np.array([max(s) for s in seeds]) - mean
            ax.errorbar(x, mean, yerr=[low, high], marker="o", capsize=3, **style)
        for level, xi in zip(levels, x, strict=True):
            g = results[key][level]["gap_closed"]["mean"]
            lbmpc = 1e3 * results[key][level]["lbmpc"]["rmse"]
            ax.annotate(
                "G = n/a" if g is None else f"G = {g:.2f}",
                (xi, lbmpc),
                textcoords="offset points",
                xytext=(6, 6),
                fontsize=8,
                color="C0",
            )
        ax.set(xlabel="uncertainty level", ylabel="tip RMSE [mm]", title=title, yscale="log")
        ax.legend(fontsize=7)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_family_gaps(results: dict, path: str | Path) -> Path:
    """The suite at a glance: per plant family, level and path, LB-MPC's gap closure G (mean, min-max bars; absent
    where the family has no exact oracle) and its tip RMSE over nominal MPC's (mean, min-max bars; 1 = no better)."""
    path = Path(path)
    families = list(results["plants"])
    series = []
    for key in ("levels", "heldout", "validation"):
        levels = {level for family in families for level in results["plants"][family].get(key, {})}
        series += [(key, level) for level in sorted(levels, key=float)]
    names = {"levels": "circle", "heldout": "figure eight", "validation": "validation"}
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2), constrained_layout=True)
    width = 0.8 / max(len(series), 1)
    x = np.arange(len(families))
    for i, (key, level) in enumerate(series):
        g_mean, g_err, r_mean, r_err = [], [[], []], [], [[], []]
        for family in families:
            entry = results["plants"][family].get(key, {}).get(level)
            gaps = [] if entry is None else [g for g in entry["gap_closed"]["per_seed"] if g is not None]
            ratios = [] if entry is None else [
                a["rmse"] / b["rmse"] for a, b in zip(entry["lbmpc"]["per_seed"], entry["mpc"]["per_seed"], strict=True)
            ]  # fmt: skip
            for values, mean, err in ((gaps, g_mean, g_err), (ratios, r_mean, r_err)):
                m = float(np.mean(values)) if values else np.nan
                mean.append(m)
                err[0].append(m - min(values) if values else 0.0)
                err[1].append(max(values) - m if values else 0.0)
        offset = x + (i - (len(series) - 1) / 2) * width
        label = f"{names[key]}, level {level}"
        axes[0].bar(offset, g_mean, width, yerr=g_err, capsize=2, label=label)
        axes[1].bar(offset, r_mean, width, yerr=r_err, capsize=2, label=label)
    for family_index, family in enumerate(families):
        if results["plants"][family]["oracle"] != "exact":
            axes[0].annotate("no exact\noracle", (family_index, 0.05), ha="center", fontsize=7)
    axes[0].axhline(1.0, color="0.5", linestyle="--", linewidth=0.8)
    axes[0].axhline(0.0, color="0.2", linewidth=0.8)
    axes[0].set(ylabel="gap closure G (1: oracle, 0: nominal MPC)", title="LB-MPC gap closure per plant family")
    axes[1].axhline(1.0, color="0.2", linewidth=0.8)
    axes[1].set(ylabel="tip RMSE LB-MPC / nominal MPC", title="LB-MPC against nominal MPC (below 1: better)",
                yscale="log")  # fmt: skip
    for ax in axes:
        ax.set_xticks(x, families)
        ax.legend(fontsize=7)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_tip_paths(runs: dict, path: str | Path) -> Path:
    """Reference and actual tip paths: one row per trajectory, one column per level."""
    path = Path(path)
    trajectories = list(runs)
    levels = list(runs[trajectories[0]])
    fig, axes = plt.subplots(
        len(trajectories), len(levels), figsize=(5 * len(levels), 4.6 * len(trajectories)), squeeze=False,
        constrained_layout=True,
    )  # fmt: skip
    for row, trajectory in enumerate(trajectories):
        for col, level in enumerate(levels):
            ax = axes[row, col]
            first = next(iter(runs[trajectory][level].values()))
            ax.plot(first.reference[:, 0], first.reference[:, 1], "k--", lw=1.2, label="reference")
            for controller, result in runs[trajectory][level].items():
                ax.plot(result.tip[:, 0], result.tip[:, 1], lw=0.9, **CONTROLLER_STYLE[controller])
            ax.set(xlabel="x [m]", ylabel="y [m]", title=f"{trajectory}, uncertainty {level}")
            ax.set_aspect("equal", adjustable="datalim")
            ax.legend(fontsize=7)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
