"""What the replay environments' ``data=`` names, resolved to episodes.

``data`` is one of: an :class:`~atd3_sumo.data.episode_set.EpisodeSet`; a split name
('train', 'validation', 'test') of the default prepared cache (``$ATD3_DATA_DIR``, else
data/cache; made by ``atd3-sumo data prepare``), unless a file or folder of that name
exists; a prepared cache folder (its train split); or an episode file (.npz, a split file
of a cache or :meth:`EpisodeSet.save`).
"""

from __future__ import annotations

import os
import pickle
import zipfile
from pathlib import Path

from atd3_sumo.data.config import EpisodeConfig
from atd3_sumo.data.episode_set import EpisodeSet
from atd3_sumo.data.episodes import rewindow
from atd3_sumo.data.prepare import SPLITS, load_split

DataSource = EpisodeSet | str | os.PathLike
"""An EpisodeSet, a split name of the default cache, a cache folder or an episode .npz."""


def episodes_from(data: DataSource, history: int, episode_steps: int | None = None
                  ) -> EpisodeSet:
    """The episodes ``data`` names, cut into windows of ``history + episode_steps`` rows
    when ``episode_steps`` is given (None: as prepared).

    A missing file or folder raises FileNotFoundError; anything else that names no
    episodes raises ValueError, both saying what ``data`` may be.
    """
    if isinstance(data, EpisodeSet):
        episodes = data
    elif isinstance(data, str | os.PathLike):
        path = Path(data)
        if isinstance(data, str) and data in SPLITS and not path.exists():
            episodes = load_split(data)
        elif path.is_dir():
            episodes = load_split("train", path)
        elif path.is_file():
            try:
                episodes = EpisodeSet.load(path)
            except (OSError, ValueError, pickle.UnpicklingError, zipfile.BadZipFile) as exc:
                raise ValueError(f"data={str(data)!r} is not an episode file ({exc})") from exc
        else:
            raise FileNotFoundError(f"data={str(data)!r}: no such file or folder, and not a "
                                    f"split name {SPLITS} (data is an EpisodeSet, a split "
                                    "name, a prepared cache folder or an episode .npz)")
    else:
        raise ValueError(f"data must be an EpisodeSet, a split name {SPLITS}, a prepared "
                         f"cache folder or an episode .npz file, not {type(data).__name__}")
    if len(episodes) == 0:
        raise ValueError("no episodes to replay")
    if episode_steps is not None:
        if episode_steps < 1:
            raise ValueError(f"episode_steps must be positive, got {episode_steps}")
        episodes = rewindow(episodes, EpisodeConfig(warmup_steps=history,
                                                    sim_steps=int(episode_steps)))
    return episodes
