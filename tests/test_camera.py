"""The simulated RGB-D camera: config validation, depth linearisation, noise, dropout, fidelity."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pybullet as p
import pytest
from scipy.special import erf

from applenbv.world import Scene, SceneError, scene_from_toml, scene_to_toml
from applenbv.world.camera import (
    PRESET_FIELDS,
    PRESETS,
    SENSORS,
    CameraConfig,
    Frame,
    Intrinsics,
    apply_sensor_model,
    incidence_angle_rad,
    linearize_depth,
    pixels_of,
    render,
    with_sensor,
)
from applenbv.world.meshes import (
    apple_mesh_obj_path,
    icosphere,
    mesh_mean_radius,
    unit_apple_mesh,
)
from applenbv.world.perception import deproject
from applenbv.world.robot import StartPose

SMALL = CameraConfig(width=160, height=120)


@pytest.fixture
def client() -> Iterator[int]:
    cid = p.connect(p.DIRECT)
    yield cid
    p.disconnect(physicsClientId=cid)


def look_pose(position: np.ndarray, target: np.ndarray, *, roll_rad: float = 0.0) -> np.ndarray:
    """OpenCV camera pose at ``position`` looking at ``target``, rolled about the optical axis."""
    z = target - position
    z = z / np.linalg.norm(z)
    up = np.array([0.0, 0.0, 1.0])
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    c, s = math.cos(roll_rad), math.sin(roll_rad)
    x, y = c * x + s * y, -s * x + c * y
    pose = np.eye(4)
    pose[:3, :3] = np.column_stack([x, y, z])
    pose[:3, 3] = position
    return pose


def add_wall(
    client: int, distance_m: float, rgba: tuple[float, float, float, float] = (0.3, 0.5, 0.8, 1)
) -> int:
    """A 4 m x 4 m box whose front face is the plane x = distance_m."""
    half = [0.05, 2.0, 2.0]
    vis = p.createVisualShape(
        p.GEOM_BOX, halfExtents=half, rgbaColor=list(rgba), physicsClientId=client
    )
    return int(
        p.createMultiBody(
            0, -1, vis, basePosition=[distance_m + 0.05, 0, 0], physicsClientId=client
        )
    )


def add_apple(client: int, center: np.ndarray, radius: float) -> int:
    vis = p.createVisualShape(
        p.GEOM_MESH,
        fileName=apple_mesh_obj_path(),
        meshScale=[radius] * 3,
        rgbaColor=[1, 0, 0, 1],
        physicsClientId=client,
    )
    return int(p.createMultiBody(0, -1, vis, basePosition=center.tolist(), physicsClientId=client))


FORWARD_X = look_pose(np.zeros(3), np.array([1.0, 0.0, 0.0]))


# -- configuration -----------------------------------------------------------------------------


def test_defaults_match_the_seed_camera() -> None:
    cfg = CameraConfig()
    assert (cfg.width, cfg.height, cfg.hfov_deg, cfg.near_m, cfg.far_m) == (
        640,
        480,
        62.4,
        0.01,
        1.0,
    )
    assert cfg.sensor == "ideal"
    assert (cfg.axial_noise_m_per_m2, cfg.dropout, cfg.is_noisy) == (0.0, 0.0, False)
    assert cfg.mount_xyz_m == (0.0, -0.05, 0.01)  # the seed's camera.xacro
    fx, fy, cx, cy = cfg.intrinsics
    assert fx == fy
    assert fx == pytest.approx(320.0 / math.tan(math.radians(31.2)))
    assert (cx, cy) == (319.5, 239.5)


def test_d435_preset_is_valid_and_noisy() -> None:
    cfg = CameraConfig(sensor="d435")
    assert cfg.hfov_deg == pytest.approx(54.81, abs=0.01)
    assert cfg.baseline_m == 0.05
    assert cfg.depth_unit_m == 0.001
    assert cfg.min_depth_m == pytest.approx(0.1773, abs=1e-4)
    assert cfg.axial_noise_m_per_m2 == pytest.approx(0.08 / (446.80 * 0.05), rel=1e-4)
    assert 0.0 < cfg.dropout < 0.05
    assert cfg.is_noisy


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"width": 0}, "width"),
        ({"height": 2.5}, "height"),
        ({"hfov_deg": 0.0}, "hfov_deg"),
        ({"hfov_deg": float("nan")}, "hfov_deg"),
        ({"near_m": -0.1}, "near_m"),
        ({"far_m": 0.005}, "far_m"),
        ({"depth_noise_m_per_m2": -1.0}, "depth_noise_m_per_m2"),
        ({"dropout": 1.0}, "dropout"),
        ({"offset_m": -0.01}, "offset_m"),
        ({"offset_m": 0.05, "mount_xyz_m": (0.0, 0.0, 0.05)}, "offset_m"),
        ({"sensor": "kinect"}, "sensor"),
        ({"subpixel_px": 0.08}, "baseline_m"),
        ({"sensor": "d435", "baseline_m": -0.05}, "baseline_m"),
        ({"depth_width_px": 848.0}, "depth_width_px"),
        ({"depth_unit_m": 0.5}, "depth_unit_m"),
        ({"min_depth_m": 2.0}, "min_depth_m"),
        ({"lateral_noise_px": -0.1}, "lateral_noise_px"),
        ({"flying_pixel_band_px": 17}, "flying_pixel_band_px"),
        ({"flying_pixel_probability": 1.5}, "flying_pixel_probability"),
        ({"flying_pixel_min_jump_m": 0.0}, "flying_pixel_min_jump_m"),
        ({"grazing_dropout_start_deg": 95.0}, "grazing_dropout_start_deg"),
        (
            {"grazing_dropout_start_deg": 70.0, "grazing_dropout_end_deg": 60.0},
            "grazing_dropout_end_deg",
        ),
        ({"dark_dropout": -0.2}, "dark_dropout"),
        ({"mount_xyz_m": (0.0, 0.05)}, "mount_xyz_m"),
        ({"mount_xyz_m": (0.0, 0.0, 0.6)}, "mount_xyz_m"),
        ({"mount_rpy_deg": (0.0, float("nan"), 0.0)}, "mount_rpy_deg"),
    ],
)
def test_bad_config_values_name_the_field(kwargs: dict[str, object], field: str) -> None:
    with pytest.raises(ValueError, match=rf"CameraConfig\.{field}"):
        CameraConfig(**kwargs)  # type: ignore[arg-type]


def test_noise_without_rng_is_rejected(client: int) -> None:
    with pytest.raises(ValueError, match="rng is required"):
        render(client, FORWARD_X, CameraConfig(width=32, height=24, dropout=0.1))


def test_bad_pose_is_rejected(client: int) -> None:
    bad = np.eye(4)
    bad[0, 0] = 2.0
    with pytest.raises(ValueError, match="rotation"):
        render(client, bad, SMALL)
    with pytest.raises(ValueError, match=r"shape \(4, 4\)"):
        render(client, np.eye(3), SMALL)


# -- depth -------------------------------------------------------------------------------------


def test_linearize_depth_inverts_the_opengl_depth_buffer() -> None:
    """The formula inverts OpenGL's z-buffer mapping exactly (to float32 rounding)."""
    near, far = 0.01, 1.0
    z = np.linspace(0.02, 0.99, 50)
    ndc = (far + near) / (far - near) - 2.0 * far * near / ((far - near) * z)
    buffer = ((ndc + 1.0) / 2.0).astype(np.float32)
    out = linearize_depth(buffer, near_m=near, far_m=far)
    np.testing.assert_allclose(out, z, rtol=2e-5)
    assert np.isnan(linearize_depth(np.ones(3, dtype=np.float32), near_m=near, far_m=far)).all()


