//! Training samples, mini-batches, augmentation and the feature scaler.

use std::sync::Arc;

use rand::Rng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::{Result, TravNetError};
use crate::sparse::{Coord, CoordSet};

/// One training cube: voxels with features, labels and a label mask.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    /// Voxel coordinates (integer voxel indices, any origin).
    pub coords: Vec<[i32; 3]>,
    /// Features, row-major `[coords.len(), n_features]`.
    pub features: Vec<f32>,
    /// Features per voxel.
    pub n_features: usize,
    /// Label per voxel: 1 TR, 0 NTR (ignored where `mask` is false).
    pub labels: Vec<f32>,
    /// Whether the voxel is labelled.
    pub mask: Vec<bool>,
}

impl Sample {
    /// Number of voxels.
    pub fn len(&self) -> usize {
        self.coords.len()
    }

    /// Whether the sample has no voxels.
    pub fn is_empty(&self) -> bool {
        self.coords.is_empty()
    }

    /// Bytes its buffers hold on the heap (their capacity, not only their length).
    pub fn heap_bytes(&self) -> usize {
        use std::mem::size_of;
        self.coords.capacity() * size_of::<[i32; 3]>()
            + self.features.capacity() * size_of::<f32>()
            + self.labels.capacity() * size_of::<f32>()
            + self.mask.capacity() * size_of::<bool>()
    }

    /// Number of labelled voxels.
    pub fn labelled(&self) -> usize {
        self.mask.iter().filter(|&&m| m).count()
    }

    /// Checks buffer lengths, the feature width and that every feature is finite.
    ///
    /// # Errors
    /// [`TravNetError::Empty`], [`TravNetError::FeatureWidth`], [`TravNetError::Length`],
    /// [`TravNetError::NonFinite`].
    pub fn validate(&self, n_features: usize) -> Result<()> {
        if self.coords.is_empty() {
            return Err(TravNetError::Empty { what: "sample" });
        }
        if self.n_features != n_features {
            return Err(TravNetError::FeatureWidth {
                expected: n_features,
                actual: self.n_features,
            });
        }
        check_map(&self.coords, &self.features, n_features)?;
        for (what, len) in [("labels", self.labels.len()), ("mask", self.mask.len())] {
            if len != self.coords.len() {
                return Err(TravNetError::Length {
                    what,
                    expected: self.coords.len(),
                    actual: len,
                });
            }
        }
        Ok(())
    }
}

/// Checks a voxel map: non-empty, `features.len() == coords.len() · n_features`, all finite.
pub(crate) fn check_map(coords: &[[i32; 3]], features: &[f32], n_features: usize) -> Result<()> {
    if coords.is_empty() {
        return Err(TravNetError::Empty { what: "voxel map" });
    }
    if n_features == 0 || features.len() != coords.len() * n_features {
        return Err(TravNetError::FeatureWidth {
            expected: n_features,
            actual: features.len().checked_div(coords.len()).unwrap_or(0),
        });
    }
    if let Some(i) = features.iter().position(|v| !v.is_finite()) {
        return Err(TravNetError::NonFinite {
            voxel: i / n_features,
            feature: i % n_features,
        });
    }
    Ok(())
}

/// Per-feature standard scaler `(x − mean) / std`, fitted on training data.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StandardScaler {
    /// Mean of each feature.
    pub mean: Vec<f32>,
    /// Standard deviation of each feature (1 where the feature is constant).
    pub std: Vec<f32>,
}

impl StandardScaler {
    /// The identity scaler for `n` features.
    pub fn identity(n: usize) -> Self {
        Self {
            mean: vec![0.0; n],
            std: vec![1.0; n],
        }
    }

