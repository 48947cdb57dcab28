//! Collision checking of arm configurations against a world of primitives, with parry.
//!
//! # Model
//! - The **arm** ([`ArmModel`]) is a set of primitives ([`LinkShape`]: capsules, flat-ended
//!   cylinders and boxes) rigidly attached to the frames of [`ArmKinematics`] (the URDF links,
//!   the flange and the camera). The Python side passes the same primitives as the `PyBullet`
//!   model's URDF (`applenbv.world.robot.kinematics`), so there is one description of the arm.
//! - The **world** ([`CollisionWorld`]) holds the ground plane (the half-space `z < ground_z_m`;
//!   every arm primitive but those on `base_link`, which stands on it), spheres (e.g. apples,
//!   already padded), capsules and cylinders (branches), oriented boxes and axis-aligned cubes of
//!   occupied voxels (centres + edge length). The solids sit in a bounding-volume hierarchy
//!   (parry's [`Bvh`]); the voxels as bare centres in one array sorted by 8³-voxel block (a
//!   counting sort, one hash lookup per voxel: a world is rebuilt from the map before every
//!   move, about 40 ns per voxel) with a hash of the blocks' ranges, queried block by block, so
//!   that a world of hundreds of thousands of voxels costs each arm primitive a few block
//!   lookups.
//! - The **swept filter** ([`SweptVoxels`], module `swept`): which voxel cubes the arm
//!   intersected on the paths it executed (a perceived world drops them), each (path, voxel)
//!   pair checked once.
//! - **Self-collision**: the primitives of the given link pairs (frame indices) are tested
//!   against each other; neighbouring links are left out by the caller.
//!
//! A configuration is *valid* when no primitive of the arm intersects the ground, an obstacle or
//! (for the listed pairs) another arm primitive; touching counts as intersecting. Exact tests are
//! parry's (`intersection_test`: separating axes for box–box, point projection for balls, GJK
//! for the rest); every query is deterministic, with no tolerance beyond parry's own.
//!
//! A straight joint path is checked at the configurations of [`interpolate`] (the same rows as
//! `applenbv.world.robot.motion.interpolate`): no joint moves more than the resolution between
//! two checked configurations.

use std::collections::HashMap;
use std::hash::BuildHasherDefault;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use parry3d_f64::bounding_volume::{Aabb, BoundingVolume};
use parry3d_f64::partitioning::{Bvh, BvhBuildStrategy};
use parry3d_f64::query;
use parry3d_f64::shape::{Ball, Capsule, Cuboid, Cylinder, Shape, SupportMap};
use rayon::prelude::*;

use crate::kinematics::{ArmKinematics, BASE_FRAME, N_FRAMES, N_JOINTS};
use crate::voxel_map::KeyHasher;
use crate::{NbvError, Result};

mod swept;
pub use swept::SweptVoxels;

/// Coordinates and sizes beyond this (metres) are rejected: no robot cell is that large.
pub const MAX_COORDINATE_M: f64 = 1e4;
/// Most configurations one straight path may be checked at (`ceil(max joint change /
/// resolution)`); a larger count means a resolution far too fine for any use.
pub const MAX_PATH_CHECKS: usize = 10_000_000;

/// The kind of an arm primitive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LinkShapeKind {
    /// The segment `p0`–`p1` swept by a ball of `radius_m`.
    Capsule,
    /// A flat-ended cylinder of `radius_m` with axis `p0`–`p1`.
    Cylinder,
    /// A box centred at `(p0 + p1) / 2` with its z axis along `p1 - p0` (which must be parallel
    /// to the frame's z axis: boxes are axis-aligned in their frame), depth `|p1 - p0|` and half
    /// sizes along the frame's x and y axes.
    Box {
        /// Half size along the frame's x axis (m).
        half_x_m: f64,
        /// Half size along the frame's y axis (m).
        half_y_m: f64,
    },
}

/// One primitive of the arm, in the coordinates of its frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkShape {
    /// Index of the frame it is attached to ([`crate::kinematics::FRAME_NAMES`]).
    pub frame: usize,
    /// Capsule, cylinder or box.
    pub kind: LinkShapeKind,
    /// First axis end point (m, frame coordinates).
    pub p0: Point3<f64>,
    /// Second axis end point (m, frame coordinates).
    pub p1: Point3<f64>,
    /// Radius of capsules and cylinders (m); ignored for boxes.
    pub radius_m: f64,
}

/// A parry primitive with a fixed pose relative to whatever carries it.
#[derive(Debug, Clone)]
enum Primitive {
    Ball(Ball),
    Capsule(Capsule),
    Cylinder(Cylinder),
    Cuboid(Cuboid),
}

impl Primitive {
    fn shape(&self) -> &dyn Shape {
        match self {
            Self::Ball(s) => s,
            Self::Capsule(s) => s,
            Self::Cylinder(s) => s,
            Self::Cuboid(s) => s,
        }
    }

    /// Lowest world z of the primitive at `pose`.
    fn lowest_z(&self, pose: &Isometry3<f64>) -> f64 {
        let down = -Vector3::z();
        match self {
            Self::Ball(s) => s.support_point(pose, &down).z,
            Self::Capsule(s) => s.support_point(pose, &down).z,
            Self::Cylinder(s) => s.support_point(pose, &down).z,
            Self::Cuboid(s) => s.support_point(pose, &down).z,
        }
    }
}

/// A rigid rotation whose +y axis is the unit vector `axis` (parry's cylinders stand on y).
fn rotation_y_to(axis: &Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::rotation_between(&Vector3::y(), axis).unwrap_or_else(|| {
        // Antiparallel: any half turn about an axis perpendicular to y.
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
    })
}

/// A cylinder (parry's, along y) with its pose for the axis `a`–`b`.
fn cylinder_between(
    name: &'static str,
    a: &Point3<f64>,
    b: &Point3<f64>,
    radius: f64,
) -> Result<(Isometry3<f64>, Primitive)> {
    let axis = b - a;
    let length = axis.norm();
    if length.is_nan() || length <= 0.0 {
        return Err(NbvError::invalid(
            name,
            format!("cylinder axis must have a length > 0, got {a} to {b}"),
        ));
    }
    let mid = nalgebra::center(a, b);
    let pose = Isometry3::from_parts(
        Translation3::from(mid.coords),
        rotation_y_to(&(axis / length)),
    );
    Ok((
        pose,
        Primitive::Cylinder(Cylinder::new(length / 2.0, radius)),
    ))
}

fn check_point(name: &'static str, p: &Point3<f64>) -> Result<()> {
    if p.iter()
        .all(|v| v.is_finite() && v.abs() <= MAX_COORDINATE_M)
    {
        Ok(())
    } else {
        Err(NbvError::invalid(
            name,
            format!("must have finite coordinates within ±{MAX_COORDINATE_M} m, got {p}"),
        ))
    }
}

fn check_size(name: &'static str, value: f64, allow_zero: bool) -> Result<()> {
    let ok = value.is_finite()
        && value <= MAX_COORDINATE_M
        && (value > 0.0 || (allow_zero && value == 0.0));
    if ok {
        Ok(())
    } else {
        let bound = if allow_zero { ">= 0" } else { "> 0" };
        Err(NbvError::invalid(
            name,
            format!("must be a finite size {bound} (m), got {value}"),
        ))
    }
}

/// One arm primitive ready for queries.
#[derive(Debug, Clone)]
struct ArmPart {
    frame: usize,
    /// Pose of the parry primitive in its frame.
    frame_from_part: Isometry3<f64>,
    prim: Primitive,
    /// Centre (frame coordinates) and radius of a ball that contains the primitive.
    bound_center: Point3<f64>,
    bound_radius: f64,
    /// A segment (frame coordinates) and radius whose capsule contains the primitive (the axis
    /// for capsules and cylinders, the bounding ball for boxes), for quick voxel tests.
    axis: (Point3<f64>, Point3<f64>),
    axis_radius: f64,
    /// The primitive *is* that capsule (a voxel centre inside it is a hit).
    is_capsule: bool,
    /// The primitive is the cylinder of that segment and radius.
    is_cylinder: bool,
}

/// The arm: its kinematics, primitives and the self-collision pairs.
#[derive(Debug, Clone)]
pub struct ArmModel {
    kin: ArmKinematics,
    shapes: Vec<LinkShape>,
    parts: Vec<ArmPart>,
    link_pairs: Vec<(usize, usize)>,
    part_pairs: Vec<(usize, usize)>,
}