@pytest.mark.parametrize("distance_m", [0.1, 0.35, 0.6, 0.95])
def test_depth_of_a_frontal_plane_is_its_distance(client: int, distance_m: float) -> None:
    """z-depth (not range) is constant over a plane perpendicular to the optical axis."""
    add_wall(client, distance_m)
    frame = render(client, FORWARD_X, SMALL)
    assert np.isfinite(frame.depth_m).all()
    np.testing.assert_allclose(frame.depth_m, distance_m, atol=2e-5 + 2e-6 * distance_m**2 * 100)


def test_depth_of_a_tilted_plane_deprojects_onto_the_plane(client: int) -> None:
    """Deprojected pixels of a wall seen obliquely lie on the wall's plane x = 0.5."""
    add_wall(client, 0.5)
    pose = look_pose(np.array([0.1, 0.2, 0.1]), np.array([0.5, -0.1, 0.0]), roll_rad=0.4)
    frame = render(client, pose, SMALL)
    points = deproject(frame, np.ones(frame.depth_m.shape, dtype=bool))
    # the far corner of the view is beyond far_m = 1 m, the rest hits the wall
    assert 0.9 * frame.depth_m.size < len(points) < frame.depth_m.size
    np.testing.assert_allclose(points[:, 0], 0.5, atol=5e-5)


def test_nothing_hit_is_nan_and_background(client: int) -> None:
    add_apple(client, np.array([0.5, 0.0, 0.0]), 0.04)
    frame = render(client, FORWARD_X, SMALL)
    background = frame.segmentation == -1
    assert 0 < background.sum() < background.size
    assert np.isnan(frame.depth_m[background]).all()
    assert np.isfinite(frame.depth_m[~background]).all()


def test_objects_beyond_far_are_not_seen(client: int) -> None:
    add_wall(client, 0.7)
    frame = render(client, FORWARD_X, CameraConfig(width=32, height=24, far_m=0.6))
    assert np.isnan(frame.depth_m).all()
    assert (frame.segmentation == -1).all()


def test_image_axes_follow_the_opencv_convention(client: int) -> None:
    """An object at camera +x appears right of centre, one at camera +y below it."""
    right = add_apple(client, np.array([0.5, -0.15, 0.0]), 0.03)  # camera +x = world -y
    below = add_apple(client, np.array([0.5, 0.0, -0.12]), 0.03)  # camera +y = world -z
    frame = render(client, FORWARD_X, SMALL)
    _, cx, cy = frame.intrinsics.fx, frame.intrinsics.cx, frame.intrinsics.cy
    v, u = np.nonzero(frame.segmentation == right)
    assert u.min() > cx
    assert abs(v.mean() - cy) < 2.0
    v, u = np.nonzero(frame.segmentation == below)
    assert v.min() > cy
    assert abs(u.mean() - cx) < 2.0


