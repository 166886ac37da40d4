"""Where a learned driver's attention goes: β traces and the paper's findings as numbers.

β_1 .. β_T are the weights on the T observations of a state, oldest first: β_T weighs the
current observation. Under uniform attention each is 1/T, so the last 8 of 10 carry 0.8,
the last 3 carry 0.3, and the entropy is ln T (2.303 for T = 10).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from atd3_sumo.data.episode_set import EpisodeSet
from atd3_sumo.envs.rollout import Rollout
from atd3_sumo.models.actors import attention_entropy


def beta_columns(history: int) -> list[str]:
    """Trace column names of β, oldest observation first."""
    return [f"beta_{j}" for j in range(1, history + 1)]


@dataclass(frozen=True)
class RegimeConfig:
    """How a decision step is classed as a sudden ΔV drop or smooth following."""

    drop_window_steps: int = 5
    """Look-back for a sudden drop, steps (0.5 s)."""
    drop_threshold_mps: float = 1.0
    """ΔV falling by at least this much over the look-back is a sudden drop, m/s."""
    smooth_dv_change_mps: float = 0.3
    """Smooth following: ΔV changed by less than this over the whole state, m/s."""
    smooth_abs_dv_mps: float = 1.0
    """Smooth following: |ΔV| stays below this over the whole state, m/s."""


def attention_table(result: Rollout, episodes: EpisodeSet, regimes: RegimeConfig = RegimeConfig()
                    ) -> pd.DataFrame:
    """One row per decision step of every episode: observation, action, β and its summaries."""
    if result.attention is None:
        raise ValueError("this model has no attention (β): use an attention policy")
    n, steps, history = result.attention.shape
    dv = result.states[..., 1]  # (N, S, T): ΔV of each observation in the state
    change = dv[..., -1] - dv[..., -1 - regimes.drop_window_steps]
    drop = change <= -regimes.drop_threshold_mps
    smooth = (np.abs(dv[..., -1] - dv[..., 0]) < regimes.smooth_dv_change_mps) & (
        np.abs(dv).max(axis=-1) < regimes.smooth_abs_dv_mps)
    row = history - 1 + np.arange(steps)  # episode row of the decision
    beta = result.attention
    table = pd.DataFrame({
        "episode_id": np.repeat(episodes.episode_id, steps),
        "driver_id": np.repeat(episodes.driver_id, steps),
        "site": np.repeat(episodes.site, steps),
        "step": np.tile(row, n),
        "time_s": (episodes.t0_s[:, None] + row[None, :] * episodes.dt_s).ravel(),
        "speed_mps": result.states[:, :, -1, 0].ravel(),
        "dv_mps": dv[..., -1].ravel(),
        "gap_m": result.states[:, :, -1, 2].ravel(),
        "accel_mps2": result.accel_mps2.ravel(),
        "obs_speed_mps": episodes.speed_mps[:, row].ravel(),
    })
    for j, name in enumerate(beta_columns(history)):
        table[name] = beta[..., j].ravel()
    table["attention_entropy"] = attention_entropy(beta).ravel()
    table["last3_mass"] = beta[..., -3:].sum(-1).ravel()
    table["last8_mass"] = beta[..., -8:].sum(-1).ravel()
    table["regime"] = np.where(drop, "sudden_drop", np.where(smooth, "smooth", "other")).ravel()
    return table


def attention_findings(table: pd.DataFrame, regimes: RegimeConfig = RegimeConfig()) -> dict:
    """The paper's three findings, measured.

    Concentration in sudden drops versus smooth following is compared per driver (the mean
    over each driver's steps of each regime), with a Wilcoxon signed-rank test over the
    drivers that have both: steps of one driver are strongly autocorrelated, so a test over
    steps would overstate the evidence.
    """
    from scipy.stats import wilcoxon

    history = sum(c.startswith("beta_") for c in table.columns)
    beta = table[beta_columns(history)].to_numpy()
    by_regime = {
        name: {
            "steps": int(len(g)),
            "last3_mass": float(g["last3_mass"].mean()),
            "entropy": float(g["attention_entropy"].mean()),
        }
        for name, g in table.groupby("regime")
    }
    per_driver = table[table.regime != "other"].pivot_table(
        index="driver_id", columns="regime", values=["last3_mass", "attention_entropy"])
    paired = per_driver.dropna()
    tests = {}
    for measure in ("last3_mass", "attention_entropy"):
        if len(paired) >= 5:
            diff = paired[(measure, "sudden_drop")] - paired[(measure, "smooth")]
            stat = wilcoxon(diff)
            tests[measure] = {"drivers": int(len(diff)), "median_drop_minus_smooth":
                              float(diff.median()), "wilcoxon_p": float(stat.pvalue)}
        else:
            tests[measure] = {"drivers": int(len(paired)), "note": "fewer than 5 drivers have "
                              "both regimes: no test"}
    return {
        "history_steps": history,
        "decision_steps": int(len(table)),
        "mean_beta_oldest_first": [float(x) for x in beta.mean(axis=0)],
        "share_last8": float(table["last8_mass"].mean()),
        "share_last8_uniform": 8 / history,
        "share_last3": float(table["last3_mass"].mean()),
        "entropy_mean": float(table["attention_entropy"].mean()),
        "entropy_uniform": float(np.log(history)),
        "regimes": by_regime,
        "drop_vs_smooth": tests,
        "regime_definition": asdict(regimes),
    }


def plot_attention(table: pd.DataFrame, findings: dict, out_dir: Path) -> list[Path]:
    """Two PNGs: mean β by position, and concentration by regime."""
    from atd3_sumo.figures import new_figure, save_png

    out_dir = Path(out_dir)
    history = findings["history_steps"]
    paths = []
    fig, ax = new_figure(figsize=(6, 3.5))
    lags = np.arange(history - 1, -1, -1) * 0.1
    ax.bar(np.arange(history), findings["mean_beta_oldest_first"], color="tab:blue")
    ax.axhline(1 / history, color="k", ls="--", lw=1, label="uniform")
    ax.set_xticks(np.arange(history), [f"-{lag:.1f}" for lag in lags])
    ax.set_xlabel("observation age, s (0 = current)")
    ax.set_ylabel("mean attention β")
    ax.set_title(f"Attention over the last {history} observations; "
                 f"last 8 hold {100 * findings['share_last8']:.1f} %")
    ax.legend()
    fig.tight_layout()
    paths.append(save_png(fig, out_dir / "attention_by_position.png"))

    fig, axes = new_figure(1, 2, figsize=(8, 3.5))
    groups = [g for g in ("smooth", "other", "sudden_drop") if g in set(table.regime)]
    for ax, measure, label in ((axes[0], "last3_mass", "attention on the last 3 steps"),
                               (axes[1], "attention_entropy", "attention entropy, nats")):
        ax.boxplot([table.loc[table.regime == g, measure] for g in groups], showfliers=False)
        ax.set_xticks(np.arange(1, len(groups) + 1), [g.replace("_", " ") for g in groups])
        ax.set_ylabel(label)
    axes[0].axhline(3 / history, color="k", ls="--", lw=1)
    axes[1].axhline(np.log(history), color="k", ls="--", lw=1)
    fig.suptitle("Concentration when ΔV drops suddenly vs smooth following (dashed: uniform)")
    fig.tight_layout()
    paths.append(save_png(fig, out_dir / "attention_by_regime.png"))
    return paths
