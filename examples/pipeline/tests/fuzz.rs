//! Fuzzed readers: every reader of outside bytes is fed mutations of real files the project
//! writes, by a deterministic, seeded mutation harness that runs on stable Rust.
//!
//! Invariant per input: the reader returns (`Ok` or `Err`), never panics, returns quickly, and
//! an `Err` names the input file. Before each call the input is written to
//! `target/fuzz-last-<target>.bin` (so an abort leaves it on disk); a panic writes it to
//! `target/fuzz-crash-<target>-<n>.bin` and fails naming that file.
//!
//! Memory: the test binary counts every allocation of each thread (a counting global
//! allocator); one call may allocate at most [`CALL_MEMORY`] bytes beyond what its thread held
//! before it, so a length field that makes a reader allocate what the input cannot hold fails
//! the target even when the allocation itself would succeed.
//!
//! Budget: `FUZZ_SECONDS` (default 2) seconds per target; `FUZZ_SEED` changes the mutator's
//! seed (fixed per target otherwise); `FUZZ_VERBOSE=1` prints every refusal.
#![allow(clippy::unwrap_used, missing_docs)]
// The counting allocator implements `GlobalAlloc`, an unsafe trait: it forwards every call
// to `System` unchanged and only adds up sizes.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use colmap::{ColMapConfig, StateLog};
use costmap::TeVoxel;
use forest_sim::{ScenePreset, SimConfig};
use ograph::{OGraph, OGraphConfig, SnapshotBuffer};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use trav_net::{Ensemble, TravModel, TravNetConfig, default_cpu_device};
use trav_pipeline::estimator::{read_te_cloud, write_te_cloud};
use trav_pipeline::ply::read_ply;
use trav_pipeline::recording::{Recording, Trajectory, read_labels, write_simulation};
use trav_pipeline::ros::msgs::{
    Header, TransformStamped, read_bool, read_odometry, read_tf_message,
};
use trav_pipeline::ros::pointcloud2::{FieldNames, PointCloud2};
use trav_pipeline::ros::{Bag, BagConfig, BagSource, TfBuffer, deskew, write_simulation_bag};
use trav_pipeline::source::Source;
use voxmap::na::{Isometry3, Point3, Vector3};
use voxmap::{
    FeatureName, FeatureSet, Ray, VoxMapConfig, VoxelMap, read_voxel_csv, write_voxel_csv,
};

/// One call longer than this counts as a hang (inputs are at most 1 MiB: a reader takes
/// milliseconds; the margin is for a loaded 2-core CI machine).
const SLOW_CALL: Duration = Duration::from_secs(10);
/// Mutated inputs are cut to this size so one call stays fast.
const MAX_INPUT: usize = 1 << 20;

/// What one call may allocate beyond what its thread held before it (inputs are at most
/// [`MAX_INPUT`]; the readers' largest legitimate use is a few tens of MiB: decoded points,
/// a burn model).
const CALL_MEMORY: usize = 256 << 20;

// ---------------------------------------------------------------------------------------------
// Memory accounting: bytes held and the peak, per thread.

thread_local! {
    /// Bytes this thread allocated minus those it freed (wraps when it frees what another
    /// thread allocated; the peak is measured from a baseline, so only differences count).
    static LIVE: Cell<usize> = const { Cell::new(0) };
    static PEAK: Cell<usize> = const { Cell::new(0) };
}

fn account(grow: usize, shrink: usize) {
    // `try_with`: allocations during a thread's teardown are not counted.
    let _ = LIVE.try_with(|live| {
        let now = live.get().wrapping_add(grow).wrapping_sub(shrink);
        live.set(now);
        let _ = PEAK.try_with(|peak| {
            // Compared as signed: LIVE may have wrapped below the baseline.
            if (now.wrapping_sub(peak.get()) as isize) > 0 {
                peak.set(now);
            }
        });
    });
}

/// `System`, with every size added to [`LIVE`] / [`PEAK`] of the calling thread.
struct Counting;

// SAFETY: every method forwards to `System` with the same arguments; the accounting touches
// only const-initialised thread-locals without destructors (no allocation, no reentrancy).
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // Counted before the call: an attempt that fails (and aborts) was still asked for.
        account(layout.size(), 0);
        // SAFETY: the caller's contract for `alloc`, passed on.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        account(layout.size(), 0);
        // SAFETY: as `alloc`.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        account(0, layout.size());
        // SAFETY: the caller's contract for `dealloc`, passed on.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        account(new_size, layout.size());
        // SAFETY: the caller's contract for `realloc`, passed on.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// Runs `f` and returns what it returned and the most bytes the calling thread held during
/// it beyond what it held before.
fn peak_memory<T>(f: impl FnOnce() -> T) -> (T, usize) {
    let base = LIVE.with(Cell::get);
    PEAK.with(|p| p.set(base));
    let out = f();
    (out, PEAK.with(Cell::get).wrapping_sub(base))
}

// ---------------------------------------------------------------------------------------------
// The mutator.

const INTERESTING_BYTES: [u8; 4] = [0, 0xFF, 0x7F, 0x80];
const INTERESTING_INTS: [u64; 7] = [
    0,
    u64::MAX, // -1
    i32::MAX as u64,
    u32::MAX as u64,
    1 << 31,
    1 << 63,
    i64::MAX as u64,
];
const NUMBER_TOKENS: [&str; 14] = [
    "NaN",
    "nan",
    "inf",
    "-inf",
    "-0",
    "1e308",
    "-1e308",
    "1e999",
    "18446744073709551616",
    "99999999999999999999999999",
    "-9223372036854775809",
    "4294967296",
    "",
    "0x10",
];