impl ArmModel {
    /// An arm with kinematics `kin`, primitives `shapes` and self-collision between the frames
    /// of every pair in `self_link_pairs`.
    ///
    /// # Errors
    /// [`NbvError::InvalidArgument`] naming `shapes[i]` or `self_link_pairs[i]` for a frame index
    /// out of range, a non-finite or out-of-range coordinate, a radius or half size that is not
    /// positive, a cylinder or box of zero length, a box not aligned with its frame's z axis, or
    /// a pair of a frame with itself.
    pub fn new(
        kin: ArmKinematics,
        shapes: &[LinkShape],
        self_link_pairs: &[(usize, usize)],
    ) -> Result<Self> {
        let mut parts = Vec::with_capacity(shapes.len());
        for (i, s) in shapes.iter().enumerate() {
            parts.push(Self::part(s).map_err(|err| prefix_error("shapes", i, err))?);
        }
        let mut part_pairs = Vec::new();
        for (k, &(fa, fb)) in self_link_pairs.iter().enumerate() {
            if fa >= N_FRAMES || fb >= N_FRAMES || fa == fb {
                return Err(NbvError::invalid(
                    "self_link_pairs",
                    format!(
                        "entry {k} must be two different frame indices in 0..{N_FRAMES}, got ({fa}, {fb})"
                    ),
                ));
            }
            for (i, pa) in parts.iter().enumerate() {
                for (j, pb) in parts.iter().enumerate() {
                    if pa.frame == fa && pb.frame == fb {
                        part_pairs.push((i, j));
                    }
                }
            }
        }
        Ok(Self {
            kin,
            shapes: shapes.to_vec(),
            parts,
            link_pairs: self_link_pairs.to_vec(),
            part_pairs,
        })
    }

    fn part(s: &LinkShape) -> Result<ArmPart> {
        if s.frame >= N_FRAMES {
            return Err(NbvError::invalid(
                "frame",
                format!("must be a frame index in 0..{N_FRAMES}, got {}", s.frame),
            ));
        }
        check_point("p0", &s.p0)?;
        check_point("p1", &s.p1)?;
        let axis = s.p1 - s.p0;
        let length = axis.norm();
        let mid = nalgebra::center(&s.p0, &s.p1);
        let (frame_from_part, prim, bound_radius) = match s.kind {
            LinkShapeKind::Capsule => {
                check_size("radius_m", s.radius_m, false)?;
                (
                    Isometry3::identity(),
                    Primitive::Capsule(Capsule::new(s.p0, s.p1, s.radius_m)),
                    length / 2.0 + s.radius_m,
                )
            }
            LinkShapeKind::Cylinder => {
                check_size("radius_m", s.radius_m, false)?;
                let (pose, prim) = cylinder_between("p0, p1", &s.p0, &s.p1, s.radius_m)?;
                (pose, prim, (length / 2.0).hypot(s.radius_m))
            }
            LinkShapeKind::Box { half_x_m, half_y_m } => {
                check_size("half_x_m", half_x_m, false)?;
                check_size("half_y_m", half_y_m, false)?;
                if length <= 0.0 || axis.x.hypot(axis.y) > 1e-9 * length {
                    return Err(NbvError::invalid(
                        "p0, p1",
                        format!(
                            "a box's axis must be a non-zero vector along its frame's z axis, got {axis}"
                        ),
                    ));
                }
                let half = Vector3::new(half_x_m, half_y_m, length / 2.0);
                (
                    Isometry3::from_parts(
                        Translation3::from(mid.coords),
                        UnitQuaternion::identity(),
                    ),
                    Primitive::Cuboid(Cuboid::new(half)),
                    half.norm(),
                )
            }
        };
        let (axis, axis_radius, is_capsule) = match s.kind {
            LinkShapeKind::Capsule => ((s.p0, s.p1), s.radius_m, true),
            LinkShapeKind::Cylinder => ((s.p0, s.p1), s.radius_m, false),
            LinkShapeKind::Box { .. } => ((mid, mid), bound_radius, false),
        };
        let is_cylinder = matches!(s.kind, LinkShapeKind::Cylinder);
        Ok(ArmPart {
            frame: s.frame,
            frame_from_part,
            prim,
            bound_center: mid,
            bound_radius,
            axis,
            axis_radius,
            is_capsule,
            is_cylinder,
        })
    }

    /// The kinematics.
    pub fn kinematics(&self) -> &ArmKinematics {
        &self.kin
    }

    /// The primitives, as given.
    pub fn shapes(&self) -> &[LinkShape] {
        &self.shapes
    }

    /// The self-collision frame pairs, as given.
    pub fn self_link_pairs(&self) -> &[(usize, usize)] {
        &self.link_pairs
    }

    /// For each primitive, the `(min, max)` corners (world, m) of an axis-aligned box that holds
    /// it on every row of `interpolate(waypoints, max_step_rad)`, grown by `margin_m`: the box
    /// of its bounding capsule (the axis and radius of a capsule or cylinder, the centre and
    /// half diagonal of a box) over the rows. Empty waypoints give empty boxes (min > max).
    ///
    /// # Errors
    /// As [`interpolate`]; [`NbvError::InvalidArgument`] naming `margin_m` (not finite, < 0).
    pub fn part_boxes_on_path(
        &self,
        waypoints: &[[f64; N_JOINTS]],
        max_step_rad: f64,
        margin_m: f64,
    ) -> Result<Vec<([f64; 3], [f64; 3])>> {
        check_size("margin_m", margin_m, true)?;
        let mut boxes = vec![([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]); self.parts.len()];
        for q in interpolate(waypoints, max_step_rad)? {
            let poses = self.poses(&q);
            for ((lo, hi), (part, (a, b))) in
                boxes.iter_mut().zip(self.parts.iter().zip(&poses.axes))
            {
                let grow = part.axis_radius + margin_m;
                for axis in 0..3 {
                    lo[axis] = lo[axis].min(a[axis].min(b[axis]) - grow);
                    hi[axis] = hi[axis].max(a[axis].max(b[axis]) + grow);
                }
            }
        }
        Ok(boxes)
    }

    /// World poses of every primitive (and of the frames) at joints `q`.
    fn poses(&self, q: &[f64; N_JOINTS]) -> Poses {
        let frames = self.kin.frames(q);
        let parts = self
            .parts
            .iter()
            .map(|p| frames[p.frame] * p.frame_from_part)
            .collect();
        let bounds = self
            .parts
            .iter()
            .map(|p| frames[p.frame] * p.bound_center)
            .collect();
        let axes = self
            .parts
            .iter()
            .map(|p| (frames[p.frame] * p.axis.0, frames[p.frame] * p.axis.1))
            .collect();
        Poses {
            parts,
            bounds,
            axes,
        }
    }
}

fn prefix_error(list: &'static str, index: usize, err: NbvError) -> NbvError {
    match err {
        NbvError::InvalidArgument { name, problem } => {
            NbvError::invalid(list, format!("[{index}] {name} {problem}"))
        }
        other => other,
    }
}

struct Poses {
    parts: Vec<Isometry3<f64>>,
    bounds: Vec<Point3<f64>>,
    axes: Vec<(Point3<f64>, Point3<f64>)>,
}

/// Distance from `p` to the segment `a`–`b`, and whether the closest point is the foot of the
/// perpendicular from `p` (its projection falls between the ends; false for a point segment).
fn segment_closest(p: &Point3<f64>, a: &Point3<f64>, b: &Point3<f64>) -> (f64, bool) {
    let ab = b - a;
    let len2 = ab.norm_squared();
    let (t, between) = if len2 > 0.0 {
        let t = (p - a).dot(&ab) / len2;
        (t.clamp(0.0, 1.0), (0.0..=1.0).contains(&t))
    } else {
        (0.0, false)
    };
    ((p - (a + ab * t)).norm(), between)
}

/// What kind of obstacle a [`ContactOther::Obstacle`] is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum ObstacleKind {
    /// A sphere (index into the world's spheres).
    Sphere,
    /// A capsule (index into the world's capsules).
    Capsule,
    /// A cylinder (index into the world's cylinders).
    Cylinder,
    /// An occupied voxel's cube (index into the world's voxel centres).
    Voxel,
    /// An oriented box (index into the world's boxes).
    Box,
}

/// Every [`ObstacleKind`], in the order of their discriminants (`kind as usize` indexes it).
const OBSTACLE_KINDS: [ObstacleKind; 5] = [
    ObstacleKind::Sphere,
    ObstacleKind::Capsule,
    ObstacleKind::Cylinder,
    ObstacleKind::Voxel,
    ObstacleKind::Box,
];

impl ObstacleKind {
    /// Lower-case name (`"sphere"`, `"capsule"`, `"cylinder"`, `"voxel"`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Sphere => "sphere",
            Self::Capsule => "capsule",
            Self::Cylinder => "cylinder",
            Self::Voxel => "voxel",
            Self::Box => "box",
        }
    }
}

#[derive(Debug, Clone)]
struct Obstacle {
    kind: ObstacleKind,
    index: usize,
    pose: Isometry3<f64>,
    prim: Primitive,
}

/// A capsule or cylinder between two points (a branch).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rod {
    /// One end of the axis (m, world).
    pub start: Point3<f64>,
    /// The other end (m, world).
    pub end: Point3<f64>,
    /// Radius (m).
    pub radius_m: f64,
}

/// An oriented box.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrientedBox {
    /// Pose of the box's centre and axes in the world.
    pub world_from_box: Isometry3<f64>,
    /// Half sizes along the box's x, y and z axes (m).
    pub half_extents_m: Vector3<f64>,
}

/// What a [`CollisionWorld`] is built from (all in the world frame, metres).
#[derive(Debug, Clone, Copy, Default)]
pub struct WorldSpec<'a> {
    /// Height of the ground plane, or `None` for no ground.
    pub ground_z_m: Option<f64>,
    /// Sphere centres and radii (any padding already added).
    pub spheres: &'a [(Point3<f64>, f64)],
    /// Capsules (segment swept by a ball).
    pub capsules: &'a [Rod],
    /// Flat-ended cylinders.
    pub cylinders: &'a [Rod],
    /// Oriented boxes.
    pub boxes: &'a [OrientedBox],
    /// Centres of occupied voxels; each is a cube of edge `voxel_size_m`.
    pub voxel_centers: &'a [Point3<f64>],
    /// Edge length of the voxel cubes (m); must be > 0 when there are voxels.
    pub voxel_size_m: f64,
}

