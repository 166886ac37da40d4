"""Files written whole or not at all, with the mode a plain open or mkdir gives: a policy
file, a figure and a run's folder, under two umasks."""

from __future__ import annotations

import os
import stat

import pytest

from atd3_sumo.interrupt import staging_dir, write_atomically, write_text_atomically


@pytest.fixture(params=[0o022, 0o077])
def umask(request):
    before = os.umask(request.param)
    yield request.param
    os.umask(before)


def _mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


def test_a_file_gets_the_umasks_mode_and_replaces_the_old_one(tmp_path, umask):
    path = tmp_path / "deep" / "er" / "a.json"
    write_text_atomically(path, "old")
    assert write_text_atomically(path, "new") == path
    assert path.read_text() == "new" and _mode(path) == 0o666 & ~umask
    assert os.listdir(path.parent) == ["a.json"]  # no temporary file left


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path, umask):
    path = tmp_path / "policy.pt"
    path.write_bytes(b"kept")
    seen = []

    def half_then_fail(tmp):
        tmp.write_bytes(b"half")
        seen.append((tmp, list(tmp_path.glob("*.pt"))))
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        write_atomically(path, half_then_fail)
    assert path.read_bytes() == b"kept" and os.listdir(tmp_path) == ["policy.pt"]
    # the writer saw a hidden sibling that no glob for the file's suffix finds
    tmp, globbed = seen[0]
    assert tmp.parent == tmp_path and tmp.name.startswith(".policy.pt.")
    assert tmp.suffix == ".tmp" and globbed == [path]


def test_policy_files_and_figures_are_readable_as_their_folder(tmp_path, umask):
    import torch

    from atd3_sumo.figures import new_figure, save_png
    from atd3_sumo.models.actors import ActorSpec, build_actor
    from atd3_sumo.observation import ObsNormalizer
    from atd3_sumo.policy_file import load_policy, save_policy

    spec = ActorSpec(hidden_size=8)
    torch.manual_seed(0)
    path = tmp_path / "p.pt"
    save_policy(path, build_actor(spec), spec, ObsNormalizer.identity())
    assert _mode(path) == 0o666 & ~umask
    assert load_policy(path).spec == spec
    fig, ax = new_figure()
    ax.plot([0, 1])
    png = save_png(fig, tmp_path / "f.png")
    assert _mode(png) == 0o666 & ~umask and png.read_bytes()[:4] == b"\x89PNG"
    # a PNG whatever the name says
    assert save_png(fig, tmp_path / "diagram").read_bytes()[:4] == b"\x89PNG"
    assert sorted(os.listdir(tmp_path)) == ["diagram", "f.png", "p.pt"]


def test_a_staging_folder_is_new_hidden_and_of_the_umasks_mode(tmp_path, umask):
    out = tmp_path / "runs" / "demo"
    a, b = staging_dir(out), staging_dir(out)
    assert a != b and a.parent == b.parent == out.parent
    assert a.name.startswith(".demo.partial-") and not list(a.iterdir())
    assert _mode(a) == 0o777 & ~umask
