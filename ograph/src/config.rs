//! Configuration of the graph, the snapshot buffer and the training samples.

use serde::{Deserialize, Serialize};
use voxmap::Voxel;

use crate::error::{OGraphError, Result};

/// Which voxels of the local map enter snapshots (and so the graph).
///
/// The local map holds every voxel a ray touched, free space included; the sparse network
/// works on voxels with returns. Voxels the robot box touched are added whatever the filter
/// (see [`SnapshotBuffer::take_batch`](crate::SnapshotBuffer::take_batch)).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VoxelFilter {
    /// Every voxel holding a measurement (observed free space included).
    AllMeasured,
    /// Voxels where at least one return (first or secondary) ended: surfaces, vegetation,
    /// permeable elements with some returns.
    WithReturns,
    /// Voxels with occupancy log-odds above 0 (`p_occ > 0.5`).
    Occupied,
}

impl VoxelFilter {
    /// Whether `voxel` passes the filter.
    ///
    /// # Examples
    /// ```
    /// use ograph::VoxelFilter;
    /// use voxmap::{Voxel, na::Point3};
    /// let mut v = Voxel::unobserved(Point3::origin());
    /// v.observed = true;
    /// v.log_odds = -1.0;
    /// assert!(VoxelFilter::AllMeasured.keeps(&v));
    /// assert!(!VoxelFilter::WithReturns.keeps(&v));
    /// v.secondary_count = 1;
    /// assert!(VoxelFilter::WithReturns.keeps(&v));
    /// assert!(!VoxelFilter::Occupied.keeps(&v));
    /// ```
    pub fn keeps(&self, voxel: &Voxel) -> bool {
        match self {
            Self::AllMeasured => true,
            Self::WithReturns => voxel.sample_count > 0 || voxel.secondary_count > 0,
            Self::Occupied => voxel.log_odds > 0.0,
        }
    }
}

/// Every parameter of the online data graph. `Default` is the configuration the project
/// measured best; [`OGraphConfig::paper`] gives the paper's values (docs/ARCHITECTURE.md, "Defaults").
///
/// # Examples
/// ```
/// let c = ograph::OGraphConfig::default();
/// assert_eq!(c.node_distance_m, 0.5);
/// assert!((c.region_radius_m() - 2.2).abs() < 1e-12);
/// let (lo, hi) = c.region_z_m();
/// assert!((lo + 0.7).abs() < 1e-12 && (hi - 1.0).abs() < 1e-12);
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OGraphConfig {
    /// Voxel edge length, metres (must equal the local map's and the collision map's).
    pub resolution: f64,
    /// `d_node`: a new node when the robot is at least this far from every node, metres.
    pub node_distance_m: f64,
    /// `r_max`: radius of a node's submap cylinder, metres (before padding).
    pub radius_m: f64,
    /// `z_min`: bottom of a node's cylinder relative to the node, metres (before padding).
    pub z_min_m: f64,
    /// `z_max`: top of a node's cylinder relative to the node, metres (before padding).
    pub z_max_m: f64,
    /// Padding added to the radius and to both ends of the cylinder, metres.
    pub padding_m: f64,
    /// Interval between snapshots of the local map, seconds.
    pub snapshot_interval_s: f64,
    /// A snapshot takes the padded node cylinder around the robot grown by this much (radius
    /// and both ends), metres, so nodes placed between snapshots are covered.
    pub snapshot_margin_m: f64,
    /// Which local-map voxels enter snapshots.
    pub voxel_filter: VoxelFilter,
    /// Voxels failing the filter are still buffered within this horizontal distance of a
    /// snapshot's centre, metres, so a voxel the robot box touches keeps its lidar features
    /// and observed flag (robot box corners are < 0.9 m from `base_link`, plus the motion
    /// between snapshots).
    pub robot_reach_m: f64,
    /// Which voxels of a node's region enter its training cube: `None` = all of them, the
    /// collision-map voxels without lidar returns (free space inside the robot boxes) included;
    /// `Some(filter)` = only voxels the filter keeps (e.g. `WithReturns`, the voxels an
    /// estimator sees in a live map). Not in the paper; `None` keeps its behaviour.
    pub sample_filter: Option<VoxelFilter>,
    /// Object-level NTR labels, metres (not in the paper; 0 = off, the paper's labels). A
    /// collision labels the part of an obstacle the robot's box touched; the rest of the object
    /// (a trunk's far side, the rest of a dense bush) is just as impassable. With a positive
    /// value, an unlabelled voxel with lidar returns takes the NTR label in training cubes when
    /// it is connected to an NTR voxel with returns (the seed) through unlabelled voxels with
    /// returns (26-neighbourhood), every one of them within this distance of the seed and not
    /// below it (so growth stays off the ground the obstacle stands on). Stored labels are
    /// unchanged; see [`OGraph::training_label`](crate::OGraph::training_label).
    pub ntr_growth_m: f64,
    /// Object-level growth enters only voxels whose NDT-TM permeability (misses / (hits +
    /// misses)) is at most this: growth follows matter that stops most rays, as a trunk or a
    /// dense bush does, and not the permeable vegetation around it. `1` = no limit.
    pub ntr_growth_max_permeability: f64,
    /// A collision's NTR label trains only on voxels whose NDT-TM permeability is at most this
    /// (not in the paper; `1` = every NTR label, the paper's). The robot's box at a contact
    /// covers the rigid object it bumped and whatever stood around it, often permeable
    /// vegetation it would have pushed through; above the limit a voxel's stored NTR label is
    /// left out of training (it trains as unlabelled) and seeds no object-level growth.
    /// Stored labels are unchanged; see [`OGraph::training_label`](crate::OGraph::training_label).
    pub collision_ntr_max_permeability: f64,
    /// Edge of a training cube, voxels.
    pub cube_voxels: u32,
    /// A cube is a training sample only with at least this many voxels.
    pub min_cube_voxels: usize,
    /// A cube is a training sample only with at least this many labelled voxels (not in
    /// the paper: a cube without labels adds nothing to the loss).
    pub min_labelled_voxels: usize,
    /// A training cycle needs at least this many cubes.
    pub min_cubes_per_cycle: usize,
    /// `δt`: the cycle period the pipeline updates the graph at, seconds.
    pub cycle_period_s: f64,
}

