//! Voxel keys: integer voxel coordinates and their conversion to and from world points.

use nalgebra::Point3;
use serde::{Deserialize, Serialize};

use crate::chunk::CHUNK_BITS;

/// Integer coordinates of one voxel, in voxels, in the map's world frame.
///
/// The voxel with key `(x, y, z)` is the cube `[x·r, (x+1)·r) × [y·r, (y+1)·r) × [z·r, (z+1)·r)`
/// for resolution `r`. Keys are global: they do not depend on where the local map is centred,
/// so two maps of the same resolution agree on every key.
///
/// Keys order lexicographically by `(x, y, z)`; every sorted output of this crate uses that order.
///
/// # Frames
/// World frame (the frame the rays are given in), metres; keys are `floor(p / resolution)`.
///
/// # Examples
/// ```
/// use voxmap::{VoxelKey, na::Point3};
/// let key = VoxelKey::from_point(&Point3::new(0.25, -0.05, 1.0), 0.1);
/// assert_eq!(key, VoxelKey::new(2, -1, 10));
/// let c = key.center(0.1);
/// assert!((c.x - 0.25).abs() < 1e-12 && (c.y + 0.05).abs() < 1e-12 && (c.z - 1.05).abs() < 1e-12);
/// ```
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize, Default,
)]
pub struct VoxelKey {
    /// Voxel index along world x.
    pub x: i32,
    /// Voxel index along world y.
    pub y: i32,
    /// Voxel index along world z.
    pub z: i32,
}

impl VoxelKey {
    /// A key from its three integer coordinates.
    pub const fn new(x: i32, y: i32, z: i32) -> Self {
        Self { x, y, z }
    }

    /// The key of the voxel containing the world point `p` at `resolution` metres per voxel.
    ///
    /// Coordinates beyond the `i32` range saturate; non-finite coordinates map to 0 (callers
    /// that can see non-finite input check it first, as [`VoxelMap::integrate`](crate::VoxelMap::integrate) does).
    ///
    /// # Frames
    /// `p` in the world frame, metres.
    #[inline]
    pub fn from_point(p: &Point3<f64>, resolution: f64) -> Self {
        let inv = 1.0 / resolution;
        Self {
            x: (p.x * inv).floor() as i32,
            y: (p.y * inv).floor() as i32,
            z: (p.z * inv).floor() as i32,
        }
    }

    /// The world point at the centre of this voxel.
    ///
    /// # Frames
    /// World frame, metres.
    #[inline]
    pub fn center(&self, resolution: f64) -> Point3<f64> {
        Point3::new(
            (self.x as f64 + 0.5) * resolution,
            (self.y as f64 + 0.5) * resolution,
            (self.z as f64 + 0.5) * resolution,
        )
    }

    /// The minimum corner of this voxel's cube.
    ///
    /// # Frames
    /// World frame, metres.
    #[inline]
    pub fn min_corner(&self, resolution: f64) -> Point3<f64> {
        Point3::new(
            self.x as f64 * resolution,
            self.y as f64 * resolution,
            self.z as f64 * resolution,
        )
    }

    /// The key offset by `(dx, dy, dz)` voxels (wrapping at the `i32` range, which no map reaches).
    #[inline]
    pub const fn offset(&self, dx: i32, dy: i32, dz: i32) -> Self {
        Self {
            x: self.x.wrapping_add(dx),
            y: self.y.wrapping_add(dy),
            z: self.z.wrapping_add(dz),
        }
    }

    /// The coordinates as an array `[x, y, z]`.
    #[inline]
    pub const fn to_array(&self) -> [i32; 3] {
        [self.x, self.y, self.z]
    }

    /// The key of the chunk holding this voxel.
    #[inline]
    pub(crate) fn chunk(&self) -> ChunkKey {
        ChunkKey {
            x: self.x >> CHUNK_BITS,
            y: self.y >> CHUNK_BITS,
            z: self.z >> CHUNK_BITS,
        }
    }

    /// Linear index of this voxel inside its chunk.
    #[inline]
    pub(crate) fn index_in_chunk(&self) -> usize {
        let m = (1 << CHUNK_BITS) - 1;
        (((self.z & m) as usize) << (2 * CHUNK_BITS))
            | (((self.y & m) as usize) << CHUNK_BITS)
            | ((self.x & m) as usize)
    }
}

impl From<[i32; 3]> for VoxelKey {
    fn from(a: [i32; 3]) -> Self {
        Self::new(a[0], a[1], a[2])
    }
}

impl std::fmt::Display for VoxelKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "({}, {}, {})", self.x, self.y, self.z)
    }
}

/// Integer coordinates of one chunk (a cube of `CHUNK_SIZE³` voxels).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub(crate) struct ChunkKey {
    pub x: i32,
    pub y: i32,
    pub z: i32,
}

impl ChunkKey {
    /// The key of the voxel at local index `i` of this chunk.
    #[inline]
    pub fn voxel(&self, i: usize) -> VoxelKey {
        let m = (1usize << CHUNK_BITS) - 1;
        VoxelKey {
            x: (self.x << CHUNK_BITS) | (i & m) as i32,
            y: (self.y << CHUNK_BITS) | ((i >> CHUNK_BITS) & m) as i32,
            z: (self.z << CHUNK_BITS) | ((i >> (2 * CHUNK_BITS)) & m) as i32,
        }
    }
}
