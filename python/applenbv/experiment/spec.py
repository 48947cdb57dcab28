"""The condition grid of an experiment: scenes, planners, views, leaf densities and seeds.

Paired design
    Every planner runs on every (scene, leaf density, seed) cell of the grid, with the same seed,
    so that two planners can be compared trial by trial (a paired test on the same scenes).

Runs and trials
    A *trial* is one condition ``(planner, views, scene, leaf_density, seed)`` and is one row of
    ``trials.csv``. A *run* is one episode that serves all the trials of a cell at once: it is
    executed with ``max(views)`` moves and the metrics are evaluated after every move (the
    episode's state after ``k`` reached moves does not depend on how many moves are allowed
    after them, so the prefix of a longer episode *is* the shorter episode, bit for bit; see
    :mod:`applenbv.experiment.runner`). So ``--views 2,3`` costs one episode per cell, not two.

Scenes (``--scenes``, comma separated)
    ``seed``                  the built-in seed scene;
    ``generated:N``           the generated canopy of seed ``N``;
    ``generated:A-B``         ``generated:A`` ... ``generated:B`` (inclusive);
    ``path/to/scene.toml``    a scene file.

Stop rule
    Every run of a sweep uses one stop rule (:class:`applenbv.episode.EpisodeConfig`'s ``stop``):
    ``"planner"`` (default; the episode runs ``max(views)`` moves unless the planner stops) or
    ``"confident"`` (it also stops once every detected apple's 95 % diameter interval is
    narrower than ``confident_width_m``). A confident stop ends the episode early: the trials of
    the view counts after it repeat its final state and say ``stop_reason = confident``, and their
    ``n_moves`` is the moves actually made. The rule is a setting of the sweep (a resumed sweep
    must use the same), so comparing stop rules takes two output directories.

Leaf density
    A generated scene ``generated:N`` under density ``d`` is
    ``generate_scene(N, leaf_density=d)`` (the apples do not depend on ``d``: the generator draws
    the apples first). Any other scene (``seed``, files) keeps its own occluders and has no
    density to vary: it runs only in the cells with density 0, and is left out of the others
    (:meth:`ExperimentSpec.runs` says so through :meth:`ExperimentSpec.skipped`).
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from applenbv.episode import DEFAULT_CONFIDENT_WIDTH_M
from applenbv.planners import PlannerConfig, RandomConfig, planner_config_type, planner_names
from applenbv.planners.options import with_options

#: The stop rules of a sweep (see the module docstring).
STOP_RULES: tuple[str, ...] = ("planner", "confident")

__all__ = [
    "DEFAULT_CONFIDENT_WIDTH_M",
    "STOP_RULES",
    "ExperimentSpec",
    "RunSpec",
    "TrialKey",
    "parse_floats",
    "parse_ints",
    "parse_scenes",
    "planner_config_for",
]

#: ``(planner, views, scene, leaf_density, seed)``: the identity of a trial (a ``trials.csv`` row).
TrialKey = tuple[str, int, str, float, int]

_GENERATED = re.compile(r"^generated:(\d+)(?:-(\d+))?$")
#: Largest leaf density the generator accepts.
MAX_LEAF_DENSITY = 3.0
#: Largest number of scenes one ``generated:A-B`` range may expand to.
MAX_RANGE = 100_000


def parse_scenes(text: str) -> tuple[str, ...]:
    """Expand a comma-separated scene list into scene specs.

    Parameters
    ----------
    text : str
        For example ``"seed,generated:0-29,my_tree.toml"``.

    Returns
    -------
    tuple of str
        One spec per scene (``"seed"``, ``"generated:N"`` or a path), duplicates removed, in
        the order given.

    Raises
    ------
    ValueError
        If the list is empty, a ``generated:`` item is malformed or its range is reversed, or a
        file does not exist.
    """
    specs: list[str] = []
    items = [item.strip() for item in text.split(",")]
    if not text.strip() or any(not item for item in items):
        raise ValueError(
            f"scenes: expected a comma-separated list of seed, generated:N, generated:A-B, "
            f"suite:NAME, suite:NAME/I or FILE.toml, got {text!r}"
        )
    for item in items:
        if item == "seed":
            specs.append(item)
            continue
        if item.startswith("suite:"):
            # deferred: applenbv.world loads PyBullet, needed only when a suite is named
            from applenbv.world.specs import expand_scene_spec

            try:
                specs.extend(expand_scene_spec(item))
            except ValueError as exc:
                raise ValueError(f"scenes: {exc}") from None
            continue
        if item.startswith("generated:"):
            match = _GENERATED.match(item)
            if match is None:
                raise ValueError(
                    f"scenes: {item!r} is not generated:N or generated:A-B with integers A <= B"
                )
            first = int(match.group(1))
            last = int(match.group(2)) if match.group(2) is not None else first
            if last < first or last - first >= MAX_RANGE:
                raise ValueError(
                    f"scenes: {item!r} needs A <= B and at most {MAX_RANGE} scenes in the range"
                )
            specs.extend(f"generated:{n}" for n in range(first, last + 1))
            continue
        if not Path(item).is_file():
            raise ValueError(
                f"scenes: {item!r} is not 'seed', not 'generated:N[-M]' and no such file"
            )
        specs.append(item)
    return tuple(dict.fromkeys(specs))


def parse_ints(text: str, name: str, *, minimum: int = 0) -> tuple[int, ...]:
    """Parse a comma-separated list of integers ``>= minimum`` (sorted, duplicates removed).

    Raises
    ------
    ValueError
        Naming ``name`` and the bad item.
    """
    values: list[int] = []
    for item in text.split(","):
        try:
            value = int(item.strip())
        except ValueError:
            raise ValueError(
                f"{name}: expected comma-separated integers >= {minimum}, got {item.strip()!r}"
            ) from None
        if value < minimum:
            raise ValueError(f"{name}: expected comma-separated integers >= {minimum}, got {value}")
        values.append(value)
    return tuple(sorted(set(values)))


def parse_floats(text: str, name: str) -> tuple[float, ...]:
    """Parse a comma-separated list of finite non-negative numbers (sorted, no duplicates).

    Raises
    ------
    ValueError
        Naming ``name`` and the bad item.
    """
    values: list[float] = []
    for item in text.split(","):
        try:
            value = float(item.strip())
        except ValueError:
            raise ValueError(
                f"{name}: expected comma-separated non-negative numbers, got {item.strip()!r}"
            ) from None
        if not (math.isfinite(value) and value >= 0.0):
            raise ValueError(
                f"{name}: expected comma-separated non-negative numbers, got {item.strip()!r}"
            )
        values.append(value)
    return tuple(sorted(set(values)))


def planner_config_for(
    planner: str, views: Sequence[int], options: Sequence[tuple[str, str]] = ()
) -> PlannerConfig | None:
    """The planner settings of a sweep: the defaults, with ``random`` allowed ``max(views)``,
    then ``options`` (``(key, value text)``, :func:`applenbv.planners.options.with_options`).

    Returns ``None`` (the planner's defaults) for every planner but ``random`` when there are no
    options.

    Raises
    ------
    ValueError
        If an option names no setting of the planner's config or its value is rejected.
    """
    config: PlannerConfig | None = None
    config_type = planner_config_type(planner)
    if config_type is RandomConfig:
        default = RandomConfig()
        most = max(views) if views else 0
        config = default if most <= default.moves else dataclasses.replace(default, moves=most)
    if not options:
        return config
    return with_options(config if config is not None else config_type(), options)


def is_generated(scene: str) -> bool:
    """Whether a scene spec is ``generated:N`` (the only kind whose leaf density can vary)."""
    return _GENERATED.match(scene) is not None and "-" not in scene


@dataclass(frozen=True)
class RunSpec:
    """One episode of a sweep; it yields the trials of ``views`` for one grid cell.

    Attributes
    ----------
    planner : str
        Planner name.
    scene : str
        Scene spec (``seed``, ``generated:N`` or a path).
    leaf_density : float
        Leaf density of a generated scene (0 for the others).
    seed : int
        Seed of the world, the planner and the fitter (the same for every planner: paired).
    views : tuple of int
        The view counts whose trials this run yields (sorted); it runs ``max(views)`` moves.
    image_size : tuple of int or None
        ``(width, height)`` of the rendered images, or ``None`` for the scene's camera.
    voxel_size_m : float
        Map voxel size (m).
    use_control : bool
        Whether to compute the control reference (the coverage metrics need it).
    cache_dir : str or None
        Control cache directory (``None``: the default of :mod:`applenbv.control`).
    stop : str
        The episode's stop rule (``"planner"`` or ``"confident"``).
    confident_width_m : float
        Diameter-interval width of the confident stop (m).
    planner_options : tuple of (str, str)
        ``(key, value text)`` settings of this run's planner config
        (:func:`applenbv.planners.options.with_options`), in order; default none.
    """

    planner: str
    scene: str
    leaf_density: float
    seed: int
    views: tuple[int, ...]
    image_size: tuple[int, int] | None = None
    voxel_size_m: float = 0.01
    use_control: bool = True
    cache_dir: str | None = None
    stop: str = "planner"
    confident_width_m: float = DEFAULT_CONFIDENT_WIDTH_M
    planner_options: tuple[tuple[str, str], ...] = ()

    @property
    def max_views(self) -> int:
        """Moves the episode is allowed to make."""
        return max(self.views)

    def trial_keys(self) -> list[TrialKey]:
        """The keys of the trials this run yields."""
        return [(self.planner, v, self.scene, self.leaf_density, self.seed) for v in self.views]

    @property
    def cell(self) -> tuple[str, float, int]:
        """``(scene, leaf_density, seed)``: the cell shared by every planner of the pairing."""
        return (self.scene, self.leaf_density, self.seed)

    @property
    def label(self) -> str:
        """A short human label (progress bar, error messages)."""
        return f"{self.planner} {self.scene} d={self.leaf_density:g} seed={self.seed}"


@dataclass(frozen=True)
class ExperimentSpec:
    """The grid of a sweep.

    Attributes
    ----------
    scenes : tuple of str
        Scene specs (see :func:`parse_scenes`).
    planners : tuple of str
        Planner names (registered in :mod:`applenbv.planners`).
    views : tuple of int
        Moves after the start scan at which trials are reported (>= 0).
    leaf_densities : tuple of float
        Leaf densities of the generated scenes (default ``(0.0,)``).
    seed : int
        Base seed (default 0); repeat ``i`` uses ``seed + i``.
    repeats : int
        Seeds per cell (default 1).
    image_size : tuple of int or None
        ``(width, height)`` rendered instead of the scene camera's size (same FOV), or ``None``.
    voxel_size_m : float
        Map voxel size (m), default 0.01.
    use_control : bool
        Compute the control references (default True; the coverage metrics need them).
    cache_dir : str or None
        Control cache directory (``None``: ``$APPLENBV_CACHE_DIR`` or ``~/.cache/applenbv``).
    stop : str
        Stop rule of every episode: ``"planner"`` (default) or ``"confident"`` (module docs).
    confident_width_m : float
        Diameter-interval width of the confident stop (m), finite and ``> 0``; default
        :data:`DEFAULT_CONFIDENT_WIDTH_M`.
    planner_options : tuple of (str, str, str)
        ``(planner, key, value text)`` settings applied to a planner's config in every run of
        that planner (``--planner-option PLANNER:KEY=VALUE``, see
        :mod:`applenbv.planners.options`), in order; default none. Checked here against the
        planner's config. The control reference of the coverage metrics always uses the
        default :class:`~applenbv.planners.ControlConfig`.
    """

    scenes: tuple[str, ...]
    planners: tuple[str, ...]
    views: tuple[int, ...]
    leaf_densities: tuple[float, ...] = (0.0,)
    seed: int = 0
    repeats: int = 1
    image_size: tuple[int, int] | None = None
    voxel_size_m: float = 0.01
    use_control: bool = True
    cache_dir: str | None = None
    stop: str = "planner"
    confident_width_m: float = DEFAULT_CONFIDENT_WIDTH_M
    planner_options: tuple[tuple[str, str, str], ...] = ()

    def __post_init__(self) -> None:
        """Check the grid."""
        if not self.scenes:
            raise ValueError("scenes: at least one scene is needed")
        if not self.planners:
            raise ValueError("planners: at least one planner is needed")
        known = planner_names()
        for name in self.planners:
            if name not in known:
                raise ValueError(f"planners: unknown planner {name!r}; known: {', '.join(known)}")
        if len(set(self.planners)) != len(self.planners):
            raise ValueError(f"planners: duplicates in {self.planners}")
        if not self.views or any(isinstance(v, bool) or v < 0 for v in self.views):
            raise ValueError(f"views: expected one or more integers >= 0, got {self.views}")
        if not self.leaf_densities or any(
            not (math.isfinite(d) and 0.0 <= d <= MAX_LEAF_DENSITY) for d in self.leaf_densities
        ):
            raise ValueError(
                f"leaf_densities: expected numbers in [0, {MAX_LEAF_DENSITY:g}], "
                f"got {self.leaf_densities}"
            )
        if isinstance(self.seed, bool) or self.seed < 0:
            raise ValueError(f"seed: expected an integer >= 0, got {self.seed}")
        if self.repeats < 1:
            raise ValueError(f"repeats: expected an integer >= 1, got {self.repeats}")
        if self.image_size is not None and (len(self.image_size) != 2 or min(self.image_size) < 8):
            raise ValueError(f"image_size: expected (width, height) >= 8, got {self.image_size}")
        if not (math.isfinite(self.voxel_size_m) and self.voxel_size_m > 0.0):
            raise ValueError(f"voxel_size_m: expected a positive number, got {self.voxel_size_m}")
        if self.stop not in STOP_RULES:
            raise ValueError(f"stop: expected one of {', '.join(STOP_RULES)}, got {self.stop!r}")
        width = self.confident_width_m
        if isinstance(width, bool) or not (math.isfinite(width) and width > 0.0):
            raise ValueError(f"confident_width_m: expected a finite number > 0, got {width!r}")
        self._check_planner_options()
        object.__setattr__(self, "views", tuple(sorted(set(self.views))))
        object.__setattr__(self, "leaf_densities", tuple(sorted(set(self.leaf_densities))))

    def _check_planner_options(self) -> None:
        options = tuple(tuple(o) for o in self.planner_options)
        seen: set[tuple[str, str]] = set()
        for option in options:
            if len(option) != 3 or not all(isinstance(part, str) and part for part in option):
                raise ValueError(
                    f"planner_options: expected (planner, key, value) strings, got {option!r}"
                )
            planner, key, _ = option
            if planner not in self.planners:
                raise ValueError(
                    f"planner_options: {planner!r} is not one of the planners of this sweep "
                    f"({', '.join(self.planners)})"
                )
            if (planner, key) in seen:
                raise ValueError(f"planner_options: {planner}:{key} is given twice")
            seen.add((planner, key))
        object.__setattr__(self, "planner_options", options)
        for planner in self.planners:
            # raises ValueError naming the option when the planner's config rejects it
            planner_config_for(planner, self.views, self.options_of(planner))

    def options_of(self, planner: str) -> tuple[tuple[str, str], ...]:
        """The ``(key, value text)`` options of ``planner``, in order."""
        return tuple((key, value) for name, key, value in self.planner_options if name == planner)

    @property
    def seeds(self) -> tuple[int, ...]:
        """The seeds of the cells: ``seed .. seed + repeats - 1``."""
        return tuple(range(self.seed, self.seed + self.repeats))

    def cells(self) -> list[tuple[str, float, int]]:
        """Every ``(scene, leaf_density, seed)`` cell that is run (see the module docstring)."""
        out: list[tuple[str, float, int]] = []
        for scene in self.scenes:
            for density in self.leaf_densities:
                if density != 0.0 and not is_generated(scene):
                    continue
                out.extend((scene, density, seed) for seed in self.seeds)
        return out

    def skipped(self) -> list[tuple[str, float]]:
        """``(scene, leaf_density)`` pairs left out because the scene is not generated."""
        return [
            (scene, density)
            for scene in self.scenes
            for density in self.leaf_densities
            if density != 0.0 and not is_generated(scene)
        ]

    def runs(self) -> list[RunSpec]:
        """One run per planner and cell, cell-major so that pairs finish close together."""
        return [
            RunSpec(
                planner=planner,
                scene=scene,
                leaf_density=density,
                seed=seed,
                views=self.views,
                image_size=self.image_size,
                voxel_size_m=self.voxel_size_m,
                use_control=self.use_control,
                cache_dir=self.cache_dir,
                stop=self.stop,
                confident_width_m=self.confident_width_m,
                planner_options=self.options_of(planner),
            )
            for scene, density, seed in self.cells()
            for planner in self.planners
        ]

    def settings(self) -> dict[str, object]:
        """The settings a resumed sweep must share with the one it resumes (not the grid);
        ``planner_options`` only when there are some (so that sweeps written before the option
        existed resume)."""
        settings: dict[str, object] = {
            "image_size": None if self.image_size is None else list(self.image_size),
            "voxel_size_m": self.voxel_size_m,
            "use_control": self.use_control,
            "stop": self.stop,
            "confident_width_m": self.confident_width_m,
        }
        if self.planner_options:
            settings["planner_options"] = [list(option) for option in self.planner_options]
        return settings
