//! Next-best-view selection: apple identities, per-bin point counts and visited bins across calls.
//!
//! Each [`NbvPlanner::next_view`] call gets the current cloud and the spheres fitted to it:
//! 1. **Identity.** Every sphere is matched to a known apple when their centres are closer than
//!    the known apple's radius. Matching is greedy over all (sphere, apple) pairs sorted by
//!    centre distance, ties by sphere index then apple id, each sphere and each apple used at most
//!    once; unmatched spheres become new apples, numbered in sphere order. A matched apple takes
//!    the sphere's centre and radius (the latest fit wins).
//! 2. **Counts.** For every matched apple, its sphere's inlier points are counted per bin
//!    ([`crate::bins`]) around the updated centre. An apple that no sphere matched this call keeps
//!    its centre, radius and counts from the last call that saw it.
//! 3. **Choice.** Candidates are the front-facing bins ([`FRONT_BINS`]) of every known apple that
//!    are not visited and have fewer than `min_points_per_bin` points, sorted by count, then apple
//!    id, then bin. The first candidate whose view has a clear line of sight is returned and
//!    marked visited.
//! 4. **Line of sight.** The segment from the camera position to the bin's surface point
//!    `c + r·v` must not pass through the ball of another apple fitted in this call (parry ray
//!    casts against [`Ball`]s; apples not fitted this call are not obstacles, since their fit is
//!    the stale one), and the camera must not lie inside its own apple. A blocked candidate is skipped
//!    for this call only — it is *not* marked visited, because the next fit may move the blocking
//!    apple — and is listed in [`NbvPlanner::last_blocked`].
//!
//! `next_view` returns `None` when no candidate is left: every front-facing bin of every apple has
//! at least `min_points_per_bin` points or was visited, or every remaining candidate was blocked
//! this call (then [`NbvPlanner::last_blocked`] is non-empty). The caller marks a bin whose view
//! proved unreachable with [`NbvPlanner::mark_visited`].

use std::collections::BTreeSet;
use std::time::Instant;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion};
use parry3d_f64::query::{Ray, RayCast};
use parry3d_f64::shape::Ball;

use crate::bins::{check_bin, BinFrame, FRONT_BINS, N_BINS};
use crate::error::{check_finite3, check_positive};
use crate::views::{view_for_bin, ReachLimits, View, ViewSettings};
use crate::{NbvError, Result};

/// Sphere centres and radii beyond this (metres) are rejected: no orchard is that large, and
/// view geometry on such values would overflow.
pub const MAX_COORDINATE_M: f64 = 1e6;

/// The planner's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlannerConfig {
    /// Views (standoff, clamps) and the bins' azimuth reference.
    pub view: ViewSettings,
    /// A bin with at least this many points is considered seen.
    pub min_points_per_bin: u64,
}

/// One fitted sphere as the planner sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SphereObservation<'a> {
    /// Fitted centre (world frame).
    pub center: [f64; 3],
    /// Fitted radius (metres).
    pub radius: f64,
    /// Rows of the cloud that belong to this sphere.
    pub inlier_indices: &'a [i64],
}

/// A known apple.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Apple {
    center: Point3<f64>,
    radius: f64,
    counts: [u64; N_BINS],
}

/// Holds apple identities, their bin counts and the visited bins across calls (module docs).
///
/// ```
/// use nbv_core::planner::{NbvPlanner, PlannerConfig, SphereObservation};
///
/// let config = PlannerConfig::new([0.0; 3], [0.0, 0.0, 0.1625], 0.8, 0.2, None, 100)?;
/// let mut planner = NbvPlanner::new(config);
/// let apple = SphereObservation { center: [0.8, -0.07, 0.6], radius: 0.05, inlier_indices: &[] };
/// // No points yet: every front bin is empty, bin 0 of apple 0 comes first.
/// let view = planner.next_view(&[], &[apple])?.expect("a view");
/// assert_eq!((view.apple, view.bin), (Some(0), 0));
/// assert!(view.position.z >= 0.2);
/// assert_eq!(planner.visited(), vec![(0, 0)]);
/// # Ok::<(), nbv_core::NbvError>(())
/// ```
#[derive(Debug, Clone)]
pub struct NbvPlanner {
    config: PlannerConfig,
    apples: Vec<Apple>,
    visited: BTreeSet<(usize, usize)>,
    last_blocked: Vec<(usize, usize)>,
    last_assignment: Vec<usize>,
    last_selection_ms: f64,
}