# -- noise and dropout -------------------------------------------------------------------------


@pytest.mark.parametrize("distance_m", [0.4, 0.8])
def test_depth_noise_sigma_grows_with_z_squared(client: int, distance_m: float) -> None:
    k = 0.01
    add_wall(client, distance_m)
    cfg = CameraConfig(width=160, height=120, depth_noise_m_per_m2=k)
    frame = render(client, FORWARD_X, cfg, rng=np.random.default_rng(3))
    err = frame.depth_m.astype(np.float64) - distance_m
    sigma = k * distance_m**2
    assert abs(err.mean()) < 4.0 * sigma / math.sqrt(err.size)
    assert err.std() == pytest.approx(sigma, rel=0.03)


def test_dropout_fraction_matches(client: int) -> None:
    add_wall(client, 0.5)
    cfg = CameraConfig(width=160, height=120, dropout=0.1)
    frame = render(client, FORWARD_X, cfg, rng=np.random.default_rng(5))
    dropped = np.isnan(frame.depth_m).mean()
    assert dropped == pytest.approx(0.1, abs=0.01)
    # dropout touches depth only
    assert (frame.segmentation != -1).all()


def test_noise_and_dropout_are_seeded(client: int) -> None:
    add_wall(client, 0.5)
    cfg = CameraConfig(width=64, height=48, depth_noise_m_per_m2=0.01, dropout=0.05)

    def depth(seed: int) -> np.ndarray:
        return render(client, FORWARD_X, cfg, rng=np.random.default_rng(seed)).depth_m

    np.testing.assert_array_equal(depth(7), depth(7))
    assert not np.array_equal(depth(7), depth(8), equal_nan=True)


# -- apple rendering fidelity ------------------------------------------------------------------


def test_apple_mesh_has_unit_mean_radius() -> None:
    """The outward scaling removes the inscribed polyhedron's inward bias."""
    vertices, faces = unit_apple_mesh()
    assert mesh_mean_radius(vertices, faces, samples_per_edge=24) == pytest.approx(1.0, abs=1e-6)
    raw_vertices, raw_faces = icosphere(5)
    assert mesh_mean_radius(raw_vertices, raw_faces) < 1.0 - 1e-4  # the bias it corrects
    radii = np.linalg.norm(vertices, axis=1)
    assert radii.min() == pytest.approx(radii.max())  # vertices on a sphere, just outside 1
    assert 1.0 < radii.min() < 1.001


def _radial_errors(frame: Frame, body: int, center: np.ndarray, radius: float) -> np.ndarray:
    points = deproject(frame, frame.segmentation == body)
    return np.asarray(np.linalg.norm(points - center, axis=1) - radius)


@pytest.mark.parametrize("radius_m", [0.03, 0.04, 0.05])
def test_rendered_apples_are_true_spheres(client: int, radius_m: float) -> None:
    """Noiseless deprojected apple pixels: |mean radial bias| <= 0.05 mm, median |err| <= 0.3 mm.

    Full 640x480 frames, apples at 0.2-0.8 m, off-axis and with the camera rolled.
    """
    rng = np.random.default_rng(int(radius_m * 1000))
    cfg = CameraConfig()
    for distance_m in (0.2, 0.4, 0.6, 0.8):
        center = rng.uniform(-0.3, 0.3, size=3)
        body = add_apple(client, center, radius_m)
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        position = center - distance_m * direction
        # aim a little off the apple so it is off-axis in the image
        aim = center + rng.uniform(-0.15, 0.15, size=3) * distance_m * 0.5
        pose = look_pose(position, aim, roll_rad=float(rng.uniform(-math.pi, math.pi)))
        frame = render(client, pose, cfg)
        err = _radial_errors(frame, body, center, radius_m)
        assert len(err) > 1000, (distance_m, len(err))
        assert abs(err.mean()) <= 0.05e-3, (distance_m, err.mean())
        assert np.median(np.abs(err)) <= 0.3e-3, (distance_m, np.median(np.abs(err)))
        p.removeBody(body, physicsClientId=client)


def test_builtin_sphere_is_biased_and_the_mesh_is_not(client: int) -> None:
    """Why the mesh exists: PyBullet's GEOM_SPHERE renders ~2 mm too small at r = 45 mm."""
    center = np.array([0.5, 0.02, 0.01])
    vis = p.createVisualShape(
        p.GEOM_SPHERE, radius=0.045, rgbaColor=[1, 0, 0, 1], physicsClientId=client
    )
    sphere = p.createMultiBody(0, -1, vis, basePosition=center.tolist(), physicsClientId=client)
    frame = render(client, FORWARD_X, CameraConfig())
    assert _radial_errors(frame, sphere, center, 0.045).mean() < -1e-3
    p.removeBody(sphere, physicsClientId=client)
    mesh = add_apple(client, center, 0.045)
    frame = render(client, FORWARD_X, CameraConfig())
    assert abs(_radial_errors(frame, mesh, center, 0.045).mean()) < 0.05e-3


