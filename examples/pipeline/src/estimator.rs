//! The estimator step of the online loop, written once: the voxels with lidar returns of a
//! local map → their features → p(TR) from a model → TE voxels for the costmap.
//!
//! `run` (the TE cloud and costmap at the end), the navigation experiment (every replan),
//! `predict` and the online tutorial all go through [`Estimator`].

use std::path::Path;
use std::sync::Arc;

use anyhow::{Result, bail};
use costmap::TeVoxel;
use nalgebra::{Point3, Vector3};
use ograph::VoxelFilter;
use trav_net::Ensemble;
use voxmap::{FeatureSet, Voxel, VoxelKey, VoxelMap};

use crate::data::{PREDICT_TILE_VOXELS, feature_names, predict_voxels};
use crate::ply::{PlyColumn, PlyType, write_ply};

/// A model and the feature set it reads: p(TR) of map voxels.
///
/// # Examples
/// ```
/// use std::sync::Arc;
/// use trav_net::{Ensemble, TravModel, TravNetConfig, default_cpu_device};
/// use trav_pipeline::Estimator;
/// use voxmap::{FeatureSet, Ray, VoxMapConfig, VoxelMap, na::Point3};
///
/// let set = FeatureSet::ohm_ratio();
/// let names: Vec<String> = set.column_names().iter().map(|s| s.to_string()).collect();
/// let net = TravNetConfig::default()
///     .with_in_features(set.len())
///     .with_base_width(4)
///     .with_levels(2);
/// let model = TravModel::untrained(net, names, &default_cpu_device()).unwrap();
/// let estimator = Estimator::new(Arc::new(Ensemble { members: vec![model] }), set).unwrap();
///
/// let mut map = VoxelMap::new(VoxMapConfig::default()).unwrap();
/// let origin = Point3::new(0.0, 0.0, 1.0);
/// let rays: Vec<Ray> = (0..50)
///     .map(|i| Ray::new(origin, Point3::new(3.0, -1.0 + 0.04 * i as f64, 0.05), 10.0))
///     .collect();
/// map.integrate(&rays);
/// let te = estimator.te_around(&map, &origin, 5.0).unwrap();
/// assert!(!te.is_empty());
/// assert!(te.iter().all(|v| (0.0..=1.0).contains(&v.prob)));
/// ```
#[derive(Clone, Debug)]
pub struct Estimator {
    model: Arc<Ensemble>,
    features: FeatureSet,
}

impl Estimator {
    /// An estimator for `model`, which must read exactly the columns of `features`.
    ///
    /// # Errors
    /// The model has no member, or a member was trained on other features (the error names
    /// both lists).
    pub fn new(model: Arc<Ensemble>, features: FeatureSet) -> Result<Self> {
        if model.members.is_empty() {
            bail!("the model has no ensemble member");
        }
        let names = feature_names(&features);
        for m in &model.members {
            m.check_features(&names)?;
        }
        Ok(Self { model, features })
    }

    /// The model.
    pub fn model(&self) -> &Arc<Ensemble> {
        &self.model
    }

    /// The feature set the model reads.
    pub fn features(&self) -> &FeatureSet {
        &self.features
    }

    /// p(TR) of each voxel, in input order: tiles of [`PREDICT_TILE_VOXELS`] with the model's
    /// receptive radius of context, so the result equals one pass over all the voxels (no
    /// seams where tiles meet).
    /// A non-finite network output becomes 0 (NTR): the planner never drives on a NaN.
    ///
    /// # Errors
    /// A failed prediction.
    pub fn predict(&self, voxels: &[(VoxelKey, Voxel)]) -> Result<Vec<f32>> {
        let mut p = predict_voxels(&self.model, voxels, &self.features, PREDICT_TILE_VOXELS)?;
        for v in &mut p {
            *v = if v.is_finite() {
                v.clamp(0.0, 1.0)
            } else {
                0.0
            };
        }
        Ok(p)
    }

    /// The TE voxels of `map`'s voxels with returns inside the box `[min, max]` (world frame,
    /// metres): what the costmap reads.
    ///
    /// # Errors
    /// A failed prediction.
    pub fn te_voxels(
        &self,
        map: &VoxelMap,
        min: &Point3<f64>,
        max: &Point3<f64>,
    ) -> Result<Vec<TeVoxel>> {
        let voxels = map_voxels(map, min, max);
        let p = self.predict(&voxels)?;
        Ok(voxels
            .into_iter()
            .zip(p)
            .map(|((k, _), p)| TeVoxel::new(k, p))
            .collect())
    }

