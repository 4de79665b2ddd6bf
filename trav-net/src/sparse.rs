//! Sparse voxel coordinates, their downsampling hierarchy and kernel maps.
//!
//! A [`CoordSet`] holds the active sites of a sparse tensor as `[batch, x, y, z]` integer
//! coordinates (in units of the set's own stride). Kernel maps, the lists of
//! `(input row, output row)` pairs of each kernel offset, are built once by hashing and cached
//! inside the set behind an [`Arc`], so the forward pass, both gradient passes and the inverse
//! convolution of the decoder all reuse the same map.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};
use std::sync::{Arc, OnceLock};

use rayon::prelude::*;

use crate::error::{Result, TravNetError};

/// One active site: `[batch, x, y, z]`.
pub type Coord = [i32; 4];

/// Number of offsets of the 3×3×3 submanifold kernel.
pub const SUBM_KERNEL_VOLUME: usize = 27;
/// Index of the centre offset `(0, 0, 0)` in the submanifold kernel.
pub const SUBM_CENTER: usize = 13;
/// Number of offsets of the 2×2×2 stride-2 kernel.
pub const STRIDED_KERNEL_VOLUME: usize = 8;

/// Multiply-rotate hasher for integer keys (FxHash constants): several times faster than
/// SipHash for the millions of lookups a kernel map needs; coordinates are not adversarial.
#[derive(Default, Clone, Copy)]
pub(crate) struct CoordHasher {
    hash: u64,
}

impl Hasher for CoordHasher {
    fn finish(&self) -> u64 {
        self.hash
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.write_u64(u64::from(b));
        }
    }
    fn write_u64(&mut self, value: u64) {
        const K: u64 = 0x51_7c_c1_b7_27_22_0a_95;
        self.hash = (self.hash.rotate_left(5) ^ value).wrapping_mul(K);
    }
    fn write_i32(&mut self, value: i32) {
        self.write_u64(u64::from(value as u32));
    }
    fn write_usize(&mut self, value: usize) {
        self.write_u64(value as u64);
    }
}

type CoordMap = HashMap<Coord, u32, BuildHasherDefault<CoordHasher>>;

/// The `(input row, output row)` pairs of one kernel offset.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct OffsetPairs {
    /// Rows of the input feature matrix.
    pub in_rows: Vec<u32>,
    /// Rows of the output feature matrix (same length as `in_rows`).
    pub out_rows: Vec<u32>,
}

impl OffsetPairs {
    /// Number of pairs.
    pub fn len(&self) -> usize {
        self.in_rows.len()
    }
    /// Whether the offset has no pairs.
    pub fn is_empty(&self) -> bool {
        self.in_rows.is_empty()
    }
}

/// Kernel map of a sparse convolution: for each kernel offset, the pairs `(in_row, out_row)`
/// such that `out[out_row] += in[in_row] · W[offset]`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct KernelMap {
    /// Kernel offsets in voxels of the input stride, one per entry of `pairs`.
    pub offsets: Vec<[i32; 3]>,
    /// Pairs of each offset.
    pub pairs: Vec<OffsetPairs>,
    /// Rows of the input.
    pub n_in: usize,
    /// Rows of the output.
    pub n_out: usize,
    /// Offset whose pairs are the identity `(i, i)` for every row, when there is one.
    pub identity_offset: Option<usize>,
    /// Row plan of the fast CPU path, built from `pairs` on its first use (a map edited after
    /// that is planned afresh on each call when its pair count changed; build a new map
    /// rather than editing a used one).
    pub(crate) plan: crate::fast::PlanCache,
}

impl KernelMap {
    /// A kernel map from its parts (`pairs[k]` belongs to `offsets[k]`).
    pub fn new(
        offsets: Vec<[i32; 3]>,
        pairs: Vec<OffsetPairs>,
        n_in: usize,
        n_out: usize,
        identity_offset: Option<usize>,
    ) -> Self {
        Self {
            offsets,
            pairs,
            n_in,
            n_out,
            identity_offset,
            plan: crate::fast::PlanCache::default(),
        }
    }

    /// Total number of pairs over all offsets.
    pub fn num_pairs(&self) -> usize {
        self.pairs.iter().map(OffsetPairs::len).sum()
    }

    /// Kernel volume (number of offsets).
    pub fn kernel_volume(&self) -> usize {
        self.offsets.len()
    }
}

/// Offsets of the 3×3×3 submanifold kernel: `k = (dx+1)·9 + (dy+1)·3 + (dz+1)`.
pub fn subm_offsets() -> Vec<[i32; 3]> {
    let mut out = Vec::with_capacity(SUBM_KERNEL_VOLUME);
    for dx in -1..=1 {
        for dy in -1..=1 {
            for dz in -1..=1 {
                out.push([dx, dy, dz]);
            }
        }
    }
    out
}

