//! Fixed-size chunks of voxels, one structure-of-arrays per enabled layer.

use serde::{Deserialize, Serialize};

use crate::config::LayerConfig;

/// log2 of the chunk edge length in voxels.
pub(crate) const CHUNK_BITS: u32 = 3;
/// Voxels per chunk.
pub(crate) const CHUNK_VOXELS: usize = 1 << (3 * CHUNK_BITS);

/// Sentinel log-odds of an unobserved voxel.
pub(crate) const UNOBSERVED: f32 = f32::NAN;

/// Mean layer entry: sub-voxel offset of the sample mean quantised to `u16` per axis, and the
/// sample count (saturating).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub(crate) struct MeanEntry {
    pub offset: [u16; 3],
    pub count: u16,
}

/// Secondary-return layer entry (Welford accumulators of the range).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub(crate) struct SecondaryEntry {
    pub count: u32,
    pub range_mean: f32,
    pub range_m2: f32,
}

/// One chunk of `CHUNK_VOXELS` voxels. Layers that are switched off are empty vectors.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub(crate) struct Chunk {
    pub occupancy: Vec<f32>,
    pub mean: Vec<MeanEntry>,
    /// Lower-triangular square root of the covariance: `[s00, s10, s11, s20, s21, s22]`.
    pub cov_sqrt: Vec<[f32; 6]>,
    /// `[hits, misses]`.
    pub hit_miss: Vec<[u32; 2]>,
    /// `[mean, variance]`.
    pub intensity: Vec<[f32; 2]>,
    pub secondary: Vec<SecondaryEntry>,
}

impl Chunk {
    pub fn new(layers: &LayerConfig, initial_sqrt: f32) -> Self {
        let n = CHUNK_VOXELS;
        let on = |b: bool| if b { n } else { 0 };
        Self {
            occupancy: vec![UNOBSERVED; n],
            mean: vec![MeanEntry::default(); on(layers.mean())],
            cov_sqrt: vec![initial_cov(initial_sqrt); on(layers.ndt)],
            hit_miss: vec![[0, 0]; on(layers.ndt_tm)],
            intensity: vec![[0.0, 0.0]; on(layers.intensity)],
            secondary: vec![SecondaryEntry::default(); on(layers.secondary)],
        }
    }

    /// Whether voxel `i` holds any measurement.
    #[inline]
    pub fn has_data(&self, i: usize) -> bool {
        !self.occupancy[i].is_nan() || self.secondary.get(i).is_some_and(|s| s.count > 0)
    }

    /// Whether every layer vector has the length the layer configuration implies.
    pub fn matches(&self, layers: &LayerConfig) -> bool {
        let n = CHUNK_VOXELS;
        let on = |b: bool| if b { n } else { 0 };
        self.occupancy.len() == n
            && self.mean.len() == on(layers.mean())
            && self.cov_sqrt.len() == on(layers.ndt)
            && self.hit_miss.len() == on(layers.ndt_tm)
            && self.intensity.len() == on(layers.intensity)
            && self.secondary.len() == on(layers.secondary)
    }

    /// Heap bytes held by this chunk.
    pub fn bytes(&self) -> usize {
        self.occupancy.len() * 4
            + self.mean.len() * std::mem::size_of::<MeanEntry>()
            + self.cov_sqrt.len() * 24
            + self.hit_miss.len() * 8
            + self.intensity.len() * 8
            + self.secondary.len() * std::mem::size_of::<SecondaryEntry>()
    }
}

#[inline]
pub(crate) fn initial_cov(s: f32) -> [f32; 6] {
    [s, 0.0, s, 0.0, 0.0, s]
}