struct Mutator {
    rng: ChaCha8Rng,
}

impl Mutator {
    fn new(target: &str) -> Self {
        // FNV-1a of the target name: a fixed seed per target, shifted by FUZZ_SEED.
        let mut seed: u64 = 0xcbf2_9ce4_8422_2325;
        for b in target.bytes() {
            seed = (seed ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
        }
        let extra: u64 = std::env::var("FUZZ_SEED")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(0);
        Self {
            rng: ChaCha8Rng::seed_from_u64(seed ^ extra),
        }
    }

    fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            0
        } else {
            self.rng.random_range(0..n)
        }
    }

    /// A mutation of one of `seeds`: one to four stacked edits.
    fn mutate(&mut self, seeds: &[Vec<u8>], text: bool) -> Vec<u8> {
        let mut data = seeds[self.below(seeds.len())].clone();
        let edits = 1 + self.below(4);
        for _ in 0..edits {
            let kinds = if text { 14 } else { 10 };
            match self.below(kinds) {
                0 => self.bit_flip(&mut data),
                1 => self.interesting_byte(&mut data),
                2 => self.interesting_int(&mut data),
                3 => self.insert_byte(&mut data),
                4 => self.delete_bytes(&mut data),
                5 => self.duplicate_chunk(&mut data),
                6 => self.remove_chunk(&mut data),
                7 => {
                    let n = self.below(data.len() + 1);
                    data.truncate(n);
                }
                8 => self.splice(&mut data, seeds),
                9 => self.random_byte(&mut data),
                10 => self.replace_number(&mut data),
                11 => self.empty_field(&mut data),
                12 => {
                    let at = self.below(data.len() + 1);
                    let what: &[u8] =
                        [&b","[..], b"\xFF", b"\xC3", b"\n", b" ", b"#"][self.below(6)];
                    data.splice(at..at, what.iter().copied());
                }
                _ => self.long_line(&mut data),
            }
        }
        data.truncate(MAX_INPUT);
        data
    }

    fn bit_flip(&mut self, data: &mut [u8]) {
        if !data.is_empty() {
            let i = self.below(data.len());
            data[i] ^= 1 << self.below(8);
        }
    }

    fn interesting_byte(&mut self, data: &mut [u8]) {
        if !data.is_empty() {
            let i = self.below(data.len());
            data[i] = INTERESTING_BYTES[self.below(INTERESTING_BYTES.len())];
        }
    }

    fn random_byte(&mut self, data: &mut [u8]) {
        if !data.is_empty() {
            let i = self.below(data.len());
            data[i] = self.rng.random();
        }
    }

    /// An interesting integer over a 1-, 2-, 4- or 8-byte window, either endianness.
    fn interesting_int(&mut self, data: &mut [u8]) {
        let width = [1, 2, 4, 8][self.below(4)];
        if data.len() < width {
            return;
        }
        let v = INTERESTING_INTS[self.below(INTERESTING_INTS.len())];
        let i = self.below(data.len() - width + 1);
        let bytes = if self.rng.random() {
            v.to_le_bytes()
        } else {
            v.to_be_bytes()
        };
        let window = if self.rng.random() {
            &bytes[..width]
        } else {
            &bytes[8 - width..]
        };
        data[i..i + width].copy_from_slice(window);
    }

    fn insert_byte(&mut self, data: &mut Vec<u8>) {
        let i = self.below(data.len() + 1);
        let b = if self.rng.random() {
            INTERESTING_BYTES[self.below(4)]
        } else {
            self.rng.random()
        };
        data.insert(i, b);
    }

    fn delete_bytes(&mut self, data: &mut Vec<u8>) {
        if !data.is_empty() {
            let i = self.below(data.len());
            let n = 1 + self.below(4.min(data.len() - i));
            data.drain(i..i + n);
        }
    }

    fn chunk(&mut self, len: usize) -> (usize, usize) {
        let start = self.below(len);
        let n = 1 + self.below((len - start).min(256));
        (start, start + n)
    }

    fn duplicate_chunk(&mut self, data: &mut Vec<u8>) {
        if !data.is_empty() {
            let (a, b) = self.chunk(data.len());
            let piece = data[a..b].to_vec();
            let at = self.below(data.len() + 1);
            data.splice(at..at, piece);
        }
    }

    fn remove_chunk(&mut self, data: &mut Vec<u8>) {
        if !data.is_empty() {
            let (a, b) = self.chunk(data.len());
            data.drain(a..b);
        }
    }

    /// The head of `data` and the tail of another seed.
    fn splice(&mut self, data: &mut Vec<u8>, seeds: &[Vec<u8>]) {
        let other = &seeds[self.below(seeds.len())];
        let cut = self.below(data.len() + 1);
        let from = self.below(other.len() + 1);
        data.truncate(cut);
        data.extend_from_slice(&other[from..]);
    }

    /// Spans of bytes that look like numbers.
    fn number_spans(data: &[u8]) -> Vec<(usize, usize)> {
        let is_num = |b: u8| b.is_ascii_digit() || b"+-.eE".contains(&b);
        let mut spans = Vec::new();
        let mut i = 0;
        while i < data.len() {
            if data[i].is_ascii_digit() {
                let mut a = i;
                while a > 0 && is_num(data[a - 1]) {
                    a -= 1;
                }
                let mut b = i;
                while b < data.len() && is_num(data[b]) {
                    b += 1;
                }
                spans.push((a, b));
                i = b;
            } else {
                i += 1;
            }
        }
        spans
    }

    fn replace_number(&mut self, data: &mut Vec<u8>) {
        let spans = Self::number_spans(data);
        if spans.is_empty() {
            return;
        }
        let (a, b) = spans[self.below(spans.len())];
        let token = NUMBER_TOKENS[self.below(NUMBER_TOKENS.len())];
        data.splice(a..b, token.bytes());
    }

    /// Removes the bytes between two separators (`,` or whitespace) at a random place.
    fn empty_field(&mut self, data: &mut Vec<u8>) {
        let seps: Vec<usize> = (0..data.len())
            .filter(|&i| data[i] == b',' || data[i] == b' ')
            .collect();
        if seps.is_empty() {
            return;
        }
        let k = self.below(seps.len());
        let a = seps[k] + 1;
        let b = seps
            .get(k + 1)
            .copied()
            .unwrap_or(data.len())
            .min(data.len());
        if a <= b {
            data.drain(a..b);
        }
    }

    /// A very long line (100 000 bytes of one character) at a random place.
    fn long_line(&mut self, data: &mut Vec<u8>) {
        let at = self.below(data.len() + 1);
        let fill = [b'1', b',', b' ', b'a'][self.below(4)];
        data.splice(at..at, std::iter::repeat_n(fill, 100_000));
    }
}