/// Offsets of the 2×2×2 stride-2 kernel: `k = dx·4 + dy·2 + dz`, with `d = c − 2·⌊c/2⌋`.
pub fn strided_offsets() -> Vec<[i32; 3]> {
    let mut out = Vec::with_capacity(STRIDED_KERNEL_VOLUME);
    for dx in 0..=1 {
        for dy in 0..=1 {
            for dz in 0..=1 {
                out.push([dx, dy, dz]);
            }
        }
    }
    out
}

/// The active sites of a sparse tensor, with cached kernel maps.
///
/// Rows are in the order the coordinates were given. The coordinate set of a downsampled level
/// is `⌊c/2⌋` (per axis, floor division), unique, in order of first appearance, so it is
/// deterministic.
#[derive(Debug)]
pub struct CoordSet {
    coords: Vec<Coord>,
    index: CoordMap,
    stride: u32,
    subm_map: OnceLock<Arc<KernelMap>>,
    down: OnceLock<(Arc<CoordSet>, Arc<KernelMap>)>,
}

impl CoordSet {
    /// Builds a coordinate set of stride 1.
    ///
    /// # Errors
    /// [`TravNetError::Empty`] for no coordinates, [`TravNetError::DuplicateCoord`] when a
    /// coordinate repeats.
    pub fn new(coords: Vec<Coord>) -> Result<Self> {
        Self::with_stride(coords, 1)
    }

    fn with_stride(coords: Vec<Coord>, stride: u32) -> Result<Self> {
        if coords.is_empty() {
            return Err(TravNetError::Empty {
                what: "coordinate set",
            });
        }
        let mut index = CoordMap::with_capacity_and_hasher(coords.len(), Default::default());
        for (row, c) in coords.iter().enumerate() {
            if index.insert(*c, row as u32).is_some() {
                return Err(TravNetError::DuplicateCoord { coord: *c });
            }
        }
        Ok(Self {
            coords,
            index,
            stride,
            subm_map: OnceLock::new(),
            down: OnceLock::new(),
        })
    }

    /// The coordinates, one per row.
    pub fn coords(&self) -> &[Coord] {
        &self.coords
    }

    /// Number of active sites.
    pub fn len(&self) -> usize {
        self.coords.len()
    }

    /// Always false: a coordinate set has at least one site.
    pub fn is_empty(&self) -> bool {
        self.coords.is_empty()
    }

    /// Tensor stride of this level (1 for the input, 2, 4, 8 below it).
    pub fn stride(&self) -> u32 {
        self.stride
    }

    /// Row of a coordinate, if active.
    pub fn row(&self, coord: &Coord) -> Option<usize> {
        self.index.get(coord).map(|&r| r as usize)
    }

    /// The submanifold 3×3×3 kernel map of this set (outputs = inputs), built on first use.
    pub fn subm_map(&self) -> Arc<KernelMap> {
        self.subm_map
            .get_or_init(|| Arc::new(self.build_subm_map()))
            .clone()
    }

    fn build_subm_map(&self) -> KernelMap {
        let offsets = subm_offsets();
        let pairs: Vec<OffsetPairs> = offsets
            .par_iter()
            .enumerate()
            .map(|(k, d)| {
                if k == SUBM_CENTER {
                    let rows: Vec<u32> = (0..self.coords.len() as u32).collect();
                    return OffsetPairs {
                        in_rows: rows.clone(),
                        out_rows: rows,
                    };
                }
                let mut p = OffsetPairs::default();
                for (out_row, c) in self.coords.iter().enumerate() {
                    let nb = [c[0], c[1] + d[0], c[2] + d[1], c[3] + d[2]];
                    if let Some(&in_row) = self.index.get(&nb) {
                        p.in_rows.push(in_row);
                        p.out_rows.push(out_row as u32);
                    }
                }
                p
            })
            .collect();
        KernelMap::new(
            offsets,
            pairs,
            self.coords.len(),
            self.coords.len(),
            Some(SUBM_CENTER),
        )
    }

    /// The downsampled (stride ×2) coordinate set and the 2×2×2 stride-2 kernel map from this
    /// set to it, built on first use. The inverse convolution uses the same map transposed.
    pub fn downsample(&self) -> (Arc<CoordSet>, Arc<KernelMap>) {
        let (set, map) = self.down.get_or_init(|| {
            let (set, map) = self.build_down();
            (Arc::new(set), Arc::new(map))
        });
        (set.clone(), map.clone())
    }

    fn build_down(&self) -> (CoordSet, KernelMap) {
        let mut coarse: Vec<Coord> = Vec::new();
        let mut index =
            CoordMap::with_capacity_and_hasher(self.coords.len() / 2, Default::default());
        let mut pairs = vec![OffsetPairs::default(); STRIDED_KERNEL_VOLUME];
        for (in_row, c) in self.coords.iter().enumerate() {
            let q = [
                c[0],
                c[1].div_euclid(2),
                c[2].div_euclid(2),
                c[3].div_euclid(2),
            ];
            let d = [c[1] - 2 * q[1], c[2] - 2 * q[2], c[3] - 2 * q[3]];
            let k = (d[0] * 4 + d[1] * 2 + d[2]) as usize;
            let next = coarse.len() as u32;
            let out_row = *index.entry(q).or_insert_with(|| {
                coarse.push(q);
                next
            });
            pairs[k].in_rows.push(in_row as u32);
            pairs[k].out_rows.push(out_row);
        }
        let n_out = coarse.len();
        let set = CoordSet {
            coords: coarse,
            index,
            stride: self.stride * 2,
            subm_map: OnceLock::new(),
            down: OnceLock::new(),
        };
        let map = KernelMap::new(strided_offsets(), pairs, self.coords.len(), n_out, None);
        (set, map)
    }

