//! A transform buffer like tf2's: the tree of frames from `/tf` (time-stamped, interpolated)
//! and `/tf_static` (timeless) transforms, looked up through the tree at any time.

use std::collections::HashMap;

use nalgebra::{Isometry3, Translation3};

use super::msgs::TransformStamped;
use super::{Result, RosError};

/// Frames deeper than this are a loop in the tree.
const MAX_DEPTH: usize = 64;

/// A time-stamped edge child → parent.
#[derive(Clone, Debug, Default)]
struct Dynamic {
    parent: String,
    /// Increasing stamps, seconds.
    times: Vec<f64>,
    /// The child in the parent at each stamp.
    poses: Vec<Isometry3<f64>>,
}

/// The pose at `t` of a sampled edge: linear in translation, slerp in rotation; held at
/// either end within `tolerance` seconds.
fn interpolate(
    times: &[f64],
    poses: &[Isometry3<f64>],
    t: f64,
    tolerance: f64,
) -> Option<Isometry3<f64>> {
    let (&first, &last) = (times.first()?, times.last()?);
    if !(t >= first - tolerance && t <= last + tolerance) {
        return None;
    }
    let i = times.partition_point(|&x| x <= t);
    if i == 0 {
        return Some(poses[0]);
    }
    if i == times.len() {
        return poses.last().copied();
    }
    let (t0, t1) = (times[i - 1], times[i]);
    let a = (t - t0) / (t1 - t0);
    let (p0, p1) = (&poses[i - 1], &poses[i]);
    let tr = p0.translation.vector.lerp(&p1.translation.vector, a);
    let rot = p0
        .rotation
        .try_slerp(&p1.rotation, a, 1e-9)
        .unwrap_or(p0.rotation);
    Some(Isometry3::from_parts(Translation3::from(tr), rot))
}

/// The frame tree.
///
/// # Frames
/// [`lookup`](Self::lookup)`(target, source, t)` is the pose of `source` in `target` at `t`
/// (it maps points of `source` into `target`), as tf2's `lookupTransform(target, source, t)`.
///
/// # Examples
/// ```
/// use trav_pipeline::ros::msgs::{Header, TransformStamped};
/// use trav_pipeline::ros::TfBuffer;
/// use voxmap::na::{Isometry3, Point3};
///
/// let tf = |t: f64, parent: &str, child: &str, x: f64| TransformStamped {
///     header: Header { stamp: t, frame_id: parent.into() },
///     child_frame_id: child.into(),
///     transform: Isometry3::translation(x, 0.0, 0.0),
/// };
/// let mut buffer = TfBuffer::new(0.0);
/// buffer.insert(&tf(0.0, "odom", "base_link", 0.0), false).unwrap();
/// buffer.insert(&tf(1.0, "odom", "base_link", 2.0), false).unwrap();
/// buffer.insert(&tf(0.0, "base_link", "lidar", 0.5), true).unwrap();
/// let pose = buffer.lookup("odom", "lidar", 0.25).unwrap();
/// assert!((pose * Point3::origin() - Point3::new(1.0, 0.0, 0.0)).norm() < 1e-12);
/// ```
#[derive(Clone, Debug, Default)]
pub struct TfBuffer {
    statics: HashMap<String, (String, Isometry3<f64>)>,
    dynamic: HashMap<String, Dynamic>,
    tolerance: f64,
}

impl TfBuffer {
    /// An empty buffer; a dynamic edge's end pose is held `tolerance` seconds beyond its
    /// first and last stamp.
    pub fn new(tolerance: f64) -> Self {
        Self {
            tolerance,
            ..Self::default()
        }
    }

