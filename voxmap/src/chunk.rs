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

/// One chunk of `CHUNK_VOXELS` voxels. Layers that are switched off are empty vectors; the
/// surface layers (mean, covariance, intensity) and the secondary layer are allocated when the
/// first sample lands in the chunk, so chunks rays only pass through hold occupancy and hit /
/// miss counts alone (12 bytes per voxel).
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
    pub fn new(layers: &LayerConfig) -> Self {
        let n = CHUNK_VOXELS;
        Self {
            occupancy: vec![UNOBSERVED; n],
            mean: Vec::new(),
            cov_sqrt: Vec::new(),
            hit_miss: vec![[0, 0]; if layers.ndt_tm { n } else { 0 }],
            intensity: Vec::new(),
            secondary: Vec::new(),
        }
    }

    /// Allocates the surface layers (mean, covariance, intensity) that are switched on.
    #[inline]
    pub fn ensure_surface(&mut self, mean: bool, ndt: bool, intensity: bool, initial_sqrt: f32) {
        if mean && self.mean.is_empty() {
            let n = CHUNK_VOXELS;
            self.mean = vec![MeanEntry::default(); n];
            if ndt {
                self.cov_sqrt = vec![initial_cov(initial_sqrt); n];
            }
            if intensity {
                self.intensity = vec![[0.0, 0.0]; n];
            }
        }
    }

    /// Allocates the secondary layer.
    #[inline]
    pub fn ensure_secondary(&mut self) {
        if self.secondary.is_empty() {
            self.secondary = vec![SecondaryEntry::default(); CHUNK_VOXELS];
        }
    }

    /// Whether voxel `i` holds any measurement.
    #[inline]
    pub fn has_data(&self, i: usize) -> bool {
        !self.occupancy[i].is_nan() || self.secondary.get(i).is_some_and(|s| s.count > 0)
    }

    /// Whether every layer vector has a length the layer configuration allows (0, or a full
    /// chunk for a layer that is on; surface layers allocated together).
    #[cfg(feature = "persistence")]
    pub fn matches(&self, layers: &LayerConfig) -> bool {
        let n = CHUNK_VOXELS;
        let ok = |len: usize, on: bool| len == 0 || (on && len == n);
        let surface = !self.mean.is_empty();
        self.occupancy.len() == n
            && ok(self.mean.len(), layers.mean())
            && ok(self.cov_sqrt.len(), layers.ndt)
            && (self.cov_sqrt.is_empty() || surface)
            && (surface != self.cov_sqrt.is_empty() || !layers.ndt)
            && self.hit_miss.len() == if layers.ndt_tm { n } else { 0 }
            && ok(self.intensity.len(), layers.intensity)
            && (surface != self.intensity.is_empty() || !layers.intensity)
            && ok(self.secondary.len(), layers.secondary)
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
