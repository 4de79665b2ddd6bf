//! Analytic ray intervals for the object shapes.
//!
//! parry3d casts rays on cylinders and capsules through GJK, which took over a quarter of a
//! sweep's time here (perf, dense preset); the closed forms below give the entry, the exit
//! and the entry normal in one go. parry keeps the BVH and all intersection tests.

use nalgebra::{Isometry3, Point3, Vector3};

use crate::geometry::ObjectShape;

/// A shape prepared for ray casts.
#[derive(Clone, Debug)]
pub(crate) enum Analytic {
    /// Finite cylinder from `a` along unit `u` for `len`, radius `r`.
    Cylinder {
        a: Point3<f64>,
        u: Vector3<f64>,
        len: f64,
        r: f64,
    },
    /// Capsule: the segment `a + s·u`, `s ∈ [0, len]`, swept by a ball of radius `r`.
    Capsule {
        a: Point3<f64>,
        u: Vector3<f64>,
        len: f64,
        r: f64,
    },
    /// Ball.
    Ball { c: Point3<f64>, r: f64 },
    /// Oriented box: world → box frame, half extents.
    Box {
        inv: Isometry3<f64>,
        half: Vector3<f64>,
    },
}

/// The ray's interval inside a shape: entry, exit, and the outward normal at the entry.
pub(crate) type Hit = (f64, f64, Vector3<f64>);

fn ball_interval(c: &Point3<f64>, r: f64, o: &Point3<f64>, d: &Vector3<f64>) -> Option<Hit> {
    let w = o - c;
    let b = w.dot(d);
    let cc = w.norm_squared() - r * r;
    let disc = b * b - cc;
    if disc < 0.0 {
        return None;
    }
    let s = disc.sqrt();
    let (t0, t1) = (-b - s, -b + s);
    Some((t0, t1, (w + d * t0) / r))
}

/// Infinite-cylinder interval and the axial slab; `caps` adds the flat caps' normals.
fn cylinder_interval(
    a: &Point3<f64>,
    u: &Vector3<f64>,
    len: f64,
    r: f64,
    o: &Point3<f64>,
    d: &Vector3<f64>,
) -> Option<Hit> {
    let w = o - a;
    let dp = d.dot(u);
    let wp = w.dot(u);
    let dr = d - u * dp;
    let wr = w - u * wp;
    let aa = dr.norm_squared();
    let bb = wr.dot(&dr);
    let cc = wr.norm_squared() - r * r;
    let (ts0, ts1) = if aa > 1e-18 {
        let disc = bb * bb - aa * cc;
        if disc < 0.0 {
            return None;
        }
        let s = disc.sqrt();
        ((-bb - s) / aa, (-bb + s) / aa)
    } else if cc <= 0.0 {
        (f64::NEG_INFINITY, f64::INFINITY)
    } else {
        return None;
    };
    let (tc0, tc1) = if dp.abs() > 1e-18 {
        let t0 = -wp / dp;
        let t1 = (len - wp) / dp;
        if t0 < t1 { (t0, t1) } else { (t1, t0) }
    } else if (0.0..=len).contains(&wp) {
        (f64::NEG_INFINITY, f64::INFINITY)
    } else {
        return None;
    };
    let t_in = ts0.max(tc0);
    let t_out = ts1.min(tc1);
    if t_in > t_out {
        return None;
    }
    let normal = if ts0 >= tc0 {
        (wr + dr * t_in) / r
    } else if dp > 0.0 {
        -u
    } else {
        *u
    };
    Some((t_in, t_out, normal))
}

impl Analytic {
    pub(crate) fn new(shape: &ObjectShape) -> Self {
        match shape {
            ObjectShape::Cylinder { base, top, radius } => {
                let axis = top - base;
                let len = axis.norm();
                Self::Cylinder {
                    a: *base,
                    u: axis / len,
                    len,
                    r: *radius,
                }
            }
            ObjectShape::Capsule { a, b, radius } => {
                let axis = b - a;
                let len = axis.norm();
                let u = if len > 0.0 { axis / len } else { Vector3::z() };
                Self::Capsule {
                    a: *a,
                    u,
                    len,
                    r: *radius,
                }
            }
            ObjectShape::Ball { center, radius } => Self::Ball {
                c: *center,
                r: *radius,
            },
            ObjectShape::Box { pose, half_extents } => Self::Box {
                inv: pose.inverse(),
                half: *half_extents,
            },
        }
    }