    /// Fits mean and standard deviation over every voxel of `samples` (in f64).
    ///
    /// # Errors
    /// [`TravNetError::Empty`] without voxels; the samples' own validation errors.
    pub fn fit<'a>(
        samples: impl IntoIterator<Item = &'a Sample>,
        n_features: usize,
    ) -> Result<Self> {
        let mut sum = vec![0.0f64; n_features];
        let mut sq = vec![0.0f64; n_features];
        let mut n = 0usize;
        for s in samples {
            s.validate(n_features)?;
            for row in s.features.chunks_exact(n_features) {
                for (j, &v) in row.iter().enumerate() {
                    sum[j] += f64::from(v);
                    sq[j] += f64::from(v) * f64::from(v);
                }
            }
            n += s.len();
        }
        if n == 0 {
            return Err(TravNetError::Empty {
                what: "training samples",
            });
        }
        let nf = n as f64;
        let mean: Vec<f32> = sum.iter().map(|s| (s / nf) as f32).collect();
        let std = sum
            .iter()
            .zip(&sq)
            .map(|(s, q)| {
                let m = s / nf;
                let var = (q / nf - m * m).max(0.0);
                let sd = var.sqrt();
                if sd > f64::from(f32::EPSILON) {
                    sd as f32
                } else {
                    1.0
                }
            })
            .collect();
        Ok(Self { mean, std })
    }

    /// Number of features.
    pub fn n_features(&self) -> usize {
        self.mean.len()
    }

    /// Scales a row-major feature matrix in place.
    pub fn transform_in_place(&self, features: &mut [f32]) {
        let n = self.mean.len();
        for row in features.chunks_exact_mut(n) {
            for (j, v) in row.iter_mut().enumerate() {
                *v = (*v - self.mean[j]) / self.std[j];
            }
        }
    }

    /// Returns the scaled copy of a row-major feature matrix.
    pub fn transform(&self, features: &[f32]) -> Vec<f32> {
        let mut out = features.to_vec();
        self.transform_in_place(&mut out);
        out
    }
}

/// The paper's augmentations (each applied independently per sample).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct AugmentConfig {
    /// Whether augmentation is applied at all.
    pub enabled: bool,
    /// Probability of dropping each voxel.
    pub drop_voxel_p: f64,
    /// Probability of rotating about z by k·90° (k uniform in 1..=3).
    pub rotate_p: f64,
    /// Probability of mirroring x.
    pub mirror_x_p: f64,
    /// Probability of mirroring y.
    pub mirror_y_p: f64,
    /// Probability of shifting x and y.
    pub shift_p: f64,
    /// Minimum shift magnitude (voxels).
    pub shift_min: i32,
    /// Maximum shift magnitude (voxels).
    pub shift_max: i32,
    /// Whether rotations and mirrors turn the covariance features with the coordinates (not
    /// in the paper; off by default): needs the covariance columns ([`CovarianceColumns`],
    /// [`Trainer::turn_covariance`](crate::Trainer::turn_covariance)). Measured once on the
    /// built-in base model's training, it scored lower on held-out maps (trav-net README).
    pub turn_covariance: bool,
}

impl Default for AugmentConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            drop_voxel_p: 0.05,
            rotate_p: 0.5,
            mirror_x_p: 0.25,
            mirror_y_p: 0.25,
            shift_p: 0.25,
            shift_min: 1,
            shift_max: 5,
            turn_covariance: false,
        }
    }
}

impl AugmentConfig {
    /// No augmentation.
    pub fn disabled() -> Self {
        Self {
            enabled: false,
            ..Self::default()
        }
    }

    /// Checks the ranges of the fields (whether or not augmentation is enabled): probabilities
    /// in `[0, 1]`, `0 <= shift_min <= shift_max`.
    ///
    /// # Errors
    /// [`TravNetError::InvalidConfig`] naming the first bad field (in declaration order) and
    /// its value.
    ///
    /// # Examples
    /// ```
    /// use trav_net::{AugmentConfig, TravNetError};
    /// let config = AugmentConfig { rotate_p: 1.5, ..AugmentConfig::default() };
    /// let err = config.validate().unwrap_err();
    /// assert!(matches!(&err, TravNetError::InvalidConfig { field: "rotate_p", value, .. } if value == "1.5"));
    /// ```
    pub fn validate(&self) -> Result<()> {
        check_augment_config!(self);
        Ok(())
    }
}