// ---------------------------------------------------------------------------------------------
// The harness.

fn budget() -> Duration {
    let s: f64 = std::env::var("FUZZ_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(2.0);
    Duration::from_secs_f64(s)
}

fn target_dir() -> PathBuf {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../target");
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Rewrites a mutated input in place before it is written (checksums, so decoders are reached).
type Fixup<'a> = &'a dyn Fn(&mut [u8]);

/// A target: the seeds, whether the format is text, the file the input goes to, the string an
/// error must contain, a fix-up applied to some mutations (checksums, so decoders are reached),
/// and the reader.
struct Target<'a> {
    name: &'a str,
    seeds: Vec<Vec<u8>>,
    text: bool,
    input: PathBuf,
    names: String,
    fixup: Option<Fixup<'a>>,
    read: &'a dyn Fn() -> Result<(), String>,
}

impl Target<'_> {
    fn run(self) {
        assert!(!self.seeds.is_empty());
        let last = target_dir().join(format!("fuzz-last-{}.bin", self.name));
        let mut mutator = Mutator::new(self.name);
        let start = Instant::now();
        let mut iterations = 0usize;
        let (mut oks, mut crashes) = (0usize, 0usize);
        let verbose = std::env::var_os("FUZZ_VERBOSE").is_some();
        // The seeds themselves read back, then mutations until the budget is spent.
        for seed in &self.seeds {
            std::fs::write(&self.input, seed).unwrap();
            if let Err(e) = (self.read)() {
                panic!("{}: an unmutated seed does not read: {e}", self.name);
            }
            // The fix-up leaves a valid file valid (it checks the harness's checksums).
            if let Some(fix) = self.fixup {
                let mut fixed = seed.clone();
                fix(&mut fixed);
                std::fs::write(&self.input, &fixed).unwrap();
                if let Err(e) = (self.read)() {
                    panic!("{}: a fixed-up seed does not read: {e}", self.name);
                }
            }
        }
        while start.elapsed() < budget() {
            let mut data = mutator.mutate(&self.seeds, self.text);
            if let Some(fix) = self.fixup
                && mutator.rng.random()
            {
                fix(&mut data);
            }
            std::fs::write(&last, &data).unwrap();
            std::fs::write(&self.input, &data).unwrap();
            let t = Instant::now();
            let (result, memory) = peak_memory(|| catch_unwind(AssertUnwindSafe(self.read)));
            let took = t.elapsed();
            iterations += 1;
            match result {
                Err(panic) => {
                    crashes += 1;
                    let crash =
                        target_dir().join(format!("fuzz-crash-{}-{crashes}.bin", self.name));
                    std::fs::write(&crash, &data).unwrap();
                    let message = panic
                        .downcast_ref::<String>()
                        .cloned()
                        .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                        .unwrap_or_default();
                    panic!(
                        "{}: the reader panicked ({message}); input saved to {}",
                        self.name,
                        crash.display()
                    );
                }
                Ok(Ok(())) => oks += 1,
                Ok(Err(e)) => {
                    assert!(
                        e.contains(&self.names),
                        "{}: the error does not name {}: {e} (input in {})",
                        self.name,
                        self.names,
                        last.display()
                    );
                    if verbose {
                        eprintln!("fuzz {}: {e}", self.name);
                    }
                }
            }
            assert!(
                took < SLOW_CALL,
                "{}: one call took {took:?} (input in {})",
                self.name,
                last.display()
            );
            assert!(
                memory <= CALL_MEMORY,
                "{}: one call allocated {memory} bytes for a {}-byte input (input in {})",
                self.name,
                data.len(),
                last.display()
            );
        }
        eprintln!(
            "fuzz {}: {iterations} inputs in {:.1} s ({oks} read, {} refused)",
            self.name,
            start.elapsed().as_secs_f64(),
            iterations - oks
        );
    }
}

// ---------------------------------------------------------------------------------------------
// Seeds: real files the project writes.

/// 1 s of the industrial scene on 12 × 12 m with a sparse lidar (as tests/recording.rs).
fn small_sim() -> SimConfig {
    let mut c = SimConfig::new(ScenePreset::Indust, 2, 1.0 / 60.0);
    c.scene.size = nalgebra::Vector2::new(12.0, 12.0);
    c.lidar.columns = 90;
    c
}

fn recording(dir: &Path) -> PathBuf {
    let rec = dir.join("REC");
    write_simulation(&small_sim(), &rec).unwrap();
    rec
}

