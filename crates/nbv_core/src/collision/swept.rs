//! The swept filter: which voxel cubes the arm intersected on the paths it executed,
//! remembered voxel by voxel.
//!
//! A cell the arm passed through holds nothing rigid, so a perceived collision world drops the
//! voxels the arm intersects on any executed path. Whether the arm on a path intersects a cube
//! depends on the path, the cube's centre and its edge only (every cube near an arm primitive is
//! tested on its own, whatever else a world holds), so each (path, voxel) answer is kept:
//! [`SweptVoxels`] registers every voxel centre it is given (by the exact bits of its
//! coordinates) with whether a path swept it, and checks only what it has not checked before —
//! a new path against the registered voxels not yet swept, a new voxel against the paths so far.
//! Both are pruned first by boxes that hold each arm primitive on every checked row of the path
//! ([`ArmModel::part_boxes_on_path`]): a cube that overlaps none of them cannot be touched. The
//! answers are those of checking every path against every voxel, bit for bit.

use std::collections::HashMap;
use std::hash::BuildHasherDefault;

use nalgebra::Point3;
use rayon::prelude::*;

use super::{
    check_point, check_size, check_step, ArmModel, CollisionChecker, CollisionWorld, ObstacleKind,
    WorldSpec,
};
use crate::kinematics::{check_joints, N_JOINTS};
use crate::voxel_map::KeyHasher;
use crate::{NbvError, Result};

/// Per arm primitive the `(min, max)` corners of a box (world, m).
type PartBoxes = Vec<([f64; 3], [f64; 3])>;

/// A remembered path with the boxes that hold the arm on its checked rows.
#[derive(Debug, Clone)]
struct SweptPath {
    waypoints: Vec<[f64; N_JOINTS]>,
    boxes: PartBoxes,
    /// The box around all of `boxes`.
    union: ([f64; 3], [f64; 3]),
}

impl SweptPath {
    /// The path `waypoints` with the boxes of its rows at `step_rad`, grown by `margin_m`.
    fn new(
        arm: &ArmModel,
        waypoints: Vec<[f64; N_JOINTS]>,
        step_rad: f64,
        margin_m: f64,
    ) -> Result<Self> {
        let boxes = arm.part_boxes_on_path(&waypoints, step_rad, margin_m)?;
        Ok(Self {
            waypoints,
            union: union_of(&boxes),
            boxes,
        })
    }

    /// Whether a cube of half edge `half_m` about `c` overlaps one of the boxes.
    fn reaches(&self, c: &Point3<f64>, half_m: f64) -> bool {
        overlaps(c, half_m, &self.union) && self.boxes.iter().any(|b| overlaps(c, half_m, b))
    }
}

fn overlaps(c: &Point3<f64>, half_m: f64, (lo, hi): &([f64; 3], [f64; 3])) -> bool {
    (0..3).all(|a| c[a] - half_m <= hi[a] && c[a] + half_m >= lo[a])
}

fn union_of(boxes: &PartBoxes) -> ([f64; 3], [f64; 3]) {
    let mut out = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for (lo, hi) in boxes {
        for a in 0..3 {
            out.0[a] = out.0[a].min(lo[a]);
            out.1[a] = out.1[a].max(hi[a]);
        }
    }
    out
}

/// The swept filter of one arm for voxel cubes of one edge (module docs).
#[derive(Debug, Clone)]
pub struct SweptVoxels {
    arm: ArmModel,
    cube_m: f64,
    step_rad: f64,
    box_margin_m: f64,
    /// Registered id of each centre, by the bits of its coordinates.
    ids: HashMap<[u64; 3], u32, BuildHasherDefault<KeyHasher>>,
    centres: Vec<Point3<f64>>,
    swept: Vec<bool>,
    paths: Vec<SweptPath>,
}

impl SweptVoxels {
    /// A filter with no paths and no voxels: cubes of edge `cube_m`, paths checked at the rows
    /// of [`super::interpolate`] with `step_rad`, pruning boxes grown by `box_margin_m`.
    ///
    /// # Errors
    /// [`NbvError::InvalidArgument`] naming `cube_m` (not finite and > 0), `step_rad` or
    /// `box_margin_m` (not finite and >= 0).
    pub fn new(arm: ArmModel, cube_m: f64, step_rad: f64, box_margin_m: f64) -> Result<Self> {
        check_size("cube_m", cube_m, false)?;
        check_step(step_rad, "step_rad")?;
        check_size("box_margin_m", box_margin_m, true)?;
        Ok(Self {
            arm,
            cube_m,
            step_rad,
            box_margin_m,
            ids: HashMap::default(),
            centres: Vec::new(),
            swept: Vec::new(),
            paths: Vec::new(),
        })
    }

    /// Edge of the voxel cubes (m).
    pub fn cube_m(&self) -> f64 {
        self.cube_m
    }

    /// Paths remembered.
    pub fn n_paths(&self) -> usize {
        self.paths.len()
    }

    /// Distinct voxel centres registered so far.
    pub fn n_voxels(&self) -> usize {
        self.centres.len()
    }

    /// Remembers the path `waypoints` (rows `(K, 6)`, rad) and marks every registered voxel it
    /// sweeps.
    ///
    /// # Errors
    /// As [`super::interpolate`] (non-finite joints, too many rows); nothing changes then.
    pub fn add_path(&mut self, waypoints: &[[f64; N_JOINTS]]) -> Result<()> {
        for (i, q) in waypoints.iter().enumerate() {
            check_joints("waypoints", q).map_err(|e| row_error("waypoints", i, e))?;
        }
        let path = SweptPath::new(
            &self.arm,
            waypoints.to_vec(),
            self.step_rad,
            self.box_margin_m,
        )?;
        for i in self.swept_among(&self.centres, |i| self.swept[i], &path)? {
            self.swept[i] = true;
        }
        self.paths.push(path);
        Ok(())
    }