/// The checks of [`AugmentConfig::validate`], each field named under the prefix literals (none
/// on its own, `"augment."` inside a [`TrainConfig`](crate::TrainConfig)): a macro, so that
/// every dotted name is a `&'static str` literal. Returns the first error from the enclosing
/// function.
macro_rules! check_augment_config {
    ($config:expr $(, $prefix:literal)*) => {{
        use $crate::error::check;
        let c: &$crate::data::AugmentConfig = $config;
        for (field, p) in [
            (concat!($($prefix,)* "drop_voxel_p"), c.drop_voxel_p),
            (concat!($($prefix,)* "rotate_p"), c.rotate_p),
            (concat!($($prefix,)* "mirror_x_p"), c.mirror_x_p),
            (concat!($($prefix,)* "mirror_y_p"), c.mirror_y_p),
            (concat!($($prefix,)* "shift_p"), c.shift_p),
        ] {
            check((0.0..=1.0).contains(&p), field, p, "must be a probability in [0, 1]")?;
        }
        check(c.shift_min >= 0, concat!($($prefix,)* "shift_min"), c.shift_min, "must be >= 0")?;
        check(
            c.shift_max >= c.shift_min,
            concat!($($prefix,)* "shift_max"),
            c.shift_max,
            format!("must be >= shift_min ({})", c.shift_min),
        )?;
    }};
}
pub(crate) use check_augment_config;

/// Where a sample's covariance features lie: the columns of the lower-triangular square root
/// `S` of a voxel's point covariance `P = S·Sᵀ` (voxmap's `covariance_{xx,xy,xz,yy,yz,zz}_sqrt`:
/// `s00`, `s10`, `s20`, `s11`, `s21`, `s22`). [`augment`] turns them with the cube: a rotation
/// or mirror `M` of the coordinates maps `P` to `M·P·Mᵀ`, whose Cholesky factor replaces `S`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct CovarianceColumns {
    /// `covariance_xx_sqrt` (`s00`).
    pub xx: usize,
    /// `covariance_xy_sqrt` (`s10`).
    pub xy: usize,
    /// `covariance_xz_sqrt` (`s20`).
    pub xz: usize,
    /// `covariance_yy_sqrt` (`s11`).
    pub yy: usize,
    /// `covariance_yz_sqrt` (`s21`).
    pub yz: usize,
    /// `covariance_zz_sqrt` (`s22`).
    pub zz: usize,
}

impl CovarianceColumns {
    /// The six columns among feature `names` (voxmap's column names), or `None` unless all
    /// six are there.
    pub fn find<S: AsRef<str>>(names: &[S]) -> Option<Self> {
        let at = |axes: &str| {
            let name = format!("covariance_{axes}_sqrt");
            names.iter().position(|n| n.as_ref() == name)
        };
        Some(Self {
            xx: at("xx")?,
            xy: at("xy")?,
            xz: at("xz")?,
            yy: at("yy")?,
            yz: at("yz")?,
            zz: at("zz")?,
        })
    }

    /// The largest column index.
    fn max(&self) -> usize {
        [self.xx, self.xy, self.xz, self.yy, self.yz, self.zz]
            .into_iter()
            .max()
            .unwrap_or(0)
    }

    /// Replaces the factor in `row` (one voxel's features) by that of `M·P·Mᵀ`, where `M`
    /// maps `(x, y)` to `(m[0]·x + m[1]·y, m[2]·x + m[3]·y)` and keeps `z`.
    fn turn(&self, row: &mut [f32], m: [f64; 4]) {
        let g = |c: usize| f64::from(row[c]);
        let s = [
            [g(self.xx), 0.0, 0.0],
            [g(self.xy), g(self.yy), 0.0],
            [g(self.xz), g(self.yz), g(self.zz)],
        ];
        // M·S, then P' = (M·S)(M·S)ᵀ.
        let ms = [
            [
                m[0] * s[0][0] + m[1] * s[1][0],
                m[0] * s[0][1] + m[1] * s[1][1],
                0.0,
            ],
            [
                m[2] * s[0][0] + m[3] * s[1][0],
                m[2] * s[0][1] + m[3] * s[1][1],
                0.0,
            ],
            s[2],
        ];
        let p = |i: usize, j: usize| (0..3).map(|k| ms[i][k] * ms[j][k]).sum::<f64>();
        let l = cholesky([
            [p(0, 0), 0.0, 0.0],
            [p(1, 0), p(1, 1), 0.0],
            [p(2, 0), p(2, 1), p(2, 2)],
        ]);
        row[self.xx] = l[0][0] as f32;
        row[self.xy] = l[1][0] as f32;
        row[self.yy] = l[1][1] as f32;
        row[self.xz] = l[2][0] as f32;
        row[self.yz] = l[2][1] as f32;
        row[self.zz] = l[2][2] as f32;
    }
}