    /// Adds a transform (static: valid at every time; a later static transform of the same
    /// child replaces it, as tf2 does).
    ///
    /// # Errors
    /// A child that already has another parent, a frame its own parent, or a non-finite stamp.
    pub fn insert(&mut self, t: &TransformStamped, is_static: bool) -> Result<()> {
        let (child, parent) = (&t.child_frame_id, &t.header.frame_id);
        if child == parent {
            return Err(RosError::Tf(format!("frame `{child}` is its own parent")));
        }
        let other = self
            .statics
            .get(child)
            .map(|(p, _)| p)
            .or_else(|| self.dynamic.get(child).map(|d| &d.parent));
        if let Some(p) = other
            && p != parent
        {
            return Err(RosError::Tf(format!(
                "frame `{child}` has two parents, `{p}` and `{parent}`"
            )));
        }
        if is_static {
            if self.dynamic.contains_key(child) {
                return Err(RosError::Tf(format!(
                    "frame `{child}` is both static and dynamic"
                )));
            }
            self.statics
                .insert(child.clone(), (parent.clone(), t.transform));
            return Ok(());
        }
        if self.statics.contains_key(child) {
            return Err(RosError::Tf(format!(
                "frame `{child}` is both static and dynamic"
            )));
        }
        let time = t.header.stamp;
        if !time.is_finite() {
            return Err(RosError::Tf(format!(
                "transform of `{child}` at time {time}"
            )));
        }
        let d = self
            .dynamic
            .entry(child.clone())
            .or_insert_with(|| Dynamic {
                parent: parent.clone(),
                ..Dynamic::default()
            });
        let i = d.times.partition_point(|&x| x < time);
        if d.times.get(i) == Some(&time) {
            d.poses[i] = t.transform;
        } else {
            d.times.insert(i, time);
            d.poses.insert(i, t.transform);
        }
        Ok(())
    }

    /// Drops the stamps of every dynamic edge before `t`, keeping each edge's last two so
    /// that it still interpolates (a live buffer's memory stays bounded).
    pub fn forget_before(&mut self, t: f64) {
        for d in self.dynamic.values_mut() {
            let n = d
                .times
                .partition_point(|&x| x < t)
                .min(d.times.len().saturating_sub(2));
            d.times.drain(..n);
            d.poses.drain(..n);
        }
    }

    /// The parent of `frame`.
    pub fn parent(&self, frame: &str) -> Option<&str> {
        self.statics
            .get(frame)
            .map(|(p, _)| p.as_str())
            .or_else(|| self.dynamic.get(frame).map(|d| d.parent.as_str()))
    }

    /// Every frame of the tree, sorted.
    pub fn frames(&self) -> Vec<String> {
        let mut f: Vec<String> = self
            .statics
            .iter()
            .map(|(c, (p, _))| [c, p])
            .chain(self.dynamic.iter().map(|(c, d)| [c, &d.parent]))
            .flatten()
            .cloned()
            .collect();
        f.sort();
        f.dedup();
        f
    }

    /// Every edge as (parent, child, static?, stamps), sorted by child.
    pub fn edges(&self) -> Vec<(String, String, bool, usize)> {
        let mut e: Vec<_> = self
            .statics
            .iter()
            .map(|(c, (p, _))| (p.clone(), c.clone(), true, 0))
            .chain(
                self.dynamic
                    .iter()
                    .map(|(c, d)| (d.parent.clone(), c.clone(), false, d.times.len())),
            )
            .collect();
        e.sort_by(|a, b| a.1.cmp(&b.1));
        e
    }

    /// `frame` and its ancestors up to the root.
    fn ancestry(&self, frame: &str) -> Result<Vec<String>> {
        let mut chain = vec![frame.to_string()];
        let mut f = frame;
        while let Some(p) = self.parent(f) {
            if chain.len() > MAX_DEPTH {
                return Err(RosError::Tf(format!(
                    "the parents of `{frame}` loop (or are deeper than {MAX_DEPTH})"
                )));
            }
            chain.push(p.to_string());
            f = p;
        }
        Ok(chain)
    }

    /// The frames from `source` up to (not including) the common ancestor, and from `target`
    /// likewise.
    fn path(&self, target: &str, source: &str) -> Result<(Vec<String>, Vec<String>)> {
        let up_s = self.ancestry(source)?;
        let up_t = self.ancestry(target)?;
        let Some(common) = up_s.iter().find(|f| up_t.contains(f)) else {
            return Err(RosError::Tf(format!(
                "no transform between `{target}` and `{source}`: they are not connected (frames: {})",
                self.frames().join(", ")
            )));
        };
        let cut = |v: &[String]| -> Vec<String> {
            v.iter().take_while(|f| *f != common).cloned().collect()
        };
        Ok((cut(&up_s), cut(&up_t)))
    }

    fn edge(&self, child: &str, t: f64) -> Result<Isometry3<f64>> {
        if let Some((_, pose)) = self.statics.get(child) {
            return Ok(*pose);
        }
        let d = self
            .dynamic
            .get(child)
            .ok_or_else(|| RosError::Tf(format!("frame `{child}` has no parent")))?;
        interpolate(&d.times, &d.poses, t, self.tolerance).ok_or_else(|| RosError::TimeOutOfRange {
            parent: d.parent.clone(),
            child: child.to_string(),
            time: t,
            first: d.times.first().copied().unwrap_or(f64::NAN),
            last: d.times.last().copied().unwrap_or(f64::NAN),
        })
    }

