"""The control scan: the exhaustive reference behind the coverage metrics, cached per scene.

The control runs the ``control`` planner (every front bin of every true apple plus grid views on
shells around the apples' centroid, see :mod:`applenbv.planners.control`) and keeps, for every
true apple, the keys of the occupied voxels attributed to it (:func:`applenbv.metrics.
attribute_voxels`, the same rule as the episodes'). The reference depends on the scene (its TOML,
camera included), the voxel size and the :class:`~applenbv.planners.control.ControlConfig`
(which holds the control's own seed) -- and on nothing of the episode it is compared with, so
those three make the cache key (a SHA-256) and one cached reference per scene serves every
episode seed and planner. The cache is a directory of ``control-<key>.npz`` files:
``$APPLENBV_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/applenbv`` or ``~/.cache/applenbv``;
callers may pass their own directory.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import tempfile
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from applenbv.episode import Episode, EpisodeConfig, EpisodeResult, ViewCallback, ViewObserver
from applenbv.metrics import ControlReference, MapSnapshot
from applenbv.planners.control import ControlConfig
from applenbv.world.scene import Scene, scene_to_toml

#: Bump when the control's views or the attribution change (invalidates old cache files).
#: 2: attribution by the nearest true surface sample; per-planner ControlConfig in the key.
#: 3: the whole scene in the map, apple-class voxels attributed; moves planned on the truth.
#: 4: each move's path search has a budget of collision checks (the same moves on any load).
CONTROL_VERSION = 4
#: Moves the control may make (its planner stops by itself long before).
CONTROL_MAX_MOVES = 10_000


def default_cache_dir() -> Path:
    """``$APPLENBV_CACHE_DIR``, else ``$XDG_CACHE_HOME/applenbv``, else ``~/.cache/applenbv``."""
    explicit = os.environ.get("APPLENBV_CACHE_DIR")
    if explicit:
        return Path(explicit)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "applenbv"


def control_key(scene: Scene, *, voxel_size_m: float, config: ControlConfig) -> str:
    """SHA-256 of everything the control reference depends on: scene, voxel size, config."""
    payload = json.dumps(
        {
            "version": CONTROL_VERSION,
            "scene": scene_to_toml(scene),
            "voxel_size_m": float(voxel_size_m),
            "control": dataclasses.asdict(config),
        },
        sort_keys=True,
    )
    return hashlib.sha256(payload.encode("utf-8")).hexdigest()


def reference_from_result(result: EpisodeResult, key: str) -> ControlReference:
    """The control reference of a finished control episode (attributed with its truth)."""
    snap = MapSnapshot.of(result.voxel_map)
    return ControlReference(
        apple_keys=snap.apple_keys(result.ground_truth),
        n_views=result.n_moves + 1,
        key=key,
        voxel_size_m=snap.voxel_size_m,
    )


def _cache_path(cache_dir: Path, key: str) -> Path:
    return cache_dir / f"control-{key}.npz"


def load_reference(cache_dir: Path, key: str) -> ControlReference | None:
    """The cached reference for ``key``, or ``None`` (also when the file is unreadable: empty,
    truncated, not a zip archive, or missing an array), so that the caller recomputes it."""
    path = _cache_path(cache_dir, key)
    if not path.is_file():
        return None
    try:
        # Our own handle: np.load leaves the file open when it fails on a damaged archive.
        with open(path, "rb") as handle, np.load(handle) as data:
            n = int(data["n_apples"])
            keys = tuple(
                np.asarray(data[f"apple_{i}"], dtype=np.int64).reshape(-1, 3) for i in range(n)
            )
            return ControlReference(
                apple_keys=keys,
                n_views=int(data["n_views"]),
                key=key,
                voxel_size_m=float(data["voxel_size_m"]),
            )
    except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile):
        return None


def store_reference(cache_dir: Path, reference: ControlReference) -> Path:
    """Write ``reference`` to the cache atomically; returns the file."""
    cache_dir.mkdir(parents=True, exist_ok=True)
    path = _cache_path(cache_dir, reference.key)
    arrays: dict[str, Any] = {f"apple_{i}": k for i, k in enumerate(reference.apple_keys)}
    arrays["n_apples"] = np.int64(len(reference.apple_keys))
    arrays["n_views"] = np.int64(reference.n_views)
    arrays["voxel_size_m"] = np.float64(reference.voxel_size_m)
    fd, tmp = tempfile.mkstemp(dir=cache_dir, suffix=".npz.tmp")
    try:
        with os.fdopen(fd, "wb") as handle:
            np.savez(handle, **arrays)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


@contextlib.contextmanager
def _computing(cache_dir: Path, key: str) -> Iterator[None]:
    """Hold the cache's lock of ``key`` (an exclusive ``flock`` on ``control-<key>.lock``):
    two processes of a sweep that need the same reference at once compute it once, the other
    waits and then reads it. Without ``fcntl`` (not POSIX) or a writable directory it holds
    nothing: both compute, and the atomic write keeps the cache whole."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        yield
        return
    try:
        cache_dir.mkdir(parents=True, exist_ok=True)
        handle = open(_cache_path(cache_dir, key).with_suffix(".lock"), "a")  # noqa: SIM115
    except OSError:
        yield
        return
    with handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def control_reference(
    scene: Scene,
    *,
    voxel_size_m: float = 0.01,
    config: ControlConfig | None = None,
    cache_dir: str | os.PathLike[str] | None = None,
    use_cache: bool = True,
    on_view: ViewCallback | None = None,
) -> tuple[ControlReference, bool]:
    """The control reference of a scene, from the cache or by running the control.

    Parameters
    ----------
    scene : Scene
        The scene (its camera is used).
    voxel_size_m : float
        Map voxel size (m); must equal the episode's.
    config : ControlConfig, optional
        The control's grid and seed (default :class:`ControlConfig`).
    cache_dir : path-like, optional
        Cache directory (default :func:`default_cache_dir`).
    use_cache : bool
        Read and write the cache (default True).
    on_view : callable, optional
        Progress callback of the control episode.

    Returns
    -------
    tuple of (ControlReference, bool)
        The reference and whether it came from the cache.
    """
    control_config = config if config is not None else ControlConfig()
    key = control_key(scene, voxel_size_m=voxel_size_m, config=control_config)
    directory = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    if use_cache:
        cached = load_reference(directory, key)
        if cached is not None:
            return cached, True
        with _computing(directory, key):
            # another process may have written it while this one waited for the lock
            cached = load_reference(directory, key)
            if cached is not None:
                return cached, True
            return _run_control(scene, voxel_size_m, control_config, key, on_view, directory), False
    return _run_control(scene, voxel_size_m, control_config, key, on_view, None), False


