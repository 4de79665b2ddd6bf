//! Object shapes in nalgebra (the public API) and their parry3d (glam, f32) counterparts.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use parry3d::bounding_volume::Aabb;
use parry3d::math::{Pose, Vector};
#[cfg(test)]
use parry3d::query::{Ray, RayCast};
use parry3d::shape::{Ball, Capsule, Cuboid, Cylinder, Shape};

/// The geometry of one scene object.
///
/// # Frames
/// World frame, metres, z up.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum ObjectShape {
    /// A cylinder of `radius` whose axis runs from `base` to `top` (trunks, posts, stems).
    Cylinder {
        /// Centre of the bottom disc.
        base: Point3<f64>,
        /// Centre of the top disc.
        top: Point3<f64>,
        /// Radius, metres.
        radius: f64,
    },
    /// A capsule (segment swept by a ball) from `a` to `b` (fallen logs, rails).
    Capsule {
        /// First end of the segment.
        a: Point3<f64>,
        /// Second end of the segment.
        b: Point3<f64>,
        /// Radius, metres.
        radius: f64,
    },
    /// An oriented box (walls, containers, barrels' crates).
    Box {
        /// Pose of the box centre in the world.
        pose: Isometry3<f64>,
        /// Half extents along the box's own axes.
        half_extents: Vector3<f64>,
    },
    /// A ball (bush crowns).
    Ball {
        /// Centre.
        center: Point3<f64>,
        /// Radius, metres.
        radius: f64,
    },
}

/// A parry shape with its pose, ready for queries.
#[derive(Clone, Debug)]
pub(crate) struct Placed {
    pub(crate) pose: Pose,
    pub(crate) geometry: Geometry,
}

/// Concrete parry shapes (static dispatch for the ray-cast hot path).
#[derive(Clone, Debug)]
pub(crate) enum Geometry {
    Cylinder(Cylinder),
    Capsule(Capsule),
    Cuboid(Cuboid),
    Ball(Ball),
}

/// f64 nalgebra point to parry vector.
#[inline]
pub(crate) fn to_vec(p: &Point3<f64>) -> Vector {
    Vector::new(p.x as f32, p.y as f32, p.z as f32)
}

/// f64 nalgebra vector to parry vector.
#[inline]
pub(crate) fn to_vec_v(v: &Vector3<f64>) -> Vector {
    Vector::new(v.x as f32, v.y as f32, v.z as f32)
}

/// f64 nalgebra isometry to parry pose (through glamx's nalgebra conversion).
pub(crate) fn to_pose(iso: &Isometry3<f64>) -> Pose {
    let iso32: Isometry3<f32> = iso.cast::<f32>();
    Pose::from(iso32)
}

/// Rotation taking +y (parry's cylinder axis) onto `dir`.
fn rotation_y_to(dir: &Vector3<f64>) -> UnitQuaternion<f64> {
    let y = Vector3::y();
    UnitQuaternion::rotation_between(&y, dir).unwrap_or_else(|| {
        // dir is anti-parallel to +y: half turn about x.
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
    })
}

impl ObjectShape {
    /// A vertical cylinder standing on `base` (z up).
    pub fn upright_cylinder(base: Point3<f64>, radius: f64, height: f64) -> Self {
        Self::Cylinder {
            base,
            top: base + Vector3::new(0.0, 0.0, height),
            radius,
        }
    }

    /// Whether every dimension is finite and positive.
    pub(crate) fn is_valid(&self) -> bool {
        match self {
            Self::Cylinder { base, top, radius } => {
                radius.is_finite()
                    && *radius > 0.0
                    && (top - base).norm() > 0.0
                    && base
                        .coords
                        .iter()
                        .chain(top.coords.iter())
                        .all(|v| v.is_finite())
            }
            Self::Capsule { a, b, radius } => {
                radius.is_finite()
                    && *radius > 0.0
                    && a.coords
                        .iter()
                        .chain(b.coords.iter())
                        .all(|v| v.is_finite())
            }
            Self::Box { pose, half_extents } => {
                half_extents.iter().all(|h| h.is_finite() && *h > 0.0)
                    && pose.translation.vector.iter().all(|v| v.is_finite())
            }
            Self::Ball { center, radius } => {
                radius.is_finite() && *radius > 0.0 && center.coords.iter().all(|v| v.is_finite())
            }
        }
    }

    /// The parry shape and pose.
    pub(crate) fn placed(&self) -> Placed {
        match self {
            Self::Cylinder { base, top, radius } => {
                let axis = top - base;
                let half = axis.norm() * 0.5;
                let rot = rotation_y_to(&(axis / axis.norm()));
                let center = base + axis * 0.5;
                let iso = Isometry3::from_parts(Translation3::from(center.coords), rot);
                Placed {
                    pose: to_pose(&iso),
                    geometry: Geometry::Cylinder(Cylinder::new(half as f32, *radius as f32)),
                }
            }
            Self::Capsule { a, b, radius } => Placed {
                pose: Pose::IDENTITY,
                geometry: Geometry::Capsule(Capsule::new(to_vec(a), to_vec(b), *radius as f32)),
            },
            Self::Box { pose, half_extents } => Placed {
                pose: to_pose(pose),
                geometry: Geometry::Cuboid(Cuboid::new(to_vec_v(half_extents))),
            },
            Self::Ball { center, radius } => Placed {
                pose: Pose::from_translation(to_vec(center)),
                geometry: Geometry::Ball(Ball::new(*radius as f32)),
            },
        }
    }

    /// Whether the world point `p` lies inside (or on) the shape.
    pub fn contains_point(&self, p: &Point3<f64>) -> bool {
        let placed = self.placed();
        placed
            .geometry
            .as_shape()
            .contains_point(&placed.pose, to_vec(p))
    }
}

impl Geometry {
    /// The shape as a parry trait object (for the generic queries).
    pub(crate) fn as_shape(&self) -> &dyn Shape {
        match self {
            Self::Cylinder(s) => s,
            Self::Capsule(s) => s,
            Self::Cuboid(s) => s,
            Self::Ball(s) => s,
        }
    }

    /// parry's ray cast (the reference the closed forms are tested against).
    #[cfg(test)]
    pub(crate) fn cast_ray(&self, pose: &Pose, ray: &Ray, max: f32, solid: bool) -> Option<f32> {
        match self {
            Self::Cylinder(s) => s.cast_ray(pose, ray, max, solid),
            Self::Capsule(s) => s.cast_ray(pose, ray, max, solid),
            Self::Cuboid(s) => s.cast_ray(pose, ray, max, solid),
            Self::Ball(s) => s.cast_ray(pose, ray, max, solid),
        }
    }
}

impl Placed {
    /// World-space bounding box.
    pub(crate) fn aabb(&self) -> Aabb {
        self.geometry.as_shape().compute_aabb(&self.pose)
    }

    /// Whether this shape intersects the cuboid `half` at `pose`.
    pub(crate) fn intersects_cuboid(&self, pose: &Pose, half: Vector) -> bool {
        let cuboid = Cuboid::new(half);
        parry3d::query::intersection_test(pose, &cuboid, &self.pose, self.geometry.as_shape())
            .is_ok_and(|hit| hit.intersecting)
    }
}
