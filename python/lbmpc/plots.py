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
    t: np.ndarray, actual: np.ndarray, predicted: np.ndarray, names: list[str], path: str | Path, title: str = ""
) -> Path:
    """The paper's Fig. 5: actual vs predicted one-step residual over time, joint angles and joint rates.

    Args:
        t: (m,) times of the residuals [s]; actual, predicted: (m, nx) residuals; names: nx state names.
    """
    path = Path(path)
    nq = actual.shape[1] // 2
    joints = [0, 1, nq, nq + 1]  # theta1, theta2 and their rates
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True, constrained_layout=True)
    for ax, i in zip(axes.ravel(), joints, strict=True):
        ax.plot(t, actual[:, i], "k", lw=0.8, label="actual residual")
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
