//! Ray casts against analytic shapes: a cylinder and the ground plane.

use forest_sim::na::{Point3, Unit, Vector3};
use forest_sim::{HitTarget, LidarConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::common::{exact_lidar, flat, scene, trunk};

#[test]
fn horizontal_rays_hit_a_cylinder_where_geometry_says() {
    let (cx, r) = (5.0, 0.5);
    let s = scene(flat(20.0), vec![trunk(cx, 0.0, r, 3.0)]);
    let lidar = exact_lidar();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let o = Point3::new(0.0, 0.0, 1.0);
    for k in 0..50 {
        // Angles inside the cylinder's angular radius asin(r / cx).
        let theta = (r / cx).asin() * (k as f64 / 50.0 - 0.5) * 1.98;
        let dir = Unit::new_normalize(Vector3::new(theta.cos(), theta.sin(), 0.0));
        let ret = lidar.trace_ray(&s, &o, &dir, &mut rng);
        let first = ret.first.expect("hits the cylinder");
        // Law of cosines: the near root of |o + t d - c|² = r².
        let expected = cx * theta.cos() - (r * r - (cx * theta.sin()).powi(2)).sqrt();
        assert_eq!(first.target, HitTarget::Object(0));
        assert!(
            (first.range - expected).abs() < 1e-4,
            "{} vs {expected}",
            first.range
        );
        assert!(ret.second.is_none());
    }
    // Beside it: no return on the sky (a horizontal ray never meets the plane).
    let dir = Unit::new_normalize(Vector3::new(1.0, 0.2, 0.0));
    assert!(lidar.trace_ray(&s, &o, &dir, &mut rng).first.is_none());
}

#[test]
fn rays_hit_the_ground_plane_within_noise() {
    let s = scene(flat(30.0), vec![]);
    let lidar = LidarConfig::default();
    let sigma = lidar.range_noise_std;
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let h = 1.2;
    let o = Point3::new(0.3, -0.7, h);
    let n = 400;
    for k in 1..=8 {
        let depression = (5.0 * k as f64).to_radians();
        let az: f64 = rng.random_range(0.0..std::f64::consts::TAU);
        let dir = Unit::new_normalize(Vector3::new(
            depression.cos() * az.cos(),
            depression.cos() * az.sin(),
            -depression.sin(),
        ));
        let expected = h / depression.sin();
        let mut sum = 0.0;
        for _ in 0..n {
            let e = lidar
                .trace_ray(&s, &o, &dir, &mut rng)
                .first
                .expect("ground");
            assert_eq!(e.target, HitTarget::Ground);
            assert!((e.range - expected).abs() < 6.0 * sigma);
            sum += e.range;
        }
        let mean = sum / n as f64;
        assert!((mean - expected).abs() < 4.0 * sigma / (n as f64).sqrt() + 1e-6);
    }
}

#[test]
fn no_return_beyond_max_range_or_on_the_sky() {
    let s = scene(flat(200.0), vec![]);
    let lidar = exact_lidar();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let o = Point3::new(0.0, 0.0, 1.0);
    // Ground at 1 / sin(0.3°) ≈ 191 m: beyond the 100 m range.
    let d = 0.3f64.to_radians();
    let dir = Unit::new_normalize(Vector3::new(d.cos(), 0.0, -d.sin()));
    assert!(lidar.trace_ray(&s, &o, &dir, &mut rng).first.is_none());
    let up = Unit::new_normalize(Vector3::new(0.3, 0.1, 1.0));
    assert!(lidar.trace_ray(&s, &o, &up, &mut rng).first.is_none());
}