/// The obstacles a configuration is checked against (module docs).
#[derive(Debug, Clone)]
pub struct CollisionWorld {
    ground_z_m: Option<f64>,
    /// Spheres, capsules, cylinders, boxes (leaves of `bvh`); the voxels are in `grid`.
    obstacles: Vec<Obstacle>,
    bvh: Bvh,
    grid: VoxelGrid,
    /// Every voxel's cube, about its centre.
    voxel_cube: Cuboid,
    counts: [usize; 5],
    voxel_size_m: f64,
}

/// Voxels per block edge of [`VoxelGrid`].
const BLOCK_VOXELS: f64 = 8.0;

type BlockKey = [i64; 3];
type BlockSlots = HashMap<BlockKey, u32, BuildHasherDefault<KeyHasher>>;

/// A segment and a distance: only voxel centres within `within_m` of the segment `a`–`b` are
/// wanted (an arm primitive's axis and the reach of its voxel quick test, see
/// `CollisionChecker::part_hits`).
struct NearAxis {
    a: Point3<f64>,
    b: Point3<f64>,
    within_m: f64,
}

/// Slack (m) of the block pruning of [`VoxelGrid::visit`]: far above the rounding of the
/// distances it compares, far below any size in the world.
const REACH_SLACK_M: f64 = 1e-9;

/// Voxel cubes bucketed by block of [`BLOCK_VOXELS`]³ voxels: built in one pass over the
/// centres (one hash lookup each, then a counting sort into one flat array; no tree), and a
/// query visits only the blocks its box overlaps. Blocks are kept in the order of their first
/// voxel, each block's voxels in index order, so every answer is the same from run to run.
#[derive(Debug, Clone, Default)]
struct VoxelGrid {
    block_m: f64,
    half_m: f64,
    /// Every voxel's index and centre, block by block.
    cells: Vec<(u32, [f64; 3])>,
    /// Each block's slot in `ranges`.
    slots: BlockSlots,
    /// Each block's key and its range of `cells`, in the order of `cells`.
    ranges: Vec<(BlockKey, u32, u32)>,
}

impl VoxelGrid {
    fn new(centres: &[Point3<f64>], voxel_size_m: f64) -> Self {
        let mut grid = Self {
            block_m: voxel_size_m * BLOCK_VOXELS,
            half_m: voxel_size_m / 2.0,
            ..Self::default()
        };
        // the slot of each voxel's block, and the voxels per block
        let mut slot_of_voxel = Vec::with_capacity(centres.len());
        let mut counts: Vec<u32> = Vec::new();
        for c in centres {
            let key = [grid.block(c.x), grid.block(c.y), grid.block(c.z)];
            let slot = *grid.slots.entry(key).or_insert_with(|| {
                grid.ranges.push((key, 0, 0));
                counts.push(0);
                (counts.len() - 1) as u32
            });
            counts[slot as usize] += 1;
            slot_of_voxel.push(slot);
        }
        let mut next = Vec::with_capacity(counts.len());
        let mut start = 0_u32;
        for (range, &n) in grid.ranges.iter_mut().zip(&counts) {
            *range = (range.0, start, start + n);
            next.push(start);
            start += n;
        }
        grid.cells = vec![(0, [0.0; 3]); centres.len()];
        for (i, (c, &slot)) in centres.iter().zip(&slot_of_voxel).enumerate() {
            let at = &mut next[slot as usize];
            grid.cells[*at as usize] = (i as u32, [c.x, c.y, c.z]);
            *at += 1;
        }
        grid
    }

    fn block(&self, v: f64) -> i64 {
        (v / self.block_m).floor() as i64
    }

    fn is_empty(&self) -> bool {
        self.cells.is_empty()
    }

    /// Calls `f` with the index and centre of every voxel whose cube overlaps `aabb`, until it
    /// returns true; returns whether it did. With `near`, blocks every centre of which is
    /// farther from the segment than its reach are skipped (a block's centres lie within its
    /// half diagonal of the block's centre).
    fn visit(
        &self,
        aabb: &Aabb,
        near: Option<&NearAxis>,
        mut f: impl FnMut(u32, &[f64; 3]) -> bool,
    ) -> bool {
        if self.cells.is_empty() {
            return false;
        }
        let block_half_diagonal = self.block_m / 2.0 * 3f64.sqrt();
        let out_of_reach = |key: &BlockKey| {
            near.is_some_and(|r| {
                let c = Point3::from(key.map(|k| (k as f64 + 0.5) * self.block_m));
                segment_closest(&c, &r.a, &r.b).0 - block_half_diagonal > r.within_m + REACH_SLACK_M
            })
        };
        let lo = aabb.mins.coords.add_scalar(-self.half_m);
        let hi = aabb.maxs.coords.add_scalar(self.half_m);
        let k0 = [self.block(lo.x), self.block(lo.y), self.block(lo.z)];
        let k1 = [self.block(hi.x), self.block(hi.y), self.block(hi.z)];
        let n_range: f64 = (0..3).map(|a| (k1[a] - k0[a] + 1) as f64).product();
        let mut scan = |start: u32, end: u32| {
            self.cells[start as usize..end as usize]
                .iter()
                .any(|(i, c)| (0..3).all(|a| c[a] >= lo[a] && c[a] <= hi[a]) && f(*i, c))
        };
        if n_range > self.ranges.len() as f64 {
            self.ranges.iter().any(|&(key, start, end)| {
                (0..3).all(|a| key[a] >= k0[a] && key[a] <= k1[a])
                    && !out_of_reach(&key)
                    && scan(start, end)
            })
        } else {
            for x in k0[0]..=k1[0] {
                for y in k0[1]..=k1[1] {
                    for z in k0[2]..=k1[2] {
                        if let Some(&slot) = self.slots.get(&[x, y, z]) {
                            let (key, start, end) = self.ranges[slot as usize];
                            if !out_of_reach(&key) && scan(start, end) {
                                return true;
                            }
                        }
                    }
                }
            }
            false
        }
    }
}

impl CollisionWorld {
    /// A world with nothing but (optionally) the ground.
    pub fn empty(ground_z_m: Option<f64>) -> Self {
        Self {
            ground_z_m,
            obstacles: Vec::new(),
            bvh: Bvh::new(),
            grid: VoxelGrid::default(),
            voxel_cube: Cuboid::new(Vector3::zeros()),
            counts: [0; 5],
            voxel_size_m: 0.0,
        }
    }

    /// Builds the world of `spec`.
    ///
    /// # Errors
    /// [`NbvError::InvalidArgument`] naming the field (`spheres[i]`, `capsules[i]`,
    /// `cylinders[i]`, `boxes[i]`, `voxel_centers[i]`, `voxel_size_m`, `ground_z_m`) for non-finite or
    /// out-of-range values, radii or a voxel size that are not positive, and zero-length
    /// cylinders.
    pub fn new(spec: &WorldSpec<'_>) -> Result<Self> {
        if let Some(z) = spec.ground_z_m {
            if !z.is_finite() || z.abs() > MAX_COORDINATE_M {
                return Err(NbvError::invalid(
                    "ground_z_m",
                    format!("must be finite (m) or None, got {z}"),
                ));
            }
        }
        let n = spec.spheres.len()
            + spec.capsules.len()
            + spec.cylinders.len()
            + spec.voxel_centers.len()
            + spec.boxes.len();
        if u32::try_from(n).is_err() {
            return Err(NbvError::invalid(
                "obstacles",
                format!("must number fewer than 2^32, got {n}"),
            ));
        }
        let mut obstacles = Vec::with_capacity(n);
        push_round_obstacles(spec, &mut obstacles)?;
        push_box_obstacles(spec, &mut obstacles)?;
        check_voxels(spec)?;
        let aabbs: Vec<Aabb> = obstacles
            .iter()
            .map(|o| o.prim.shape().compute_aabb(&o.pose))
            .collect();
        let bvh = Bvh::from_leaves(BvhBuildStrategy::Binned, &aabbs);
        let grid = VoxelGrid::new(spec.voxel_centers, spec.voxel_size_m);
        Ok(Self {
            ground_z_m: spec.ground_z_m,
            obstacles,
            bvh,
            grid,
            voxel_cube: Cuboid::new(Vector3::repeat(spec.voxel_size_m / 2.0)),
            counts: [
                spec.spheres.len(),
                spec.capsules.len(),
                spec.cylinders.len(),
                spec.voxel_centers.len(),
                spec.boxes.len(),
            ],
            voxel_size_m: if spec.voxel_centers.is_empty() {
                0.0
            } else {
                spec.voxel_size_m
            },
        })
    }

    /// Calls `f` with every obstacle whose bounding box may overlap `aabb` (solids from the
    /// BVH, then voxels from the grid), until it returns true; returns whether it did.
    fn visit(&self, aabb: &Aabb, f: impl FnMut(&Obstacle) -> bool) -> bool {
        self.visit_near(aabb, None, f)
    }

