//! One graph update for a 40 s map batch at the default configuration (0.5 m/s), with the fusion
//! that builds the batch and the sample extraction that follows it.
//!
//! The batch is synthesised from a deterministic forest floor: undulating ground (one voxel
//! per column), grass with returns in half the columns (1–3 voxels), bushes in one column in
//! eight (up to 1.2 m) and trunks (through the whole cylinder), and the observed free space
//! above the surface, as a real local map holds it. Snapshots are taken every second around an
//! S-curve driven at 0.5 m/s with states at 10 Hz and one collision per cycle.
#![allow(missing_docs)] // criterion_group! generates an undocumented function.

use colmap::{ColMapConfig, StateLog};
use criterion::{BatchSize, Criterion, criterion_group, criterion_main};
use ograph::{FeatureSet, MapBatch, OGraph, OGraphConfig, SnapshotBuffer, VoxelFilter};
use voxmap::na::{Isometry3, Point3, UnitQuaternion, Vector3};
use voxmap::{Voxel, VoxelKey};

const RES: f64 = 0.1;
const PERIOD: f64 = 40.0;

fn ground(x: f64, y: f64) -> f64 {
    0.3 * (0.2 * x).sin() + 0.15 * (0.35 * y).cos()
}

fn hash(x: i32, y: i32, z: i32) -> u32 {
    let mut h = (x as u32).wrapping_mul(0x9E37_79B1)
        ^ (y as u32).wrapping_mul(0x85EB_CA77)
        ^ (z as u32).wrapping_mul(0xC2B2_AE3D);
    h ^= h >> 15;
    h = h.wrapping_mul(0x2C1B_3C6D);
    h ^ (h >> 12)
}

fn voxel(key: VoxelKey, t: f64, with_returns: bool) -> Voxel {
    let mut v = Voxel::unobserved(key.center(RES));
    let h = hash(key.x, key.y, key.z);
    v.observed = true;
    if with_returns {
        v.log_odds = 0.4 + (h % 9) as f32 * 0.4;
        v.sample_count = 1 + h % 20 + t as u32 / 4;
        v.hit_count = v.sample_count;
        v.miss_count = h % 7;
        v.intensity_mean = 10.0 + (h % 80) as f32;
        v.intensity_variance = 1.0 + (h % 5) as f32;
        v.cov_sqrt = [0.02, 0.003, 0.018, -0.001, 0.002, 0.01];
        v.secondary_count = h % 4;
    } else {
        v.log_odds = -1.5;
        v.miss_count = 3 + h % 10;
    }
    v
}

/// The surface voxels of a column (ground, grass, bush, trunk), bottom up.
fn column(x: i32, y: i32) -> (i32, Vec<i32>) {
    let c = |k: i32| (f64::from(k) + 0.5) * RES;
    let gz = (ground(c(x), c(y)) / RES).floor() as i32;
    let h = hash(x, y, 7);
    let mut zs = vec![gz];
    if h.is_multiple_of(2) {
        zs.extend(gz + 1..=gz + 1 + (h / 2 % 3) as i32);
    }
    if h % 8 == 1 {
        zs.extend(gz + 1..=gz + 4 + (h / 8 % 9) as i32);
    }
    if h % 400 == 3 {
        zs.extend(gz + 1..=gz + 30);
    }
    zs.sort_unstable();
    zs.dedup();
    (gz, zs)
}

/// The local map's voxels in the snapshot cylinder: surfaces, plus the observed free space
/// above them when `free_space`.
fn snapshot(
    c: &Point3<f64>,
    config: &OGraphConfig,
    t: f64,
    free_space: bool,
) -> Vec<(VoxelKey, Voxel)> {
    let (r, lo, hi) = config.snapshot_cylinder_m();
    let kmin = VoxelKey::from_point(&Point3::new(c.x - r, c.y - r, c.z + lo), RES);
    let kmax = VoxelKey::from_point(&Point3::new(c.x + r, c.y + r, c.z + hi), RES);
    let mut out = Vec::new();
    for x in kmin.x..=kmax.x {
        for y in kmin.y..=kmax.y {
            let (cx, cy) = (
                (f64::from(x) + 0.5) * RES - c.x,
                (f64::from(y) + 0.5) * RES - c.y,
            );
            if cx * cx + cy * cy > r * r {
                continue;
            }
            let (gz, zs) = column(x, y);
            for z in kmin.z.max(gz)..=kmax.z {
                let k = VoxelKey::new(x, y, z);
                let surface = zs.binary_search(&z).is_ok();
                if surface || free_space {
                    out.push((k, voxel(k, t, surface)));
                }
            }
        }
    }
    out
}