    /// The interval of the line `o + t·d` (unit `d`) inside the shape, unclipped.
    pub(crate) fn interval(&self, o: &Point3<f64>, d: &Vector3<f64>) -> Option<Hit> {
        match self {
            Self::Cylinder { a, u, len, r } => cylinder_interval(a, u, *len, *r, o, d),
            Self::Capsule { a, u, len, r } => {
                let mut best: Option<Hit> = None;
                let b = a + u * *len;
                let pieces = [
                    cylinder_interval(a, u, *len, *r, o, d),
                    ball_interval(a, *r, o, d),
                    ball_interval(&b, *r, o, d),
                ];
                for piece in pieces.into_iter().flatten() {
                    best = Some(match best {
                        None => piece,
                        Some(cur) => {
                            let (t_in, n) = if piece.0 < cur.0 {
                                (piece.0, piece.2)
                            } else {
                                (cur.0, cur.2)
                            };
                            (t_in, cur.1.max(piece.1), n)
                        }
                    });
                }
                best
            }
            Self::Ball { c, r } => ball_interval(c, *r, o, d),
            Self::Box { inv, half } => {
                let lo = inv * o;
                let ld = inv * d;
                let mut t0 = f64::NEG_INFINITY;
                let mut t1 = f64::INFINITY;
                let mut axis = 0;
                for k in 0..3 {
                    if ld[k].abs() < 1e-18 {
                        if lo[k].abs() > half[k] {
                            return None;
                        }
                        continue;
                    }
                    let inv_d = 1.0 / ld[k];
                    let mut ta = (-half[k] - lo[k]) * inv_d;
                    let mut tb = (half[k] - lo[k]) * inv_d;
                    if ta > tb {
                        std::mem::swap(&mut ta, &mut tb);
                    }
                    if ta > t0 {
                        t0 = ta;
                        axis = k;
                    }
                    t1 = t1.min(tb);
                }
                if t0 > t1 {
                    return None;
                }
                let mut local_n = Vector3::zeros();
                local_n[axis] = -ld[axis].signum();
                Some((t0, t1, inv.inverse_transform_vector(&local_n)))
            }
        }
    }

    /// Entry distance in `[0, max]` for a solid shape (0 from inside), with the normal.
    #[inline]
    pub(crate) fn cast(
        &self,
        o: &Point3<f64>,
        d: &Vector3<f64>,
        max: f64,
    ) -> Option<(f64, Vector3<f64>)> {
        let (t_in, t_out, n) = self.interval(o, d)?;
        if t_out < 0.0 || t_in > max {
            return None;
        }
        if t_in < 0.0 {
            Some((0.0, -d))
        } else {
            Some((t_in, n))
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::geometry::to_vec;
    use parry3d::query::Ray;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The closed forms agree with parry's (GJK / analytic) ray casts on random rays.
    #[test]
    fn closed_forms_match_parry() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let shapes = [
            ObjectShape::Cylinder {
                base: Point3::new(0.2, -0.1, -0.5),
                top: Point3::new(0.5, 0.3, 1.2),
                radius: 0.4,
            },
            ObjectShape::Capsule {
                a: Point3::new(-0.5, 0.0, 0.1),
                b: Point3::new(0.7, 0.4, 0.3),
                radius: 0.25,
            },
            ObjectShape::Ball {
                center: Point3::new(0.1, 0.2, 0.3),
                radius: 0.6,
            },
            ObjectShape::Box {
                pose: Isometry3::new(Vector3::new(0.1, 0.0, 0.2), Vector3::new(0.3, -0.2, 0.9)),
                half_extents: Vector3::new(0.5, 0.2, 0.3),
            },
        ];
        for shape in &shapes {
            let analytic = Analytic::new(shape);
            let placed = shape.placed();
            let mut hits = 0;
            for _ in 0..2000 {
                let o = Point3::new(
                    rng.random_range(-3.0..3.0),
                    rng.random_range(-3.0..3.0),
                    rng.random_range(-3.0..3.0),
                );
                let target = Point3::new(
                    rng.random_range(-0.8..0.8),
                    rng.random_range(-0.8..0.8),
                    rng.random_range(-0.8..0.8),
                );
                let d = (target - o).normalize();
                let ray = Ray::new(to_vec(&o), to_vec(&Point3::from(d)));
                let reference = placed.geometry.cast_ray(&placed.pose, &ray, 10.0, true);
                let ours = analytic.cast(&o, &d, 10.0).map(|(t, _)| t);
                match (reference, ours) {
                    (Some(a), Some(b)) => {
                        hits += 1;
                        assert!((a as f64 - b).abs() < 2e-3, "{shape:?}: {a} vs {b}");
                    }
                    (None, None) => {}
                    (a, b) => {
                        // Grazing rays may differ at f32 precision only.
                        let (o32, d32) = (ray.origin, ray.dir);
                        panic!("{shape:?}: parry {a:?} vs ours {b:?} at {o32:?} {d32:?}");
                    }
                }
            }
            assert!(hits > 100);
        }
    }
}