def run_control(
    scene: Scene,
    *,
    voxel_size_m: float = 0.01,
    config: ControlConfig | None = None,
    on_view: ViewCallback | None = None,
    observer: ViewObserver | None = None,
) -> EpisodeResult:
    """Run the control episode of ``scene`` itself (no cache): every view it makes, its map and
    the truth (:func:`control_reference` keeps only what the metrics need).

    Parameters
    ----------
    scene : Scene
        The scene (its camera is used).
    voxel_size_m : float
        Map voxel size (m).
    config : ControlConfig, optional
        The control's grid and seed (default :class:`ControlConfig`).
    on_view : callable, optional
        Progress callback of the control episode.
    observer : callable, optional
        Called after each view with its record, its scan and the estimator (as
        :meth:`Episode.run`'s).

    Returns
    -------
    EpisodeResult
        The control episode; :func:`reference_from_result` makes its reference.
    """
    control_config = config if config is not None else ControlConfig()
    episode_config = EpisodeConfig(
        max_views=CONTROL_MAX_MOVES,
        seed=control_config.seed,
        voxel_size_m=voxel_size_m,
        keep_images=False,
        planner_config=control_config,
        planning_world="true",  # an oracle: it may plan its moves on the true world
    )
    return Episode(scene, "control", config=episode_config).run(on_view, observer=observer)


def _run_control(
    scene: Scene,
    voxel_size_m: float,
    control_config: ControlConfig,
    key: str,
    on_view: ViewCallback | None,
    cache_dir: Path | None,
) -> ControlReference:
    """Run the control episode of ``scene``; its reference, stored in ``cache_dir`` (if any)."""
    result = run_control(scene, voxel_size_m=voxel_size_m, config=control_config, on_view=on_view)
    reference = reference_from_result(result, key)
    if cache_dir is not None:
        store_reference(cache_dir, reference)
    return reference