def test_icosphere_is_a_closed_outward_unit_mesh() -> None:
    vertices, faces = icosphere(4)
    assert (len(vertices), len(faces)) == (2562, 5120)
    np.testing.assert_allclose(np.linalg.norm(vertices, axis=1), 1.0)
    a, b, c = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    normals = np.cross(b - a, c - a)
    assert np.all(np.einsum("ij,ij->i", normals, a + b + c) > 0.0)  # wound outward
    edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert np.all(counts == 2)  # closed, manifold
    with pytest.raises(ValueError, match="subdivisions"):
        icosphere(9)


# -- sensor presets ----------------------------------------------------------------------------

# Datasheet numbers, written independently of the module: depth imager 848 px wide at 87° HFOV.
_F_DEPTH_PX = 424.0 / math.tan(math.radians(43.5))
_BASELINE_M = {"d435": 0.050, "d405": 0.018}
_UNIT_M = {"d435": 0.001, "d405": 0.0001}


def test_presets_follow_the_datasheets() -> None:
    """sigma_z = z²·0.08/(f·B) with the depth imager's f at 848 px; units, minimum ranges."""
    for name in ("d435", "d405"):
        cfg = CameraConfig(sensor=name)
        for z in (0.3, 0.5, 0.8):
            expected = z * z * 0.08 / (_F_DEPTH_PX * _BASELINE_M[name])
            assert cfg.axial_sigma_m(z) == pytest.approx(expected, rel=1e-9)
        assert cfg.depth_unit_m == _UNIT_M[name]
    assert CameraConfig(sensor="d435").min_depth_m == pytest.approx(_F_DEPTH_PX * 0.05 / 126)
    assert CameraConfig(sensor="d405").min_depth_m == 0.07
    ideal = CameraConfig(sensor="ideal")
    assert ideal == CameraConfig()
    assert not ideal.is_noisy
    assert (ideal.axial_noise_m_per_m2, ideal.depth_unit_m, ideal.min_depth_m) == (0.0, 0.0, 0.0)
    assert set(PRESETS) == set(SENSORS)
    assert all(set(PRESETS[n]) == set(PRESET_FIELDS) for n in SENSORS)


def test_explicit_fields_override_the_preset() -> None:
    """Unset fields take the preset's value; a given one wins; depth_noise overrides the formula."""
    cfg = CameraConfig(sensor="d435", dropout=0.0, width=320, height=240)
    assert (cfg.dropout, cfg.width, cfg.height) == (0.0, 320, 240)
    assert cfg.baseline_m == 0.05
    assert cfg.lateral_noise_px == PRESETS["d435"]["lateral_noise_px"]
    assert CameraConfig(sensor="d435", depth_noise_m_per_m2=0.01).axial_sigma_m(0.5) == 0.0025
    wider = CameraConfig(sensor="d435", baseline_m=0.095)  # a D455-like baseline
    assert wider.axial_sigma_m(0.5) == pytest.approx(0.25 * 0.08 / (_F_DEPTH_PX * 0.095))


def test_with_sensor_switches_the_preset_and_keeps_overrides() -> None:
    """with_sensor: preset fields follow the new preset unless they overrode the old one; the
    clips and the mount are the scene's and stay."""
    base = CameraConfig(width=320, height=240, far_m=1.5, mount_xyz_m=(0.0, 0.0, 0.05))
    d405 = with_sensor(base, "d405")
    assert d405.sensor == "d405"
    assert (d405.width, d405.height, d405.far_m, d405.mount_xyz_m) == (
        320,
        240,
        1.5,
        (0.0, 0.0, 0.05),
    )
    assert (d405.baseline_m, d405.depth_unit_m, d405.min_depth_m) == (0.018, 0.0001, 0.07)
    assert d405.hfov_deg == PRESETS["d405"]["hfov_deg"]
    assert with_sensor(d405, "ideal") == base
    assert with_sensor(CameraConfig(), "d435") == CameraConfig(sensor="d435")
    with pytest.raises(ValueError, match="sensor must be one of"):
        with_sensor(base, "d455")


def _quantised_sigma(sigma: float, unit: float, z_true: np.ndarray) -> float:
    """Standard deviation of round((z + N(0, sigma²)) / unit)·unit over pixels of true depth z.

    Exact sum over the quantisation cells (Gaussian CDF) for each distinct true depth, combined
    over the pixels by the law of total variance.
    """
    values, counts = np.unique(z_true, return_counts=True)
    half_width = math.ceil(8.0 * sigma / unit) + 2
    cells = (np.round(values / unit)[:, None] + np.arange(-half_width, half_width + 1)) * unit
    scale = sigma * math.sqrt(2.0)
    prob = 0.5 * (
        erf((cells + unit / 2 - values[:, None]) / scale)
        - erf((cells - unit / 2 - values[:, None]) / scale)
    )
    assert np.allclose(prob.sum(axis=1), 1.0)
    mean = (prob * cells).sum(axis=1)
    var = (prob * cells**2).sum(axis=1) - mean**2
    weights = counts / counts.sum()
    total = (weights * var).sum() + (weights * (mean - (weights * mean).sum()) ** 2).sum()
    return float(np.sqrt(total))