    /// Whether the arm intersects each cube (centres `centres`) on a remembered path or, with
    /// `q`, at joints `q`; the centres are registered for later calls.
    ///
    /// # Errors
    /// [`NbvError::InvalidArgument`] naming `voxel_centers` (with the row) for a centre that is
    /// not finite or out of range, or `q`; nothing changes then.
    pub fn dropped(
        &mut self,
        centres: &[Point3<f64>],
        q: Option<&[f64; N_JOINTS]>,
    ) -> Result<Vec<bool>> {
        for (i, c) in centres.iter().enumerate() {
            check_point("voxel_centers", c).map_err(|e| row_error("voxel_centers", i, e))?;
        }
        // the joints of the self filter as a path of one row
        let here = match q {
            Some(q) => {
                check_joints("q", q)?;
                Some(SweptPath::new(
                    &self.arm,
                    vec![*q],
                    self.step_rad,
                    self.box_margin_m,
                )?)
            }
            None => None,
        };
        let bits = |c: &Point3<f64>| [c.x.to_bits(), c.y.to_bits(), c.z.to_bits()];
        // The known ones looked up in parallel; the new ones (each distinct centre once, in
        // order of first appearance) are checked against every remembered path before
        // anything is registered, so that a failed check leaves the filter as it was.
        let known: Vec<Option<u32>> = centres
            .par_iter()
            .map(|c| self.ids.get(&bits(c)).copied())
            .collect();
        let first = self.centres.len() as u32;
        // sized for every unknown row at once (no rehash as it grows; at most that many)
        let n_unknown = known.iter().filter(|id| id.is_none()).count();
        let mut fresh_ids: HashMap<[u64; 3], u32, BuildHasherDefault<KeyHasher>> =
            HashMap::with_capacity_and_hasher(n_unknown, BuildHasherDefault::default());
        let mut fresh: Vec<Point3<f64>> = Vec::with_capacity(n_unknown);
        let ids: Vec<u32> = centres
            .iter()
            .zip(known)
            .map(|(c, id)| {
                id.unwrap_or_else(|| {
                    *fresh_ids.entry(bits(c)).or_insert_with(|| {
                        fresh.push(*c);
                        first + (fresh.len() - 1) as u32
                    })
                })
            })
            .collect();
        let mut fresh_swept = vec![false; fresh.len()];
        for path in &self.paths {
            for j in self.swept_among(&fresh, |j| fresh_swept[j], path)? {
                fresh_swept[j] = true;
            }
        }
        let swept_at = |id: u32| match id.checked_sub(first) {
            Some(j) => fresh_swept[j as usize],
            None => self.swept[id as usize],
        };
        let mut drop: Vec<bool> = ids.iter().map(|&i| swept_at(i)).collect();
        if let Some(here) = here {
            for row in self.swept_among(centres, |row| drop[row], &here)? {
                drop[row] = true;
            }
        }
        // every check passed: register the new centres
        self.ids.reserve(fresh_ids.len());
        self.ids.extend(fresh_ids);
        self.centres.extend(fresh);
        self.swept.extend(fresh_swept);
        Ok(drop)
    }

    /// Indices of `centres` whose cubes the arm intersects on `path`, leaving out those
    /// `done` says are known already and, before any check, those out of the path's boxes.
    fn swept_among(
        &self,
        centres: &[Point3<f64>],
        done: impl Fn(usize) -> bool,
        path: &SweptPath,
    ) -> Result<Vec<usize>> {
        let half = self.cube_m / 2.0;
        let near: Vec<usize> = (0..centres.len())
            .filter(|&i| !done(i) && path.reaches(&centres[i], half))
            .collect();
        let rows: Vec<Point3<f64>> = near.iter().map(|&i| centres[i]).collect();
        Ok(self
            .touched_among(&rows, &path.waypoints)?
            .into_iter()
            .map(|j| near[j])
            .collect())
    }

    /// Rows of `centres` whose cubes the arm intersects on `path` (the rows of
    /// [`super::interpolate`]; one row for joints at rest), in a world of them alone.
    fn touched_among(
        &self,
        centres: &[Point3<f64>],
        path: &[[f64; N_JOINTS]],
    ) -> Result<Vec<usize>> {
        if centres.is_empty() {
            return Ok(Vec::new());
        }
        let world = CollisionWorld::new(&WorldSpec {
            voxel_centers: centres,
            voxel_size_m: self.cube_m,
            ground_z_m: None,
            ..WorldSpec::default()
        })?;
        let checker = CollisionChecker::new(self.arm.clone(), world, false);
        Ok(checker
            .touched_obstacles_on_path(path, self.step_rad)?
            .into_iter()
            .filter(|(kind, _)| *kind == ObstacleKind::Voxel)
            .map(|(_, j)| j)
            .collect())
    }
}

fn row_error(name: &'static str, row: usize, err: NbvError) -> NbvError {
    match err {
        NbvError::InvalidArgument { problem, .. } => {
            NbvError::invalid(name, format!("row {row} {problem}"))
        }
        other => other,
    }
}

#[cfg(test)]
mod tests;