impl NbvPlanner {
    /// A planner with no apples and no visited bins.
    pub fn new(config: PlannerConfig) -> Self {
        Self {
            config,
            apples: Vec::new(),
            visited: BTreeSet::new(),
            last_blocked: Vec::new(),
            last_assignment: Vec::new(),
            last_selection_ms: 0.0,
        }
    }

    /// The settings.
    pub fn config(&self) -> &PlannerConfig {
        &self.config
    }

    /// The view of the least-filled unvisited front-facing bin with a clear line of sight, or
    /// `None` (module docs). Validates everything before changing any state, so an error leaves
    /// the planner as it was.
    ///
    /// # Errors
    /// [`NbvError::InvalidArgument`] naming `points` (a non-finite point) or
    /// `spheres[i].center` / `spheres[i].radius` / `spheres[i].inlier_indices` (non-finite centre,
    /// radius not > 0, centre or radius beyond [`MAX_COORDINATE_M`], index outside
    /// `0..len(points)`), with `i` given in the message.
    pub fn next_view(
        &mut self,
        points: &[Point3<f64>],
        spheres: &[SphereObservation<'_>],
    ) -> Result<Option<View>> {
        let start = Instant::now();
        let result = self.select(points, spheres);
        self.last_selection_ms = start.elapsed().as_secs_f64() * 1e3;
        result
    }

    fn select(
        &mut self,
        points: &[Point3<f64>],
        spheres: &[SphereObservation<'_>],
    ) -> Result<Option<View>> {
        validate(points, spheres)?;
        let toward = self.config.view.toward_in_world;
        // Bin frames first: they can fail (toward directly above a centre) before any state moves.
        let frames = spheres
            .iter()
            .map(|s| BinFrame::new(s.center, toward))
            .collect::<Result<Vec<_>>>()?;
        let assignment = self.assign(spheres);
        for ((sphere, frame), &apple) in spheres.iter().zip(&frames).zip(&assignment) {
            let mut counts = [0; N_BINS];
            for &row in sphere.inlier_indices {
                // In range: checked by `validate`.
                if let Some(point) = points.get(row as usize) {
                    counts[frame.bin_of(point)] += 1;
                }
            }
            let entry = Apple {
                center: frame.center(),
                radius: sphere.radius,
                counts,
            };
            if let Some(known) = self.apples.get_mut(apple) {
                *known = entry;
            } else {
                self.apples.push(entry);
            }
        }
        self.last_assignment = assignment;
        self.last_blocked.clear();

        let mut candidates: Vec<(u64, usize, usize)> = Vec::new();
        for (id, apple) in self.apples.iter().enumerate() {
            for &bin in &FRONT_BINS {
                let count = apple.counts[bin];
                if count < self.config.min_points_per_bin && !self.visited.contains(&(id, bin)) {
                    candidates.push((count, id, bin));
                }
            }
        }
        candidates.sort_unstable();
        for (_, id, bin) in candidates {
            let Some(apple) = self.apples.get(id) else {
                continue;
            };
            let mut view = view_for_bin(apple.center.coords.into(), bin, &self.config.view)?;
            view.apple = Some(id);
            let frame = BinFrame::new(apple.center.coords.into(), toward)?;
            let surface = apple.center + frame.direction(bin)?.into_inner() * apple.radius;
            if self.line_of_sight_clear(id, &view.position, &surface) {
                self.visited.insert((id, bin));
                return Ok(Some(view));
            }
            self.last_blocked.push((id, bin));
        }
        Ok(None)
    }

    /// Greedy one-to-one matching of spheres to known apples (module docs); returns the apple id
    /// of every sphere, new apples numbered after the known ones in sphere order.
    fn assign(&self, spheres: &[SphereObservation<'_>]) -> Vec<usize> {
        let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
        for (i, sphere) in spheres.iter().enumerate() {
            let center = Point3::from(sphere.center);
            for (a, apple) in self.apples.iter().enumerate() {
                let distance = (center - apple.center).norm();
                if distance < apple.radius {
                    pairs.push((distance, i, a));
                }
            }
        }
        pairs.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)).then(x.2.cmp(&y.2)));
        let mut of_sphere: Vec<Option<usize>> = vec![None; spheres.len()];
        let mut apple_taken = vec![false; self.apples.len()];
        for (_, i, a) in pairs {
            if of_sphere[i].is_none() && !apple_taken[a] {
                of_sphere[i] = Some(a);
                apple_taken[a] = true;
            }
        }
        let mut next_id = self.apples.len();
        of_sphere
            .into_iter()
            .map(|a| {
                a.unwrap_or_else(|| {
                    next_id += 1;
                    next_id - 1
                })
            })
            .collect()
    }