@pytest.mark.parametrize("sensor", ["d435", "d405"])
@pytest.mark.parametrize("distance_m", [0.3, 0.5, 0.8])
def test_flat_target_sigma_matches_the_preset_formula(
    client: int, sensor: str, distance_m: float
) -> None:
    """The sigma test: a frontal wall at 0.3 / 0.5 / 0.8 m, deprojected; the spread of the points
    along the optical axis equals the preset's stereo formula (after its depth quantisation)
    within 10 %. 320x240 frames give ~75 000 points, so sigma is measured to ~0.3 %."""
    add_wall(client, distance_m)
    cfg = CameraConfig(sensor=sensor, width=320, height=240)
    ideal = render(client, FORWARD_X, CameraConfig(width=320, height=240, hfov_deg=cfg.hfov_deg))
    frame = render(client, FORWARD_X, cfg, rng=np.random.default_rng(11))
    points = deproject(frame, np.ones(frame.depth_m.shape, dtype=bool))
    assert len(points) > 0.9 * frame.depth_m.size  # only ~1 % uniform dropout
    along_axis = points[:, 0]  # FORWARD_X looks along world +x
    sigma_formula = distance_m**2 * 0.08 / (_F_DEPTH_PX * _BASELINE_M[sensor])
    z_true = ideal.depth_m[np.isfinite(frame.depth_m)].astype(np.float64)
    expected = _quantised_sigma(sigma_formula, _UNIT_M[sensor], z_true)
    assert along_axis.std() == pytest.approx(expected, rel=0.10)
    assert abs(along_axis.mean() - distance_m) < 0.1 * expected + 1e-5
    # and the same with the ideal preset: exact depth, sigma ~ 0 (depth-buffer precision only)
    ideal_points = deproject(ideal, np.ones(ideal.depth_m.shape, dtype=bool))
    assert ideal_points[:, 0].std() < 2e-5
    assert ideal_points[:, 0].std() < 0.05 * sigma_formula


def test_depth_is_quantised_to_the_depth_unit(client: int) -> None:
    """Every D435 depth is a whole number of millimetres, every D405 depth of 0.1 mm."""
    add_wall(client, 0.6)
    add_apple(client, np.array([0.45, 0.02, 0.0]), 0.04)
    for sensor, unit in _UNIT_M.items():
        cfg = CameraConfig(sensor=sensor, width=160, height=120)
        depth = render(client, FORWARD_X, cfg, rng=np.random.default_rng(2)).depth_m
        steps = depth[np.isfinite(depth)].astype(np.float64) / unit
        assert np.abs(steps - np.round(steps)).max() < 1e-3 * (1.0 / unit) * 1e-4 + 2e-3


@pytest.mark.parametrize(
    ("distance_m", "d435_valid", "d405_valid"), [(0.15, False, True), (0.06, False, False)]
)
def test_minimum_range(client: int, distance_m: float, d435_valid: bool, d405_valid: bool) -> None:
    """A target closer than the preset's minimum range gives no depth at all."""
    add_wall(client, distance_m)
    for sensor, valid in (("d435", d435_valid), ("d405", d405_valid)):
        cfg = CameraConfig(sensor=sensor, width=80, height=60)
        depth = render(client, FORWARD_X, cfg, rng=np.random.default_rng(4)).depth_m
        fraction = float(np.isfinite(depth).mean())
        assert fraction > 0.9 if valid else fraction == 0.0, (sensor, fraction)


def _apple_in_front_of_wall(client: int) -> tuple[np.ndarray, float, float]:
    center, radius, wall_m = np.array([0.5, 0.0, 0.0]), 0.04, 0.8
    add_wall(client, wall_m)
    add_apple(client, center, radius)
    return center, radius, wall_m


def _ghosts(frame: Frame, center: np.ndarray, radius: float, wall_m: float) -> np.ndarray:
    """Points more than 1 cm off both the apple's sphere and the wall: between the two."""
    points = deproject(frame, np.ones(frame.depth_m.shape, dtype=bool))
    off_apple = np.abs(np.linalg.norm(points - center, axis=1) - radius) > 0.01
    off_wall = np.abs(points[:, 0] - wall_m) > 0.01
    return np.asarray(points[off_apple & off_wall])


def _edge_windows(depth: np.ndarray, cfg: CameraConfig) -> tuple[np.ndarray, ...]:
    """Pixels whose (2·band + 1)² window spans a depth edge, spread > 2·band·max(jump,
    z·tan 88°/fx) (an independent re-count of the module's rule): rows, cols, window min, max."""
    band, (h, w) = cfg.flying_pixel_band_px, depth.shape
    pad = np.pad(depth, band, mode="edge")
    windows = np.stack(
        [pad[dy : dy + h, dx : dx + w] for dy in range(2 * band + 1) for dx in range(2 * band + 1)]
    )
    lo, hi = windows.min(axis=0), windows.max(axis=0)
    step = np.maximum(
        cfg.flying_pixel_min_jump_m, lo * math.tan(math.radians(88.0)) / cfg.intrinsics.fx
    )
    rows, cols = np.nonzero(hi - lo > 2 * band * step)
    return rows, cols, lo[rows, cols], hi[rows, cols]