/// A small voxel map: rays from a sensor at 0.8 m to a ground grid and a wall.
fn small_map() -> VoxelMap {
    map_of_rays(20, 2.5)
}

/// A map of a few chunks, small enough for fast mutation (a few hundred kB saved).
fn tiny_map() -> VoxelMap {
    map_of_rays(3, 0.4)
}

fn map_of_rays(half: i32, wall: f64) -> VoxelMap {
    let mut map = VoxelMap::new(VoxMapConfig {
        local_half_extents: Some([8.0, 8.0, 3.0]),
        ..VoxMapConfig::default()
    })
    .unwrap();
    let origin = Point3::new(0.0, 0.0, 0.8);
    map.set_center(&origin);
    let mut rays = Vec::new();
    for i in -half..=half {
        for j in -half..=half {
            let (x, y) = (0.1 * i as f64, 0.1 * j as f64);
            rays.push(Ray::new(origin, Point3::new(x, y, 0.0), 10.0));
            rays.push(Ray::new(origin, Point3::new(wall, x, 0.8 + y * 0.3), 20.0));
        }
    }
    map.integrate(&rays);
    map
}

fn map_voxels(map: &VoxelMap) -> Vec<(voxmap::VoxelKey, voxmap::Voxel)> {
    map.voxels_in_aabb(&Point3::new(-3.0, -3.0, -0.5), &Point3::new(3.0, 3.0, 1.5))
}

/// A graph after a 10 s drive past the small map, with a collision.
fn small_graph() -> OGraph {
    let config = OGraphConfig::default();
    let mut log = StateLog::new(ColMapConfig::default()).unwrap();
    let mut buffer = SnapshotBuffer::new(config.clone()).unwrap();
    let mut graph = OGraph::new(config).unwrap();
    let voxels = map_voxels(&small_map());
    for i in 0..100 {
        let t = 0.1 * f64::from(i);
        let p = Vector3::new(0.02 * t, 0.0, 0.3);
        let pose = Isometry3::from_parts(p.into(), Default::default());
        log.push(t, pose, (6.0..6.5).contains(&t)).unwrap();
        if buffer.is_due(t) {
            buffer
                .push_snapshot(t, Point3::from(p), voxels.iter().copied())
                .unwrap();
        }
    }
    let batch = buffer.take_batch(&log, 10.0).unwrap();
    graph.update(&batch).unwrap();
    graph
}

fn names() -> Vec<String> {
    vec!["indicator".into(), "noise".into()]
}

fn tiny_net() -> TravNetConfig {
    TravNetConfig::new()
        .with_in_features(2)
        .with_base_width(4)
        .with_convs_per_level(1)
        .with_seed(7)
}

/// Rewrites a voxmap/ograph header (magic 8, version 4, length 8, CRC-32 4) to match the
/// payload, so that mutations reach the decoder.
fn fix_crc_header(data: &mut [u8]) {
    if data.len() < 24 {
        return;
    }
    let payload = data[24..].to_vec();
    data[12..20].copy_from_slice(&(payload.len() as u64).to_le_bytes());
    data[20..24].copy_from_slice(&crc32fast_hash(&payload).to_le_bytes());
}

/// CRC-32 (IEEE), bitwise: the checksum voxmap and ograph write (crc32fast).
fn crc32fast_hash(bytes: &[u8]) -> u32 {
    let mut crc = !0u32;
    for &b in bytes {
        crc ^= u32::from(b);
        for _ in 0..8 {
            crc = if crc & 1 == 1 {
                (crc >> 1) ^ 0xEDB8_8320
            } else {
                crc >> 1
            };
        }
    }
    !crc
}

fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
    }
    h
}

fn err<E: std::fmt::Display>(e: E) -> String {
    format!("{e:#}")
}

fn err_anyhow(e: anyhow::Error) -> String {
    format!("{e:#}")
}

/// An ascii PLY seed with mixed property types.
const ASCII_PLY: &str = "ply\nformat ascii 1.0\ncomment hand-written\n\
element vertex 3\nproperty float x\nproperty float y\nproperty float z\n\
property double time\nproperty uchar return_number\nproperty int ring\nend_header\n\
0.5 -1.25 2 0.001 1 7\n1e-3 2.5 -0.0 0.002 2 -3\n3 4 5 0.003 1 0\n";

// ---------------------------------------------------------------------------------------------
// Targets.

#[test]
fn fuzz_ply_binary() {
    let dir = tempfile::tempdir().unwrap();
    let rec = recording(dir.path());
    let mut seeds: Vec<Vec<u8>> = Recording::open(&rec)
        .unwrap()
        .scans
        .iter()
        .take(3)
        .map(|p| std::fs::read(p).unwrap())
        .collect();
    let te = dir.path().join("te.ply");
    let keys = map_voxels(&small_map());
    let te_voxels: Vec<TeVoxel> = keys
        .iter()
        .take(50)
        .map(|(k, _)| TeVoxel::new(*k, 0.3))
        .collect();
    write_te_cloud(&te, &te_voxels, 0.1).unwrap();
    seeds.push(std::fs::read(&te).unwrap());
    let input = dir.path().join("input.ply");
    let path = input.clone();
    Target {
        name: "ply-binary",
        seeds,
        text: true, // the header is text
        names: input.display().to_string(),
        input,
        fixup: None,
        read: &|| read_ply(&path).map(|_| ()).map_err(err_anyhow),
    }
    .run();
}