    /// Whether the segment from `camera` to `surface` (on apple `id`) misses the ball of every
    /// other apple fitted in this call, and the camera is outside apple `id`.
    fn line_of_sight_clear(&self, id: usize, camera: &Point3<f64>, surface: &Point3<f64>) -> bool {
        let Some(own) = self.apples.get(id) else {
            return false;
        };
        if (camera - own.center).norm() <= own.radius {
            return false;
        }
        let ray = Ray::new(*camera, surface - camera);
        self.last_assignment.iter().all(|&other| {
            let Some(apple) = self.apples.get(other) else {
                return true;
            };
            if other == id {
                return true;
            }
            let pose = Isometry3::from_parts(
                Translation3::from(apple.center.coords),
                UnitQuaternion::identity(),
            );
            // Time of impact is in units of the segment length: hits beyond the surface point
            // (behind the target) do not block it. `solid`: a camera inside a ball is blocked.
            Ball::new(apple.radius)
                .cast_ray(&pose, &ray, 1.0, true)
                .is_none()
        })
    }

    /// Marks `bin` of `apple` visited (e.g. because its view proved unreachable).
    ///
    /// # Errors
    /// [`NbvError::InvalidArgument`] naming `bin` outside `0..16` or `apple` not below
    /// [`NbvPlanner::n_apples`].
    pub fn mark_visited(&mut self, apple: i64, bin: i64) -> Result<()> {
        let bin = check_bin("bin", bin)?;
        let n = self.apples.len();
        if !(0..n as i64).contains(&apple) {
            return Err(NbvError::invalid(
                "apple",
                format!("must be a known apple id in 0..{n}, got {apple}"),
            ));
        }
        self.visited.insert((apple as usize, bin));
        Ok(())
    }

    /// The visited `(apple, bin)` pairs, sorted.
    pub fn visited(&self) -> Vec<(usize, usize)> {
        self.visited.iter().copied().collect()
    }

    /// The `(apple, bin)` candidates the last [`NbvPlanner::next_view`] skipped because their line
    /// of sight was blocked, in the order they were tried.
    pub fn last_blocked(&self) -> &[(usize, usize)] {
        &self.last_blocked
    }

    /// The apple id of each sphere of the last [`NbvPlanner::next_view`] call.
    pub fn last_assignment(&self) -> &[usize] {
        &self.last_assignment
    }

    /// Number of known apples.
    pub fn n_apples(&self) -> usize {
        self.apples.len()
    }

    /// The latest centre of every known apple, by id.
    pub fn apple_centers(&self) -> Vec<[f64; 3]> {
        self.apples.iter().map(|a| a.center.coords.into()).collect()
    }

    /// The latest radius of every known apple, by id.
    pub fn apple_radii(&self) -> Vec<f64> {
        self.apples.iter().map(|a| a.radius).collect()
    }

    /// The per-bin point counts of `apple` from the last call that saw it.
    ///
    /// # Errors
    /// [`NbvError::InvalidArgument`] naming `apple` when it is not a known apple id.
    pub fn bin_counts(&self, apple: i64) -> Result<[u64; N_BINS]> {
        usize::try_from(apple)
            .ok()
            .and_then(|a| self.apples.get(a))
            .map(|a| a.counts)
            .ok_or_else(|| {
                NbvError::invalid(
                    "apple",
                    format!(
                        "must be a known apple id in 0..{}, got {apple}",
                        self.apples.len()
                    ),
                )
            })
    }

    /// Wall time of the last [`NbvPlanner::next_view`] (milliseconds, measured with `Instant`).
    pub fn last_selection_ms(&self) -> f64 {
        self.last_selection_ms
    }

    /// Forgets every apple, count and visited bin (the settings stay).
    pub fn reset(&mut self) {
        self.apples.clear();
        self.visited.clear();
        self.last_blocked.clear();
        self.last_assignment.clear();
        self.last_selection_ms = 0.0;
    }
}

impl PlannerConfig {
    /// Checked settings from the constructor's arguments.
    ///
    /// # Errors
    /// As [`ReachLimits::new`] and [`ViewSettings::new`].
    pub fn new(
        toward_in_world: [f64; 3],
        shoulder_in_world: [f64; 3],
        reach_m: f64,
        min_z_m: f64,
        standoff_m: Option<f64>,
        min_points_per_bin: u64,
    ) -> Result<Self> {
        let limits = ReachLimits::new(shoulder_in_world, reach_m, min_z_m)?;
        Ok(Self {
            view: ViewSettings::new(toward_in_world, standoff_m, limits)?,
            min_points_per_bin,
        })
    }
}