def _expected_ghosts(
    ideal: Frame, cfg: CameraConfig, center: np.ndarray, radius: float, wall_m: float
) -> tuple[int, float]:
    """Edge-window pixels, and the expected ghost count: probability times the fraction of the
    uniform mixtures z_fg + w·(z_bg - z_fg) of each that land > 1 cm off apple and wall."""
    rows, cols, lo, hi = _edge_windows(ideal.depth_m.astype(np.float64), cfg)
    fx, fy, cx, cy = cfg.intrinsics
    ray = np.stack([np.ones_like(lo), -(cols - cx) / fx, -(rows - cy) / fy], axis=1)  # FORWARD_X
    w = np.linspace(0.0, 1.0, 201)
    z = lo[:, None] + w[None, :] * (hi - lo)[:, None]
    points = ray[:, None, :] * z[..., None]
    off_apple = np.abs(np.linalg.norm(points - center, axis=2) - radius) > 0.01
    off_wall = np.abs(points[..., 0] - wall_m) > 0.01
    return len(rows), float(
        cfg.flying_pixel_probability * (off_apple & off_wall).mean(axis=1).sum()
    )


def test_flying_pixels_put_ghost_points_between_apple_and_wall(client: int) -> None:
    """An apple at 0.5 m in front of a wall at 0.8 m: flying pixels alone give the ghost count
    their rule predicts (probability times mixtures off both surfaces, summed over the edge windows)
    within 12 %; the full D435 preset gives them too; the ideal sensor and D435 without flying
    pixels give none."""
    center, radius, wall_m = _apple_in_front_of_wall(client)
    d435 = CameraConfig(sensor="d435")
    ideal_cfg = CameraConfig(hfov_deg=d435.hfov_deg)
    ideal = render(client, FORWARD_X, ideal_cfg)
    assert len(_ghosts(ideal, center, radius, wall_m)) == 0
    flying_only = CameraConfig(
        hfov_deg=d435.hfov_deg, flying_pixel_band_px=1, flying_pixel_probability=0.5
    )
    n_edge, expected = _expected_ghosts(ideal, flying_only, center, radius, wall_m)
    assert n_edge > 600
    frame = render(client, FORWARD_X, flying_only, rng=np.random.default_rng(8))
    ghosts = _ghosts(frame, center, radius, wall_m)
    assert len(ghosts) == pytest.approx(expected, rel=0.12), (len(ghosts), expected, n_edge)
    assert np.all((ghosts[:, 0] > center[0] - radius) & (ghosts[:, 0] < wall_m))
    full = render(client, FORWARD_X, d435, rng=np.random.default_rng(8))
    assert len(_ghosts(full, center, radius, wall_m)) > 0.5 * expected
    no_flying = CameraConfig(sensor="d435", flying_pixel_probability=0.0)
    quiet = render(client, FORWARD_X, no_flying, rng=np.random.default_rng(8))
    assert len(_ghosts(quiet, center, radius, wall_m)) <= 5  # axial-noise tails only


def test_lateral_noise_moves_silhouettes_without_mixing_depths(client: int) -> None:
    """Lateral noise alone: the apple's silhouette jitters, no depth between apple and wall."""
    center, radius, wall_m = _apple_in_front_of_wall(client)
    cfg = CameraConfig(width=320, height=240, lateral_noise_px=0.7)
    ideal = render(client, FORWARD_X, CameraConfig(width=320, height=240))
    frame = render(client, FORWARD_X, cfg, rng=np.random.default_rng(3))
    on_apple = ideal.depth_m < 0.6
    moved = on_apple != (frame.depth_m < 0.6)
    assert moved.sum() > 50  # rim pixels swapped between apple and wall
    assert len(_ghosts(frame, center, radius, wall_m)) == 0
    wall_only = ~on_apple & (np.abs(ideal.depth_m - frame.depth_m) < 1e-4)
    assert wall_only.sum() > 0.9 * (~on_apple).sum()  # the flat wall keeps its depth


def test_incidence_angle_of_a_frontal_plane_is_the_ray_angle(client: int) -> None:
    """On a frontal wall the normal is the optical axis: incidence = angle of the pixel's ray."""
    add_wall(client, 0.5)
    cfg = CameraConfig(width=160, height=120)
    frame = render(client, FORWARD_X, cfg)
    fx, fy, cx, cy = cfg.intrinsics
    u, v = np.meshgrid(np.arange(160), np.arange(120))
    expected = np.arctan(np.hypot((u - cx) / fx, (v - cy) / fy))
    np.testing.assert_allclose(incidence_angle_rad(frame.depth_m, cfg), expected, atol=2e-3)