    /// As [`CollisionWorld::visit`], leaving out voxels whose centres are farther than
    /// `near`'s reach from its segment (every solid whose box overlaps `aabb` is visited).
    fn visit_near(
        &self,
        aabb: &Aabb,
        near: Option<&NearAxis>,
        mut f: impl FnMut(&Obstacle) -> bool,
    ) -> bool {
        for leaf in self.bvh.intersect_aabb(aabb) {
            if f(&self.obstacles[leaf as usize]) {
                return true;
            }
        }
        self.grid
            .visit(aabb, near, |i, c| f(&self.voxel_obstacle(i as usize, c)))
    }

    /// Voxel `index` (centre `c`) as an obstacle.
    fn voxel_obstacle(&self, index: usize, c: &[f64; 3]) -> Obstacle {
        Obstacle {
            kind: ObstacleKind::Voxel,
            index,
            pose: Isometry3::translation(c[0], c[1], c[2]),
            prim: Primitive::Cuboid(self.voxel_cube),
        }
    }

    /// Every obstacle: the solids, then the voxels in index order.
    #[cfg(test)]
    fn every_obstacle(&self) -> Vec<Obstacle> {
        let mut voxels: Vec<(u32, [f64; 3])> = self.grid.cells.clone();
        voxels.sort_unstable_by_key(|&(i, _)| i);
        let mut out = self.obstacles.clone();
        out.extend(
            voxels
                .iter()
                .map(|(i, c)| self.voxel_obstacle(*i as usize, c)),
        );
        out
    }

    /// Height of the ground plane (m), if any.
    pub fn ground_z_m(&self) -> Option<f64> {
        self.ground_z_m
    }

    /// Number of obstacles of a kind.
    pub fn count(&self, kind: ObstacleKind) -> usize {
        self.counts[kind as usize]
    }

    /// Edge length of the voxel cubes (m; 0 without voxels).
    pub fn voxel_size_m(&self) -> f64 {
        self.voxel_size_m
    }
}

/// Spheres, capsules and cylinders of `spec`, checked.
fn push_round_obstacles(spec: &WorldSpec<'_>, obstacles: &mut Vec<Obstacle>) -> Result<()> {
    for (i, (c, r)) in spec.spheres.iter().enumerate() {
        check_point("center", c)
            .and_then(|()| check_size("radius", *r, false))
            .map_err(|e| prefix_error("spheres", i, e))?;
        obstacles.push(Obstacle {
            kind: ObstacleKind::Sphere,
            index: i,
            pose: Isometry3::translation(c.x, c.y, c.z),
            prim: Primitive::Ball(Ball::new(*r)),
        });
    }
    for (i, rod) in spec.capsules.iter().enumerate() {
        check_rod(rod).map_err(|e| prefix_error("capsules", i, e))?;
        obstacles.push(Obstacle {
            kind: ObstacleKind::Capsule,
            index: i,
            pose: Isometry3::identity(),
            prim: Primitive::Capsule(Capsule::new(rod.start, rod.end, rod.radius_m)),
        });
    }
    for (i, rod) in spec.cylinders.iter().enumerate() {
        check_rod(rod).map_err(|e| prefix_error("cylinders", i, e))?;
        let (pose, prim) = cylinder_between("start, end", &rod.start, &rod.end, rod.radius_m)
            .map_err(|e| prefix_error("cylinders", i, e))?;
        obstacles.push(Obstacle {
            kind: ObstacleKind::Cylinder,
            index: i,
            pose,
            prim,
        });
    }
    Ok(())
}

/// Oriented boxes of `spec`, checked.
fn push_box_obstacles(spec: &WorldSpec<'_>, obstacles: &mut Vec<Obstacle>) -> Result<()> {
    for (i, b) in spec.boxes.iter().enumerate() {
        crate::kinematics::check_isometry("world_from_box", &b.world_from_box)
            .and_then(|()| {
                check_point("center", &Point3::from(b.world_from_box.translation.vector))
            })
            .and_then(|()| {
                b.half_extents_m
                    .iter()
                    .try_for_each(|&h| check_size("half_extents_m", h, false))
            })
            .map_err(|e| prefix_error("boxes", i, e))?;
        obstacles.push(Obstacle {
            kind: ObstacleKind::Box,
            index: i,
            pose: b.world_from_box,
            prim: Primitive::Cuboid(Cuboid::new(b.half_extents_m)),
        });
    }
    Ok(())
}

/// The voxel centres and size of `spec`, checked.
fn check_voxels(spec: &WorldSpec<'_>) -> Result<()> {
    if !spec.voxel_centers.is_empty() {
        check_size("voxel_size_m", spec.voxel_size_m, false)?;
    }
    for (i, c) in spec.voxel_centers.iter().enumerate() {
        check_point("voxel_centers", c).map_err(|e| match e {
            NbvError::InvalidArgument { problem, .. } => {
                NbvError::invalid("voxel_centers", format!("row {i} {problem}"))
            }
            other => other,
        })?;
    }
    Ok(())
}

fn check_rod(rod: &Rod) -> Result<()> {
    check_point("start", &rod.start)?;
    check_point("end", &rod.end)?;
    check_size("radius", rod.radius_m, false)
}

/// What an arm primitive touches.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ContactOther {
    /// The ground plane.
    Ground,
    /// An obstacle of the world.
    Obstacle {
        /// Its kind.
        kind: ObstacleKind,
        /// Its index among the world's obstacles of that kind.
        index: usize,
    },
    /// Another primitive of the arm.
    Arm {
        /// The other primitive's index in [`ArmModel::shapes`].
        shape: usize,
        /// Its frame.
        frame: usize,
    },
}

/// A collision found by [`CollisionChecker::first_contact`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Contact {
    /// The arm primitive (index in [`ArmModel::shapes`]).
    pub shape: usize,
    /// Its frame.
    pub frame: usize,
    /// What it touches.
    pub other: ContactOther,
    /// Signed distance (m): `<= 0`, minus the penetration depth.
    pub distance_m: f64,
}

/// Checks arm configurations against a [`CollisionWorld`] (module docs).
#[derive(Debug, Clone)]
pub struct CollisionChecker {
    arm: ArmModel,
    world: CollisionWorld,
    self_collision: bool,
}

impl CollisionChecker {
    /// A checker of `arm` in `world`; `self_collision = false` skips the arm's self pairs.
    pub fn new(arm: ArmModel, world: CollisionWorld, self_collision: bool) -> Self {
        Self {
            arm,
            world,
            self_collision,
        }
    }

    /// The arm.
    pub fn arm(&self) -> &ArmModel {
        &self.arm
    }

    /// The world.
    pub fn world(&self) -> &CollisionWorld {
        &self.world
    }

    /// Whether self-collision is checked.
    pub fn self_collision(&self) -> bool {
        self.self_collision
    }

    /// Whether joints `q` (rad) are free of collisions.
    pub fn is_valid(&self, q: &[f64; N_JOINTS]) -> bool {
        let poses = self.arm.poses(q);
        self.ground_gap(&poses).is_none_or(|(_, gap)| gap > 0.0)
            && !self.any_self_hit(&poses)
            && !self.any_obstacle_hit(&poses)
    }

    /// [`CollisionChecker::is_valid`] for every row of `qs`, in parallel (the result does not
    /// depend on the thread count).
    pub fn are_valid(&self, qs: &[[f64; N_JOINTS]]) -> Vec<bool> {
        qs.par_iter()
            .with_min_len(16)
            .map(|q| self.is_valid(q))
            .collect()
    }

    /// The collision of `q`, or `None` when `q` is valid: the deepest ground contact if any,
    /// else the deepest obstacle contact, else the first self contact in the order of the self
    /// pairs.
    pub fn first_contact(&self, q: &[f64; N_JOINTS]) -> Option<Contact> {
        let poses = self.arm.poses(q);
        if let Some((shape, gap)) = self.ground_gap(&poses) {
            if gap <= 0.0 {
                return Some(Contact {
                    shape,
                    frame: self.arm.parts[shape].frame,
                    other: ContactOther::Ground,
                    distance_m: gap,
                });
            }
        }
        let mut best: Option<Contact> = None;
        for (i, part) in self.arm.parts.iter().enumerate() {
            let pose = &poses.parts[i];
            let aabb = part.prim.shape().compute_aabb(pose);
            let near = self.reach(&poses, i);
            self.world.visit_near(&aabb, Some(&near), |obstacle| {
                if self.part_hits(&poses, i, obstacle) {
                    let d = depth(pose, &part.prim, &obstacle.pose, &obstacle.prim);
                    if best.is_none_or(|b| d < b.distance_m) {
                        best = Some(Contact {
                            shape: i,
                            frame: part.frame,
                            other: ContactOther::Obstacle {
                                kind: obstacle.kind,
                                index: obstacle.index,
                            },
                            distance_m: d,
                        });
                    }
                }
                false
            });
        }
        if best.is_some() {
            return best;
        }
        if self.self_collision {
            for &(i, j) in &self.arm.part_pairs {
                if self.self_pair_hit(&poses, i, j) {
                    let (a, b) = (&self.arm.parts[i], &self.arm.parts[j]);
                    let d = depth(&poses.parts[i], &a.prim, &poses.parts[j], &b.prim);
                    return Some(Contact {
                        shape: i,
                        frame: a.frame,
                        other: ContactOther::Arm {
                            shape: j,
                            frame: b.frame,
                        },
                        distance_m: d,
                    });
                }
            }
        }
        None
    }

