"""Every driver of every split scored while unseen, and whether an ensemble's spread predicts
its error.

Training drivers are scored by the member of the cross-validated ensemble that was trained
without them, validation and test drivers by the whole ensemble (no member saw them); each
drives as the unknown driver (z = 0), beside IDM-CMA calibrated on the training split (the
baseline of `atd3-sumo evaluate --driver population`, cached in the episode cache). Then,
on the validation and test drivers, the members' spread against the error, per site, and
inside and outside the box of another policy's training envelope (by default the NGSIM-only
file's).

    .venv/bin/python benchmarks/unseen_drivers.py POLICY [--cache DIR] [--sites S ...]
        [--box policies/atd3_ngsim.pt] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from atd3_sumo.data.episode_set import EpisodeSet
from atd3_sumo.data.prepare import load_split
from atd3_sumo.evaluation.unseen_drivers import site_summary, spread_vs_error, unseen_scores
from atd3_sumo.observation import HISTORY_STEPS
from atd3_sumo.policy_file import load_policy
from atd3_sumo.scoring import evaluate
from atd3_sumo.training.idm_calibration import IDMDriver, calibrate_cma_cached


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("policy", type=Path)
    ap.add_argument("--cache", type=Path, default=Path("runs/cache_all"))
    ap.add_argument("--sites", nargs="*", help="sites whose every driver is scored (default "
                    "all; the test split's drivers of every site are scored anyway)")
    ap.add_argument("--box", type=Path, default=Path("policies/atd3_ngsim.pt"),
                    help="policy whose training envelope is the box of the spread test")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    policy = load_policy(args.policy)
    splits = {s: load_split(s, args.cache) for s in ("train", "validation", "test")}
    idm = IDMDriver(calibrate_cma_cached(splits["train"], args.cache))
    rows, members = [], []
    for name, eps in splits.items():
        if args.sites and name != "test":
            eps = EpisodeSet.concat([eps.where_site(s) for s in args.sites
                                     if s in set(eps.site.tolist())])
        for r in unseen_scores(policy, eps, idm):
            rows.append({**r, "split": name})
    summary = site_summary(rows)
    print(f"{args.policy}: every driver scored while unseen (the unknown driver), RMSPE of "
          "speed against IDM-CMA on the same episodes")
    for r in rows:
        if r["site"].startswith("OpenACC"):
            print(f"  {r['site']:<17}{r['driver']:<42}{r['split']:<11}{r['scored_by']:<10}"
                  f"{100 * r['rmspe']:6.2f} %  x{r['ratio']:.2f}  collisions {r['collisions']}")
    for site, s in summary.items():
        print(f"{site:<17} {s['drivers']:4d} drivers  mean x{s['mean_ratio']:.2f}  worst "
              f"x{s['worst_ratio']:.2f} ({s['worst_driver']})  collisions {s['collisions']}")
    test = splits["test"]
    sites = {s: test.where_site(s) for s in sorted(set(test.site.tolist()))}
    bounds = policy.accel_bounds_mps2
    idm_rmspe = {s: evaluate(idm, e, HISTORY_STEPS, bounds).rmspe for s, e in sites.items()}
    print("each member alone on the test split (every training seed), RMSPE x IDM-CMA:")
    models = {f"member {k}": policy.member(k) for k in range(policy.members)}
    for name, model in {**models, f"ensemble ({policy.combine})": policy}.items():
        scored = {s: evaluate(model, e, HISTORY_STEPS, bounds) for s, e in sites.items()}
        ratios = {s: m.rmspe / idm_rmspe[s] for s, m in scored.items()}
        collisions = sum(m.collisions for m in scored.values())
        members.append({"model": name, "collisions": collisions, "x_idm_cma": ratios})
        print(f"  {name:<18}" + "  ".join(f"{site} x{r:.2f}" for site, r in ratios.items())
              + f"  collisions {collisions}")
    held_out = EpisodeSet.concat([splits["validation"], test])
    box = load_policy(args.box).envelope if args.box else None
    spread = spread_vs_error(policy, held_out, box)
    print(f"spread against error on the validation and test drivers (threshold "
          f"{spread['threshold_mps2']:.3f} m/s²):")
    for site, s in spread["sites"].items():
        line = (f"  {site:<17}{s['episodes']:4d} episodes  Spearman rho {s['spearman_rho']:+.2f}"
                f" (p {s['spearman_p']:.2g})  above threshold "
                f"{100 * s['share_above_threshold']:.2f} %")
        if box is not None:
            i, o = s["inside_box"], s["outside_box"]
            line += (f"; inside {args.box.name}'s box {i['decisions']} decisions, spread "
                     f"{i['mean_spread_mps2']:.3f}, outside {o['decisions']}, spread "
                     f"{o['mean_spread_mps2']:.3f} m/s² ({100 * o['share_above_threshold']:.1f}"
                     " % above)")
        print(line)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"rows": rows, "sites": summary, "members": members,
                                         "spread": spread},
                                        indent=1, default=float) + "\n")
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