fn pose_at(t: f64) -> Isometry3<f64> {
    let x = 0.5 * t;
    let y = 2.0 * (0.05 * t).sin();
    let yaw = (2.0 * 0.05 * (0.05 * t).cos() / 0.5).atan();
    Isometry3::from_parts(
        Vector3::new(x, y, ground(x, y) + 0.3).into(),
        UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
    )
}

/// Drives one cycle, leaving the buffer full at its end.
fn drive(
    log: &mut StateLog,
    buffer: &mut SnapshotBuffer,
    config: &OGraphConfig,
    cycle: usize,
    free_space: bool,
) {
    let t0 = cycle as f64 * PERIOD;
    for i in 0..(PERIOD * 10.0) as usize {
        let t = t0 + 0.1 * i as f64;
        let pose = pose_at(t);
        let collision = (250..255).contains(&i);
        log.push(t, pose, collision).expect("valid state");
        if buffer.is_due(t) {
            let p = Point3::from(pose.translation.vector);
            buffer
                .push_snapshot(t, p, snapshot(&p, config, t, free_space))
                .expect("snapshots in order");
        }
    }
}

struct Scenario {
    log: StateLog,
    buffer: SnapshotBuffer,
    graph: OGraph,
    batch: MapBatch,
    until: f64,
}

/// `history` cycles folded into the graph, then one more cycle driven and batched.
fn scenario(history: usize, filter: VoxelFilter, free_space: bool) -> Scenario {
    let config = OGraphConfig {
        voxel_filter: filter,
        ..Default::default()
    };
    let mut log = StateLog::new(ColMapConfig::default()).expect("valid config");
    let mut buffer = SnapshotBuffer::new(config.clone()).expect("valid config");
    let mut graph = OGraph::new(config.clone()).expect("valid config");
    for c in 0..history {
        drive(&mut log, &mut buffer, &config, c, free_space);
        let batch = buffer
            .take_batch(&log, (c + 1) as f64 * PERIOD)
            .expect("batch");
        graph.update(&batch).expect("update");
    }
    drive(&mut log, &mut buffer, &config, history, free_space);
    let until = (history + 1) as f64 * PERIOD;
    let batch = buffer.clone().take_batch(&log, until).expect("batch");
    Scenario {
        log,
        buffer,
        graph,
        batch,
        until,
    }
}

fn report(name: &str, s: &Scenario) {
    let mut g = s.graph.clone();
    let r = g.update(&s.batch).expect("update");
    let m = g.memory();
    eprintln!(
        "{name}: batch {} voxels ({} never seen), {} poses; update: {} new nodes, {} nodes updated, {} inserted, {} replaced, {} outside; graph after: {} nodes, {} voxels, {:.1} MB",
        s.batch.len(),
        s.batch
            .voxels()
            .iter()
            .filter(|(_, v)| v.voxel.is_none())
            .count(),
        s.batch.poses().len(),
        r.new_nodes,
        r.nodes_updated,
        r.inserted,
        r.replaced,
        r.outside,
        m.nodes,
        m.voxels,
        m.bytes as f64 / 1e6
    );
}

fn bench_update(c: &mut Criterion) {
    // (name, cycles of history, filter); every local map holds its observed free space.
    let cases = [
        ("update_40s_batch_first_cycle", 0, VoxelFilter::WithReturns),
        ("update_40s_batch_after_8_min", 11, VoxelFilter::WithReturns),
        ("update_40s_batch_all_measured", 0, VoxelFilter::AllMeasured),
    ];
    for (name, history, filter) in cases {
        let s = scenario(history, filter, true);
        report(name, &s);
        c.bench_function(name, |b| {
            b.iter_batched(
                || s.graph.clone(),
                |mut g| g.update(&s.batch).expect("update").inserted,
                BatchSize::LargeInput,
            )
        });
        if history == 0 && filter == VoxelFilter::WithReturns {
            c.bench_function("take_batch_40s_fusion", |b| {
                b.iter_batched(
                    || s.buffer.clone(),
                    |mut buf| buf.take_batch(&s.log, s.until).expect("batch").len(),
                    BatchSize::LargeInput,
                )
            });
        }
        if history == 11 {
            let mut g = s.graph.clone();
            g.update(&s.batch).expect("update");
            let set = FeatureSet::ohm();
            eprintln!(
                "samples after 8 min: {}",
                g.samples(&set).expect("samples").len()
            );
            c.bench_function("samples_ohm_after_8_min", |b| {
                b.iter(|| g.samples(&set).expect("samples").len())
            });
        }
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = bench_update
}
criterion_main!(benches);