#[test]
fn fuzz_ply_ascii() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("input.ply");
    let path = input.clone();
    Target {
        name: "ply-ascii",
        seeds: vec![ASCII_PLY.as_bytes().to_vec()],
        text: true,
        names: input.display().to_string(),
        input,
        fixup: None,
        read: &|| read_ply(&path).map(|_| ()).map_err(err_anyhow),
    }
    .run();
}

#[test]
fn fuzz_tum_poses() {
    let dir = tempfile::tempdir().unwrap();
    let rec = recording(dir.path());
    let input = dir.path().join("poses.tum");
    let path = input.clone();
    Target {
        name: "tum",
        seeds: vec![std::fs::read(rec.join("poses.tum")).unwrap()],
        text: true,
        names: input.display().to_string(),
        input,
        fixup: None,
        read: &|| Trajectory::read_tum(&path).map(|_| ()).map_err(err_anyhow),
    }
    .run();
}

/// A recording directory whose one file `file` is mutated, read through `Recording::open`
/// (and its first sweep, which reads a scan against the trajectory).
fn fuzz_recording_file(name: &str, file: &str) {
    let dir = tempfile::tempdir().unwrap();
    let rec = recording(dir.path());
    let input = rec.join(file);
    let seed = std::fs::read(&input).unwrap();
    let names = rec.display().to_string();
    let path = rec.clone();
    Target {
        name,
        seeds: vec![seed],
        text: true,
        input,
        names,
        fixup: None,
        read: &|| {
            let r = Recording::open(&path).map_err(err_anyhow)?;
            r.sweep(0).map(|_| ()).map_err(err_anyhow)
        },
    }
    .run();
}

#[test]
fn fuzz_collisions_csv() {
    fuzz_recording_file("collisions", "collisions.csv");
}

#[test]
fn fuzz_recording_toml() {
    fuzz_recording_file("recording-toml", "recording.toml");
}

#[test]
fn fuzz_labels_csv() {
    let dir = tempfile::tempdir().unwrap();
    let rec = recording(dir.path());
    // The whole file, and its first 40 lines (a faster seed: the whole one is ~600 kB).
    let full = std::fs::read(rec.join("labels.csv")).unwrap();
    let head: Vec<u8> = full
        .split_inclusive(|&b| b == b'\n')
        .take(40)
        .flatten()
        .copied()
        .collect();
    let input = dir.path().join("labels.csv");
    let path = input.clone();
    Target {
        name: "labels",
        seeds: vec![full, head],
        text: true,
        names: input.display().to_string(),
        input,
        fixup: None,
        read: &|| read_labels(&path, 0.1).map(|_| ()).map_err(err_anyhow),
    }
    .run();
}

#[test]
fn fuzz_voxel_csv() {
    let dir = tempfile::tempdir().unwrap();
    let voxels: Vec<_> = map_voxels(&small_map()).into_iter().take(40).collect();
    let with_all = dir.path().join("all.csv");
    write_voxel_csv(
        &with_all,
        0.1,
        &voxels,
        &FeatureSet::new(FeatureName::ALL.to_vec()),
        Some(
            &voxels
                .iter()
                .map(|_| voxmap::VoxelLabel {
                    label: 1,
                    prob: Some(0.25),
                    observed: None,
                })
                .collect::<Vec<_>>(),
        ),
    )
    .unwrap();
    let ohm = dir.path().join("ohm.csv");
    write_voxel_csv(&ohm, 0.1, &voxels, &FeatureSet::ohm(), None).unwrap();
    let input = dir.path().join("input.csv");
    let path = input.clone();
    Target {
        name: "voxel-csv",
        seeds: vec![
            std::fs::read(&with_all).unwrap(),
            std::fs::read(&ohm).unwrap(),
        ],
        text: true,
        names: input.display().to_string(),
        input,
        fixup: None,
        read: &|| read_voxel_csv(&path, 0.1).map(|_| ()).map_err(err),
    }
    .run();
}

fn te_seed(dir: &Path, file: &str) -> Vec<u8> {
    let te: Vec<TeVoxel> = map_voxels(&small_map())
        .iter()
        .take(60)
        .enumerate()
        .map(|(i, (k, _))| TeVoxel::new(*k, i as f32 / 60.0))
        .collect();
    let path = dir.join(file);
    write_te_cloud(&path, &te, 0.1).unwrap();
    std::fs::read(path).unwrap()
}

#[test]
fn fuzz_te_cloud_csv() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("input.csv");
    let path = input.clone();
    Target {
        name: "te-csv",
        seeds: vec![te_seed(dir.path(), "te.csv")],
        text: true,
        names: input.display().to_string(),
        input,
        fixup: None,
        read: &|| read_te_cloud(&path).map(|_| ()).map_err(err_anyhow),
    }
    .run();
}

#[test]
fn fuzz_te_cloud_ply() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("input.ply");
    let path = input.clone();
    Target {
        name: "te-ply",
        seeds: vec![te_seed(dir.path(), "te.ply")],
        text: true, // the header is text
        names: input.display().to_string(),
        input,
        fixup: None,
        read: &|| read_te_cloud(&path).map(|_| ()).map_err(err_anyhow),
    }
    .run();
}