def test_grazing_dropout_follows_the_incidence_angle(client: int) -> None:
    """A wall seen obliquely (median incidence ~61°) loses the depth fraction the linear
    60°-85° ramp predicts from the per-pixel angles; a frontal wall only the 1 % uniform
    dropout."""
    add_wall(client, 0.3)
    cfg = CameraConfig(sensor="d435", width=160, height=120, far_m=2.0)  # only the wall's face
    pose = look_pose(np.zeros(3), np.array([0.4, 1.0, 0.0]))  # axis 68° off the normal
    ideal = render(
        client, pose, CameraConfig(width=160, height=120, hfov_deg=cfg.hfov_deg, far_m=2.0)
    )
    angle = np.degrees(incidence_angle_rad(ideal.depth_m, cfg))
    seen = np.isfinite(ideal.depth_m) & np.isfinite(angle)
    assert 55.0 < np.median(angle[seen]) < 75.0
    p_expected = 1.0 - 0.99 * (1.0 - np.clip((angle[seen] - 60.0) / 25.0, 0.0, 1.0))
    drops = []
    for seed in range(4):
        frame = render(client, pose, cfg, rng=np.random.default_rng(seed))
        drops.append(np.isnan(frame.depth_m[seen]).mean())
    assert np.mean(drops) == pytest.approx(p_expected.mean(), abs=0.02)
    frontal = render(client, FORWARD_X, cfg, rng=np.random.default_rng(0))
    assert np.isnan(frontal.depth_m).mean() == pytest.approx(0.01, abs=0.005)


def test_dark_surfaces_drop_out(client: int) -> None:
    """A near-black wall loses depth as p = 0.9·(1 - V/0.15) of its rendered HSV value V."""
    add_wall(client, 0.5, rgba=(0.02, 0.02, 0.02, 1.0))
    cfg = CameraConfig(sensor="d435", width=160, height=120)
    frame = render(client, FORWARD_X, cfg, rng=np.random.default_rng(6))
    value = frame.rgb.max(axis=2) / 255.0
    assert value.max() < 0.05
    p_expected = 1.0 - 0.99 * (1.0 - 0.9 * np.clip(1.0 - value / 0.15, 0.0, 1.0))
    assert np.isnan(frame.depth_m).mean() == pytest.approx(p_expected.mean(), abs=0.02)
    assert np.isnan(frame.depth_m).mean() > 0.7


@pytest.mark.parametrize("sensor", ["d435", "d405"])
def test_sensor_frames_are_seeded(client: int, sensor: str) -> None:
    """Same seed, identical frames (every noise term at once: an apple's edges and a wall)."""
    _apple_in_front_of_wall(client)
    cfg = CameraConfig(sensor=sensor, width=160, height=120)

    def depth(seed: int) -> np.ndarray:
        return render(client, FORWARD_X, cfg, rng=np.random.default_rng(seed)).depth_m

    np.testing.assert_array_equal(depth(5), depth(5))
    assert not np.array_equal(depth(5), depth(6), equal_nan=True)


def test_sensor_model_rejects_mismatched_images() -> None:
    """apply_sensor_model names the argument with the wrong shape."""
    cfg = CameraConfig(sensor="d435")
    depth = np.full((12, 16), 0.5, dtype=np.float32)
    with pytest.raises(ValueError, match="rgb must have shape"):
        apply_sensor_model(depth, np.zeros((12, 15, 3), np.uint8), cfg, np.random.default_rng(0))
    with pytest.raises(ValueError, match="depth_m must have shape"):
        apply_sensor_model(depth[0], np.zeros((16, 3), np.uint8), cfg, np.random.default_rng(0))


# -- scene files ([camera] and [robot]) --------------------------------------------------------


def test_camera_and_start_round_trip_through_toml() -> None:
    """Every CameraConfig field and the start pose are written and read back exactly."""
    camera = CameraConfig(
        sensor="d435",
        width=320,
        height=240,
        dropout=0.0,
        depth_noise_m_per_m2=0.002,
        mount_xyz_m=(0.01, -0.05, 0.02),
        mount_rpy_deg=(1.0, -2.5, 3.0),
    )
    start = StartPose(camera_xyz_m=(0.3, 0.05, 0.7), camera_rpy_deg=(-90.0, 5.0, -90.0))
    scene = Scene(name="s", camera=camera, robot_start=start)
    text = scene_to_toml(scene)
    assert 'sensor = "d435"' in text
    assert "start_camera_xyz_m = [0.3, 0.05, 0.7]" in text
    back = scene_from_toml(text)
    assert back.camera == camera
    assert back.robot_start == start
    assert scene_to_toml(back) == text
    # an unset override (depth_noise_m_per_m2 = None) is left out and stays unset
    plain = scene_from_toml(scene_to_toml(Scene(name="p")))
    assert plain.camera == CameraConfig()
    assert plain.camera.depth_noise_m_per_m2 is None


