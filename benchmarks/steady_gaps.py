"""The time gap learned drivers settle at behind a leader at constant speed.

A car-following model's equilibrium: at each ``--speed`` the leader keeps that speed and
the follower starts at it, ``--start-gap`` seconds of time gap behind (bumper to bumper),
and drives closed loop for ``--seconds``. Every driver of a driver-conditioned policy's
population drives (and its unknown driver, z = 0); a single network is one driver. The
report is the time gap each ends at: a driver with one equilibrium ends at the same gap
from every start, one that keeps what it is given ends where it started. A driver that
ends more than ``SETTLED_DV_MPS`` off the leader's speed has not settled: it is counted,
and its gap left out.

Beside it, the recorded drivers' time gaps (every split of ``--cache``) while they follow
steadily (leader within ``STEADY_DV_MPS`` of their speed, |acceleration| under
``STEADY_ACCEL_MPS2``, one sample a second) at speeds near each ``--speed``: NGSIM I-80
and US-101, and OpenACC's motorway drivers where the cache holds them. A scenario's own
headways (``benchmarks/headways.py``) also depend on its demand; these do not.

    .venv/bin/python benchmarks/steady_gaps.py POLICY [POLICY ...] [--speed 10 20 27]
        [--start-gap 0.8 1.2 2 3] [--seconds 120] [--cache DIR]
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np

from atd3_sumo.data.synthetic import synthetic_episodes
from atd3_sumo.driver_population import MEAN_DRIVER
from atd3_sumo.envs.rollout import rollout
from atd3_sumo.observation import warmup_steps
from atd3_sumo.policy_file import load_policy
from atd3_sumo.sumo.outputs.headways import HeadwayConfig, time_headways

STEADY_DV_MPS = 0.5
"""A recorded follower follows steadily while its leader is within this of its speed, m/s."""
STEADY_ACCEL_MPS2 = 0.3
"""... and its acceleration is under this in magnitude, m/s²."""
SETTLED_DV_MPS = 0.5
"""A simulated follower has settled when it ends within this of the leader's speed, m/s."""
SPEED_BAND_MPS = 2.5
"""Recorded samples within this of a probed speed count at that speed, m/s."""
REFERENCE_SITES = ("I-80", "US-101", "OpenACC motorway")


def constant_leader_episodes(n: int, speed_mps: float, time_gap_s: float, rows: int,
                             dt_s: float = 0.1):
    """``n`` identical episodes: leader and follower at ``speed_mps``, the follower
    ``time_gap_s`` behind (gap = time gap · speed, m), for ``rows`` rows."""
    speed = np.full((n, rows), speed_mps)
    return replace(synthetic_episodes(n, n_steps=rows, dt_s=dt_s), speed_mps=speed,
                   accel_mps2=np.zeros((n, rows)), leader_speed_mps=speed.copy(),
                   gap_m=np.full((n, rows), time_gap_s * speed_mps))


def steady_time_gaps(episodes, speed_mps: float) -> np.ndarray:
    """Recorded time gaps, s, while following steadily within ``SPEED_BAND_MPS`` of
    ``speed_mps`` (one sample a second per episode; a gap is read as the headway
    benchmark reads it, :func:`~atd3_sumo.sumo.outputs.headways.time_headways`)."""
    stride = max(int(round(1.0 / episodes.dt_s)), 1)
    v = episodes.speed_mps[:, ::stride]
    steady = ((np.abs(episodes.leader_speed_mps[:, ::stride] - v) < STEADY_DV_MPS)
              & (np.abs(episodes.accel_mps2[:, ::stride]) < STEADY_ACCEL_MPS2))
    band = (speed_mps - SPEED_BAND_MPS, speed_mps + SPEED_BAND_MPS)
    return time_headways(np.where(steady, episodes.gap_m[:, ::stride], np.nan), v,
                         HeadwayConfig(speed_range_mps=(max(band[0], 0.0), band[1])))