impl Default for OGraphConfig {
    fn default() -> Self {
        Self {
            resolution: 0.1,
            node_distance_m: 0.5,
            radius_m: 2.0,
            z_min_m: -0.5,
            z_max_m: 0.8,
            padding_m: 0.2,
            snapshot_interval_s: 1.0,
            snapshot_margin_m: 0.5,
            voxel_filter: VoxelFilter::WithReturns,
            robot_reach_m: 1.5,
            sample_filter: Some(VoxelFilter::WithReturns),
            ntr_growth_m: 0.5,
            ntr_growth_max_permeability: 0.5,
            collision_ntr_max_permeability: 1.0,
            cube_voxels: 32,
            min_cube_voxels: 100,
            min_labelled_voxels: 1,
            min_cubes_per_cycle: 10,
            cycle_period_s: 40.0,
        }
    }
}

impl OGraphConfig {
    /// The paper's values (docs/ARCHITECTURE.md, "Defaults"). They differ from `Default` in three fields:
    /// - `sample_filter: None`: training cubes hold every labelled voxel, the free space
    ///   inside the robot boxes included (80 % of them in the pipeline's default run), not only
    ///   the voxels with returns an estimator sees in a live map (default
    ///   `Some(VoxelFilter::WithReturns)`: the held-out MCC of the default run rose from 0.27 to
    ///   0.72 with it);
    /// - `ntr_growth_m: 0.0` and `ntr_growth_max_permeability: 1.0`: no object-level NTR
    ///   growth (default 0.5 m through voxels of permeability ≤ 0.5: correct NTR labels 1202 →
    ///   2461, label MCC 0.77 → 0.80 on the default run).
    ///
    /// # Examples
    /// ```
    /// let paper = ograph::OGraphConfig::paper();
    /// assert_eq!(paper.sample_filter, None);
    /// assert_eq!(paper.ntr_growth_m, 0.0);
    /// assert_eq!(ograph::OGraphConfig::default().ntr_growth_m, 0.5);
    /// ```
    pub fn paper() -> Self {
        Self {
            sample_filter: None,
            ntr_growth_m: 0.0,
            ntr_growth_max_permeability: 1.0,
            ..Self::default()
        }
    }

    /// The padded cylinder radius of a node's submap, metres.
    pub fn region_radius_m(&self) -> f64 {
        self.radius_m + self.padding_m
    }

    /// The padded `(bottom, top)` of a node's cylinder relative to the node, metres.
    pub fn region_z_m(&self) -> (f64, f64) {
        (self.z_min_m - self.padding_m, self.z_max_m + self.padding_m)
    }

    /// The cylinder a snapshot takes around the robot: `(radius, bottom, top)`, metres,
    /// bottom and top relative to the robot.
    pub fn snapshot_cylinder_m(&self) -> (f64, f64, f64) {
        let (lo, hi) = self.region_z_m();
        let m = self.snapshot_margin_m;
        (self.region_radius_m() + m, lo - m, hi + m)
    }