#[test]
fn fuzz_voxmap_file() {
    let dir = tempfile::tempdir().unwrap();
    let saved = dir.path().join("map.voxmap");
    tiny_map().save(&saved).unwrap();
    let input = dir.path().join("input.voxmap");
    let path = input.clone();
    Target {
        name: "voxmap",
        seeds: vec![std::fs::read(&saved).unwrap()],
        text: false,
        names: input.display().to_string(),
        input,
        fixup: Some(&fix_crc_header as Fixup<'_>),
        read: &|| VoxelMap::load(&path).map(|_| ()).map_err(err),
    }
    .run();
}

#[test]
fn fuzz_ograph_file() {
    let dir = tempfile::tempdir().unwrap();
    let saved = dir.path().join("graph.og");
    small_graph().save(&saved).unwrap();
    let input = dir.path().join("input.og");
    let path = input.clone();
    // The streamed load too, under a budget small enough that it evicts as it goes.
    let budget = ograph::MemoryBudget {
        bytes: 4096,
        spill_dir: dir.path().join("spill"),
    };
    Target {
        name: "ograph",
        seeds: vec![std::fs::read(&saved).unwrap()],
        text: false,
        names: input.display().to_string(),
        input,
        fixup: Some(&fix_crc_header as Fixup<'_>),
        read: &|| {
            let whole = OGraph::load(&path).map(|_| ()).map_err(err);
            let within = OGraph::load_within(&path, Some(&budget));
            whole.and(within.map(|_| ()).map_err(err))
        },
    }
    .run();
}

fn saved_model(dir: &Path) -> PathBuf {
    let device = default_cpu_device();
    let model = TravModel::untrained(tiny_net(), names(), &device).unwrap();
    let ckpt = dir.join("model");
    model.save(&ckpt).unwrap();
    ckpt
}

#[test]
fn fuzz_checkpoint_json() {
    let dir = tempfile::tempdir().unwrap();
    let ckpt = saved_model(dir.path());
    let input = ckpt.join("checkpoint.json");
    let names = ckpt.display().to_string();
    let path = ckpt.clone();
    let device = default_cpu_device();
    Target {
        name: "checkpoint-json",
        seeds: vec![std::fs::read(&input).unwrap()],
        text: true,
        input,
        names,
        fixup: None,
        read: &|| {
            TravModel::load(&path, &device).map_err(err)?;
            Ensemble::load(&path, &device).map(|_| ()).map_err(err)
        },
    }
    .run();
}

#[test]
fn fuzz_checkpoint_weights() {
    let dir = tempfile::tempdir().unwrap();
    let ckpt = saved_model(dir.path());
    let input = ckpt.join("weights.bpk");
    let manifest_path = ckpt.join("checkpoint.json");
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&manifest_path).unwrap()).unwrap();
    let names = ckpt.display().to_string();
    let path = ckpt.clone();
    let device = default_cpu_device();
    // The fix-up rewrites the manifest's length and hash to the mutated weights, so that the
    // weights decoder itself is reached; without it the manifest refuses them first.
    let fix = |data: &mut [u8]| {
        let mut m = manifest.clone();
        m["weights_len"] = serde_json::json!(data.len());
        m["weights_fnv1a"] = serde_json::json!(fnv1a(data));
        std::fs::write(&manifest_path, serde_json::to_vec(&m).unwrap()).unwrap();
    };
    let restore = std::fs::read(&manifest_path).unwrap();
    let fixed_manifest = manifest_path.clone();
    Target {
        name: "checkpoint-weights",
        seeds: vec![std::fs::read(&input).unwrap()],
        text: false,
        input,
        names,
        fixup: Some(&fix),
        read: &|| {
            let r = TravModel::load(&path, &device).map(|_| ()).map_err(err);
            // The next input starts from the saved manifest unless fixed up again.
            std::fs::write(&fixed_manifest, &restore).unwrap();
            r
        },
    }
    .run();
}

/// A resume state as a session saves it after a graph cycle: a collision-map log of 10 s with
/// a collision, the tiny map, the clocks.
fn small_resume_state() -> trav_pipeline::resume::ResumeState {
    let mut log = StateLog::new(ColMapConfig::default()).unwrap();
    for i in 0..100 {
        let t = 0.1 * f64::from(i);
        let pose = Isometry3::translation(0.02 * t, 0.0, 0.3);
        log.push(t, pose, (6.0..6.5).contains(&t)).unwrap();
    }
    trav_pipeline::resume::ResumeState {
        graph_cycle: 1,
        front: trav_pipeline::frontend::FrontEndState {
            log,
            local_map: tiny_map().to_bytes().unwrap(),
            pose: Some(Isometry3::translation(0.2, 0.0, 0.3)),
            start: Some(0.0),
            cycle_start: Some(9.9),
            last_time: Some(9.9),
            snapshot_times: (Some(9.0), Some(9.9)),
        },
        collision: false,
        skip_time: 9.9,
        skip_count: 1,
        submitted: vec![(0, 1), (1, 1)],
    }
}

#[test]
fn fuzz_resume_state() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("resume-000001.state");
    let path = input.clone();
    Target {
        name: "resume-state",
        seeds: vec![small_resume_state().to_bytes().unwrap()],
        text: false,
        names: input.display().to_string(),
        input,
        fixup: Some(&fix_crc_header as Fixup<'_>),
        // What a resume reads: the state, then its local map.
        read: &|| {
            let s = trav_pipeline::resume::ResumeState::load(&path).map_err(err_anyhow)?;
            VoxelMap::from_bytes(&s.front.local_map, &path)
                .map(|_| ())
                .map_err(err)
        },
    }
    .run();
}

