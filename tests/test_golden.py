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


@pytest.fixture(scope="module")
def all_human_data(tmp_path_factory):
    """NGSIM + OpenACC prepared as the NGSIM + OpenACC files' cards say."""
    if not (OPENACC.is_dir() and default_source_dir().is_dir()):
        pytest.skip(f"no NGSIM or OpenACC sources at {default_source_dir()}, {OPENACC}")
    cache = tmp_path_factory.mktemp("all_human_data")
    prepare([default_source_dir(), OPENACC], cache)
    return cache


def _reproduces(policy, cache) -> None:
    from atd3_sumo.evaluation.report import evaluate_by_site

    # the sources are the shipped ones: another digest means ingestion changed under the file
    assert load_split("train", cache).digest() == policy.metadata["train_digest"]
    _compare(evaluate_by_site(policy, load_split("test", cache)),
             policy.metadata["test_metrics"])


@pytest.mark.slow
def test_shipped_policy_reproduces_its_test_metrics(policy, all_human_data):
    """The default (policies/atd3_distilled_v3.pt, the students of an ensemble on NGSIM +
    OpenACC): one batched pass of its members gives the stored metrics."""
    assert policy.members > 1 and "distillation" in policy.metadata
    _reproduces(policy, all_human_data)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["atd3_ensemble_v3.pt", "atd3_distilled_v2.pt",
                                  "atd3_ensemble_v2.pt", "atd3_distilled.pt",
                                  "atd3_ensemble.pt"])
def test_named_ensembles_reproduce_their_test_metrics(name, all_human_data):
    """The default's teacher, and the earlier defaults with their teachers."""
    from atd3_sumo.policy_file import load_policy
    from atd3_sumo.shipped import POLICY_PATH

    _reproduces(load_policy(POLICY_PATH.with_name(name)), all_human_data)


@pytest.mark.slow
def test_motorway_policy_reproduces_its_test_metrics(all_human_data):
    """policies/atd3_ngsim_openacc.pt, the named alternative of one network."""
    from atd3_sumo.policy_file import load_policy
    from atd3_sumo.shipped import POLICY_PATH

    _reproduces(load_policy(POLICY_PATH.with_name("atd3_ngsim_openacc.pt")), all_human_data)


@pytest.mark.slow
def test_ngsim_policy_reproduces_its_test_metrics():
    """policies/atd3_ngsim.pt, the NGSIM-only alternative, on the default prepared cache."""
    from atd3_sumo.policy_file import load_policy
    from atd3_sumo.shipped import POLICY_PATH

    policy = load_policy(POLICY_PATH.with_name("atd3_ngsim.pt"))
    try:
        train = load_split("train")
    except FileNotFoundError:
        pytest.skip(f"no prepared cache at {default_cache_dir()} (run `atd3-sumo data prepare`)")
    if train.digest() != policy.metadata.get("train_digest"):
        pytest.skip("the prepared training split is not the one the NGSIM policy was trained "
                    f"on (digest {train.digest()[:12]} != {policy.metadata.get('train_digest')})")
    _reproduces(policy, default_cache_dir())
