"""Golden tests: the shipped policies, evaluated on the prepared test split they were trained
beside, reproduce the test metrics stored in their files."""

from __future__ import annotations

from pathlib import Path

import pytest

from atd3_sumo.data.paths import default_cache_dir, default_source_dir
from atd3_sumo.data.prepare import load_split, prepare

OPENACC = Path(__file__).resolve().parents[1].parent / "shared" / "openacc"


def _compare(now, stored, where: str = "metrics") -> None:
    """Every number of ``stored`` equals ``now``, recursively through dicts and lists; floats
    to 1e-6 relative, since torch picks its kernels by the CPU's instruction set and the
    results move in the 9th digit from one CPU to the next."""
    if isinstance(stored, dict):
        assert set(now) == set(stored), where
        for key in stored:
            _compare(now[key], stored[key], f"{where}[{key!r}]")
    elif isinstance(stored, list | tuple):
        assert len(now) == len(stored), where
        for k, (a, b) in enumerate(zip(now, stored, strict=True)):
            _compare(a, b, f"{where}[{k}]")
    elif isinstance(stored, float):
        assert now == pytest.approx(stored, rel=1e-6, abs=1e-9), where
    else:
        assert now == stored, where


@pytest.mark.slow
def test_shipped_policy_reproduces_its_test_metrics(policy):
    from atd3_sumo.evaluation.report import evaluate_by_site

    try:
        train = load_split("train")
    except FileNotFoundError:
        pytest.skip(f"no prepared cache at {default_cache_dir()} (run `atd3-sumo data prepare`)")
    if train.digest() != policy.metadata.get("train_digest"):
        pytest.skip("the prepared training split is not the one the shipped policy was trained "
                    f"on (digest {train.digest()[:12]} != {policy.metadata.get('train_digest')})")
    stored = policy.metadata["test_metrics"]
    _compare(evaluate_by_site(policy, load_split("test")), stored)


@pytest.mark.slow
def test_motorway_policy_reproduces_its_test_metrics(tmp_path):
    """policies/atd3_ngsim_openacc.pt on NGSIM + OpenACC, prepared here as its card says."""
    from atd3_sumo.evaluation.report import evaluate_by_site
    from atd3_sumo.policy_file import load_policy
    from atd3_sumo.shipped import POLICY_PATH

    if not (OPENACC.is_dir() and default_source_dir().is_dir()):
        pytest.skip(f"no NGSIM or OpenACC sources at {default_source_dir()}, {OPENACC}")
    prepare([default_source_dir(), OPENACC], tmp_path)
    policy = load_policy(POLICY_PATH.with_name("atd3_ngsim_openacc.pt"))
    # the sources are the shipped ones: another digest means ingestion changed under the file
    assert load_split("train", tmp_path).digest() == policy.metadata["train_digest"]
    _compare(evaluate_by_site(policy, load_split("test", tmp_path)),
             policy.metadata["test_metrics"])