/// The run configuration (`run --config F`), read through the command line: the parser lives
/// in the binary. A configuration that parses makes `run` stop at its next check, `--out`
/// being a file, before any work; one that does not is an error naming `F`.
#[test]
fn fuzz_run_config_toml() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("run.toml");
    let out_file = dir.path().join("not-a-directory");
    let stderr_file = dir.path().join("stderr.txt");
    std::fs::write(&out_file, b"").unwrap();
    let defaults = std::process::Command::new(env!("CARGO_BIN_EXE_trav-pipeline"))
        .arg("config")
        .output()
        .unwrap()
        .stdout;
    let tiny =
        std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/examples/tiny.toml"))
            .unwrap();
    let path = input.clone();
    let read = || -> Result<(), String> {
        let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_trav-pipeline"))
            .args([
                "run",
                "--minutes",
                "0.01",
                "--no-test",
                "--quiet",
                "--config",
            ])
            .arg(&path)
            .arg("--out")
            .arg(&out_file)
            .stdout(std::process::Stdio::null())
            // A file, not a pipe: an error quoting a long key would fill a pipe's buffer.
            .stderr(std::fs::File::create(&stderr_file).unwrap())
            .spawn()
            .unwrap();
        let start = Instant::now();
        let status = loop {
            if let Some(s) = child.try_wait().unwrap() {
                break s;
            }
            if start.elapsed() > SLOW_CALL {
                child.kill().unwrap();
                child.wait().unwrap();
                panic!("run --config hangs");
            }
            std::thread::sleep(Duration::from_millis(2));
        };
        let stderr = String::from_utf8_lossy(&std::fs::read(&stderr_file).unwrap()).into_owned();
        if stderr.contains("panicked") || status.code() != Some(2) {
            let head: String = stderr.chars().take(2000).collect();
            panic!("run --config: exit {status}, stderr {head}");
        }
        if stderr.contains("is a file; expected an output directory") {
            Ok(())
        } else {
            Err(stderr)
        }
    };
    Target {
        name: "run-config",
        seeds: vec![defaults, tiny, common_tiny().into_bytes()],
        text: true,
        names: input.display().to_string(),
        input,
        fixup: None,
        read: &read,
    }
    .run();
}

/// The CLI tests' tiny configuration (tests/common/mod.rs).
fn common_tiny() -> String {
    "[sim]\nsize = [12.0, 12.0]\nlidar_columns = 240\n[graph]\ncycle_period_s = 10.0\n\
     cube_voxels = 16\n[online]\ncycle_period_s = 4.0\nmin_samples = 2\n[net]\nbase_width = 4\n\
     levels = 2\n[nav]\nenabled = false\n"
        .to_string()
}

// ---------------------------------------------------------------------------------------------
// ROS 2 bags and CDR messages. Seeds: the fixture bags written by Python's rosbags
// (tests/data) and a bag `simulate --format mcap` writes (`write_simulation_bag`).

fn bag_data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

/// A quarter second of the small simulation as a bag (zstd chunks, as rosbag2 writes).
fn simulated_bag(dir: &Path) -> PathBuf {
    let mut c = small_sim();
    c.duration_s = 0.25;
    let bag = dir.join("sim.mcap");
    write_simulation_bag(&c, &bag).unwrap();
    bag
}

/// The serialised messages of type `type_name` in the fixture bags and a simulated bag
/// (not `bad_cloud.mcap`: a seed must read; tests/bags.rs checks its error).
fn message_seeds(type_name: &str) -> Vec<Vec<u8>> {
    let dir = tempfile::tempdir().unwrap();
    let bags = [
        bag_data("ouster_bag"),
        bag_data("velodyne_be.mcap"),
        simulated_bag(dir.path()),
    ];
    let mut seeds = Vec::new();
    for bag in &bags {
        let opened = Bag::open(bag, &BagConfig::default()).unwrap();
        for m in opened.messages() {
            let m = m.unwrap();
            // A few of each type and bag keep the seeds varied and the calls fast.
            if m.type_name == type_name && m.index < 3 {
                seeds.push(m.data);
            }
        }
    }
    assert!(!seeds.is_empty(), "no {type_name} message in the seed bags");
    seeds
}

/// A target over one CDR message: the decoder sees the file's bytes. A message decoder's
/// errors name the problem (`CDR: truncated …`, `PointCloud2: …`); the bag reader adds the
/// file, topic and index (the bag targets check that), so no name is required here.
fn fuzz_message(name: &str, type_name: &str, decode: &dyn Fn(&[u8]) -> Result<(), String>) {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("message.cdr");
    let path = input.clone();
    Target {
        name,
        seeds: message_seeds(type_name),
        text: false,
        input,
        names: String::new(),
        fixup: None,
        read: &|| decode(&std::fs::read(&path).unwrap()),
    }
    .run();
}

/// A cloud decoded, its points read with the default field names, and deskewed through a
/// static sensor → odom transform (the per-point times reach the tf lookups).
#[test]
fn fuzz_cdr_point_cloud2() {
    fuzz_message("cdr-pointcloud2", "sensor_msgs/msg/PointCloud2", &|b| {
        let cloud = PointCloud2::from_cdr(b).map_err(err)?;
        let decoded = cloud.points(&FieldNames::default()).map_err(err)?;
        let frame = cloud.header.frame_id.as_str();
        let mut tf = TfBuffer::new(0.05);
        if frame != "odom" {
            let edge = TransformStamped {
                header: Header {
                    stamp: 0.0,
                    frame_id: "odom".into(),
                },
                child_frame_id: frame.into(),
                transform: Isometry3::translation(0.0, 0.0, 1.0),
            };
            tf.insert(&edge, true).map_err(err)?;
        }
        deskew(&decoded.points, &tf, "odom", frame).map_err(err)?;
        Ok(())
    });
}