    /// The smallest signed distance (m) between the arm and anything checked (ground,
    /// obstacles, self pairs) at `q`, or `max_distance_m` when nothing is closer than that.
    /// Negative values are penetration depths.
    ///
    /// # Errors
    /// [`NbvError::InvalidArgument`] when `max_distance_m` is not finite and `> 0`.
    pub fn clearance_m(&self, q: &[f64; N_JOINTS], max_distance_m: f64) -> Result<f64> {
        check_size("max_distance_m", max_distance_m, false)?;
        let poses = self.arm.poses(q);
        let mut best = max_distance_m;
        if let Some((_, gap)) = self.ground_gap(&poses) {
            best = best.min(gap);
        }
        for (i, part) in self.arm.parts.iter().enumerate() {
            let pose = &poses.parts[i];
            let aabb = part.prim.shape().compute_aabb(pose).loosened(best.max(0.0));
            self.world.visit(&aabb, |obstacle| {
                if let Some(d) =
                    signed_distance(pose, &part.prim, &obstacle.pose, &obstacle.prim, best)
                {
                    best = best.min(d);
                }
                false
            });
        }
        if self.self_collision {
            for &(i, j) in &self.arm.part_pairs {
                let (a, b) = (&self.arm.parts[i], &self.arm.parts[j]);
                let centre_gap =
                    (poses.bounds[i] - poses.bounds[j]).norm() - a.bound_radius - b.bound_radius;
                if centre_gap >= best {
                    continue;
                }
                if let Some(d) =
                    signed_distance(&poses.parts[i], &a.prim, &poses.parts[j], &b.prim, best)
                {
                    best = best.min(d);
                }
            }
        }
        Ok(best)
    }

    /// Whether the straight joint path `q0 -> q1` is free at the configurations of
    /// [`interpolate`] with step `resolution_rad` (both ends included).
    ///
    /// # Errors
    /// [`NbvError::InvalidArgument`] for a resolution that is not finite and `> 0`, or one that
    /// would need more than [`MAX_PATH_CHECKS`] checks.
    pub fn path_is_valid(
        &self,
        q0: &[f64; N_JOINTS],
        q1: &[f64; N_JOINTS],
        resolution_rad: f64,
    ) -> Result<bool> {
        let n = steps_between(q0, q1, resolution_rad, "resolution_rad")?;
        // Coarse to fine (every 8th row first): a blocked path is usually found early.
        let stride = 8.min(n);
        for start in 0..stride {
            let mut k = start;
            while k <= n {
                if !self.is_valid(&lerp(q0, q1, k, n)) {
                    return Ok(false);
                }
                k += stride;
            }
        }
        Ok(true)
    }

    /// Whether the motion `q0 -> q1` is free, decided exactly as OMPL's
    /// `DiscreteMotionValidator::checkMotion(s1, s2)` decides it with this checker as its state
    /// validity checker: `q1` first, then the states `q0 + (q1 - q0) t` at `t = j / n_segments`
    /// for `j = 1 .. n_segments - 1` in the validator's order (the middle of the first interval
    /// left, breadth first), until one collides; `q0` is taken to be valid. Returns the answer
    /// and how many configurations were checked (the validator's calls to its checker).
    ///
    /// # Errors
    /// [`NbvError::InvalidArgument`] naming `n_segments` above [`MAX_PATH_CHECKS`].
    pub fn motion_is_valid(
        &self,
        q0: &[f64; N_JOINTS],
        q1: &[f64; N_JOINTS],
        n_segments: u64,
    ) -> Result<(bool, usize)> {
        if n_segments > MAX_PATH_CHECKS as u64 {
            return Err(NbvError::invalid(
                "n_segments",
                format!("must be at most {MAX_PATH_CHECKS}, got {n_segments}"),
            ));
        }
        if !self.is_valid(q1) {
            return Ok((false, 1));
        }
        let mut checked = 1;
        if n_segments >= 2 {
            let nd = n_segments as f64;
            let mut queue = std::collections::VecDeque::from([(1_u64, n_segments - 1)]);
            while let Some(&(lo, hi)) = queue.front() {
                let mid = u64::midpoint(lo, hi); // (lo + hi) / 2, as OMPL's ints
                let t = mid as f64 / nd;
                // OMPL's RealVectorStateSpace::interpolate, operation for operation
                let q = std::array::from_fn(|j| q0[j] + (q1[j] - q0[j]) * t);
                checked += 1;
                if !self.is_valid(&q) {
                    return Ok((false, checked));
                }
                queue.pop_front();
                if lo < mid {
                    queue.push_back((lo, mid - 1));
                }
                if hi > mid {
                    queue.push_back((mid + 1, hi));
                }
            }
        }
        Ok((true, checked))
    }

    /// Index of the first configuration of `interpolate(waypoints, max_step_rad)` in collision,
    /// or `None` when all are free (the rows are checked in order).
    ///
    /// # Errors
    /// As [`interpolate`].
    pub fn first_invalid_on_path(
        &self,
        waypoints: &[[f64; N_JOINTS]],
        max_step_rad: f64,
    ) -> Result<Option<usize>> {
        for pair in waypoints.windows(2) {
            steps_between(&pair[0], &pair[1], max_step_rad, "max_step_rad")?;
        }
        check_step(max_step_rad, "max_step_rad")?;
        let mut index = 0usize;
        if let Some(first) = waypoints.first() {
            if !self.is_valid(first) {
                return Ok(Some(0));
            }
            index = 1;
        }
        for pair in waypoints.windows(2) {
            let (a, b) = (&pair[0], &pair[1]);
            let n = steps_between(a, b, max_step_rad, "max_step_rad")?;
            for k in 1..=n {
                if !self.is_valid(&lerp(a, b, k, n)) {
                    return Ok(Some(index));
                }
                index += 1;
            }
        }
        Ok(None)
    }

    /// Every obstacle of the world the arm intersects at `q` (ground and self not included),
    /// as `(kind, index)` sorted.
    pub fn touched_obstacles(&self, q: &[f64; N_JOINTS]) -> Vec<(ObstacleKind, usize)> {
        let poses = self.arm.poses(q);
        let mut out = std::collections::BTreeSet::new();
        self.collect_touched(&poses, &mut out);
        out.into_iter().collect()
    }

    /// The union of [`CollisionChecker::touched_obstacles`] over the rows of
    /// `interpolate(waypoints, max_step_rad)`, sorted.
    ///
    /// # Errors
    /// As [`interpolate`].
    pub fn touched_obstacles_on_path(
        &self,
        waypoints: &[[f64; N_JOINTS]],
        max_step_rad: f64,
    ) -> Result<Vec<(ObstacleKind, usize)>> {
        let rows = interpolate(waypoints, max_step_rad)?;
        // runs of rows in parallel (a set union, the same for any thread count); in a run, an
        // obstacle touched on one row is not tested again on the next ones
        let run = rows
            .len()
            .div_ceil(4 * rayon::current_num_threads())
            .max(16);
        let none = || -> Vec<Vec<bool>> {
            OBSTACLE_KINDS
                .iter()
                .map(|&kind| vec![false; self.world.count(kind)])
                .collect()
        };
        let touched = rows
            .par_chunks(run)
            .map(|rows| {
                let mut touched = none();
                for q in rows {
                    let poses = self.arm.poses(q);
                    for (i, part) in self.arm.parts.iter().enumerate() {
                        let aabb = part.prim.shape().compute_aabb(&poses.parts[i]);
                        let near = self.reach(&poses, i);
                        self.world.visit_near(&aabb, Some(&near), |obstacle| {
                            let seen = &mut touched[obstacle.kind as usize][obstacle.index];
                            if !*seen && self.part_hits(&poses, i, obstacle) {
                                *seen = true;
                            }
                            false
                        });
                    }
                }
                touched
            })
            .reduce(none, |mut a, b| {
                for (a, b) in a.iter_mut().zip(&b) {
                    for (a, &b) in a.iter_mut().zip(b) {
                        *a |= b;
                    }
                }
                a
            });
        let mut out: Vec<(ObstacleKind, usize)> = OBSTACLE_KINDS
            .iter()
            .zip(&touched)
            .flat_map(|(&kind, flags)| {
                flags
                    .iter()
                    .enumerate()
                    .filter(|(_, &t)| t)
                    .map(move |(index, _)| (kind, index))
            })
            .collect();
        out.sort_unstable();
        Ok(out)
    }

    fn collect_touched(
        &self,
        poses: &Poses,
        out: &mut std::collections::BTreeSet<(ObstacleKind, usize)>,
    ) {
        for (i, part) in self.arm.parts.iter().enumerate() {
            let pose = &poses.parts[i];
            let aabb = part.prim.shape().compute_aabb(pose);
            let near = self.reach(poses, i);
            self.world.visit_near(&aabb, Some(&near), |obstacle| {
                if self.part_hits(poses, i, obstacle) {
                    out.insert((obstacle.kind, obstacle.index));
                }
                false
            });
        }
    }