    /// The pose of `source` in `target` at time `t` (seconds): each edge of the chain through
    /// their common ancestor interpolated at `t` (static edges at any time).
    ///
    /// # Errors
    /// Frames not connected, or `t` outside a dynamic edge's stamps by more than the
    /// tolerance ([`RosError::TimeOutOfRange`]).
    pub fn lookup(&self, target: &str, source: &str, t: f64) -> Result<Isometry3<f64>> {
        self.chain(target, source)?.at(t)
    }

    /// The chain from `source` to `target`, resolved once for many lookups.
    ///
    /// # Errors
    /// Frames not connected.
    pub fn chain(&self, target: &str, source: &str) -> Result<Chain<'_>> {
        let (from_source, from_target) = self.path(target, source)?;
        Ok(Chain {
            buffer: self,
            from_source,
            from_target,
        })
    }

    /// The stamps of every dynamic edge between `target` and `source`, merged and sorted (the
    /// times at which the chain's pose is known, not interpolated); empty for a static chain.
    ///
    /// # Errors
    /// Frames not connected.
    pub fn chain_stamps(&self, target: &str, source: &str) -> Result<Vec<f64>> {
        let (a, b) = self.path(target, source)?;
        let mut times: Vec<f64> = a
            .iter()
            .chain(&b)
            .filter_map(|f| self.dynamic.get(f))
            .flat_map(|d| d.times.iter().copied())
            .collect();
        times.sort_by(f64::total_cmp);
        times.dedup();
        Ok(times)
    }

    /// The time span over which every dynamic edge between `target` and `source` is known
    /// (`None` for a static chain).
    ///
    /// # Errors
    /// Frames not connected.
    pub fn chain_span(&self, target: &str, source: &str) -> Result<Option<(f64, f64)>> {
        let (a, b) = self.path(target, source)?;
        let mut span: Option<(f64, f64)> = None;
        for d in a.iter().chain(&b).filter_map(|f| self.dynamic.get(f)) {
            if let (Some(&f), Some(&l)) = (d.times.first(), d.times.last()) {
                span = Some(span.map_or((f, l), |(a, b)| (a.max(f), b.min(l))));
            }
        }
        Ok(span)
    }
}

/// A resolved chain of frames ([`TfBuffer::chain`]).
#[derive(Clone, Debug)]
pub struct Chain<'a> {
    buffer: &'a TfBuffer,
    from_source: Vec<String>,
    from_target: Vec<String>,
}