/// A tf message decoded, its transforms inserted into a buffer (static and dynamic) and each
/// looked up at its stamp.
#[test]
fn fuzz_cdr_tf_message() {
    fuzz_message("cdr-tf", "tf2_msgs/msg/TFMessage", &|b| {
        let transforms = read_tf_message(b).map_err(err)?;
        let mut dynamic = TfBuffer::new(0.05);
        let mut statics = TfBuffer::new(0.05);
        for t in &transforms {
            dynamic.insert(t, false).map_err(err)?;
            statics.insert(t, true).map_err(err)?;
        }
        for t in &transforms {
            dynamic
                .lookup(&t.header.frame_id, &t.child_frame_id, t.header.stamp)
                .map_err(err)?;
        }
        Ok(())
    });
}

#[test]
fn fuzz_cdr_odometry() {
    fuzz_message("cdr-odometry", "nav_msgs/msg/Odometry", &|b| {
        let t = read_odometry(b).map_err(err)?;
        let mut tf = TfBuffer::new(0.05);
        tf.insert(&t, false).map_err(err)?;
        tf.lookup(&t.header.frame_id, &t.child_frame_id, t.header.stamp)
            .map(|_| ())
            .map_err(err)
    });
}

#[test]
fn fuzz_cdr_bool() {
    fuzz_message("cdr-bool", "std_msgs/msg/Bool", &|b| {
        read_bool(b).map(|_| ()).map_err(err)
    });
}

/// What `run --bag`, `map --bag` and `bag info` do with a bag at `path`: open it (one pass:
/// topics, tf, collisions, cloud headers), describe it, plan and stream every event (the
/// second pass: clouds decoded and deskewed), with the default configuration, with
/// odometry poses (the Velodyne fixture) and without collision flags, resampled poses.
fn read_bag(path: &Path) -> Result<(), String> {
    let configs = [
        BagConfig::default(),
        BagConfig {
            odometry_topic: "/odom".into(),
            ..BagConfig::default()
        },
        BagConfig {
            collision_topic: String::new(),
            pose_rate_hz: 20.0,
            ..BagConfig::default()
        },
    ];
    let mut errors = Vec::new();
    for config in &configs {
        let result = (|| -> anyhow::Result<()> {
            let bag = Bag::open(path, config)?;
            let _ = bag.info();
            let mut source = BagSource::new(bag)?;
            while source.next_event()?.is_some() {}
            Ok(())
        })();
        match result {
            Ok(()) => return Ok(()),
            Err(e) => errors.push(err_anyhow(e)),
        }
    }
    // Each error must name the bag: the last one is checked by the harness, the others here.
    let last = errors.pop().unwrap_or_default();
    if let Some(e) = errors
        .iter()
        .find(|e| !e.contains(&path.display().to_string()))
    {
        panic!("a bag error does not name {}: {e}", path.display());
    }
    Err(last)
}

/// Bare `.mcap` files: the rosbags fixtures (uncompressed chunks, so mutations reach the
/// message decoders) and a simulated bag (zstd chunks: the decompressor's inputs).
#[test]
fn fuzz_bag_mcap() {
    let dir = tempfile::tempdir().unwrap();
    let seeds = vec![
        std::fs::read(bag_data("velodyne_be.mcap")).unwrap(),
        std::fs::read(bag_data("ouster_bag/ouster_bag.mcap")).unwrap(),
        std::fs::read(simulated_bag(dir.path())).unwrap(),
    ];
    let input = dir.path().join("input.mcap");
    let path = input.clone();
    Target {
        name: "bag-mcap",
        seeds,
        text: false,
        names: input.display().to_string(),
        input,
        fixup: None,
        read: &|| read_bag(&path),
    }
    .run();
}

/// A rosbag2 directory whose `metadata.yaml` is mutated (storage, the file list: missing,
/// absolute, outside the directory), its `.mcap` files the rosbags fixture's and ours.
#[test]
fn fuzz_bag_metadata_yaml() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("ouster_bag");
    std::fs::create_dir(&bag).unwrap();
    std::fs::copy(
        bag_data("ouster_bag/ouster_bag.mcap"),
        bag.join("ouster_bag.mcap"),
    )
    .unwrap();
    let seed = std::fs::read(bag_data("ouster_bag/metadata.yaml")).unwrap();
    let ours = dir.path().join("ours");
    let mut c = small_sim();
    c.duration_s = 0.1;
    write_simulation_bag(&c, &ours).unwrap();
    // Our metadata.yaml lists ours_0.mcap: both bags' files sit in the directory.
    std::fs::copy(ours.join("ours_0.mcap"), bag.join("ours_0.mcap")).unwrap();
    let our_seed = std::fs::read(ours.join("metadata.yaml")).unwrap();
    let names = bag.display().to_string();
    let path = bag.clone();
    Target {
        name: "bag-metadata",
        seeds: vec![seed, our_seed],
        text: true,
        input: bag.join("metadata.yaml"),
        names,
        fixup: None,
        read: &|| read_bag(&path),
    }
    .run();
}

/// The bags `fuzz_bag_mcap` found, read as the target reads them: an error naming the file,
/// within the per-call memory limit, no panic.
/// - `fuzz_chunk_overrun.mcap`: a record longer than what is left of its chunk (mcap 0.26's
///   reader panicked on a subtraction underflow).
/// - `fuzz_length_bomb.mcap`: a channel record whose topic length claims 1.9·10^9 bytes
///   (the record parser allocated 1.9 GB for the 13 kB file).
#[test]
fn fuzz_found_bags_are_errors_in_bounded_memory() {
    for name in ["fuzz_chunk_overrun.mcap", "fuzz_length_bomb.mcap"] {
        let path = bag_data(name);
        let (result, memory) = peak_memory(|| read_bag(&path));
        let e = result.unwrap_err();
        assert!(e.contains(name), "{e}");
        assert!(memory <= CALL_MEMORY, "{name}: {memory} bytes");
    }
}