def _spread(h: np.ndarray, count: bool = False) -> str:
    """Median [10 %, 90 %] of time gaps, s (and how many with ``count``)."""
    if not len(h):
        return "no samples"
    lo, mid, hi = np.quantile(h, [0.1, 0.5, 0.9])
    return f"{mid:.2f} s [{lo:.2f}, {hi:.2f}]" + (f", n={len(h)}" if count else "")


def _settled(end: np.ndarray) -> str:
    """The settled drivers' time gaps (NaN: not settled), and how many did not settle."""
    gaps = end[np.isfinite(end)]
    text = (_spread(gaps) if len(end) > 1 else f"{gaps[0]:.2f} s") if len(gaps) else "-"
    return text + (f" ({len(end) - len(gaps)} unsettled)" if len(gaps) < len(end) else "")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("policies", nargs="+", type=Path)
    ap.add_argument("--speed", type=float, nargs="+", default=[10.0, 20.0, 27.0],
                    help="leader speeds, m/s (default 10 20 27)")
    ap.add_argument("--start-gap", type=float, nargs="+", default=[0.8, 1.2, 2.0, 3.0],
                    help="starting time gaps, s (default 0.8 1.2 2 3)")
    ap.add_argument("--seconds", type=float, default=120.0,
                    help="closed-loop driving after the warm-up, s (default 120)")
    ap.add_argument("--cache", type=Path, help="episode cache for the recorded drivers' "
                    "steady gaps (default: data/cache, NGSIM only)")
    args = ap.parse_args(argv)
    if min(args.speed) <= 0 or min(args.start_gap) <= 0 or args.seconds <= 0:
        raise SystemExit("--speed, --start-gap and --seconds must be > 0")

    from atd3_sumo.data.episode_set import EpisodeSet
    from atd3_sumo.data.prepare import load_split

    recorded = EpisodeSet.concat([load_split(s, args.cache)
                                  for s in ("train", "validation", "test")])
    print("recorded drivers, steady following (median time gap [10 %, 90 %]):")
    for site in REFERENCE_SITES:
        eps = recorded.where_site(site)
        if len(eps):
            print(f"  {site:17s}" + "".join(
                f"  at {v:4.1f} m/s: {_spread(steady_time_gaps(eps, v), True):32s}"
                for v in args.speed))
    for path in args.policies:
        policy = load_policy(path)
        history = warmup_steps(policy.history_steps)
        rows = history + int(round(args.seconds / policy.dt_s))
        if policy.drivers is None:
            drive, n, groups = policy, 1, {"the one driver": np.array([0])}
        else:
            z = np.vstack([policy.drivers.vector(MEAN_DRIVER)[None], policy.drivers.z])
            drive, n = policy.as_drivers(z), len(z)
            sites = np.asarray(policy.drivers.sites)
            groups = {"unknown driver": np.array([0])} | {
                f"{site} drivers ({int((sites == site).sum())})": 1 + np.flatnonzero(sites == site)
                for site in dict.fromkeys(sites)}
        print(f"{path}: time gap after {args.seconds:g} s behind the leader (median "
              "[10 %, 90 %] over drivers)")
        for v in args.speed:
            ends, collided = [], 0
            for h0 in args.start_gap:
                sim = rollout(drive, constant_leader_episodes(n, v, h0, rows, policy.dt_s),
                              history, policy.accel_bounds_mps2)
                settled = (np.abs(sim.speed_mps[:, -1] - v) <= SETTLED_DV_MPS) & ~sim.collided
                ends.append(np.where(settled, sim.gap_m[:, -1] / v, np.nan))
                collided += int(sim.collided.sum())
            print(f"  at {v:4.1f} m/s" + (f" ({collided} collided)" if collided else "")
                  + ", from " + " / ".join(f"{h0:g}" for h0 in args.start_gap) + " s:")
            for name, rows_of in groups.items():
                print(f"    {name:32s}" + " / ".join(_settled(end[rows_of]) for end in ends))


if __name__ == "__main__":
    main()