def test_toml_sensor_preset_with_overrides_and_the_offset_alias() -> None:
    """[camera] sensor = "d405" takes the preset; given keys override it; wave 1's offset_m
    still reads as the on-axis mount."""
    cam = scene_from_toml('[camera]\nsensor = "d405"\nwidth = 320\n').camera
    assert cam == CameraConfig(sensor="d405", width=320)
    assert cam.height == 480
    assert cam.baseline_m == 0.018
    old = scene_from_toml("[camera]\noffset_m = 0.05\n").camera
    assert old.mount_xyz_m == (0.0, 0.0, 0.05)
    assert old.mount_rpy_deg == (0.0, 0.0, 0.0)


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ('[camera]\nsensor = "kinect"\n', "camera.sensor"),
        ("[camera]\nsensor = 435\n", "camera.sensor"),
        ("[camera]\noffset_m = 0.05\nmount_xyz_m = [0.0, 0.0, 0.05]\n", "camera.offset_m"),
        ("[camera]\nmount_xyz_m = [0.0, 0.05]\n", "camera.mount_xyz_m"),
        ("[camera]\nflying_pixel_band_px = 1.5\n", "camera.flying_pixel_band_px"),
        ("[camera]\nsubpixel_px = 0.08\n", "camera.baseline_m"),
        ("[robot]\nstart_camera_xyz_m = [0.3, 0.0]\n", "robot.start_camera_xyz_m"),
        ("[robot]\nstart_camera_xyz_m = [3.0, 0.0, 0.5]\n", "robot.start_camera_xyz_m"),
        ("[robot]\nstart_camera_rpy_deg = [0.0, 0.0]\n", "robot.start_camera_rpy_deg"),
        ("[robot]\nstart = [0.3, 0.0, 0.7]\n", "robot"),
    ],
)
def test_bad_camera_and_robot_keys_name_the_field(text: str, field: str) -> None:
    with pytest.raises(SceneError, match=field.replace(".", r"\.")):
        scene_from_toml(text, source="bad.toml")


def test_sensor_model_is_local_to_the_pixels_with_depth(client: int) -> None:
    """Working on the bounding box of the valid pixels changes nothing: an apple rendered in a
    frame with empty space around it gives the same noisy depth as the whole frame processed."""
    from applenbv.world.camera import _sensor_model

    add_apple(client, np.array([0.5, 0.05, 0.02]), 0.04)
    cfg = CameraConfig(sensor="d435", width=200, height=150)
    ideal = render(client, FORWARD_X, CameraConfig(width=200, height=150, hfov_deg=cfg.hfov_deg))
    boxed = apply_sensor_model(ideal.depth_m, ideal.rgb, cfg, np.random.default_rng(1))
    whole = _sensor_model(ideal.depth_m, ideal.rgb, cfg, np.random.default_rng(1), (0, 0))
    np.testing.assert_array_equal(boxed, whole)
    assert 0.5 * np.isfinite(ideal.depth_m).sum() < np.isfinite(boxed).sum()


def test_pixels_of_inverts_the_pixel_rays_of_deproject() -> None:
    """Every pixel of a tilted camera deprojected at its depth projects back to that pixel and
    depth; points behind the camera or off the image are not in it."""
    rng = np.random.default_rng(4)
    pose = np.eye(4)
    angle = 0.3
    pose[:3, :3] = [
        [math.cos(angle), 0.0, math.sin(angle)],
        [0.0, 1.0, 0.0],
        [-math.sin(angle), 0.0, math.cos(angle)],
    ]
    pose[:3, 3] = [0.2, -0.1, 0.7]
    depth = rng.uniform(0.3, 2.0, size=(12, 16)).astype(np.float32)
    frame = Frame(
        rgb=np.zeros((12, 16, 3), np.uint8),
        depth_m=depth,
        segmentation=np.zeros((12, 16), np.int32),
        world_from_camera=pose,
        intrinsics=Intrinsics(fx=11.0, fy=11.0, cx=7.5, cy=5.5),
    )
    points = deproject(frame, np.ones((12, 16), bool))
    pixels = pixels_of(points, pose, frame.intrinsics, depth.shape)
    rows, cols = np.nonzero(np.ones((12, 16), bool))
    assert pixels.in_image.all()
    assert pixels.u.tolist() == cols.tolist()
    assert pixels.v.tolist() == rows.tolist()
    np.testing.assert_allclose(pixels.z_m, depth[rows, cols], rtol=1e-6)
    optical_axis = pose[:3, 2]
    behind = pose[:3, 3] - optical_axis
    off_side = pose[:3, 3] + optical_axis + 10.0 * pose[:3, 0]
    # the centres of the column and the row just past the image's edges (u = 16, v = 12)
    past_column = pose[:3, :3] @ np.array([(16 - 7.5) / 11.0, 0.0, 1.0]) + pose[:3, 3]
    past_row = pose[:3, :3] @ np.array([0.0, (12 - 5.5) / 11.0, 1.0]) + pose[:3, 3]
    last_column = pose[:3, :3] @ np.array([(15 - 7.5) / 11.0, 0.0, 1.0]) + pose[:3, 3]
    outside = pixels_of(
        np.array([behind, off_side, past_column, past_row]), pose, frame.intrinsics, depth.shape
    )
    assert not outside.in_image.any()
    edge = pixels_of(last_column[None, :], pose, frame.intrinsics, depth.shape)
    assert edge.in_image.tolist() == [True]
    assert edge.u.tolist() == [15]
    assert outside.z_m[0] < 0.0
