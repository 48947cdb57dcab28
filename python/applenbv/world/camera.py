"""The simulated RGB-D camera: configuration, sensor presets, rendering and the depth sensor model.

Camera frame
------------
OpenCV optical convention (as everywhere in applenbv): +z forward along the optical axis, +x right
in the image, +y down. ``world_from_camera`` is the 4x4 pose of that frame in the world. PyBullet
(OpenGL) looks along -z with +y up; :func:`view_matrix` converts.

Pixels and intrinsics
---------------------
Square pixels, principal point at the image centre. Pixel ``(u, v)`` (column, row; row 0 at the
top) has its centre at integer coordinates, so ``cx = (width - 1)/2``, ``cy = (height - 1)/2`` and
``fx = fy = (width/2) / tan(hfov/2)``. The ray through pixel ``(u, v)`` is
``((u - cx)/fx, (v - cy)/fy, 1)`` in the camera frame.

Depth
-----
``Frame.depth_m`` is the *z-depth* along the optical axis (not the range along the ray), recovered
from PyBullet's non-linear depth buffer ``d ∈ [0, 1]`` as ``z = far·near / (far - (far - near)·d)``,
then passed through the sensor model below. Pixels where nothing is hit before the far plane, or
that the sensor model invalidates, are NaN. The frame is the colour image with the depth aligned to
it (what ``rs2::align`` to colour gives on a RealSense), so ``width``/``height``/``hfov_deg`` are
the colour camera's; the depth imager's own focal length enters only the noise model.

Mount
-----
``CameraConfig.flange_from_camera`` is the pose of the optical frame in the flange frame ``tool0``
(= UR's DH flange frame, +z out of the flange): ``mount_xyz_m`` then URDF roll-pitch-yaw
``mount_rpy_deg`` (``R = Rz(yaw)·Ry(pitch)·Rx(roll)``). The default is the seed's: its
``camera.xacro`` fixes ``camera_link`` on ``wrist_3_link`` at ``xyz = (0, -0.05, 0.01)`` m,
``rpy = (π/2, -π/2, 0)`` and the optical frame on ``camera_link`` at ``rpy = (-π/2, 0, -π/2)``;
with ur_description's ``wrist_3_link`` → ``tool0`` rotation (identity for the ROS 2 description
the seed vendored) that is the optical centre 1 cm in front of the flange and 5 cm off the tool
axis along tool -y, axes parallel to tool0's (looking along tool +z). ``offset_m`` (wave 1's mount,
the optical centre ``offset_m`` along tool +z on the axis) is accepted as an alias for
``mount_xyz_m = (0, 0, offset_m)``, ``mount_rpy_deg = (0, 0, 0)``.

Sensor presets
--------------
``sensor`` picks a preset for every field in :data:`PRESET_FIELDS`; each such field given
explicitly overrides the preset, the others take the preset's value. The clip planes, the mount
and ``depth_noise_m_per_m2`` belong to the scene, not to a preset. :func:`with_sensor` switches the
preset of an existing config, keeping the fields that override its old preset.

``ideal``
    Exact depth (the seed reproduction, Gazebo's noiseless depth camera): 640x480, 62.4° (the
    seed's ``horizontal_fov = 1.089`` rad), no noise, no quantisation, no minimum range, no
    flying pixels, no dropout.
``d435``
    Intel RealSense D435, depth aligned to a 640x480 colour stream.
``d405``
    Intel RealSense D405 (short-range, colour from the left depth imager), 640x480.

Depth sensor model (in this order; every random draw from the ``rng`` given to :func:`render`)
--------------------------------------------------------------------------------------------
A *depth edge* between neighbouring pixels is a depth difference of more than
``max(flying_pixel_min_jump_m, z·tan(88°)/fx)`` (``z`` the nearer depth): the second term is the
step a continuous surface makes per pixel at 88° incidence, so a steep but continuous surface is
not an edge at any resolution, while an occlusion boundary (an apple in front of a wall) is.

1. **Lateral noise**: the depth of pixel ``(u, v)`` is read at ``(u + δu, v + δv)``,
   ``δ ~ N(0, lateral_noise_px²)`` per axis: to first order (``z + z_u·δu + z_v·δv`` with the
   central-difference depth gradient) where no depth edge is within one pixel, from the nearest
   pixel ``(round(u + δu), round(v + δv))`` otherwise: silhouettes jitter (without mixing
   depths), slanted surfaces get slope-proportional noise, a frontal plane is unaffected.
2. **Flying pixels**: a pixel whose ``(2·flying_pixel_band_px + 1)²`` window spans a depth edge
   (spread of more than ``2·band`` edge thresholds; foreground ``z_fg`` = window minimum,
   background ``z_bg`` = window maximum, over valid pixels) becomes, with probability
   ``flying_pixel_probability``, ``z_fg + w·(z_bg - z_fg)`` with ``w ~ U(0, 1)``: the mixed
   foreground/background depths of a stereo matching window straddling an edge, the ghost points
   between an apple and what is behind it. Pixels with no return (NaN) are never mixed.
3. **Axial noise**: ``z += N(0, sigma_z²)``, ``sigma_z = k·z²`` with
   ``k = depth_noise_m_per_m2`` when given, else the stereo formula
   ``k = subpixel_px / (f_depth_px · baseline_m)`` (Intel's "Depth RMS error = distance² ·
   subpixel / (focal length in px · baseline)"), where
   ``f_depth_px = (depth_width_px / 2) / tan(depth_hfov_deg / 2)`` is the depth imager's focal
   length at its stream resolution.
4. **Minimum range**: pixels whose (pre-noise) depth is below ``min_depth_m`` are invalid (the
   disparity exceeds the matcher's search range).
5. **Quantisation**: ``z = round(z / depth_unit_m) · depth_unit_m`` (the 16-bit depth unit).
6. **Dropout**: each valid pixel becomes NaN with probability
   ``1 - (1 - dropout)(1 - p_grazing)(1 - p_dark)``: ``dropout`` uniform;
   ``p_grazing`` rises linearly from 0 at an incidence angle (between the ray and the local surface
   normal, from the noiseless depth) of ``grazing_dropout_start_deg`` to 1 at
   ``grazing_dropout_end_deg``; ``p_dark = dark_dropout · clip(1 - V / dark_value, 0, 1)`` with
   ``V`` the pixel's HSV value (max RGB channel / 255) — a colour-independent brightness, since the
   IR stereo pair does not see hue but does fail on dark, low-signal surfaces.

The numbers and where they come from
------------------------------------
* Stereo noise (both RealSense presets): ``subpixel_px = 0.08``, the value Intel's RealSense CTO
  recommends for the depth RMS formula ("for a well calibrated camera it could in principle be as
  low as 0.032 but it is best to use about 0.08", librealsense issue #3904); Intel's tuning guide
  ("Tuning depth cameras for best performance", Grunnet-Jepsen et al.) gives < 0.1 for a
  well-textured target. Depth stream 848x480 (the tuning guide's optimal D435 depth resolution)
  with the datasheet's 87° depth HFOV: ``f_depth_px = 446.8``.
* D435: baseline 50 mm (datasheet), so ``k = 0.08 / (446.8 · 0.050) = 3.58e-3 m/m²``:
  sigma_z = 0.32 / 0.90 / 2.29 mm at 0.3 / 0.5 / 0.8 m. Depth unit 1 mm (the D4xx default).
  Minimum range ``f_depth_px · baseline / 126`` = 0.177 m (the tuning guide's MinZ formula with
  the 126-px disparity search range; the datasheet's ≈ 0.28 m MinZ is at the maximum 1280x720
  resolution, f ≈ 640-675 px). Colour 640x480 is a 4:3 crop of the 16:9 colour imager
  (69.4° x 42.5°): HFOV = 2·atan(4/3 · tan(42.5°/2)) = 54.8° (fx ≈ 615 px, as in D435 colour
  intrinsics at 640x480).
* D405: baseline 18 mm (datasheet, D401 module), ``k = 0.08 / (446.8 · 0.018) = 9.95e-3 m/m²``:
  sigma_z = 0.90 / 2.49 / 6.37 mm at 0.3 / 0.5 / 0.8 m (about 0.5 % at 0.5 m, inside Intel's
  "< 2 % at 50 cm"); it is a close-range camera (ideal range 7-50 cm). Depth unit 0.1 mm (the
  D405's finer default depth unit). Minimum range 0.07 m (Intel's stated D405 minimum, confirmed
  by Intel support's tests in realsense-ros issue #2367; the 126-px formula gives 0.064 m).
  Colour from the left imager at 640x480, fx ≈ 382 px (realsense-ros #2367): HFOV 79.9°.
* Lateral noise 0.5 px, flying-pixel band 1 px with probability 0.5 and a 2 cm minimum jump,
  uniform dropout 1 %, grazing dropout from 60° to 85°, dark dropout below V = 0.15 rising to
  0.9: **assumed**, not vendor figures (Intel publishes none). The lateral value is of the order
  of the 0.8 px measured for the Kinect by Nguyen, Izadi & Lovell (3DIMPVT 2012); the grazing and
  dark terms follow the qualitative fill-rate behaviour in Intel's tuning guide (texture-poor,
  dark and steeply inclined surfaces lose depth). Override them per scene.

Not modelled: the stereo occlusion shadow (background pixels next to a foreground object that only
one imager sees, invalid on one side), depth bias/non-linearity, temporal correlation, the IR
projector pattern and post-processing filters.

Lighting
--------
Apples are pure red (255, 0, 0) and the rest of the scene has non-red hues, so the colour filter in
:mod:`applenbv.world.perception` only needs the renderer to keep hue. Rendering uses no shadows, no
specular term (which would add white and desaturate), ambient 0.6 and diffuse 0.4 with a headlight
(light placed behind the camera): every visible surface keeps its hue and saturation exactly, with
brightness (HSV value) between 0.6 and 1.0 of its base colour.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from types import MappingProxyType
from typing import NamedTuple

import numpy as np
import pybullet as p
from numpy.typing import NDArray

from applenbv.world.lighting import Lighting

__all__ = [
    "LIGHT_AMBIENT",
    "LIGHT_DIFFUSE",
    "PRESETS",
    "PRESET_FIELDS",
    "SEED_MOUNT_RPY_DEG",
    "SEED_MOUNT_XYZ_M",
    "SENSORS",
    "CameraConfig",
    "Frame",
    "Intrinsics",
    "Pixels",
    "apply_sensor_model",
    "incidence_angle_rad",
    "linearize_depth",
    "pixels_of",
    "projection_matrix",
    "render",
    "view_matrix",
    "with_sensor",
]

#: Ambient lighting coefficient passed to TinyRenderer.
LIGHT_AMBIENT = Lighting.ambient
#: Diffuse lighting coefficient passed to TinyRenderer.
LIGHT_DIFFUSE = Lighting.diffuse
_LIGHT_DISTANCE_M = 2.0

# OpenCV optical frame -> OpenGL camera frame: flip y and z.
_GL_FROM_CV = np.diag([1.0, -1.0, -1.0, 1.0])

Vec3 = tuple[float, float, float]

#: The seed's camera mount: optical centre in ``tool0`` (m), 1 cm in front of the flange and 5 cm
#: off the tool axis along tool -y (its ``camera.xacro``).
SEED_MOUNT_XYZ_M: Vec3 = (0.0, -0.05, 0.01)
#: The seed's mount orientation: optical axes parallel to tool0's (URDF rpy, degrees).
SEED_MOUNT_RPY_DEG: Vec3 = (0.0, 0.0, 0.0)

#: Names of the sensor presets.
SENSORS: tuple[str, ...] = ("ideal", "d435", "d405")


def _focal_px(width_px: float, hfov_deg: float) -> float:
    return (width_px / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)


# Stereo matcher's disparity search range (px) in the MinZ formula of Intel's tuning guide.
_DISPARITY_SEARCH_PX = 126.0
_REALSENSE_DEPTH_WIDTH_PX = 848
_REALSENSE_DEPTH_HFOV_DEG = 87.0
_D435_BASELINE_M = 0.050
_D405_BASELINE_M = 0.018
# D435 colour at 640x480: a 4:3 crop of the 69.4° x 42.5° colour imager.
_D435_COLOR_HFOV_DEG = 2.0 * math.degrees(math.atan(4.0 / 3.0 * math.tan(math.radians(42.5 / 2))))
# D405 colour (left imager) at 640x480, fx ≈ 382.26 px.
_D405_COLOR_HFOV_DEG = 2.0 * math.degrees(math.atan(320.0 / 382.26))

_COMMON_REALSENSE: dict[str, object] = {
    "width": 640,
    "height": 480,
    "subpixel_px": 0.08,
    "depth_hfov_deg": _REALSENSE_DEPTH_HFOV_DEG,
    "depth_width_px": _REALSENSE_DEPTH_WIDTH_PX,
    "lateral_noise_px": 0.5,
    "flying_pixel_band_px": 1,
    "flying_pixel_probability": 0.5,
    "flying_pixel_min_jump_m": 0.02,
    "dropout": 0.01,
    "grazing_dropout_start_deg": 60.0,
    "grazing_dropout_end_deg": 85.0,
    "dark_value": 0.15,
    "dark_dropout": 0.9,
}

PRESETS: Mapping[str, Mapping[str, object]] = MappingProxyType(
    {
        "ideal": MappingProxyType(
            {
                "width": 640,
                "height": 480,
                "hfov_deg": 62.4,
                "baseline_m": 0.0,
                "subpixel_px": 0.0,
                "depth_hfov_deg": 62.4,
                "depth_width_px": 640,
                "depth_unit_m": 0.0,
                "min_depth_m": 0.0,
                "lateral_noise_px": 0.0,
                "flying_pixel_band_px": 0,
                "flying_pixel_probability": 0.0,
                "flying_pixel_min_jump_m": 0.02,
                "dropout": 0.0,
                "grazing_dropout_start_deg": 90.0,
                "grazing_dropout_end_deg": 90.0,
                "dark_value": 0.0,
                "dark_dropout": 0.0,
            }
        ),
        "d435": MappingProxyType(
            {
                **_COMMON_REALSENSE,
                "hfov_deg": _D435_COLOR_HFOV_DEG,
                "baseline_m": _D435_BASELINE_M,
                "depth_unit_m": 0.001,
                "min_depth_m": _focal_px(_REALSENSE_DEPTH_WIDTH_PX, _REALSENSE_DEPTH_HFOV_DEG)
                * _D435_BASELINE_M
                / _DISPARITY_SEARCH_PX,
            }
        ),
        "d405": MappingProxyType(
            {
                **_COMMON_REALSENSE,
                "hfov_deg": _D405_COLOR_HFOV_DEG,
                "baseline_m": _D405_BASELINE_M,
                "depth_unit_m": 0.0001,
                "min_depth_m": 0.07,
            }
        ),
    }
)
"""The sensor presets: field name -> value for every field in :data:`PRESET_FIELDS` (module
docstring for the numbers and their sources)."""

#: The fields a preset sets (every other field belongs to the scene).
PRESET_FIELDS: tuple[str, ...] = tuple(PRESETS["ideal"])

_INT_FIELDS = ("width", "height", "depth_width_px", "flying_pixel_band_px")


class Intrinsics(NamedTuple):
    """Pinhole intrinsics in pixels (pixel centres at integer coordinates)."""

    fx: float
    fy: float
    cx: float
    cy: float


def _rotation_from_rpy_deg(rpy_deg: Vec3) -> NDArray[np.float64]:
    """URDF roll-pitch-yaw (degrees) to a rotation matrix, ``R = Rz(yaw) Ry(pitch) Rx(roll)``."""
    r, p_, y = (math.radians(a) for a in rpy_deg)
    cr, sr, cp, sp = math.cos(r), math.sin(r), math.cos(p_), math.sin(p_)
    cy, sy = math.cos(y), math.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ],
        dtype=np.float64,
    )


def _vec3(value: object, name: str) -> Vec3:
    if (
        not isinstance(value, list | tuple)
        or len(value) != 3
        or not all(isinstance(x, int | float) and not isinstance(x, bool) for x in value)
    ):
        raise ValueError(f"CameraConfig.{name} must be 3 numbers, got {value!r}")
    out = (float(value[0]), float(value[1]), float(value[2]))
    if not all(math.isfinite(x) for x in out):
        raise ValueError(f"CameraConfig.{name} must be finite, got {value!r}")
    return out


@dataclass(frozen=True, init=False)
class CameraConfig:
    """Configuration of the simulated wrist RGB-D camera: optics, depth sensor model and mount.

    Every argument is keyword-only. ``sensor`` picks a preset (``"ideal"``, ``"d435"``,
    ``"d405"``); each field of :data:`PRESET_FIELDS` left unset (``None``) takes the preset's
    value, a given one overrides it. See the module docstring for the model and the numbers.

    Attributes
    ----------
    sensor : str
        Preset name (default ``"ideal"``, the seed's exact depth).
    width, height : int
        Image size in pixels (all presets 640x480).
    hfov_deg : float
        Horizontal field of view of the (colour) image in degrees; the vertical FOV follows from
        the aspect ratio with square pixels (ideal 62.4, the seed's; d435 54.8; d405 79.9).
    near_m, far_m : float
        Render clip distances along the optical axis in m (defaults 0.01 and 1.0; nothing beyond
        ``far_m`` is seen). Not part of a preset.
    baseline_m : float
        Stereo baseline in m (ideal 0: no stereo noise; d435 0.050; d405 0.018).
    subpixel_px : float
        RMS disparity (subpixel) error in px of the stereo matcher (RealSense presets 0.08);
        needs ``baseline_m > 0`` when positive.
    depth_hfov_deg : float
        Horizontal field of view of the depth imager in degrees (RealSense presets 87).
    depth_width_px : int
        Width of the depth stream in px (RealSense presets 848); with ``depth_hfov_deg`` it gives
        the depth imager's focal length :attr:`depth_focal_px`.
    depth_noise_m_per_m2 : float or None
        Axial noise coefficient k in m/m² (sigma_z = k·z²) overriding the stereo formula; ``None``
        (default) uses ``subpixel_px / (depth_focal_px · baseline_m)``. Not part of a preset.
    depth_unit_m : float
        Depth quantisation step in m (0: none; d435 0.001; d405 0.0001).
    min_depth_m : float
        Minimum valid depth in m (0: none; d435 0.177; d405 0.07).
    lateral_noise_px : float
        Standard deviation of the depth sampling position in image px (RealSense 0.5).
    flying_pixel_band_px : int
        Half-width in px of the window that detects a depth edge (0: no flying pixels; 1).
    flying_pixel_probability : float
        Probability that a pixel in an edge window gets a mixed depth (0..1; RealSense 0.5).
    flying_pixel_min_jump_m : float
        Smallest depth jump in m that counts as a depth edge (module docstring), for the flying
        pixels and the continuity tests of the lateral resampling and of the surface normals
        (> 0; 0.02).
    dropout : float
        Uniform probability in [0, 1) that a valid pixel is dropped (RealSense 0.01).
    grazing_dropout_start_deg, grazing_dropout_end_deg : float
        Incidence angles in degrees where grazing dropout starts (probability 0) and reaches 1;
        ``0 <= start <= end <= 90``, ``start = 90`` disables it (ideal 90/90; RealSense 60/85).
    dark_value : float
        HSV value (0..1) below which dark-surface dropout starts (0 disables; RealSense 0.15).
    dark_dropout : float
        Dark-surface dropout probability at value 0 (0..1; RealSense 0.9).
    mount_xyz_m : tuple of 3 float
        Optical centre in the flange frame tool0 in m (default the seed's (0, -0.05, 0.01)).
    mount_rpy_deg : tuple of 3 float
        Optical frame orientation in tool0, URDF roll-pitch-yaw in degrees (default (0, 0, 0)).

    Other Parameters
    ----------------
    offset_m : float, optional
        Alias (wave 1's mount): ``mount_xyz_m = (0, 0, offset_m)``, ``mount_rpy_deg = (0, 0, 0)``;
        cannot be combined with ``mount_xyz_m``/``mount_rpy_deg``.

    Raises
    ------
    ValueError
        If any field is invalid; the message names it (``CameraConfig.<field>``).
    """

    sensor: str
    width: int
    height: int
    hfov_deg: float
    near_m: float
    far_m: float
    baseline_m: float
    subpixel_px: float
    depth_hfov_deg: float
    depth_width_px: int
    depth_noise_m_per_m2: float | None
    depth_unit_m: float
    min_depth_m: float
    lateral_noise_px: float
    flying_pixel_band_px: int
    flying_pixel_probability: float
    flying_pixel_min_jump_m: float
    dropout: float
    grazing_dropout_start_deg: float
    grazing_dropout_end_deg: float
    dark_value: float
    dark_dropout: float
    mount_xyz_m: Vec3
    mount_rpy_deg: Vec3

    def __init__(
        self,
        *,
        sensor: str = "ideal",
        width: int | None = None,
        height: int | None = None,
        hfov_deg: float | None = None,
        near_m: float = 0.01,
        far_m: float = 1.0,
        baseline_m: float | None = None,
        subpixel_px: float | None = None,
        depth_hfov_deg: float | None = None,
        depth_width_px: int | None = None,
        depth_noise_m_per_m2: float | None = None,
        depth_unit_m: float | None = None,
        min_depth_m: float | None = None,
        lateral_noise_px: float | None = None,
        flying_pixel_band_px: int | None = None,
        flying_pixel_probability: float | None = None,
        flying_pixel_min_jump_m: float | None = None,
        dropout: float | None = None,
        grazing_dropout_start_deg: float | None = None,
        grazing_dropout_end_deg: float | None = None,
        dark_value: float | None = None,
        dark_dropout: float | None = None,
        mount_xyz_m: Vec3 | None = None,
        mount_rpy_deg: Vec3 | None = None,
        offset_m: float | None = None,
    ) -> None:
        if not isinstance(sensor, str) or sensor not in SENSORS:
            raise ValueError(f"CameraConfig.sensor must be one of {list(SENSORS)}, got {sensor!r}")
        given = {
            "width": width,
            "height": height,
            "hfov_deg": hfov_deg,
            "baseline_m": baseline_m,
            "subpixel_px": subpixel_px,
            "depth_hfov_deg": depth_hfov_deg,
            "depth_width_px": depth_width_px,
            "depth_unit_m": depth_unit_m,
            "min_depth_m": min_depth_m,
            "lateral_noise_px": lateral_noise_px,
            "flying_pixel_band_px": flying_pixel_band_px,
            "flying_pixel_probability": flying_pixel_probability,
            "flying_pixel_min_jump_m": flying_pixel_min_jump_m,
            "dropout": dropout,
            "grazing_dropout_start_deg": grazing_dropout_start_deg,
            "grazing_dropout_end_deg": grazing_dropout_end_deg,
            "dark_value": dark_value,
            "dark_dropout": dark_dropout,
        }
        preset = PRESETS[sensor]
        values: dict[str, object] = {"sensor": sensor, "near_m": near_m, "far_m": far_m}
        for name in PRESET_FIELDS:
            value = given[name]
            values[name] = preset[name] if value is None else value
        values["depth_noise_m_per_m2"] = depth_noise_m_per_m2
        if offset_m is not None:
            if mount_xyz_m is not None or mount_rpy_deg is not None:
                raise ValueError(
                    "CameraConfig.offset_m is an alias of mount_xyz_m = (0, 0, offset_m) with "
                    "mount_rpy_deg = (0, 0, 0); give either offset_m or mount_xyz_m/mount_rpy_deg"
                )
            if isinstance(offset_m, bool) or not isinstance(offset_m, int | float):
                raise ValueError(f"CameraConfig.offset_m must be a number, got {offset_m!r}")
            if not (math.isfinite(offset_m) and 0.0 < offset_m <= 0.5):
                raise ValueError(f"CameraConfig.offset_m must be in (0, 0.5] m, got {offset_m!r}")
            mount_xyz_m, mount_rpy_deg = (0.0, 0.0, float(offset_m)), (0.0, 0.0, 0.0)
        values["mount_xyz_m"] = _vec3(
            SEED_MOUNT_XYZ_M if mount_xyz_m is None else mount_xyz_m, "mount_xyz_m"
        )
        values["mount_rpy_deg"] = _vec3(
            SEED_MOUNT_RPY_DEG if mount_rpy_deg is None else mount_rpy_deg, "mount_rpy_deg"
        )
        for name, item in values.items():
            if name in _INT_FIELDS:
                if isinstance(item, bool) or not isinstance(item, int):
                    raise ValueError(f"CameraConfig.{name} must be an integer, got {item!r}")
            elif name in ("sensor", "mount_xyz_m", "mount_rpy_deg") or item is None:
                pass
            else:
                if isinstance(item, bool) or not isinstance(item, int | float):
                    raise ValueError(f"CameraConfig.{name} must be a number, got {item!r}")
                if not math.isfinite(item):
                    raise ValueError(f"CameraConfig.{name} must be finite, got {item!r}")
                item = float(item)
            object.__setattr__(self, name, item)
        self._check_ranges()

    def _check_ranges(self) -> None:
        def bad(name: str, expected: str) -> ValueError:
            return ValueError(
                f"CameraConfig.{name} must be {expected}, got {getattr(self, name)!r}"
            )

        for name in ("width", "height", "depth_width_px"):
            if not 8 <= getattr(self, name) <= 8192:
                raise bad(name, "an integer in 8..8192")
        for name in ("hfov_deg", "depth_hfov_deg"):
            if not 1.0 <= getattr(self, name) <= 170.0:
                raise bad(name, "in [1, 170] degrees")
        if not self.near_m > 0.0:
            raise bad("near_m", "> 0 m")
        if not self.far_m > self.near_m:
            raise bad("far_m", f"> near_m ({self.near_m!r} m)")
        for name in ("baseline_m", "subpixel_px", "depth_unit_m", "min_depth_m"):
            if getattr(self, name) < 0.0:
                raise bad(name, ">= 0")
        if self.subpixel_px > 0.0 and self.baseline_m <= 0.0:
            raise bad(
                "baseline_m",
                f"> 0 m when subpixel_px > 0 ({self.subpixel_px!r} px; "
                "sigma_z = z²·subpixel/(f·baseline))",
            )
        if self.depth_noise_m_per_m2 is not None and self.depth_noise_m_per_m2 < 0.0:
            raise bad("depth_noise_m_per_m2", ">= 0 (or None for the stereo formula)")
        if self.depth_unit_m > 0.01:
            raise bad("depth_unit_m", "at most 0.01 m (0 disables quantisation)")
        if self.min_depth_m >= self.far_m:
            raise bad("min_depth_m", f"< far_m ({self.far_m!r} m)")
        if not 0.0 <= self.lateral_noise_px <= 5.0:
            raise bad("lateral_noise_px", "in [0, 5] px")
        if not 0 <= self.flying_pixel_band_px <= 16:
            raise bad("flying_pixel_band_px", "an integer in 0..16")
        for name in ("flying_pixel_probability", "dark_value", "dark_dropout"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise bad(name, "in [0, 1]")
        if not self.flying_pixel_min_jump_m > 0.0:
            raise bad("flying_pixel_min_jump_m", "> 0 m")
        if not 0.0 <= self.dropout < 1.0:
            raise bad("dropout", "in [0, 1)")
        if not 0.0 <= self.grazing_dropout_start_deg <= 90.0:
            raise bad("grazing_dropout_start_deg", "in [0, 90] degrees")
        if not self.grazing_dropout_start_deg <= self.grazing_dropout_end_deg <= 90.0:
            raise bad(
                "grazing_dropout_end_deg",
                f"in [grazing_dropout_start_deg ({self.grazing_dropout_start_deg!r}), 90] degrees",
            )
        if float(np.linalg.norm(self.mount_xyz_m)) > 0.5:
            raise bad("mount_xyz_m", "within 0.5 m of the flange")

    # -- derived quantities ----------------------------------------------------------------------

    @property
    def hfov_rad(self) -> float:
        """Horizontal field of view in radians."""
        return math.radians(self.hfov_deg)

    @property
    def vfov_rad(self) -> float:
        """Vertical field of view in radians (square pixels)."""
        return 2.0 * math.atan((self.height / 2.0) / self.intrinsics.fy)

    @property
    def intrinsics(self) -> Intrinsics:
        """Pinhole intrinsics consistent with :func:`render`."""
        fx = _focal_px(self.width, self.hfov_deg)
        return Intrinsics(fx, fx, (self.width - 1) / 2.0, (self.height - 1) / 2.0)

    @property
    def depth_focal_px(self) -> float:
        """Focal length of the depth imager in px at ``depth_width_px`` and ``depth_hfov_deg``."""
        return _focal_px(self.depth_width_px, self.depth_hfov_deg)

    @property
    def axial_noise_m_per_m2(self) -> float:
        """The axial noise coefficient k (m/m²) in use: sigma_z = k·z².

        ``depth_noise_m_per_m2`` when given, else ``subpixel_px / (depth_focal_px · baseline_m)``
        (0 without a baseline).
        """
        if self.depth_noise_m_per_m2 is not None:
            return self.depth_noise_m_per_m2
        if self.baseline_m <= 0.0:
            return 0.0
        return self.subpixel_px / (self.depth_focal_px * self.baseline_m)

    def axial_sigma_m(self, z_m: float) -> float:
        """Standard deviation (m) of the axial noise at z-depth ``z_m`` (before quantisation)."""
        return self.axial_noise_m_per_m2 * z_m * z_m

    @property
    def flange_from_camera(self) -> NDArray[np.float64]:
        """(4, 4) pose of the optical frame in the flange frame tool0 (the mount)."""
        pose = np.eye(4)
        pose[:3, :3] = _rotation_from_rpy_deg(self.mount_rpy_deg)
        pose[:3, 3] = self.mount_xyz_m
        return pose

    @property
    def is_noisy(self) -> bool:
        """Whether rendering draws random numbers (and so needs an ``rng``)."""
        return (
            self.axial_noise_m_per_m2 > 0.0
            or self.lateral_noise_px > 0.0
            or (self.flying_pixel_band_px > 0 and self.flying_pixel_probability > 0.0)
            or self.dropout > 0.0
            or self.grazing_dropout_start_deg < 90.0
            or (self.dark_value > 0.0 and self.dark_dropout > 0.0)
        )


def with_sensor(camera: CameraConfig, name: str) -> CameraConfig:
    """``camera`` with sensor preset ``name`` (the ``--sensor`` flag).

    Every field of :data:`PRESET_FIELDS` that equals ``camera``'s own preset value follows the new
    preset; a field that overrides the old preset keeps its value, and so do the fields outside
    the presets (clips, mount, ``depth_noise_m_per_m2``).

    Raises
    ------
    ValueError
        If ``name`` is not a preset, or the combination is invalid (message names the field).
    """
    if not isinstance(camera, CameraConfig):
        raise TypeError(f"camera must be a CameraConfig, got {type(camera).__name__}")
    if not isinstance(name, str) or name not in SENSORS:
        raise ValueError(f"sensor must be one of {list(SENSORS)}, got {name!r}")
    old, new = PRESETS[camera.sensor], PRESETS[name]
    kwargs: dict[str, object] = {f.name: getattr(camera, f.name) for f in fields(camera)}
    for key in PRESET_FIELDS:
        if kwargs[key] == old[key]:
            kwargs[key] = new[key]
    kwargs["sensor"] = name
    return CameraConfig(**kwargs)  # type: ignore[arg-type]


@dataclass(frozen=True, eq=False)
class Frame:
    """One rendered RGB-D image.

    Attributes
    ----------
    rgb : ndarray
        ``(H, W, 3)`` uint8 colour image, row 0 at the top.
    depth_m : ndarray
        ``(H, W)`` float32 z-depth along the optical axis in m; NaN where nothing was hit or the
        sensor model invalidated the pixel.
    segmentation : ndarray
        ``(H, W)`` int32 PyBullet body unique ids, -1 for background.
    world_from_camera : ndarray
        ``(4, 4)`` float64 pose of the (OpenCV optical) camera frame when the image was taken.
    intrinsics : Intrinsics
        ``(fx, fy, cx, cy)`` in pixels.
    """

    rgb: NDArray[np.uint8]
    depth_m: NDArray[np.float32]
    segmentation: NDArray[np.int32]
    world_from_camera: NDArray[np.float64]
    intrinsics: Intrinsics


def _check_pose(world_from_camera: NDArray[np.float64] | object) -> NDArray[np.float64]:
    pose = np.asarray(world_from_camera, dtype=np.float64)
    if pose.shape != (4, 4):
        raise ValueError(f"world_from_camera must have shape (4, 4), got {pose.shape}")
    if not np.all(np.isfinite(pose)):
        raise ValueError("world_from_camera must be finite")
    rot = pose[:3, :3]
    if np.abs(rot.T @ rot - np.eye(3)).max() > 1e-6 or np.linalg.det(rot) < 0.0:
        raise ValueError(
            "world_from_camera[:3, :3] must be a rotation matrix (orthonormal, det +1)"
        )
    if np.abs(pose[3] - np.array([0.0, 0.0, 0.0, 1.0])).max() > 1e-12:
        raise ValueError("world_from_camera's last row must be [0, 0, 0, 1]")
    return pose


class Pixels(NamedTuple):
    """Where world points fall in an image (:func:`pixels_of`)."""

    #: ``(N,)`` int64 column of each point's nearest pixel (0 where not :attr:`in_image`).
    u: NDArray[np.int64]
    #: ``(N,)`` int64 row of each point's nearest pixel (0 where not :attr:`in_image`).
    v: NDArray[np.int64]
    #: ``(N,)`` z-depth of each point along the optical axis (m; <= 0 behind the camera).
    z_m: NDArray[np.float64]
    #: ``(N,)`` whether the point is in front of the camera and its nearest pixel in the image.
    in_image: NDArray[np.bool_]


def pixels_of(
    points_in_world: NDArray[np.float64],
    world_from_camera: NDArray[np.float64],
    intrinsics: Intrinsics,
    image_shape: tuple[int, ...],
) -> Pixels:
    """Project ``(N, 3)`` world points into an image of ``image_shape`` ``(height, width, ...)``
    taken from ``world_from_camera`` (the inverse of the module docs' pixel ray: pixel centres at
    integer coordinates, the nearest one by rounding)."""
    points = np.asarray(points_in_world, dtype=np.float64).reshape(-1, 3)
    pose = np.asarray(world_from_camera, dtype=np.float64)
    in_camera = (points - pose[:3, 3]) @ pose[:3, :3]  # rows: R^T (p - o)
    z = in_camera[:, 2]
    safe_z = np.where(z > 0.0, z, 1.0)
    u = np.rint(intrinsics.fx * in_camera[:, 0] / safe_z + intrinsics.cx)
    v = np.rint(intrinsics.fy * in_camera[:, 1] / safe_z + intrinsics.cy)
    height, width = image_shape[0], image_shape[1]
    inside = (z > 0.0) & (u >= 0) & (u < width) & (v >= 0) & (v < height)
    return Pixels(
        u=np.where(inside, u, 0.0).astype(np.int64),
        v=np.where(inside, v, 0.0).astype(np.int64),
        z_m=z,
        in_image=inside,
    )


def view_matrix(world_from_camera: NDArray[np.float64]) -> list[float]:
    """PyBullet view matrix (column-major 16 floats) for an OpenCV-convention camera pose."""
    pose = _check_pose(world_from_camera)
    world_from_gl = pose @ _GL_FROM_CV
    gl_from_world = np.linalg.inv(world_from_gl)
    return [float(x) for x in gl_from_world.T.reshape(-1)]


def projection_matrix(config: CameraConfig) -> list[float]:
    """PyBullet (OpenGL) projection matrix, column-major, for the config's intrinsics and clips."""
    fx, fy, _, _ = config.intrinsics
    n, f = config.near_m, config.far_m
    proj = np.zeros((4, 4))
    proj[0, 0] = 2.0 * fx / config.width
    proj[1, 1] = 2.0 * fy / config.height
    # TinyRenderer samples each pixel at its corner, not its centre (measured: without this shift
    # the image's principal point sits at (W/2, H/2 - 1) in pixel-centre coordinates). Shifting the
    # image by half a pixel in x and y puts every sample at its pixel centre, so the principal point
    # is exactly ((W - 1)/2, (H - 1)/2) and deprojection is unbiased.
    proj[0, 2] = 1.0 / config.width
    proj[1, 2] = 1.0 / config.height
    proj[2, 2] = -(f + n) / (f - n)
    proj[2, 3] = -2.0 * f * n / (f - n)
    proj[3, 2] = -1.0
    return [float(x) for x in proj.T.reshape(-1)]


def linearize_depth(
    depth_buffer: NDArray[np.float32], *, near_m: float, far_m: float
) -> NDArray[np.float32]:
    """Linear z-depth (m) from PyBullet's depth buffer; NaN where the buffer is at the far plane.

    ``z = far·near / (far - (far - near)·d)``, computed in float64 and returned as float32.
    """
    d = np.asarray(depth_buffer, dtype=np.float64)
    z = far_m * near_m / (far_m - (far_m - near_m) * d)
    z[~(d < 1.0)] = np.nan
    return z.astype(np.float32)


def render(
    client: int,
    world_from_camera: NDArray[np.float64],
    config: CameraConfig,
    *,
    rng: np.random.Generator | None = None,
    lighting: Lighting | None = None,
) -> Frame:
    """Render an RGB-D frame with PyBullet's TinyRenderer and apply the sensor model.

    Parameters
    ----------
    client
        PyBullet physics client id (DIRECT or GUI).
    world_from_camera
        ``(4, 4)`` pose of the OpenCV-convention camera frame in the world.
    config
        Camera configuration (size, FOV, clips, sensor model).
    rng
        Random generator of the sensor model; required when the config is noisy
        (:attr:`CameraConfig.is_noisy`).
    lighting
        Light direction (towards the light, world) and TinyRenderer coefficients; ``None`` is
        the headlight with :data:`LIGHT_AMBIENT`, :data:`LIGHT_DIFFUSE`, no specular, no shadows.

    Returns
    -------
    Frame
        RGB, depth (NaN where nothing is hit or the sensor invalidated it), segmentation and the
        camera pose.

    Raises
    ------
    ValueError
        If the pose is not a rigid transform, or the sensor model is noisy and ``rng`` is None.
    """
    pose = _check_pose(world_from_camera)
    if config.is_noisy and rng is None:
        raise ValueError(
            f"rng is required when the sensor model is noisy (sensor {config.sensor!r}: noise, "
            "dropout or flying pixels enabled; pass numpy.random.default_rng(seed))"
        )
    # Headlight: light arrives along the optical axis (direction towards the light = -z_cam).
    light = lighting if lighting is not None else Lighting()
    light_direction = (
        -pose[:3, 2] if light.toward_light_in_world is None else light.toward_light_in_world
    )
    _, _, rgba, depth_buffer, seg = p.getCameraImage(
        config.width,
        config.height,
        viewMatrix=view_matrix(pose),
        projectionMatrix=projection_matrix(config),
        lightDirection=[float(x) for x in light_direction],
        lightColor=[1.0, 1.0, 1.0],
        lightDistance=_LIGHT_DISTANCE_M,
        shadow=int(light.shadows),
        lightAmbientCoeff=light.ambient,
        lightDiffuseCoeff=light.diffuse,
        lightSpecularCoeff=light.specular,
        renderer=p.ER_TINY_RENDERER,
        physicsClientId=client,
    )
    shape = (config.height, config.width)
    rgb = np.ascontiguousarray(np.reshape(np.asarray(rgba, dtype=np.uint8), (*shape, 4))[..., :3])
    depth = linearize_depth(
        np.reshape(np.asarray(depth_buffer, dtype=np.float32), shape),
        near_m=config.near_m,
        far_m=config.far_m,
    )
    segmentation = np.reshape(np.asarray(seg, dtype=np.int32), shape)
    if config.is_noisy and rng is not None:
        depth = apply_sensor_model(depth, rgb, config, rng)
    elif config.min_depth_m > 0.0 or config.depth_unit_m > 0.0:
        # deterministic steps only (minimum range, quantisation): the generator draws nothing
        depth = apply_sensor_model(depth, rgb, config, np.random.default_rng(0))
    return Frame(
        rgb=rgb,
        depth_m=depth,
        segmentation=np.ascontiguousarray(segmentation),
        world_from_camera=pose.copy(),
        intrinsics=config.intrinsics,
    )


# ---------------------------------------------------------------------------------------------
# The depth sensor model


def apply_sensor_model(
    depth_m: NDArray[np.float32],
    rgb: NDArray[np.uint8],
    config: CameraConfig,
    rng: np.random.Generator,
) -> NDArray[np.float32]:
    """Apply the depth sensor model of ``config`` to an exact depth image.

    Parameters
    ----------
    depth_m
        ``(H, W)`` exact z-depth (m), NaN where nothing was hit.
    rgb
        ``(H, W, 3)`` uint8 colour image of the same view (for dark-surface dropout).
    config
        The camera (its intrinsics give the geometry of the surface normals).
    rng
        Random generator; the same generator state and inputs give the identical output.

    Returns
    -------
    ndarray
        ``(H, W)`` float32 measured depth (m), NaN where invalid. The steps, in order, are listed
        in the module docstring. Computed in float32 (the depth image's own precision).
    """
    z_full = np.asarray(depth_m, dtype=np.float32)
    if z_full.ndim != 2 or min(z_full.shape) < 3:
        raise ValueError(f"depth_m must have shape (H, W) with H, W >= 3, got {z_full.shape}")
    if rgb.shape != (*z_full.shape, 3):
        raise ValueError(f"rgb must have shape {(*z_full.shape, 3)}, got {rgb.shape}")
    # Work on the bounding box of the pixels with depth plus a margin (every step is local, and
    # outside the box there is nothing to perturb): the same result, faster on sparse views.
    valid = np.isfinite(z_full)
    rows, cols = np.flatnonzero(valid.any(axis=1)), np.flatnonzero(valid.any(axis=0))
    out = np.full(z_full.shape, np.nan, dtype=np.float32)
    if rows.size == 0:
        return out
    h, w = z_full.shape
    margin = config.flying_pixel_band_px + 4
    r0, r1 = max(int(rows[0]) - margin, 0), min(int(rows[-1]) + margin + 1, h)
    c0, c1 = max(int(cols[0]) - margin, 0), min(int(cols[-1]) + margin + 1, w)
    if r1 - r0 < 3:  # the window needs 3 pixels per axis (central differences)
        r0 = min(r0, h - 3)
        r1 = r0 + 3
    if c1 - c0 < 3:
        c0 = min(c0, w - 3)
        c1 = c0 + 3
    out[r0:r1, c0:c1] = _sensor_model(
        z_full[r0:r1, c0:c1], rgb[r0:r1, c0:c1], config, rng, (r0, c0)
    )
    return out


def _sensor_model(
    z0: NDArray[np.float32],
    rgb: NDArray[np.uint8],
    config: CameraConfig,
    rng: np.random.Generator,
    origin: tuple[int, int],
) -> NDArray[np.float32]:
    """The sensor model on an image window whose top-left pixel is ``origin`` (row, column)."""
    edge = _EdgeThreshold(config.flying_pixel_min_jump_m, _EDGE_TAN / config.intrinsics.fx)
    grazing = config.grazing_dropout_start_deg < 90.0
    gradients = None
    if config.lateral_noise_px > 0.0 or grazing:
        gradients = _depth_gradients(z0, edge)
    z = z0
    if config.lateral_noise_px > 0.0 and gradients is not None:
        z = _lateral_resample(z0, gradients, config.lateral_noise_px, rng)
    if config.flying_pixel_band_px > 0 and config.flying_pixel_probability > 0.0:
        z = _flying_pixels(
            z, config.flying_pixel_band_px, config.flying_pixel_probability, edge, rng
        )
    # From here on per pixel with depth only (random draws too: the cost follows the valid area).
    index = np.flatnonzero(np.isfinite(z))
    true_z = z.ravel()[index]
    zf = true_z.copy()
    k = config.axial_noise_m_per_m2
    if k > 0.0:
        noise = rng.standard_normal(index.size, dtype=np.float32)
        zf += noise * (np.float32(k) * np.square(zf))
    if config.min_depth_m > 0.0:
        zf[true_z < config.min_depth_m] = np.nan
    if config.depth_unit_m > 0.0:
        unit = np.float32(config.depth_unit_m)
        zf = np.round(zf / unit) * unit
    keep: NDArray[np.float32] | None = None
    if config.dropout > 0.0:
        keep = np.full(index.size, 1.0 - config.dropout, dtype=np.float32)
    if grazing and gradients is not None:
        cos = _incidence_cos(z0, gradients, config, index, origin)
        p_graze = _grazing_probability(cos, config)
        keep = 1.0 - p_graze if keep is None else keep * (1.0 - p_graze)
    if config.dark_value > 0.0 and config.dark_dropout > 0.0:
        brightest = np.maximum(np.maximum(rgb[..., 0], rgb[..., 1]), rgb[..., 2]).ravel()[index]
        # keep-probability per HSV value 0..255 as a lookup table
        value = np.arange(256, dtype=np.float32) / np.float32(255.0)
        lut = 1.0 - np.float32(config.dark_dropout) * np.clip(
            1.0 - value / np.float32(config.dark_value), 0.0, 1.0
        )
        keep_dark = lut[brightest].astype(np.float32, copy=False)  # float32 already
        keep = keep_dark if keep is None else keep * keep_dark
    if keep is not None:
        zf[rng.random(index.size, dtype=np.float32) >= keep] = np.nan
    out = np.full(z.shape, np.nan, dtype=np.float32)
    out.ravel()[index] = zf
    return out


# tan(88°): the per-pixel depth step of a continuous surface seen at 88° incidence is
# z·tan(88°)/fx; larger steps are depth edges (occlusion boundaries).
_EDGE_TAN = math.tan(math.radians(88.0))


class _EdgeThreshold(NamedTuple):
    """A depth edge between neighbours: |dz| > max(jump_m, slope_per_m · nearer z)."""

    jump_m: float
    slope_per_m: float

    def of(self, z_near: NDArray[np.float32]) -> NDArray[np.float32]:
        """The threshold (m) for neighbours whose nearer depth is ``z_near``."""
        threshold = np.maximum(np.float32(self.jump_m), np.float32(self.slope_per_m) * z_near)
        return np.asarray(threshold, dtype=np.float32)


class _Gradients(NamedTuple):
    """Edge-aware depth derivatives (m/px) along u (columns) and v (rows), NaN where undefined."""

    zu: NDArray[np.float32]
    zv: NDArray[np.float32]
    interior: NDArray[np.bool_]  # central differences along both axes (no edge within 1 px)


def _edge_aware_derivative(
    z: NDArray[np.float32], axis: int, edge: _EdgeThreshold
) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    """dz/d(pixel) along ``axis``: central, one-sided next to an edge, NaN if neither side.

    Also returns where the central difference was used (no edge within one pixel).
    """
    step = np.diff(z, axis=axis)
    if axis == 1:
        near = np.fmin(z[:, 1:], z[:, :-1])
        pad = ((0, 0), (1, 1))
    else:
        near = np.fmin(z[1:], z[:-1])
        pad = ((1, 1), (0, 0))
    padded = np.pad(step, pad, constant_values=np.nan)
    ok = np.pad(np.abs(step) <= edge.of(near), pad, constant_values=False)  # False where NaN
    if axis == 1:
        fwd, bwd, fwd_ok, bwd_ok = padded[:, 1:], padded[:, :-1], ok[:, 1:], ok[:, :-1]
    else:
        fwd, bwd, fwd_ok, bwd_ok = padded[1:], padded[:-1], ok[1:], ok[:-1]
    both = fwd_ok & bwd_ok
    out = np.where(both, np.float32(0.5) * (fwd + bwd), np.where(fwd_ok, fwd, bwd))
    return np.asarray(out, dtype=np.float32), both


def _depth_gradients(z: NDArray[np.float32], edge: _EdgeThreshold) -> _Gradients:
    zu, both_u = _edge_aware_derivative(z, 1, edge)
    zv, both_v = _edge_aware_derivative(z, 0, edge)
    return _Gradients(zu, zv, both_u & both_v)


def _lateral_resample(
    z: NDArray[np.float32], gradients: _Gradients, sigma_px: float, rng: np.random.Generator
) -> NDArray[np.float32]:
    """Depth read at a Gaussian-jittered position: first order on smooth surfaces, nearest pixel
    next to an edge or a pixel without depth.

    Only pixels with depth or next to one are jittered (one draw pair each): a pixel far from
    any depth stays NaN whatever its offset.
    """
    h, w = z.shape
    near_valid = np.isfinite(z)
    near_valid[1:] |= near_valid[:-1].copy()
    near_valid[:-1] |= near_valid[1:].copy()
    near_valid[:, 1:] |= near_valid[:, :-1].copy()
    near_valid[:, :-1] |= near_valid[:, 1:].copy()
    index = np.flatnonzero(near_valid)
    du = np.float32(sigma_px) * rng.standard_normal(index.size, dtype=np.float32)
    dv = np.float32(sigma_px) * rng.standard_normal(index.size, dtype=np.float32)
    flat = z.ravel()
    out = z.copy()
    out_flat = out.ravel()
    interior = gradients.interior.ravel()[index]
    smooth = index[interior]
    out_flat[smooth] = (
        flat[smooth]
        + gradients.zu.ravel()[smooth] * du[interior]
        + gradients.zv.ravel()[smooth] * dv[interior]
    )
    moved = ~interior & ((np.abs(du) >= 0.5) | (np.abs(dv) >= 0.5))
    target = index[moved]
    rows = np.clip(target // w + np.rint(dv[moved]).astype(np.intp), 0, h - 1)
    cols = np.clip(target % w + np.rint(du[moved]).astype(np.intp), 0, w - 1)
    out_flat[target] = z[rows, cols]
    return out


def _window_extreme(a: NDArray[np.float32], band_px: int, op: np.ufunc) -> NDArray[np.float32]:
    """Min or max (``op``) over each pixel's (2·band + 1)² window (separable, edges clamped)."""
    out = a.copy()
    for axis in (0, 1):
        src = out.copy()
        n = src.shape[axis]
        for shift in range(1, band_px + 1):
            k = min(shift, n - 1)
            if axis == 0:
                op(out[k:], src[:-k], out=out[k:])
                op(out[:-k], src[k:], out=out[:-k])
            else:
                op(out[:, k:], src[:, :-k], out=out[:, k:])
                op(out[:, :-k], src[:, k:], out=out[:, :-k])
    return out


def _flying_pixels(
    z: NDArray[np.float32],
    band_px: int,
    probability: float,
    edge: _EdgeThreshold,
    rng: np.random.Generator,
) -> NDArray[np.float32]:
    """Mix foreground and background depths in windows that straddle a depth edge."""
    valid = np.isfinite(z)
    lo = _window_extreme(np.where(valid, z, np.float32(np.inf)), band_px, np.minimum)
    hi = _window_extreme(np.where(valid, z, np.float32(-np.inf)), band_px, np.maximum)
    lo_valid = np.where(valid, lo, np.float32(0.0))
    spread = np.where(valid, hi - lo_valid, np.float32(0.0))
    # a continuous surface spans up to 2·band per-pixel steps across the window
    rows, cols = np.nonzero(spread > np.float32(2 * band_px) * edge.of(lo_valid))
    chosen = rng.random(rows.size, dtype=np.float32) < probability
    rows, cols = rows[chosen], cols[chosen]
    weight = rng.random(rows.size, dtype=np.float32)
    out = z.copy()
    out[rows, cols] = lo[rows, cols] + weight * spread[rows, cols]
    return out


def _incidence_cos(
    z: NDArray[np.float32],
    gradients: _Gradients,
    config: CameraConfig,
    index: NDArray[np.intp] | None = None,
    origin: tuple[int, int] = (0, 0),
) -> NDArray[np.float32]:
    """|cos| of the angle between each pixel's ray and the surface normal; NaN where unknown.

    For the flat pixel ``index`` of the window ``z`` whose top-left pixel is ``origin`` (row,
    column) in the image (all pixels, window-shaped, if None). The normal is the cross
    product of the image-space derivatives of the deprojected point ``P = z·r`` with
    ``r = (a, b, 1)``, ``a = (u - cx)/fx``, ``b = (v - cy)/fy``: ``∂P/∂u = z_u·r + (z/fx)·e_x``
    and ``∂P/∂v = z_v·r + (z/fy)·e_y``, so with ``A = z/fx``, ``B = z/fy``:
    ``n = (-z_u·B, -z_v·A, a·z_u·B + b·z_v·A + A·B)`` and ``n·r = A·B``.
    """
    h, w = z.shape
    fx, fy, cx, cy = config.intrinsics
    a_col = (np.arange(origin[1], origin[1] + w, dtype=np.float32) - np.float32(cx)) / np.float32(
        fx
    )
    b_row = (np.arange(origin[0], origin[0] + h, dtype=np.float32) - np.float32(cy)) / np.float32(
        fy
    )
    if index is None:
        a, b = a_col[None, :], b_row[:, None]
        zz, zu, zv = z, gradients.zu, gradients.zv
    else:
        a, b = a_col[index % w], b_row[index // w]
        zz, zu, zv = z.ravel()[index], gradients.zu.ravel()[index], gradients.zv.ravel()[index]
    big_a, big_b = zz / np.float32(fx), zz / np.float32(fy)
    nx = zu * big_b
    ny = zv * big_a
    nz = a * nx + b * ny + big_a * big_b
    norm = np.sqrt((nx * nx + ny * ny + nz * nz) * (a * a + b * b + np.float32(1.0)))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.asarray(np.abs(big_a * big_b) / norm, dtype=np.float32)


def incidence_angle_rad(depth_m: NDArray[np.floating], config: CameraConfig) -> NDArray[np.float64]:
    """Angle (rad) between each pixel's ray and the local surface normal; NaN where unknown.

    The normal comes from the image-space derivatives of the deprojected points: central
    differences of the depth, one-sided next to a depth edge (module docstring) or a pixel
    without depth (the geometry the grazing dropout uses).
    """
    z = np.asarray(depth_m, dtype=np.float32)
    if z.ndim != 2 or min(z.shape) < 3:
        raise ValueError(f"depth_m must have shape (H, W) with H, W >= 3, got {z.shape}")
    edge = _EdgeThreshold(config.flying_pixel_min_jump_m, _EDGE_TAN / config.intrinsics.fx)
    cos = _incidence_cos(z, _depth_gradients(z, edge), config)
    return np.arccos(np.clip(cos.astype(np.float64), 0.0, 1.0))


def _grazing_probability(cos: NDArray[np.float32], config: CameraConfig) -> NDArray[np.float32]:
    """Grazing dropout probability from |cos(incidence)| (0 where the angle is unknown)."""
    angle = np.arccos(np.clip(np.nan_to_num(cos, nan=1.0), 0.0, 1.0))
    start = np.float32(math.radians(config.grazing_dropout_start_deg))
    end = np.float32(math.radians(config.grazing_dropout_end_deg))
    if end <= start:
        return np.asarray(angle >= start, dtype=np.float32)
    return np.asarray(np.clip((angle - start) / (end - start), 0.0, 1.0), dtype=np.float32)
