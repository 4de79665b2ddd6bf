//! Loading a graph larger than its memory budget (`OGraph::load_within`): the graph the whole
//! load gives, held under the budget, at a fraction of the whole load's peak memory. Peaks are
//! measured by a counting allocator; this binary holds this one test, so the process-wide
//! counts are its own.

// The counting allocator implements `GlobalAlloc`, an unsafe trait: it forwards every call to
// `System` unchanged and only adds up sizes.
#![allow(unsafe_code, clippy::unwrap_used)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use colmap::{ColMapConfig, StateLog};
use ograph::{MemoryBudget, OGraph, OGraphConfig, SnapshotBuffer};
use voxmap::FeatureSet;

#[allow(dead_code)] // the helpers the other test binary uses too
#[path = "common.rs"]
mod common;

static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

fn account(grow: usize, shrink: usize) {
    let now = LIVE.fetch_add(grow, Ordering::Relaxed) + grow;
    PEAK.fetch_max(now, Ordering::Relaxed);
    LIVE.fetch_sub(shrink, Ordering::Relaxed);
}

/// `System`, with every size added to [`LIVE`] / [`PEAK`].
struct Counting;

// SAFETY: every method forwards to `System` with the same arguments; the accounting only
// touches atomics (no allocation, no reentrancy).
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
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

/// `f`'s result and the most bytes it held at once beyond what was held before it.
fn peak_during<T>(f: impl FnOnce() -> T) -> (T, usize) {
    let base = LIVE.load(Ordering::Relaxed);
    PEAK.store(base, Ordering::Relaxed);
    let out = f();
    (out, PEAK.load(Ordering::Relaxed) - base)
}

#[test]
fn a_graph_larger_than_its_budget_loads_within_it_and_equals_the_whole_load() {
    // NTR growth on, so the strip-by-strip growth of the streamed load is compared too.
    let config = OGraphConfig {
        ntr_growth_m: 0.5,
        ntr_growth_max_permeability: 1.0,
        ..OGraphConfig::default()
    };
    let mut log = StateLog::new(ColMapConfig::default()).unwrap();
    let mut buffer = SnapshotBuffer::new(config.clone()).unwrap();
    let mut graph = OGraph::new(config).unwrap();
    // 2 minutes at 0.5 m/s: 60 m of drive, some 37 strips of tiles.
    common::run_cycles(&mut log, &mut buffer, &mut graph, 0, 12, 10.0);
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("g.og");
    graph.save(&file).unwrap();
    drop(graph);

    let (whole, whole_peak) = peak_during(|| OGraph::load(&file).unwrap());
    assert!(whole.grown_ntr() > 0, "the drive grows some NTR");
    let held = whole.memory().bytes;
    let budget = MemoryBudget {
        bytes: held / 4,
        spill_dir: dir.path().join("spill"),
    };
    let (g, peak) = peak_during(|| OGraph::load_within(&file, Some(&budget)).unwrap());
    let memory = g.memory();
    assert!(g.has_evicted());
    assert!(
        memory.bytes <= budget.bytes,
        "{} B held after the load, budget {} B",
        memory.bytes,
        budget.bytes
    );
    // The whole load holds the file, the decoded columns and the graph at once; the streamed
    // one the budget, the strips NTR growth still reads and its read buffers (1 MiB).
    assert!(
        peak < whole_peak / 3 && peak < 2 * budget.bytes + (1 << 20),
        "peak {peak} B loading within {} B (whole load {whole_peak} B, graph {held} B)",
        budget.bytes
    );
    eprintln!(
        "load_within: peak {peak} B under a budget of {} B; whole load {whole_peak} B (graph {held} B)",
        budget.bytes
    );

    // The same graph: voxels, derived growth, labels, samples, the file it saves.
    assert!(g == whole);
    assert_eq!(g.memory_budget(), Some(budget.bytes));
    assert_eq!(
        (memory.nodes, memory.voxels, memory.columns),
        (
            whole.memory().nodes,
            whole.memory().voxels,
            whole.memory().columns
        )
    );
    assert_eq!(g.grown_ntr(), whole.grown_ntr());
    for (k, _) in whole.voxels().unwrap() {
        assert_eq!(
            g.training_label(&k).unwrap(),
            whole.training_label(&k).unwrap(),
            "{k:?}"
        );
    }
    let set = FeatureSet::ohm();
    assert_eq!(g.samples(&set).unwrap(), whole.samples(&set).unwrap());
    let again = dir.path().join("again.og");
    g.save(&again).unwrap();
    assert_eq!(
        std::fs::read(&again).unwrap(),
        std::fs::read(&file).unwrap()
    );

    // A budget the graph fits in evicts nothing; a corrupt file is an error naming it.
    let roomy = MemoryBudget {
        bytes: 4 * held,
        spill_dir: dir.path().join("spill"),
    };
    let g = OGraph::load_within(&file, Some(&roomy)).unwrap();
    assert!(!g.has_evicted() && g == whole);
    let mut bytes = std::fs::read(&file).unwrap();
    let n = bytes.len();
    bytes[n / 2] ^= 0x40;
    let bad = dir.path().join("bad.og");
    std::fs::write(&bad, &bytes).unwrap();
    let e = OGraph::load_within(&bad, Some(&budget)).unwrap_err();
    assert!(
        e.to_string().contains("bad.og") && e.to_string().contains("checksum"),
        "{e}"
    );
    std::fs::write(&bad, &bytes[..n - 10]).unwrap();
    let e = OGraph::load_within(&bad, Some(&budget)).unwrap_err();
    assert!(e.to_string().contains("truncated"), "{e}");
}
