"""Who is driving, inferred two ways: an encoder against the gradient fit of z.

The personal protocol (:mod:`atd3_sumo.evaluation.driver_protocols`) observes the first K s
of each test episode and infers the driver vector z from them. The package does it by
gradient, the actor frozen (:func:`~atd3_sumo.training.driver_fit.fit_driver_vectors`).
This script measures the alternative: an encoder (a GRU over the K s of normalised
observations and accelerations, then a linear layer to z), trained to regress the
auto-decoded z of each training driver from windows of K s of that driver's own driving
(every recorded row, windows every 10 rows), and scored on exactly the personal protocol's
steps beside the gradient fit.

    .venv/bin/python benchmarks/driver_encoder.py POLICY [--observe-s 10] [--updates 1500]
        [--json runs/driver_encoder.json]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch


class Encoder(torch.nn.Module):
    """K s of (normalised observation, acceleration / 3 m/s²) -> z."""

    def __init__(self, dim: int, hidden: int = 32):
        super().__init__()
        self.gru = torch.nn.GRU(4, hidden, batch_first=True)
        self.out = torch.nn.Linear(hidden, dim)

    def forward(self, x):
        _, h = self.gru(x)
        return self.out(h[-1])


def encoder_inputs(policy, speed, leader, gap, accel) -> torch.Tensor:
    """(N, K, 4) float32 inputs of the encoder, from SI arrays (N, K)."""
    from atd3_sumo.observation import make_observation

    obs = policy.normalizer(make_observation(speed, leader, gap))
    return torch.from_numpy(np.concatenate([obs, (np.asarray(accel) / 3.0)[..., None]],
                                           axis=-1).astype(np.float32))


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("policy", type=Path)
    ap.add_argument("--observe-s", type=float, default=10.0)
    ap.add_argument("--updates", type=int, default=1500)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path, default=Path("runs") / "driver_encoder.json")
    args = ap.parse_args(argv)

    from atd3_sumo.data.paths import default_cache_dir
    from atd3_sumo.data.prepare import load_split
    from atd3_sumo.data.windows import split_windows
    from atd3_sumo.evaluation.driver_protocols import (
        ProtocolConfig,
        format_protocol_table,
        personal_protocol,
        protocol_table,
        score_runs,
    )
    from atd3_sumo.observation import warmup_steps
    from atd3_sumo.policy_file import load_policy
    from atd3_sumo.training.idm_calibration import calibrate_cma_cached

    torch.manual_seed(args.seed)
    torch.set_num_threads(1)
    policy = load_policy(args.policy)
    if policy.drivers is None:
        raise SystemExit(f"{args.policy} is not a driver-conditioned policy")
    test, train = load_split("test"), load_split("train")
    k = int(round(args.observe_s / test.dt_s))
    start = time.perf_counter()
    w = split_windows("train", k, 10)
    x = encoder_inputs(policy, w.speed_mps, w.leader_speed_mps, w.gap_m, w.accel_mps2)
    target = torch.from_numpy(np.stack([policy.drivers.vector(d) for d in w.driver_id]))
    encoder = Encoder(policy.driver_dim)
    optimiser = torch.optim.Adam(encoder.parameters(), lr=3e-3)
    for _ in range(args.updates):
        pick = torch.randint(len(x), (256,))
        loss = ((encoder(x[pick]) - target[pick]) ** 2).mean()
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    with torch.no_grad():
        fit_mse = float(((encoder(x) - target) ** 2).mean())
    train_s = time.perf_counter() - start
    T = warmup_steps(policy.history_steps)
    idm = calibrate_cma_cached(train, default_cache_dir())
    rows = personal_protocol(policy, test, idm, ProtocolConfig(observe_s=args.observe_s))
    observed, scored = test.steps(0, k), test.steps(k - T)
    with torch.no_grad():
        z = encoder(encoder_inputs(policy, observed.speed_mps, observed.leader_speed_mps,
                                   observed.gap_m, observed.accel_mps2)).numpy()
    rows.append(score_runs("personal", "ATD3-pop, z from the encoder",
                           [policy.as_drivers(z)], scored, T))
    table = protocol_table(rows)
    print(format_protocol_table(table))
    print(f"encoder: {len(x)} training windows of {k} rows, {args.updates} updates in "
          f"{train_s:.0f} s; mean squared error of z {fit_mse:.4f} (variance of the drivers' "
          f"z {float(policy.drivers.z.var(0).mean()):.4f})")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"rows": table, "encoder_z_mse": fit_mse,
                                     "drivers_z_var": float(policy.drivers.z.var(0).mean()),
                                     "train_s": train_s}, indent=2))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
