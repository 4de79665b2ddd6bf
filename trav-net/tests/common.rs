use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use trav_net::Sample;
use trav_net::burn::tensor::{DType, Device, Tensor, TensorData};

pub fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// Random active sites in a `side`³ grid with occupancy `p` (batch 0), at least 2 sites.
pub fn random_coords(side: i32, p: f64, seed: u64) -> Vec<[i32; 4]> {
    let mut r = rng(seed);
    let mut out = Vec::new();
    for x in 0..side {
        for y in 0..side {
            for z in 0..side {
                if r.random_bool(p) {
                    out.push([0, x, y, z]);
                }
            }
        }
    }
    if out.len() < 2 {
        out = vec![[0, 0, 0, 0], [0, 1, 0, 0]];
    }
    out
}

pub fn random_vec(n: usize, seed: u64) -> Vec<f64> {
    let mut r = rng(seed);
    (0..n).map(|_| r.random_range(-1.0..1.0)).collect()
}

pub fn tensor2(v: &[f64], shape: [usize; 2], device: &Device, dtype: DType) -> Tensor<2> {
    Tensor::from_data(TensorData::new(v.to_vec(), shape), (device, dtype))
}

pub fn tensor3(v: &[f64], shape: [usize; 3], device: &Device, dtype: DType) -> Tensor<3> {
    Tensor::from_data(TensorData::new(v.to_vec(), shape), (device, dtype))
}

pub fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f64> {
    t.into_data().iter::<f64>().collect()
}

/// A synthetic cube: a bumpy ground sheet plus a few "posts"; feature 0 is a noisy
/// indicator of the class (TR iff feature 0 > 0), feature 1 is pure noise.
pub fn synthetic_sample(seed: u64, side: i32) -> Sample {
    let mut r = rng(seed);
    let mut coords = Vec::new();
    let mut features = Vec::new();
    let mut labels = Vec::new();
    let mut mask = Vec::new();
    for x in 0..side {
        for y in 0..side {
            let z = ((x as f64 / 3.0).sin() * 1.5).round() as i32;
            coords.push([x, y, z]);
            let tr = r.random_bool(0.5);
            let f0: f32 = if tr {
                r.random_range(0.2..2.0)
            } else {
                r.random_range(-2.0..-0.2)
            };
            features.push(f0 * 3.0 + 1.0);
            features.push(r.random_range(-5.0..5.0));
            labels.push(if tr { 1.0 } else { 0.0 });
            mask.push(r.random_bool(0.8));
        }
    }
    Sample {
        coords,
        features,
        n_features: 2,
        labels,
        mask,
    }
}
