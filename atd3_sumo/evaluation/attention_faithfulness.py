"""Is β where the decision comes from? Attention weights against the action's sensitivity.

Users read β_j as "how much the driver attended to observation j". That reading holds only
if the acceleration depends on observation j roughly as β says (Jain & Wallace 2019,
"Attention is not Explanation"; Wiegreffe & Pinter 2019, "Attention is not not
Explanation"). For every decision this module measures two sensitivities of the action to
each of the T observations, both against the same baseline, the training drivers' mean
observation (0 after the policy's normaliser):

- **occlusion**: |a(s) − a(s with observation j set to the baseline)|, m/s²;
- **gradient × input**: |Σ_f ∂a/∂x_jf · x_jf| over the normalised features f, m/s².

β is faithful to a sensitivity where they rank the observations alike: the Spearman
correlation over the T positions of one decision is near 1, and the mass β puts on the
oldest observations is the share of the sensitivity there. A β that ignores the
sensitivity gives correlations around 0. A β that only repeats where the model looks on
average does no better than the mean β profile, the same for every decision: its
correlation with each decision's sensitivity is reported beside (``rho_mean_profile``),
so what β adds per decision is the difference.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
import torch

from atd3_sumo.paired_stats import StatsConfig, mean_ci
from atd3_sumo.policy_file import Policy

SENSITIVITIES = ("occlusion", "grad_x_input")
"""The sensitivity measures β is compared with."""


@dataclass(frozen=True)
class FaithfulnessConfig:
    """How decisions are sampled and summarised."""

    max_decisions: int = 50_000
    """Decisions measured at most, drawn evenly over every episode's steps (all if fewer)."""
    batch_size: int = 4096
    """Decisions per forward pass."""
    oldest: int = 2
    """Positions counted as 'the oldest observations' in the mass comparison."""
    stats: StatsConfig = StatsConfig()
    """Interval over drivers (a Student-t interval of the per-driver means)."""


def _sensitivities(policy: Policy, states_si: np.ndarray, batch_size: int):
    """β, occlusion and gradient×input, each (B, T), for SI states (B, T, 3)."""
    actor = policy.actor
    t = policy.history_steps
    out = {k: [] for k in ("beta", *SENSITIVITIES)}
    for start in range(0, len(states_si), batch_size):
        x = torch.from_numpy(policy.normalizer(states_si[start:start + batch_size, -t:]))
        x.requires_grad_(True)
        with torch.enable_grad():
            accel, beta = actor(x)
            (grad,) = torch.autograd.grad(accel.sum(), x)
        if beta is None:
            raise ValueError("this model has no attention (β): use an attention policy")
        with torch.no_grad():
            occluded = x.detach()[:, None].repeat(1, t, 1, 1)  # (B, T occluded, T, 3)
            occluded[:, np.arange(t), np.arange(t)] = 0.0
            a_occ, _ = actor(occluded.reshape(-1, t, x.shape[-1]))
            occ = (a_occ.reshape(-1, t) - accel.detach()[:, None]).abs()
        out["beta"].append(beta.detach().numpy())
        out["occlusion"].append(occ.numpy())
        out["grad_x_input"].append((grad * x.detach()).sum(-1).abs().numpy())
    return {k: np.concatenate(v).astype(np.float64) for k, v in out.items()}