fn validate(points: &[Point3<f64>], spheres: &[SphereObservation<'_>]) -> Result<()> {
    if let Some((row, p)) = points
        .iter()
        .enumerate()
        .find(|(_, p)| !p.iter().all(|v| v.is_finite()))
    {
        return Err(NbvError::invalid(
            "points",
            format!(
                "must have finite coordinates, got {:?} in row {row}",
                <[f64; 3]>::from(p.coords)
            ),
        ));
    }
    for (i, sphere) in spheres.iter().enumerate() {
        check_finite3("spheres[i].center", sphere.center)
            .map_err(|e| NbvError::invalid("spheres[i].center", format!("(i = {i}): {e}")))?;
        check_positive("spheres[i].radius", sphere.radius)
            .map_err(|e| NbvError::invalid("spheres[i].radius", format!("(i = {i}): {e}")))?;
        if sphere.center.iter().any(|v| v.abs() > MAX_COORDINATE_M) {
            return Err(NbvError::invalid(
                "spheres[i].center",
                format!(
                    "(i = {i}) must be within {MAX_COORDINATE_M} m of the origin on every axis, \
                     got {:?}",
                    sphere.center
                ),
            ));
        }
        if sphere.radius > MAX_COORDINATE_M {
            return Err(NbvError::invalid(
                "spheres[i].radius",
                format!(
                    "(i = {i}) must be at most {MAX_COORDINATE_M} m, got {}",
                    sphere.radius
                ),
            ));
        }
        let n = points.len();
        if let Some(&bad) = sphere
            .inlier_indices
            .iter()
            .find(|&&row| !(0..n as i64).contains(&row))
        {
            return Err(NbvError::invalid(
                "spheres[i].inlier_indices",
                format!("(i = {i}) contains {bad}, but indices must be rows of points, in 0..{n}"),
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)] // tests: a panic is the failure report
mod tests {
    use super::*;

    fn planner(min_points: u64) -> NbvPlanner {
        let config =
            PlannerConfig::new([0.0; 3], [0.0, 0.0, 0.1625], 0.8, 0.2, None, min_points).unwrap();
        NbvPlanner::new(config)
    }

    #[test]
    fn one_apple_without_points_visits_its_eight_front_bins_in_order() {
        let mut p = planner(100);
        let sphere = SphereObservation {
            center: [0.8, -0.07, 0.6],
            radius: 0.05,
            inlier_indices: &[],
        };
        let mut bins = Vec::new();
        while let Some(view) = p.next_view(&[], &[sphere]).unwrap() {
            assert_eq!(view.apple, Some(0));
            bins.push(view.bin);
        }
        assert_eq!(bins, FRONT_BINS.to_vec());
        assert_eq!(p.visited().len(), 8);
        assert!(p.last_blocked().is_empty());
    }

    #[test]
    fn bad_spheres_are_named_with_their_index() {
        let mut p = planner(100);
        let ok = SphereObservation {
            center: [0.8, 0.0, 0.6],
            radius: 0.05,
            inlier_indices: &[0],
        };
        let bad = SphereObservation {
            inlier_indices: &[0, 3],
            ..ok
        };
        let err = p
            .next_view(&[Point3::new(0.8, 0.0, 0.65)], &[ok, bad])
            .unwrap_err();
        assert!(err
            .to_string()
            .starts_with("spheres[i].inlier_indices (i = 1) contains 3"));
        let bad = SphereObservation { radius: 0.0, ..ok };
        let err = p
            .next_view(&[Point3::new(0.8, 0.0, 0.65)], &[bad])
            .unwrap_err();
        assert!(err.to_string().starts_with("spheres[i].radius (i = 0)"));
        assert_eq!(p.n_apples(), 0, "a failed call changes nothing");
        assert!(p.mark_visited(0, 0).is_err());
        assert!(p.bin_counts(-1).is_err());
    }

    #[test]
    fn reset_forgets_everything() {
        let mut p = planner(100);
        let sphere = SphereObservation {
            center: [0.8, -0.07, 0.6],
            radius: 0.05,
            inlier_indices: &[],
        };
        assert!(p.next_view(&[], &[sphere]).unwrap().is_some());
        p.reset();
        assert_eq!(p.n_apples(), 0);
        assert!(p.visited().is_empty());
        assert!(p.next_view(&[], &[]).unwrap().is_none());
    }
}
