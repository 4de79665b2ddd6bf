//! Query regions (world boxes and voxel key ranges) and time windows.

use nalgebra::Point3;
use serde::{Deserialize, Serialize};
use voxmap::VoxelKey;

use crate::error::{ColMapError, Result};

/// An inclusive, axis-aligned range of voxel keys: every key `k` with `min ≤ k ≤ max` per axis.
///
/// # Examples
/// ```
/// use colmap::KeyRange;
/// use voxmap::VoxelKey;
/// let r = KeyRange::new(VoxelKey::new(0, 0, 0), VoxelKey::new(1, 2, 3));
/// assert_eq!(r.len(), 2 * 3 * 4);
/// assert!(r.contains(&VoxelKey::new(1, 2, 3)));
/// assert!(!r.contains(&VoxelKey::new(2, 0, 0)));
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct KeyRange {
    /// Smallest key on every axis.
    pub min: VoxelKey,
    /// Largest key on every axis (inclusive).
    pub max: VoxelKey,
}

impl KeyRange {
    /// The range between two corners (each axis ordered, so the corners may come in any order).
    pub fn new(a: VoxelKey, b: VoxelKey) -> Self {
        Self {
            min: VoxelKey::new(a.x.min(b.x), a.y.min(b.y), a.z.min(b.z)),
            max: VoxelKey::new(a.x.max(b.x), a.y.max(b.y), a.z.max(b.z)),
        }
    }

    /// Every voxel containing a point of the closed world box `[min, max]`.
    ///
    /// # Errors
    /// [`ColMapError::InvalidRegion`] if a coordinate is not finite or `min > max` on an axis.
    ///
    /// # Frames
    /// World frame, metres.
    pub fn from_world(min: &Point3<f64>, max: &Point3<f64>, resolution: f64) -> Result<Self> {
        let ok = (0..3).all(|i| min[i].is_finite() && max[i].is_finite() && min[i] <= max[i]);
        if !ok {
            return Err(ColMapError::InvalidRegion {
                min: [min.x, min.y, min.z],
                max: [max.x, max.y, max.z],
            });
        }
        Ok(Self::new(
            VoxelKey::from_point(min, resolution),
            VoxelKey::from_point(max, resolution),
        ))
    }

    /// Whether `key` lies in the range.
    pub fn contains(&self, key: &VoxelKey) -> bool {
        (self.min.x..=self.max.x).contains(&key.x)
            && (self.min.y..=self.max.y).contains(&key.y)
            && (self.min.z..=self.max.z).contains(&key.z)
    }

    /// The keys in both ranges, if any.
    pub fn intersection(&self, other: &Self) -> Option<Self> {
        let min = VoxelKey::new(
            self.min.x.max(other.min.x),
            self.min.y.max(other.min.y),
            self.min.z.max(other.min.z),
        );
        let max = VoxelKey::new(
            self.max.x.min(other.max.x),
            self.max.y.min(other.max.y),
            self.max.z.min(other.max.z),
        );
        (min.x <= max.x && min.y <= max.y && min.z <= max.z).then_some(Self { min, max })
    }

    /// Number of keys in the range.
    pub fn len(&self) -> u64 {
        let side = |lo: i32, hi: i32| (i64::from(hi) - i64::from(lo) + 1) as u64;
        side(self.min.x, self.max.x) * side(self.min.y, self.max.y) * side(self.min.z, self.max.z)
    }

    /// Always `false`: a range holds at least its corner key.
    pub fn is_empty(&self) -> bool {
        false
    }
}

/// A closed time interval `[start, end]`, seconds; either end may be infinite.
///
/// # Examples
/// ```
/// use colmap::TimeWindow;
/// let w = TimeWindow::new(1.0, 2.0).unwrap();
/// assert!(w.contains(1.0) && w.contains(2.0) && !w.contains(2.5));
/// assert!(TimeWindow::until(5.0).contains(-1e9));
/// assert!(TimeWindow::new(2.0, 1.0).is_err());
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TimeWindow {
    /// First time included, seconds.
    pub start: f64,
    /// Last time included, seconds.
    pub end: f64,
}

impl TimeWindow {
    /// The window `[start, end]`.
    ///
    /// # Errors
    /// [`ColMapError::InvalidWindow`] if an end is NaN or `start > end`.
    pub fn new(start: f64, end: f64) -> Result<Self> {
        if start.is_nan() || end.is_nan() || start > end {
            return Err(ColMapError::InvalidWindow { start, end });
        }
        Ok(Self { start, end })
    }

    /// Every time.
    pub const fn all() -> Self {
        Self {
            start: f64::NEG_INFINITY,
            end: f64::INFINITY,
        }
    }

    /// Every time up to and including `end` (the paper's "all previous states").
    pub const fn until(end: f64) -> Self {
        Self {
            start: f64::NEG_INFINITY,
            end,
        }
    }

    /// Whether `t` lies in the window.
    pub fn contains(&self, t: f64) -> bool {
        self.start <= t && t <= self.end
    }

    pub(crate) fn validate(&self) -> Result<()> {
        Self::new(self.start, self.end).map(|_| ())
    }
}