    /// The coordinate sets of `levels` levels (this one first), each downsampled from the
    /// previous, and the stride-2 maps between consecutive levels.
    pub fn hierarchy(self: &Arc<Self>, levels: usize) -> (Vec<Arc<CoordSet>>, Vec<Arc<KernelMap>>) {
        let mut sets = vec![self.clone()];
        let mut maps = Vec::new();
        for _ in 1..levels.max(1) {
            let (next, map) = sets[sets.len() - 1].downsample();
            sets.push(next);
            maps.push(map);
        }
        (sets, maps)
    }
}

/// Coordinates of the `plane` benchmark case of `trav-pipeline bench conv`: side = ⌈√n⌉, sites
/// `(i, j, round(3·sin(i/7)))` for `i, j` in `0..side`, row-major (`i` outer), the first `n`.
pub fn plane_coords(n: usize) -> Vec<Coord> {
    let side = (n as f64).sqrt().ceil() as i32;
    let mut out = Vec::with_capacity(n);
    'outer: for i in 0..side {
        let z = (3.0 * (f64::from(i) / 7.0).sin()).round() as i32;
        for j in 0..side {
            if out.len() == n {
                break 'outer;
            }
            out.push([0, i, j, z]);
        }
    }
    out
}

/// Coordinates of the `dense` benchmark case of `trav-pipeline bench conv`: side = ⌈∛n⌉, sites `(i, j, k)` of
/// the side³ cube in row-major order, the first `n`.
pub fn dense_coords(n: usize) -> Vec<Coord> {
    let mut side = (n as f64).cbrt().round() as i32;
    while (side as i64).pow(3) < n as i64 {
        side += 1;
    }
    while side > 1 && ((side - 1) as i64).pow(3) >= n as i64 {
        side -= 1;
    }
    let mut out = Vec::with_capacity(n);
    'outer: for i in 0..side {
        for j in 0..side {
            for k in 0..side {
                if out.len() == n {
                    break 'outer;
                }
                out.push([0, i, j, k]);
            }
        }
    }
    out
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn subm_map_matches_brute_force() {
        let coords = vec![
            [0, 0, 0, 0],
            [0, 1, 0, 0],
            [0, 1, 1, 1],
            [1, 0, 0, 0],
            [0, 3, 3, 3],
        ];
        let set = CoordSet::new(coords.clone()).unwrap();
        let map = set.subm_map();
        let offs = subm_offsets();
        let mut expected = 0;
        for (k, d) in offs.iter().enumerate() {
            for (o, c) in coords.iter().enumerate() {
                for (i, c2) in coords.iter().enumerate() {
                    if c2[0] == c[0]
                        && c2[1] == c[1] + d[0]
                        && c2[2] == c[2] + d[1]
                        && c2[3] == c[3] + d[2]
                    {
                        expected += 1;
                        let p = &map.pairs[k];
                        assert!(
                            p.in_rows
                                .iter()
                                .zip(&p.out_rows)
                                .any(|(&a, &b)| a as usize == i && b as usize == o)
                        );
                    }
                }
            }
        }
        assert_eq!(map.num_pairs(), expected);
        assert!(Arc::ptr_eq(&map, &set.subm_map()), "map is cached");
    }

    #[test]
    fn downsample_floor_and_order() {
        let set = CoordSet::new(vec![
            [0, -1, 0, 0],
            [0, 3, 2, 1],
            [0, -2, 1, 1],
            [0, 2, 3, 0],
        ])
        .unwrap();
        let (coarse, map) = set.downsample();
        assert_eq!(coarse.coords(), &[[0, -1, 0, 0], [0, 1, 1, 0]]);
        assert_eq!(map.num_pairs(), 4);
        assert_eq!(coarse.stride(), 2);
    }

    #[test]
    fn bench_case_builders() {
        let p = plane_coords(10);
        assert_eq!(p.len(), 10);
        assert_eq!(p[4], [0, 1, 0, 0]);
        let d = dense_coords(30);
        assert_eq!(d.len(), 30);
        assert_eq!(d[27], [0, 1, 2, 3]);
        assert_eq!(dense_coords(27).last(), Some(&[0, 2, 2, 2]));
    }

    #[test]
    fn duplicates_and_empty_rejected() {
        assert!(matches!(
            CoordSet::new(vec![]),
            Err(TravNetError::Empty { .. })
        ));
        assert!(matches!(
            CoordSet::new(vec![[0, 1, 1, 1], [0, 1, 1, 1]]),
            Err(TravNetError::DuplicateCoord { .. })
        ));
    }
}