    /// The voxel centres primitive `i` (at `poses`) can reach: within its bounding radius plus
    /// a cube's half diagonal of its axis (the first quick test of
    /// [`CollisionChecker::part_hits`], which rejects every other voxel), so leaving the others
    /// out of a visit changes no answer.
    fn reach(&self, poses: &Poses, i: usize) -> NearAxis {
        let (a, b) = poses.axes[i];
        NearAxis {
            a,
            b,
            within_m: self.arm.parts[i].axis_radius + self.world.voxel_size_m / 2.0 * 3f64.sqrt(),
        }
    }

    /// Whether arm primitive `i` (at `poses`) intersects `obstacle`. Voxel cubes first get the
    /// quick tests of their centre `c` (distance `d` to the primitive's axis) that decide what
    /// the exact test would: no intersection is possible when `d` exceeds the bounding radius
    /// plus the cube's half diagonal; a capsule of radius `r` whose axis comes within `r + h`
    /// of `c` (`h` the cube's half edge) reaches the ball of radius `h` inside the cube, and so
    /// does a cylinder when the closest axis point is the foot of the perpendicular from `c`
    /// (then the closest point of the cylinder is on its side). Only the cubes in between get
    /// parry's exact test.
    fn part_hits(&self, poses: &Poses, i: usize, obstacle: &Obstacle) -> bool {
        let part = &self.arm.parts[i];
        let voxel_half_m = self.world.voxel_size_m / 2.0;
        if obstacle.kind == ObstacleKind::Voxel {
            let c = Point3::from(obstacle.pose.translation.vector);
            let (a, b) = &poses.axes[i];
            let (d, between) = segment_closest(&c, a, b);
            if d > part.axis_radius + voxel_half_m * 3f64.sqrt() {
                return false;
            }
            let side = part.is_capsule || (part.is_cylinder && between);
            if side && d <= part.axis_radius + voxel_half_m {
                return true;
            }
        }
        hit(&poses.parts[i], &part.prim, &obstacle.pose, &obstacle.prim)
    }

    /// Ground gap (m) of the lowest non-base primitive, with its index.
    fn ground_gap(&self, poses: &Poses) -> Option<(usize, f64)> {
        let ground = self.world.ground_z_m?;
        let mut best: Option<(usize, f64)> = None;
        for (i, part) in self.arm.parts.iter().enumerate() {
            if part.frame == BASE_FRAME {
                continue;
            }
            let gap = part.prim.lowest_z(&poses.parts[i]) - ground;
            if best.is_none_or(|(_, g)| gap < g) {
                best = Some((i, gap));
            }
        }
        best
    }

    fn any_obstacle_hit(&self, poses: &Poses) -> bool {
        if self.world.obstacles.is_empty() && self.world.grid.is_empty() {
            return false;
        }
        self.arm.parts.iter().enumerate().any(|(i, part)| {
            let pose = &poses.parts[i];
            let aabb = part.prim.shape().compute_aabb(pose);
            let near = self.reach(poses, i);
            self.world.visit_near(&aabb, Some(&near), |obstacle| {
                self.part_hits(poses, i, obstacle)
            })
        })
    }

    fn self_pair_hit(&self, poses: &Poses, i: usize, j: usize) -> bool {
        let (a, b) = (&self.arm.parts[i], &self.arm.parts[j]);
        let reach = a.bound_radius + b.bound_radius;
        if (poses.bounds[i] - poses.bounds[j]).norm_squared() > reach * reach {
            return false;
        }
        hit(&poses.parts[i], &a.prim, &poses.parts[j], &b.prim)
    }

    fn any_self_hit(&self, poses: &Poses) -> bool {
        self.self_collision
            && self
                .arm
                .part_pairs
                .iter()
                .any(|&(i, j)| self.self_pair_hit(poses, i, j))
    }
}

/// Exact intersection test (touching counts). Every pair of our primitives is supported by
/// parry's dispatcher; an unsupported pair would be a bug and counts as a hit (safe side).
fn hit(pa: &Isometry3<f64>, a: &Primitive, pb: &Isometry3<f64>, b: &Primitive) -> bool {
    query::intersection_test(pa, a.shape(), pb, b.shape()).unwrap_or(true)
}

/// Signed distance of two intersecting primitives (`<= 0`); 0 when parry cannot tell.
fn depth(pa: &Isometry3<f64>, a: &Primitive, pb: &Isometry3<f64>, b: &Primitive) -> f64 {
    match query::contact(pa, a.shape(), pb, b.shape(), 0.0) {
        Ok(Some(c)) => c.dist.min(0.0),
        _ => 0.0,
    }
}

/// Signed distance of two primitives when below `limit` (m).
fn signed_distance(
    pa: &Isometry3<f64>,
    a: &Primitive,
    pb: &Isometry3<f64>,
    b: &Primitive,
    limit: f64,
) -> Option<f64> {
    match query::contact(pa, a.shape(), pb, b.shape(), limit.max(0.0)) {
        Ok(Some(c)) => Some(c.dist),
        _ if hit(pa, a, pb, b) => Some(0.0),
        _ => None,
    }
}

fn check_step(step_rad: f64, name: &'static str) -> Result<()> {
    if step_rad.is_finite() && step_rad > 0.0 {
        Ok(())
    } else {
        Err(NbvError::invalid(
            name,
            format!("must be a finite angle > 0 (rad), got {step_rad}"),
        ))
    }
}

/// Number of steps `n` of [`interpolate`] between `a` and `b`.
fn steps_between(
    a: &[f64; N_JOINTS],
    b: &[f64; N_JOINTS],
    step_rad: f64,
    name: &'static str,
) -> Result<usize> {
    check_step(step_rad, name)?;
    let max_change = a
        .iter()
        .zip(b)
        .map(|(x, y)| (y - x).abs())
        .fold(0.0_f64, f64::max);
    let steps = (max_change / step_rad - 1e-12).ceil().max(1.0);
    if !steps.is_finite() || steps > MAX_PATH_CHECKS as f64 {
        return Err(NbvError::invalid(
            name,
            format!(
                "{step_rad} rad over a joint change of {max_change} rad would need {steps} checks, more than {MAX_PATH_CHECKS}"
            ),
        ));
    }
    Ok(steps as usize)
}

/// Row `k` of `n` between `a` and `b`: `a + (k / n) (b - a)`, exactly as numpy computes it.
fn lerp(a: &[f64; N_JOINTS], b: &[f64; N_JOINTS], k: usize, n: usize) -> [f64; N_JOINTS] {
    let t = k as f64 / n as f64;
    std::array::from_fn(|j| a[j] + t * (b[j] - a[j]))
}

