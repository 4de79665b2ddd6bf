//! Permeable media follow the extinction law: P(pass through d) = exp(-k d).

use forest_sim::na::{Point3, Unit, Vector3};
use forest_sim::{HitTarget, LidarConfig, Traversability};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::common::{exact_lidar, flat, medium_box, scene, wall};

const N: usize = 6000;

fn slab_lidar() -> LidarConfig {
    LidarConfig {
        dual_min_separation: 0.5,
        ..exact_lidar()
    }
}

#[test]
fn hit_fraction_and_depth_in_a_slab_match_exp_law() {
    let (k, x0, d) = (2.0, 2.0, 0.5);
    let s = scene(
        flat(50.0),
        vec![medium_box(
            [x0, -5.0, 0.0],
            [x0 + d, 5.0, 3.0],
            k,
            Traversability::Traversable,
        )],
    );
    let lidar = slab_lidar();
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let o = Point3::new(0.0, 0.0, 1.5);
    let dir = Unit::new_normalize(Vector3::x());
    let (mut hits, mut depth) = (0usize, 0.0);
    for _ in 0..N {
        if let Some(e) = lidar.trace_ray(&s, &o, &dir, &mut rng).first {
            assert_eq!(e.target, HitTarget::Object(0));
            assert!(e.partial);
            hits += 1;
            depth += e.range - x0;
        }
    }
    let p = 1.0 - (-k * d).exp();
    let frac = hits as f64 / N as f64;
    let sd = (p * (1.0 - p) / N as f64).sqrt();
    assert!((frac - p).abs() < 4.0 * sd, "hit fraction {frac} vs {p}");
    // Mean depth of a truncated exponential on [0, d].
    let mean = depth / hits as f64;
    let expected = 1.0 / k - d * (-k * d).exp() / p;
    assert!((mean - expected).abs() < 0.01, "depth {mean} vs {expected}");
}

#[test]
fn second_returns_come_from_partial_hits_with_exp_law_frequency() {
    let (k, x0, d, xw) = (3.0, 2.0, 0.4, 4.0);
    let s = scene(
        flat(50.0),
        vec![
            medium_box(
                [x0, -5.0, 0.0],
                [x0 + d, 5.0, 3.0],
                k,
                Traversability::Traversable,
            ),
            wall([xw, -5.0, 0.0], [xw + 0.3, 5.0, 3.0]),
        ],
    );
    let lidar = slab_lidar();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let o = Point3::new(0.0, 0.0, 1.5);
    let dir = Unit::new_normalize(Vector3::x());
    let mut seconds = 0usize;
    for _ in 0..N {
        let r = lidar.trace_ray(&s, &o, &dir, &mut rng);
        let first = r.first.expect("the wall stops every ray");
        match r.second {
            Some(second) => {
                seconds += 1;
                assert!(first.partial && !second.partial);
                assert_eq!(second.target, HitTarget::Object(1));
                assert!((second.range - xw).abs() < 1e-6);
            }
            None => {
                assert_eq!(first.target, HitTarget::Object(1));
                assert!((first.range - xw).abs() < 1e-6);
            }
        }
    }
    let p = 1.0 - (-k * d).exp();
    let frac = seconds as f64 / N as f64;
    let sd = (p * (1.0 - p) / N as f64).sqrt();
    assert!(
        (frac - p).abs() < 4.0 * sd,
        "second-return fraction {frac} vs {p}"
    );
}

#[test]
fn no_second_return_without_dual_mode() {
    let s = scene(
        flat(50.0),
        vec![
            medium_box(
                [2.0, -5.0, 0.0],
                [3.0, 5.0, 3.0],
                2.0,
                Traversability::Traversable,
            ),
            wall([4.0, -5.0, 0.0], [4.5, 5.0, 3.0]),
        ],
    );
    let lidar = LidarConfig {
        dual_return: false,
        ..slab_lidar()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let o = Point3::new(0.0, 0.0, 1.5);
    let dir = Unit::new_normalize(Vector3::x());
    for _ in 0..500 {
        assert!(lidar.trace_ray(&s, &o, &dir, &mut rng).second.is_none());
    }
}