/// The lower-triangular Cholesky factor (non-negative diagonal) of the symmetric positive
/// semi-definite 3×3 matrix whose lower triangle is `p`; a pivot that rounding left at or
/// below zero is taken as zero, with the column below it.
fn cholesky(p: [[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut l = [[0.0f64; 3]; 3];
    for j in 0..3 {
        let d = p[j][j] - (0..j).map(|k| l[j][k] * l[j][k]).sum::<f64>();
        // Relative to the matrix's scale: covariances of 0.1 m voxels are ~1e-4 m².
        let scale = p[0][0].max(p[1][1]).max(p[2][2]);
        if d <= 1e-12 * scale || d <= 0.0 {
            continue;
        }
        l[j][j] = d.sqrt();
        for i in j + 1..3 {
            let v = p[i][j] - (0..j).map(|k| l[i][k] * l[j][k]).sum::<f64>();
            l[i][j] = v / l[j][j];
        }
    }
    l
}

/// Returns an augmented copy of `sample` (deterministic for a given RNG state). A sample whose
/// voxels would all be dropped keeps its voxels. With [`AugmentConfig::turn_covariance`] and
/// `covariance` (the columns of the covariance features, [`CovarianceColumns::find`]),
/// rotations and mirrors turn each voxel's covariance with its coordinates; otherwise the
/// features are copied unchanged.
pub fn augment(
    sample: &Sample,
    config: &AugmentConfig,
    covariance: Option<&CovarianceColumns>,
    rng: &mut ChaCha8Rng,
) -> Sample {
    if !config.enabled {
        return sample.clone();
    }
    let nf = sample.n_features;
    let keep: Vec<bool> = (0..sample.len())
        .map(|_| !rng.random_bool(config.drop_voxel_p.clamp(0.0, 1.0)))
        .collect();
    let keep_all = !keep.iter().any(|&k| k);
    let rot = if rng.random_bool(config.rotate_p.clamp(0.0, 1.0)) {
        rng.random_range(1..=3)
    } else {
        0
    };
    let mx = rng.random_bool(config.mirror_x_p.clamp(0.0, 1.0));
    let my = rng.random_bool(config.mirror_y_p.clamp(0.0, 1.0));
    let shift = if rng.random_bool(config.shift_p.clamp(0.0, 1.0))
        && config.shift_max >= config.shift_min
    {
        let mut mag = || {
            let m = rng.random_range(config.shift_min..=config.shift_max);
            if rng.random_bool(0.5) { m } else { -m }
        };
        [mag(), mag()]
    } else {
        [0, 0]
    };
    // The linear part of the coordinate map, for the covariance features.
    let mut m = [1.0, 0.0, 0.0, 1.0];
    for _ in 0..rot {
        // (x, y) -> (-y, x), after what came before.
        m = [-m[2], -m[3], m[0], m[1]];
    }
    if mx {
        m = [-m[0], -m[1], m[2], m[3]];
    }
    if my {
        m = [m[0], m[1], -m[2], -m[3]];
    }
    let covariance =
        covariance.filter(|c| config.turn_covariance && m != [1.0, 0.0, 0.0, 1.0] && c.max() < nf);
    let mut out = Sample {
        coords: Vec::with_capacity(sample.len()),
        features: Vec::with_capacity(sample.features.len()),
        n_features: nf,
        labels: Vec::with_capacity(sample.len()),
        mask: Vec::with_capacity(sample.len()),
    };
    for (i, &kept) in keep.iter().enumerate() {
        if !keep_all && !kept {
            continue;
        }
        let [mut x, mut y, z] = sample.coords[i];
        for _ in 0..rot {
            (x, y) = (-y, x);
        }
        if mx {
            x = -x;
        }
        if my {
            y = -y;
        }
        out.coords.push([x + shift[0], y + shift[1], z]);
        out.features
            .extend_from_slice(&sample.features[i * nf..(i + 1) * nf]);
        if let Some(c) = covariance {
            let start = out.features.len() - nf;
            c.turn(&mut out.features[start..], m);
        }
        out.labels.push(sample.labels[i]);
        out.mask.push(sample.mask[i]);
    }
    out
}

/// A mini-batch of samples stacked into one sparse tensor (batch index = position).
#[derive(Debug, Clone)]
pub struct Batch {
    /// Active sites `[batch, x, y, z]` of all samples.
    pub coords: Arc<CoordSet>,
    /// Scaled features, row-major `[N, n_features]`.
    pub features: Vec<f32>,
    /// Features per voxel.
    pub n_features: usize,
    /// Labels per row.
    pub labels: Vec<f32>,
    /// Label mask per row.
    pub mask: Vec<bool>,
}

impl Batch {
    /// Stacks `samples`, scaling their features with `scaler`.
    ///
    /// # Errors
    /// [`TravNetError::Empty`] for no samples, validation errors of the samples, and
    /// [`TravNetError::DuplicateCoord`] when a sample repeats a voxel.
    pub fn new<'a>(
        samples: impl IntoIterator<Item = &'a Sample>,
        scaler: &StandardScaler,
    ) -> Result<Self> {
        let nf = scaler.n_features();
        let mut coords: Vec<Coord> = Vec::new();
        let mut features = Vec::new();
        let mut labels = Vec::new();
        let mut mask = Vec::new();
        for (b, s) in samples.into_iter().enumerate() {
            s.validate(nf)?;
            coords.extend(s.coords.iter().map(|c| [b as i32, c[0], c[1], c[2]]));
            features.extend_from_slice(&s.features);
            labels.extend_from_slice(&s.labels);
            mask.extend_from_slice(&s.mask);
        }
        if coords.is_empty() {
            return Err(TravNetError::Empty { what: "batch" });
        }
        scaler.transform_in_place(&mut features);
        Ok(Self {
            coords: Arc::new(CoordSet::new(coords)?),
            features,
            n_features: nf,
            labels,
            mask,
        })
    }
}

/// Shuffles `indices` in place with `rng`.
pub(crate) fn shuffle(indices: &mut [usize], rng: &mut ChaCha8Rng) {
    indices.shuffle(rng);
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn sample() -> Sample {
        Sample {
            coords: (0..50).map(|i| [i % 7, i / 7, i % 3]).collect(),
            features: (0..100).map(|v| v as f32).collect(),
            n_features: 2,
            labels: vec![1.0; 50],
            mask: vec![true; 50],
        }
    }

    #[test]
    fn scaler_standardises() {
        let s = sample();
        let sc = StandardScaler::fit([&s], 2).unwrap();
        let t = sc.transform(&s.features);
        let m: f32 = t.iter().step_by(2).sum::<f32>() / 50.0;
        let v: f32 = t.iter().step_by(2).map(|x| x * x).sum::<f32>() / 50.0;
        assert!(m.abs() < 1e-5 && (v - 1.0).abs() < 1e-4);
    }

    /// `S·Sᵀ` of a packed factor `[s00, s10, s20, s11, s21, s22]`.
    fn product(f: [f64; 6]) -> [[f64; 3]; 3] {
        let s = [[f[0], 0.0, 0.0], [f[1], f[3], 0.0], [f[2], f[4], f[5]]];
        let mut p = [[0.0; 3]; 3];
        for (i, row) in p.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = (0..3).map(|k| s[i][k] * s[j][k]).sum();
            }
        }
        p
    }

    #[test]
    fn rotations_and_mirrors_turn_the_covariance_with_the_coordinates() {
        // Columns: one other feature, then the factor in voxmap's order (xx, xy, xz, yy, yz,
        // zz), of a covariance elongated along x and tilted: P = S·Sᵀ.
        let names = [
            "permeability",
            "covariance_xx_sqrt",
            "covariance_xy_sqrt",
            "covariance_xz_sqrt",
            "covariance_yy_sqrt",
            "covariance_yz_sqrt",
            "covariance_zz_sqrt",
        ];
        let cols = CovarianceColumns::find(&names).unwrap();
        assert_eq!((cols.xx, cols.xy, cols.zz), (1, 2, 6));
        assert_eq!(CovarianceColumns::find(&names[..6]), None);
        let factor = [0.04f32, 0.012, -0.006, 0.015, 0.004, 0.009];
        let p = product(factor.map(f64::from));
        // Three voxels whose differences give the coordinate map's linear part.
        let coords = vec![[0, 0, 0], [1, 0, 0], [0, 1, 0]];
        let mut features = Vec::new();
        for _ in 0..3 {
            features.push(0.3f32);
            features.extend_from_slice(&factor);
        }
        let s = Sample {
            coords,
            features,
            n_features: 7,
            labels: vec![1.0; 3],
            mask: vec![true; 3],
        };
        let cfg = AugmentConfig {
            drop_voxel_p: 0.0,
            rotate_p: 0.7,
            mirror_x_p: 0.5,
            mirror_y_p: 0.5,
            shift_p: 0.5,
            turn_covariance: true,
            ..AugmentConfig::default()
        };
        let mut seen = std::collections::BTreeSet::new();
        for seed in 0..64 {
            let a = augment(&s, &cfg, Some(&cols), &mut ChaCha8Rng::seed_from_u64(seed));
            // M's columns are the images of the unit steps along x and y.
            let d = |i: usize| {
                [
                    f64::from(a.coords[i][0] - a.coords[0][0]),
                    f64::from(a.coords[i][1] - a.coords[0][1]),
                ]
            };
            let (ex, ey) = (d(1), d(2));
            let m = [[ex[0], ey[0], 0.0], [ex[1], ey[1], 0.0], [0.0, 0.0, 1.0]];
            seen.insert(m.map(|r| r.map(|v| v as i32)));
            // Expected M·P·Mᵀ.
            let mut want = [[0.0; 3]; 3];
            for (i, row) in want.iter_mut().enumerate() {
                for (j, v) in row.iter_mut().enumerate() {
                    *v = (0..3)
                        .flat_map(|k| (0..3).map(move |l| (k, l)))
                        .map(|(k, l)| m[i][k] * p[k][l] * m[j][l])
                        .sum();
                }
            }
            for v in 0..3 {
                let row = &a.features[v * 7..(v + 1) * 7];
                assert_eq!(row[0], 0.3, "other features unchanged");
                let f = [row[1], row[2], row[3], row[4], row[5], row[6]].map(f64::from);
                assert!(
                    f[0] >= 0.0 && f[3] >= 0.0 && f[5] >= 0.0,
                    "a Cholesky factor: {f:?}"
                );
                let got = product(f);
                for i in 0..3 {
                    for j in 0..3 {
                        assert!(
                            (got[i][j] - want[i][j]).abs() <= 1e-6 * (1.0 + want[i][j].abs()),
                            "seed {seed}, M {m:?}: P'[{i}][{j}] = {} against {}",
                            got[i][j],
                            want[i][j]
                        );
                    }
                }
            }
            if m == [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]] {
                assert_eq!(a.features, s.features, "no turn: the features as they were");
            }
        }
        // The eight maps of the dihedral group (four rotations, mirrored or not) all drawn.
        assert_eq!(seen.len(), 8, "{seen:?}");
        // Without the columns, or with the switch off, every feature is copied.
        let a = augment(&s, &cfg, None, &mut ChaCha8Rng::seed_from_u64(5));
        assert_eq!(a.features, s.features);
        let off = AugmentConfig {
            turn_covariance: false,
            ..cfg
        };
        for seed in 0..8 {
            let a = augment(&s, &off, Some(&cols), &mut ChaCha8Rng::seed_from_u64(seed));
            assert_eq!(a.features, s.features);
        }
    }

    #[test]
    fn augment_is_deterministic_and_bijective_on_kept_voxels() {
        let s = sample();
        let cfg = AugmentConfig {
            drop_voxel_p: 0.0,
            rotate_p: 1.0,
            mirror_x_p: 1.0,
            ..AugmentConfig::default()
        };
        let a = augment(&s, &cfg, None, &mut ChaCha8Rng::seed_from_u64(3));
        let b = augment(&s, &cfg, None, &mut ChaCha8Rng::seed_from_u64(3));
        assert_eq!(a, b);
        assert_eq!(a.len(), s.len());
        let mut set: Vec<_> = a.coords.clone();
        set.sort();
        set.dedup();
        assert_eq!(
            set.len(),
            s.len(),
            "rotation/mirror/shift keep voxels distinct"
        );
    }
}