    /// Checks every field.
    ///
    /// # Errors
    /// [`OGraphError::InvalidConfig`] naming the first bad field (in declaration order) and its
    /// value.
    ///
    /// # Examples
    /// ```
    /// use ograph::{OGraphConfig, OGraphError};
    /// let config = OGraphConfig { cube_voxels: 31, ..OGraphConfig::default() };
    /// let err = config.validate().unwrap_err();
    /// assert!(matches!(&err, OGraphError::InvalidConfig { field: "cube_voxels", value, .. } if value == "31"));
    /// assert_eq!(err.to_string(), "invalid ograph config `cube_voxels` = 31: must be even and >= 2");
    /// ```
    pub fn validate(&self) -> Result<()> {
        fn check(
            ok: bool,
            field: &'static str,
            value: impl std::fmt::Debug,
            reason: impl Into<String>,
        ) -> Result<()> {
            if ok {
                Ok(())
            } else {
                Err(OGraphError::invalid_config(field, value, reason))
            }
        }
        let positive = |v: f64| v.is_finite() && v > 0.0;
        let non_negative = |v: f64| v.is_finite() && v >= 0.0;
        check(
            positive(self.resolution),
            "resolution",
            self.resolution,
            "must be finite and > 0",
        )?;
        check(
            positive(self.node_distance_m),
            "node_distance_m",
            self.node_distance_m,
            "must be finite and > 0",
        )?;
        check(
            positive(self.radius_m),
            "radius_m",
            self.radius_m,
            "must be finite and > 0",
        )?;
        check(
            self.z_min_m.is_finite(),
            "z_min_m",
            self.z_min_m,
            "must be finite",
        )?;
        check(
            self.z_max_m.is_finite() && self.z_max_m > self.z_min_m,
            "z_max_m",
            self.z_max_m,
            format!("must be finite and > z_min_m ({})", self.z_min_m),
        )?;
        check(
            non_negative(self.padding_m),
            "padding_m",
            self.padding_m,
            "must be finite and >= 0",
        )?;
        check(
            non_negative(self.snapshot_interval_s),
            "snapshot_interval_s",
            self.snapshot_interval_s,
            "must be finite and >= 0",
        )?;
        check(
            non_negative(self.snapshot_margin_m),
            "snapshot_margin_m",
            self.snapshot_margin_m,
            "must be finite and >= 0",
        )?;
        check(
            non_negative(self.robot_reach_m),
            "robot_reach_m",
            self.robot_reach_m,
            "must be finite and >= 0",
        )?;
        check(
            non_negative(self.ntr_growth_m),
            "ntr_growth_m",
            self.ntr_growth_m,
            "must be finite and >= 0",
        )?;
        check(
            (0.0..=1.0).contains(&self.ntr_growth_max_permeability),
            "ntr_growth_max_permeability",
            self.ntr_growth_max_permeability,
            "must be in [0, 1]",
        )?;
        check(
            (0.0..=1.0).contains(&self.collision_ntr_max_permeability),
            "collision_ntr_max_permeability",
            self.collision_ntr_max_permeability,
            "must be in [0, 1]",
        )?;
        check(
            self.cube_voxels >= 2 && self.cube_voxels.is_multiple_of(2),
            "cube_voxels",
            self.cube_voxels,
            "must be even and >= 2",
        )?;
        check(
            positive(self.cycle_period_s),
            "cycle_period_s",
            self.cycle_period_s,
            "must be finite and > 0",
        )?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn default_is_valid_and_round_trips() {
        let c = OGraphConfig::default();
        c.validate().unwrap();
        let back: OGraphConfig = serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
        assert_eq!(back, c);
        let partial: OGraphConfig =
            serde_json::from_str(r#"{"voxel_filter":"all_measured"}"#).unwrap();
        assert_eq!(partial.voxel_filter, VoxelFilter::AllMeasured);
        assert_eq!(partial.cube_voxels, 32);
    }

    /// The field and value of a config's `InvalidConfig` error.
    fn bad_field(c: &OGraphConfig) -> (&'static str, String) {
        match c.validate() {
            Err(OGraphError::InvalidConfig { field, value, .. }) => (field, value),
            other => panic!("expected InvalidConfig, got {other:?}"),
        }
    }

    #[test]
    fn invalid_fields_are_named_with_their_value() {
        let c = OGraphConfig {
            z_max_m: -1.0,
            ..Default::default()
        };
        assert_eq!(bad_field(&c), ("z_max_m", "-1.0".into()));
        assert_eq!(
            c.validate().unwrap_err().to_string(),
            "invalid ograph config `z_max_m` = -1.0: must be finite and > z_min_m (-0.5)"
        );
        let c = OGraphConfig {
            cube_voxels: 31,
            ..Default::default()
        };
        assert_eq!(bad_field(&c), ("cube_voxels", "31".into()));
        let c = OGraphConfig {
            node_distance_m: f64::NAN,
            ..Default::default()
        };
        assert_eq!(bad_field(&c), ("node_distance_m", "NaN".into()));
        let c = OGraphConfig {
            ntr_growth_max_permeability: 1.5,
            ..Default::default()
        };
        assert_eq!(bad_field(&c), ("ntr_growth_max_permeability", "1.5".into()));
        // Two bad fields: the first in declaration order is named.
        let c = OGraphConfig {
            cycle_period_s: 0.0,
            padding_m: -0.1,
            ..Default::default()
        };
        assert_eq!(bad_field(&c), ("padding_m", "-0.1".into()));
    }
}