/// `waypoints` densified so that no joint moves more than `max_step_rad` between rows: each
/// segment `a -> b` becomes `a + (k / n)(b - a)` for `k = 1..=n` with
/// `n = max(1, ceil(max |b - a| / max_step_rad - 1e-12))`, after the first row.
///
/// # Errors
/// [`NbvError::InvalidArgument`] for a step that is not finite and `> 0`, or a segment that
/// would need more than [`MAX_PATH_CHECKS`] rows.
pub fn interpolate(
    waypoints: &[[f64; N_JOINTS]],
    max_step_rad: f64,
) -> Result<Vec<[f64; N_JOINTS]>> {
    check_step(max_step_rad, "max_step_rad")?;
    let mut out = Vec::with_capacity(waypoints.len());
    if let Some(first) = waypoints.first() {
        out.push(*first);
    }
    for pair in waypoints.windows(2) {
        let n = steps_between(&pair[0], &pair[1], max_step_rad, "max_step_rad")?;
        out.extend((1..=n).map(|k| lerp(&pair[0], &pair[1], k, n)));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kinematics::{CAMERA_FRAME, UR5E_DH};

    /// The arm primitives of `applenbv.world.robot.kinematics` (`ARM_SHAPES` + camera box).
    fn ur5e_shapes() -> Vec<LinkShape> {
        let p = Point3::new;
        let a = UR5E_DH.a_m;
        let d = UR5E_DH.d_m;
        let cap = |frame, p0, p1, r| LinkShape {
            frame,
            kind: LinkShapeKind::Capsule,
            p0,
            p1,
            radius_m: r,
        };
        let up = 0.138;
        let fore = 0.138 - 0.131;
        vec![
            LinkShape {
                frame: 0,
                kind: LinkShapeKind::Cylinder,
                p0: p(0.0, 0.0, 0.0),
                p1: p(0.0, 0.0, 0.10),
                radius_m: 0.075,
            },
            cap(1, p(0.0, 0.0, 0.10), p(0.0, 0.0, 0.1625), 0.06),
            cap(2, p(0.0, 0.0, 0.0), p(0.0, 0.0, up), 0.06),
            cap(2, p(0.0, 0.0, up), p(a[1], 0.0, up), 0.05),
            cap(2, p(a[1], 0.0, up), p(a[1], 0.0, 0.02), 0.05),
            cap(3, p(0.0, 0.0, fore), p(a[2], 0.0, fore), 0.038),
            cap(4, p(0.0, 0.0, 0.0), p(0.0, 0.0, d[3]), 0.045),
            cap(5, p(0.0, 0.0, 0.0), p(0.0, 0.0, d[4]), 0.045),
            LinkShape {
                frame: 6,
                kind: LinkShapeKind::Cylinder,
                p0: p(0.0, 0.0, 0.02),
                p1: p(0.0, 0.0, d[5]),
                radius_m: 0.045,
            },
            LinkShape {
                frame: CAMERA_FRAME,
                kind: LinkShapeKind::Box {
                    half_x_m: 0.045,
                    half_y_m: 0.015,
                },
                p0: p(0.0, 0.0, -0.05),
                p1: p(0.0, 0.0, 0.0),
                radius_m: 0.0,
            },
        ]
    }

    pub(super) const HOME: [f64; 6] = [
        2.052_292_148_318_86,
        -2.008_699_849_761_219,
        1.128_627_467_350_325_8,
        0.880_072_382_410_893_5,
        0.481_495_821_523_963_1,
        -std::f64::consts::PI,
    ];

    fn self_pairs() -> Vec<(usize, usize)> {
        // Links with shapes: 0..=6 and 8; all pairs minus neighbours, wrist1/wrist3 and the
        // never-touching pairs of kinematics.py.
        let skip = [
            (0, 1),
            (1, 2),
            (2, 3),
            (3, 4),
            (4, 5),
            (5, 6),
            (6, 8),
            (4, 6),
            (0, 2),
            (3, 5),
            (5, 8),
            (4, 8),
        ];
        let links = [0, 1, 2, 3, 4, 5, 6, 8];
        let mut out = Vec::new();
        for (x, &a) in links.iter().enumerate() {
            for &b in &links[x + 1..] {
                if !skip.contains(&(a, b)) {
                    out.push((a, b));
                }
            }
        }
        out
    }

    /// The `UR5e` at the origin with the camera 5 cm off the flange.
    pub(super) fn ur5e_arm() -> ArmModel {
        let kin = ArmKinematics::ur5e(
            Isometry3::identity(),
            Isometry3::translation(0.0, 0.0, 0.05),
        )
        .unwrap();
        ArmModel::new(kin, &ur5e_shapes(), &self_pairs()).unwrap()
    }

    fn checker(spec: &WorldSpec<'_>) -> CollisionChecker {
        CollisionChecker::new(ur5e_arm(), CollisionWorld::new(spec).unwrap(), true)
    }

    #[test]
    fn home_is_free_and_a_sphere_on_the_camera_is_not() {
        let free = checker(&WorldSpec {
            ground_z_m: Some(0.0),
            ..WorldSpec::default()
        });
        assert!(free.is_valid(&HOME));
        let cam = free
            .arm()
            .kinematics()
            .world_from_camera(&HOME)
            .translation
            .vector;
        let spheres = [(Point3::from(cam), 0.02)];
        let blocked = checker(&WorldSpec {
            ground_z_m: Some(0.0),
            spheres: &spheres,
            ..WorldSpec::default()
        });
        assert!(!blocked.is_valid(&HOME));
        let contact = blocked.first_contact(&HOME).unwrap();
        assert_eq!(
            contact.other,
            ContactOther::Obstacle {
                kind: ObstacleKind::Sphere,
                index: 0
            }
        );
        assert!(contact.distance_m < 0.0);
    }

    #[test]
    fn voxels_block_where_they_are_and_not_elsewhere() {
        let cam = checker(&WorldSpec::default())
            .arm()
            .kinematics()
            .world_from_camera(&HOME)
            .translation
            .vector;
        // A wall of voxels 10 cm in front of the camera (+x), then one right at the camera.
        let mut wall = Vec::new();
        for iy in -20..=20 {
            for iz in -20..=20 {
                wall.push(Point3::new(
                    cam.x + 0.1,
                    cam.y + 0.01 * f64::from(iy),
                    cam.z + 0.01 * f64::from(iz),
                ));
            }
        }
        let c = checker(&WorldSpec {
            voxel_centers: &wall,
            voxel_size_m: 0.01,
            ..WorldSpec::default()
        });
        assert!(c.is_valid(&HOME));
        let clearance = c.clearance_m(&HOME, 0.5).unwrap();
        assert!(clearance > 0.0 && clearance < 0.1, "{clearance}");
        wall.push(Point3::from(cam));
        let c = checker(&WorldSpec {
            voxel_centers: &wall,
            voxel_size_m: 0.01,
            ..WorldSpec::default()
        });
        assert!(!c.is_valid(&HOME));
        match c.first_contact(&HOME).unwrap().other {
            ContactOther::Obstacle { kind, index } => {
                assert_eq!(kind, ObstacleKind::Voxel);
                assert_eq!(index, wall.len() - 1);
            }
            other => panic!("{other:?}"),
        }
    }

    /// `n` points drawn uniformly from the box around the arm at home.
    fn random_cloud(rng: &mut rand_chacha::ChaCha8Rng, n: usize) -> Vec<Point3<f64>> {
        use rand::Rng;
        (0..n)
            .map(|_| {
                Point3::new(
                    rng.gen_range(-0.9..0.9),
                    rng.gen_range(-0.9..0.9),
                    rng.gen_range(0.0..1.2),
                )
            })
            .collect()
    }

    /// The quick tests of a voxel's centre against the primitive's bounding capsule (in
    /// `part_hits`) only ever decide what parry's exact test would: over random configurations
    /// in a cloud of voxels around the arm, `is_valid` equals "no primitive intersects any
    /// voxel" by parry alone, and the touched voxels are the ones parry alone finds.
    #[test]
    fn voxel_quick_tests_agree_with_the_exact_test() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let cloud = random_cloud(&mut rng, 300);
        let c = checker(&WorldSpec {
            voxel_centers: &cloud,
            voxel_size_m: 0.02,
            ..WorldSpec::default()
        });
        let (mut n_free, mut n_hit) = (0, 0);
        let every = c.world.every_obstacle();
        assert_eq!(every.len(), cloud.len());
        for _ in 0..300 {
            let q: [f64; N_JOINTS] = std::array::from_fn(|_| rng.gen_range(-3.1..3.1));
            let poses = c.arm.poses(&q);
            let exact = c.arm.parts.iter().enumerate().any(|(i, part)| {
                every
                    .iter()
                    .any(|o| hit(&poses.parts[i], &part.prim, &o.pose, &o.prim))
            });
            assert_eq!(c.any_obstacle_hit(&poses), exact, "{q:?}");
            let exact_set: Vec<(ObstacleKind, usize)> = every
                .iter()
                .filter(|o| {
                    c.arm
                        .parts
                        .iter()
                        .enumerate()
                        .any(|(i, part)| hit(&poses.parts[i], &part.prim, &o.pose, &o.prim))
                })
                .map(|o| (o.kind, o.index))
                .collect();
            assert_eq!(c.touched_obstacles(&q), exact_set, "{q:?}");
            if exact {
                n_hit += 1;
            } else {
                n_free += 1;
            }
        }
        assert!(n_free > 10 && n_hit > 10, "free {n_free}, hit {n_hit}");
    }

    /// In a dense cloud of 1 cm voxels filling the space in front of the camera (as an unseen
    /// canopy does), where most blocks a primitive's box overlaps are out of its reach
    /// and skipped, the checker still answers as parry over every voxel: `is_valid`, the
    /// touched voxels, and the depth of the first contact; some configurations are free.
    #[test]
    fn skipping_blocks_out_of_reach_changes_no_answer_in_a_dense_cloud() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(13);
        let arm = ur5e_arm();
        let camera = arm.kinematics().world_from_camera(&HOME);
        // a 40 cm cube of cells half full, its near face 2 cm in front of the camera
        let centre = camera.translation.vector + camera.rotation * Vector3::z() * 0.22;
        let mut cloud = Vec::new();
        for x in -20..20 {
            for y in -20..20 {
                for z in -20..20 {
                    let offset = Vector3::new(f64::from(x), f64::from(y), f64::from(z)) * 0.01;
                    if rng.gen_bool(0.5) {
                        cloud.push(Point3::from(centre + offset));
                    }
                }
            }
        }
        let c = checker(&WorldSpec {
            voxel_centers: &cloud,
            voxel_size_m: 0.01,
            ..WorldSpec::default()
        });
        let every = c.world.every_obstacle();
        let (mut n_free, mut n_hit) = (0, 0);
        for _ in 0..40 {
            let q: [f64; N_JOINTS] = std::array::from_fn(|j| HOME[j] + rng.gen_range(-0.3..0.3));
            let poses = c.arm.poses(&q);
            let hits: Vec<(usize, &Obstacle)> = every
                .iter()
                .flat_map(|o| {
                    c.arm
                        .parts
                        .iter()
                        .enumerate()
                        .filter(|(i, part)| hit(&poses.parts[*i], &part.prim, &o.pose, &o.prim))
                        .map(move |(i, _)| (i, o))
                })
                .collect();
            assert_eq!(c.any_obstacle_hit(&poses), !hits.is_empty(), "{q:?}");
            let mut exact_set: Vec<(ObstacleKind, usize)> =
                hits.iter().map(|(_, o)| (o.kind, o.index)).collect();
            exact_set.dedup();
            assert_eq!(c.touched_obstacles(&q), exact_set, "{q:?}");
            let deepest = hits
                .iter()
                .map(|(i, o)| depth(&poses.parts[*i], &c.arm.parts[*i].prim, &o.pose, &o.prim))
                .fold(f64::INFINITY, f64::min);
            match c.first_contact(&q) {
                Some(Contact {
                    other: ContactOther::Obstacle { .. },
                    distance_m,
                    ..
                }) => {
                    assert_eq!(distance_m.to_bits(), deepest.to_bits(), "{q:?}");
                    n_hit += 1;
                }
                Some(other) => panic!("{q:?}: {other:?}"),
                None => {
                    assert!(hits.is_empty(), "{q:?}");
                    n_free += 1;
                }
            }
        }
        assert!(n_free > 3 && n_hit > 3, "free {n_free}, hit {n_hit}");
    }

    /// A path's touched obstacles (each tested until touched once) are the union of the
    /// touched obstacles of its rows.
    #[test]
    fn touched_on_a_path_is_the_union_over_its_rows() {
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let cloud = random_cloud(&mut rng, 3000);
        let spheres = [(Point3::new(0.3, 0.2, 0.5), 0.05)];
        let c = checker(&WorldSpec {
            voxel_centers: &cloud,
            voxel_size_m: 0.03,
            spheres: &spheres,
            ..WorldSpec::default()
        });
        let ends = [
            HOME,
            [0.4, -1.2, 1.0, -1.5, -1.2, 0.3],
            [-0.6, -1.9, 1.6, -0.9, -1.5, -0.4],
        ];
        let step = 0.01;
        let path = c.touched_obstacles_on_path(&ends, step).unwrap();
        let mut union = std::collections::BTreeSet::new();
        for q in interpolate(&ends, step).unwrap() {
            union.extend(c.touched_obstacles(&q));
        }
        assert!(union.len() > 20, "{}", union.len());
        assert_eq!(path, union.into_iter().collect::<Vec<_>>());
    }

    /// Every primitive stays inside its path box on every row (a voxel at a box corner just
    /// outside is never touched, one inside the axis is), and the boxes are tight to the margin.
    #[test]
    fn part_boxes_hold_the_primitives_on_every_row() {
        let c = checker(&WorldSpec::default());
        let ends = [HOME, [0.4, -1.2, 1.0, -1.5, -1.2, 0.3]];
        let step = 0.02;
        let boxes = c.arm().part_boxes_on_path(&ends, step, 0.0).unwrap();
        assert_eq!(boxes.len(), c.arm().parts.len());
        for q in interpolate(&ends, step).unwrap() {
            let poses = c.arm().poses(&q);
            for (i, part) in c.arm().parts.iter().enumerate() {
                let aabb = part.prim.shape().compute_aabb(&poses.parts[i]);
                let (lo, hi) = boxes[i];
                for axis in 0..3 {
                    assert!(aabb.mins[axis] >= lo[axis] - 1e-12, "part {i} axis {axis}");
                    assert!(aabb.maxs[axis] <= hi[axis] + 1e-12, "part {i} axis {axis}");
                }
            }
        }
        let grown = c.arm().part_boxes_on_path(&ends, step, 0.01).unwrap();
        for (b, g) in boxes.iter().zip(&grown) {
            for axis in 0..3 {
                assert!((b.0[axis] - g.0[axis] - 0.01).abs() < 1e-12);
                assert!((g.1[axis] - b.1[axis] - 0.01).abs() < 1e-12);
            }
        }
        assert!(c.arm().part_boxes_on_path(&ends, step, -0.1).is_err());
        assert!(c.arm().part_boxes_on_path(&ends, 0.0, 0.0).is_err());
    }

    #[test]
    fn ground_and_self_collisions_are_found() {
        let c = checker(&WorldSpec {
            ground_z_m: Some(0.0),
            ..WorldSpec::default()
        });
        // Shoulder lift down by 90 degrees from horizontal: the arm points into the floor.
        let down = [0.0, std::f64::consts::FRAC_PI_2, 0.0, 0.0, 0.0, 0.0];
        let contact = c.first_contact(&down).unwrap();
        assert_eq!(contact.other, ContactOther::Ground);
        assert!(!c.is_valid(&down));
        // Elbow folded fully back: the forearm lies on the upper arm's offset tube.
        let folded = [
            0.0,
            -std::f64::consts::FRAC_PI_2,
            std::f64::consts::PI,
            0.0,
            0.0,
            0.0,
        ];
        assert!(!c.is_valid(&folded));
        assert!(matches!(
            c.first_contact(&folded).unwrap().other,
            ContactOther::Arm { .. } | ContactOther::Ground
        ));
    }

    #[test]
    fn interpolation_matches_the_python_rule() {
        let a = [0.0; 6];
        let b = [0.1, -0.05, 0.0, 0.0, 0.0, 0.0];
        let rows = interpolate(&[a, b], 0.01).unwrap();
        assert_eq!(rows.len(), 11);
        assert!(rows[10].iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-15));
        let rows = interpolate(&[a, a], 0.01).unwrap();
        assert_eq!(rows.len(), 2);
        assert!(interpolate(&[a, b], 0.0).is_err());
        assert!(interpolate(&[a, b], 1e-12).is_err());
    }

    #[test]
    fn path_check_agrees_with_pointwise_checks() {
        let apples = [
            (Point3::new(0.8, -0.07, 0.62), 0.07),
            (Point3::new(0.75, 0.11, 0.67), 0.07),
        ];
        let c = checker(&WorldSpec {
            ground_z_m: Some(0.0),
            spheres: &apples,
            ..WorldSpec::default()
        });
        for t in path_targets() {
            let step = 0.25_f64.to_radians();
            let rows = interpolate(&[HOME, t], step).unwrap();
            let pointwise = rows.iter().all(|q| c.is_valid(q));
            assert_eq!(c.path_is_valid(&HOME, &t, step).unwrap(), pointwise);
            let first = c.first_invalid_on_path(&[HOME, t], step).unwrap();
            assert_eq!(first, rows.iter().position(|q| !c.is_valid(q)));
        }
    }

    /// Goals of straight paths from `HOME`: three far-off ones and a pan of the shoulder (the
    /// last).
    fn path_targets() -> [[f64; N_JOINTS]; 4] {
        [
            [1.6, -1.8, 1.3, 0.6, 0.5, -3.0],
            [0.2, -1.0, 0.5, 0.3, 1.2, 0.0],
            [2.5, -2.5, 2.0, 1.5, -0.5, -2.0],
            [
                HOME[0] - 1.5,
                HOME[1] + 0.6,
                HOME[2],
                HOME[3],
                HOME[4],
                HOME[5],
            ],
        ]
    }

    #[test]
    fn the_bisecting_motion_check_checks_the_states_between_in_order_until_one_collides() {
        let pan = path_targets()[3];
        // a sphere where the camera passes halfway through the pan: that motion is blocked
        let halfway: [f64; N_JOINTS] = std::array::from_fn(|k| 0.5 * (HOME[k] + pan[k]));
        let camera = ur5e_arm()
            .kinematics()
            .world_from_camera(&halfway)
            .translation
            .vector;
        let apples = [
            (Point3::new(0.8, -0.07, 0.62), 0.07),
            (Point3::from(camera), 0.05),
        ];
        let c = checker(&WorldSpec {
            ground_z_m: Some(0.0),
            spheres: &apples,
            ..WorldSpec::default()
        });
        let mut n_blocked = 0;
        for t in path_targets() {
            for n in [0_u64, 1, 2, 3, 7, 64, 301] {
                let states: Vec<[f64; N_JOINTS]> = (1..n.max(1))
                    .map(|j| {
                        let t_j = j as f64 / n as f64;
                        std::array::from_fn(|k| HOME[k] + (t[k] - HOME[k]) * t_j)
                    })
                    .collect();
                let free = c.is_valid(&t) && states.iter().all(|q| c.is_valid(q));
                let (valid, checked) = c.motion_is_valid(&HOME, &t, n).unwrap();
                assert_eq!(valid, free, "{t:?} in {n}");
                // a free motion checks the goal and every state between, each once
                if valid {
                    assert_eq!(checked, 1 + states.len());
                } else {
                    n_blocked += 1;
                    assert!((1..=1 + states.len()).contains(&checked));
                }
            }
        }
        assert!(n_blocked > 0);
        assert!(c.motion_is_valid(&HOME, &HOME, 1 << 40).is_err());
    }

    #[test]
    fn bad_worlds_name_the_field() {
        let spheres = [(Point3::new(0.0, 0.0, f64::NAN), 0.1)];
        let err = CollisionWorld::new(&WorldSpec {
            spheres: &spheres,
            ..WorldSpec::default()
        })
        .unwrap_err()
        .to_string();
        assert!(err.starts_with("spheres [0] center"), "{err}");
        let voxels = [Point3::new(0.0, 0.0, 0.0)];
        let err = CollisionWorld::new(&WorldSpec {
            voxel_centers: &voxels,
            voxel_size_m: -1.0,
            ..WorldSpec::default()
        })
        .unwrap_err()
        .to_string();
        assert!(err.starts_with("voxel_size_m"), "{err}");
        let rods = [Rod {
            start: Point3::origin(),
            end: Point3::origin(),
            radius_m: 0.01,
        }];
        let err = CollisionWorld::new(&WorldSpec {
            cylinders: &rods,
            ..WorldSpec::default()
        })
        .unwrap_err()
        .to_string();
        assert!(err.starts_with("cylinders [0]"), "{err}");
    }
}