impl Chain<'_> {
    /// The pose of the chain's source in its target at `t` ([`TfBuffer::lookup`]).
    ///
    /// # Errors
    /// `t` outside a dynamic edge's stamps by more than the tolerance.
    pub fn at(&self, t: f64) -> Result<Isometry3<f64>> {
        let mut common_source = Isometry3::identity();
        for f in self.from_source.iter().rev() {
            common_source *= self.buffer.edge(f, t)?;
        }
        let mut common_target = Isometry3::identity();
        for f in self.from_target.iter().rev() {
            common_target *= self.buffer.edge(f, t)?;
        }
        Ok(common_target.inverse() * common_source)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use std::f64::consts::FRAC_PI_2;

    use nalgebra::{Point3, UnitQuaternion, Vector3};

    use super::*;
    use crate::ros::msgs::Header;

    fn tf(t: f64, parent: &str, child: &str, pose: Isometry3<f64>) -> TransformStamped {
        TransformStamped {
            header: Header {
                stamp: t,
                frame_id: parent.into(),
            },
            child_frame_id: child.into(),
            transform: pose,
        }
    }

    fn yaw(a: f64) -> UnitQuaternion<f64> {
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), a)
    }

    /// map → odom (static) → base_link (rotating 90° about z and moving in 1 s) → lidar
    /// (static, 1 m ahead): the analytic pose at t = 0.5 is a 45° yaw.
    #[test]
    fn chain_interpolation_against_the_analytic_pose() {
        let mut b = TfBuffer::new(0.0);
        b.insert(
            &tf(0.0, "map", "odom", Isometry3::translation(10.0, 0.0, 0.0)),
            true,
        )
        .unwrap();
        b.insert(&tf(0.0, "odom", "base_link", Isometry3::identity()), false)
            .unwrap();
        b.insert(
            &tf(
                1.0,
                "odom",
                "base_link",
                Isometry3::from_parts(Translation3::new(2.0, 4.0, 0.0), yaw(FRAC_PI_2)),
            ),
            false,
        )
        .unwrap();
        b.insert(
            &tf(
                5.0,
                "base_link",
                "lidar",
                Isometry3::translation(1.0, 0.0, 0.0),
            ),
            true,
        )
        .unwrap();
        let p = b.lookup("map", "lidar", 0.5).unwrap();
        let a = std::f64::consts::FRAC_PI_4;
        let expected = Point3::new(10.0 + 1.0 + a.cos(), 2.0 + a.sin(), 0.0);
        assert!((p * Point3::origin() - expected).norm() < 1e-12, "{p}");
        assert!((p.rotation.angle() - a).abs() < 1e-12);
        // The inverse direction and a sibling lookup.
        let q = b.lookup("lidar", "map", 0.5).unwrap();
        assert!((q * p).translation.vector.norm() < 1e-12);
        let r = b.lookup("lidar", "odom", 1.0).unwrap();
        let o = r * Point3::new(2.0, 5.0, 0.0); // 1 m beside the robot's left at t = 1
        assert!((o - Point3::new(0.0, 0.0, 0.0)).norm() < 1e-12, "{o}");
        assert_eq!(b.chain_stamps("map", "lidar").unwrap(), vec![0.0, 1.0]);
        assert_eq!(b.chain_span("map", "lidar").unwrap(), Some((0.0, 1.0)));
        assert_eq!(b.chain_span("base_link", "lidar").unwrap(), None);
        assert_eq!(b.frames(), vec!["base_link", "lidar", "map", "odom"]);
    }

    #[test]
    fn static_transforms_are_timeless_and_dynamic_ones_bounded() {
        let mut b = TfBuffer::new(0.05);
        b.insert(
            &tf(
                100.0,
                "base_link",
                "lidar",
                Isometry3::translation(0.0, 0.0, 1.0),
            ),
            true,
        )
        .unwrap();
        assert!(b.lookup("base_link", "lidar", -1e6).is_ok());
        b.insert(
            &tf(
                2.0,
                "odom",
                "base_link",
                Isometry3::translation(1.0, 0.0, 0.0),
            ),
            false,
        )
        .unwrap();
        b.insert(&tf(1.0, "odom", "base_link", Isometry3::identity()), false)
            .unwrap();
        // Inserted out of order: sorted.
        let p = b.lookup("odom", "base_link", 1.25).unwrap();
        assert!((p.translation.x - 0.25).abs() < 1e-12);
        // Held within the tolerance, an error beyond.
        let p = b.lookup("odom", "lidar", 2.04).unwrap();
        assert!((p.translation.vector - Vector3::new(1.0, 0.0, 1.0)).norm() < 1e-12);
        match b.lookup("odom", "lidar", 2.06) {
            Err(RosError::TimeOutOfRange {
                child, first, last, ..
            }) => {
                assert_eq!((child.as_str(), first, last), ("base_link", 1.0, 2.0));
            }
            other => panic!("{other:?}"),
        }
        assert!(b.lookup("odom", "lidar", 0.9).is_err());
    }

    #[test]
    fn tree_errors() {
        let mut b = TfBuffer::new(0.0);
        b.insert(&tf(0.0, "a", "b", Isometry3::identity()), false)
            .unwrap();
        let e = b
            .insert(&tf(0.0, "c", "b", Isometry3::identity()), false)
            .unwrap_err();
        assert!(e.to_string().contains("two parents"), "{e}");
        assert!(
            b.insert(&tf(0.0, "a", "b", Isometry3::identity()), true)
                .is_err()
        );
        assert!(
            b.insert(&tf(0.0, "x", "x", Isometry3::identity()), true)
                .is_err()
        );
        b.insert(&tf(0.0, "y", "z", Isometry3::identity()), true)
            .unwrap();
        let e = b.lookup("a", "z", 0.0).unwrap_err().to_string();
        assert!(e.contains("not connected"), "{e}");
        // A loop.
        b.insert(&tf(0.0, "z", "y", Isometry3::identity()), true)
            .unwrap();
        let e = b.lookup("a", "z", 0.0).unwrap_err().to_string();
        assert!(e.contains("loop"), "{e}");
    }
}