def rank_correlation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Spearman correlation of each row of ``a`` with the same row of ``b`` (ties share
    their mean rank); NaN where a row is constant."""
    from scipy.stats import rankdata

    ra, rb = rankdata(a, axis=-1), rankdata(b, axis=-1)
    ra = ra - ra.mean(-1, keepdims=True)
    rb = rb - rb.mean(-1, keepdims=True)
    den = np.sqrt((ra**2).sum(-1) * (rb**2).sum(-1))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, (ra * rb).sum(-1) / den, np.nan)


def _shares(x: np.ndarray) -> np.ndarray:
    """Each row as shares of its sum (NaN rows where the sum is 0)."""
    s = x.sum(-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(s > 0, x / s, np.nan)


def faithfulness_table(policy: Policy, states_si: np.ndarray, driver_id: np.ndarray,
                       cfg: FaithfulnessConfig = FaithfulnessConfig()) -> pd.DataFrame:
    """One row per measured decision: its driver, β, both sensitivities (as shares of their
    sum over the T positions) and their rank correlations with β.

    ``states_si``: (N, S, T, 3) states of a rollout, SI; ``driver_id``: (N,)."""
    n, s, t, _ = states_si.shape
    total = n * s
    pick = np.unique(np.linspace(0, total - 1, min(cfg.max_decisions, total)).astype(int))
    flat = states_si.reshape(total, t, -1)[pick]
    m = _sensitivities(policy, np.ascontiguousarray(flat, dtype=np.float32), cfg.batch_size)
    table = pd.DataFrame({"driver_id": np.asarray(driver_id)[pick // s], "step": pick % s})
    for j in range(t):
        table[f"beta_{j + 1}"] = m["beta"][:, j]
    for name in SENSITIVITIES:
        shares = _shares(m[name])
        for j in range(t):
            table[f"{name}_{j + 1}"] = shares[:, j]
        table[f"rho_{name}"] = rank_correlation(m["beta"], m[name])
        profile = np.broadcast_to(m["beta"].mean(0), m["beta"].shape)
        table[f"rho_profile_{name}"] = rank_correlation(profile, m[name])
        table[f"top1_{name}"] = m["beta"].argmax(-1) == m[name].argmax(-1)
    return table


def faithfulness_findings(table: pd.DataFrame, cfg: FaithfulnessConfig = FaithfulnessConfig()
                          ) -> dict:
    """How faithful β is: the rank correlations (decision-level, and per-driver means with
    an interval over drivers), top-1 agreement against chance, and the mean profiles."""
    t = sum(c.startswith("beta_") for c in table.columns)
    beta = table[[f"beta_{j + 1}" for j in range(t)]].to_numpy()
    findings = {"decisions": int(len(table)), "drivers": int(table["driver_id"].nunique()),
                "history_steps": t, "oldest_positions": cfg.oldest,
                "mean_beta_oldest_first": beta.mean(0).tolist(),
                "beta_mass_oldest": float(beta[:, :cfg.oldest].sum(-1).mean()),
                "top1_chance": 1.0 / t}
    for name in SENSITIVITIES:
        shares = table[[f"{name}_{j + 1}" for j in range(t)]].to_numpy()
        rho = table[f"rho_{name}"]
        per_driver = rho.groupby(table["driver_id"]).mean()
        est = mean_ci(per_driver.to_numpy(), cfg.stats)
        # what β adds over its mean profile, per driver (paired over the same decisions)
        gain = (rho - table[f"rho_profile_{name}"]).groupby(table["driver_id"]).mean()
        added = mean_ci(gain.to_numpy(), cfg.stats)
        findings[name] = {
            "mean_share_oldest_first": np.nanmean(shares, 0).tolist(),
            "mass_oldest": float(np.nanmean(shares[:, :cfg.oldest].sum(-1))),
            "rho_median": float(rho.median()),
            "rho_positive_share": float((rho > 0).mean()),
            "rho_driver_mean": est.mean, "rho_driver_ci": [est.lo, est.hi],
            "rho_mean_profile_median": float(table[f"rho_profile_{name}"].median()),
            "rho_over_profile_driver_mean": added.mean,
            "rho_over_profile_driver_ci": [added.lo, added.hi],
            "top1_agreement": float(table[f"top1_{name}"].mean()),
        }
    return findings


def plot_faithfulness(findings: dict, table: pd.DataFrame, path):
    """Mean β against the mean share of each sensitivity by position, and the distribution
    of the per-decision rank correlations."""
    from atd3_sumo.figures import new_figure, save_png

    t = findings["history_steps"]
    fig, (ax, bx) = new_figure(1, 2, figsize=(10, 3.8))
    pos = np.arange(t)
    width = 0.27
    ax.bar(pos - width, findings["mean_beta_oldest_first"], width, label="β")
    for k, (name, label) in enumerate((("occlusion", "occlusion"),
                                       ("grad_x_input", "gradient × input"))):
        ax.bar(pos + k * width, findings[name]["mean_share_oldest_first"], width,
               label=f"{label} (share)")
    ax.set_xticks(pos, [f"-{(t - 1 - j) * 0.1:.1f}" for j in pos])
    ax.set_xlabel("observation age, s (0 = current)")
    ax.set_ylabel("mean weight / share")
    ax.set_title("Where β looks and where the action is sensitive")
    ax.legend(fontsize=8)
    bins = np.linspace(-1, 1, 21)
    for name, label in (("occlusion", "occlusion"), ("grad_x_input", "gradient × input")):
        bx.hist(table[f"rho_{name}"].dropna(), bins=bins, histtype="step", lw=1.5,
                label=f"{label}: median {findings[name]['rho_median']:+.2f}")
    bx.axvline(0, color="k", lw=0.8, ls="--")
    bx.set_xlabel("Spearman ρ of β with the sensitivity, per decision")
    bx.set_ylabel("decisions")
    bx.legend(fontsize=8)
    fig.tight_layout()
    return save_png(fig, path)