    /// [`Estimator::te_voxels`] in the cube of half extent `half_extent` metres around
    /// `center`.
    ///
    /// # Errors
    /// A failed prediction.
    pub fn te_around(
        &self,
        map: &VoxelMap,
        center: &Point3<f64>,
        half_extent: f64,
    ) -> Result<Vec<TeVoxel>> {
        let h = Vector3::repeat(half_extent);
        self.te_voxels(map, &(center - h), &(center + h))
    }
}

/// The voxels with returns of `map` inside `[min, max]`: the voxels an estimator rates (free
/// space carries no evidence of what the robot can push through).
pub fn map_voxels(map: &VoxelMap, min: &Point3<f64>, max: &Point3<f64>) -> Vec<(VoxelKey, Voxel)> {
    let mut voxels = map.voxels_in_aabb(min, max);
    voxels.retain(|(_, v)| VoxelFilter::WithReturns.keeps(v));
    voxels
}

/// Colour of p(TR): red (0) through yellow to green (1).
pub fn prob_color(p: f32) -> [u8; 3] {
    let p = p.clamp(0.0, 1.0);
    if p < 0.5 {
        [220, (440.0 * p) as u8, 40]
    } else {
        [(220.0 * (2.0 - 2.0 * p)) as u8, 200, 40]
    }
}

/// Writes a TE cloud: voxel centres with p(TR), as CSV (`x,y,z,prob`, what `trav-pipeline
/// costmap --te-cloud` and [`costmap::read_te_cloud_csv`] read) when `path` ends in `.csv`,
/// else as binary PLY (`x, y, z, prob` as float, `red, green, blue` as uchar: red = NTR …
/// green = TR). Written to a temporary file and moved into place.
///
/// # Errors
/// The file cannot be written.
pub fn write_te_cloud(path: &Path, te: &[TeVoxel], resolution: f64) -> Result<()> {
    let csv = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("csv"));
    if !csv {
        return write_te_ply(path, te, resolution);
    }
    crate::durable::write_atomic_with(path, |w| {
        writeln!(w, "x,y,z,prob")?;
        for v in te {
            let c = v.key.center(resolution);
            writeln!(w, "{:.4},{:.4},{:.4},{:.6}", c.x, c.y, c.z, v.prob)?;
        }
        Ok(())
    })
}

/// Reads a TE cloud as [`write_te_cloud`] writes it: a `.ply` with vertex properties `x, y, z,
/// prob` (any others ignored), anything else as the CSV `x,y,z,prob`.
///
/// # Errors
/// An unreadable or malformed file, a PLY without those properties, naming the file.
pub fn read_te_cloud(path: &Path) -> Result<Vec<costmap::TePoint>> {
    let ply = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("ply"));
    if !ply {
        return Ok(costmap::read_te_cloud_csv(path)?);
    }
    let cloud = crate::ply::read_ply(path)?;
    let col = |n: &str| cloud.column(n);
    let (Some(ix), Some(iy), Some(iz), Some(ip)) = (col("x"), col("y"), col("z"), col("prob"))
    else {
        anyhow::bail!(
            "{}: a TE cloud PLY needs vertex properties x, y, z and prob",
            path.display()
        );
    };
    let c = cloud.names.len();
    Ok(cloud
        .values
        .chunks_exact(c)
        .map(|v| costmap::TePoint {
            position: nalgebra::Point3::new(v[ix], v[iy], v[iz]),
            prob: v[ip] as f32,
        })
        .collect())
}

fn write_te_ply(path: &Path, te: &[TeVoxel], resolution: f64) -> Result<()> {
    let col = |name, ty| PlyColumn { name, ty };
    let cols = [
        col("x", PlyType::F32),
        col("y", PlyType::F32),
        col("z", PlyType::F32),
        col("prob", PlyType::F32),
        col("red", PlyType::U8),
        col("green", PlyType::U8),
        col("blue", PlyType::U8),
    ];
    write_ply(path, &cols, te.len(), |r, j| {
        let v = te[r];
        let c = v.key.center(resolution);
        match j {
            0 => c.x,
            1 => c.y,
            2 => c.z,
            3 => f64::from(v.prob),
            _ => f64::from(prob_color(v.prob)[j - 4]),
        }
    })
}
