//! The memory budget: a graph fed past its budget stays under it, its evicted tiles read back
//! bit for bit, and it reads, samples, labels and saves exactly as the same graph without a
//! budget; NTR growth, recomputed only around each change, equals a recomputation over the
//! whole graph.

use ograph::{MemoryBudget, OGraph, OGraphConfig, OGraphError};
use voxmap::FeatureSet;

use crate::common::{drive, setup};

/// Drives cycles `from..from + cycles` of 10 s, feeding the batches to both graphs; `b` evicts after
/// every update. Returns the most bytes `b` held after an eviction, and whether it ever
/// evicted.
fn feed(a: &mut OGraph, b: &mut OGraph, from: usize, cycles: usize) -> (usize, usize) {
    let config = a.config().clone();
    let (mut log, mut buffer, _) = setup(&config);
    let (mut peak, mut evicted) = (0, 0);
    for c in from..from + cycles {
        let (t0, t1) = (c as f64 * 10.0, (c + 1) as f64 * 10.0);
        drive(
            &mut log,
            &mut buffer,
            &config,
            t0,
            t1,
            Some((t0 + 6.0, t0 + 6.5)),
        );
        let batch = buffer.take_batch(&log, t1).unwrap();
        let ra = a.update(&batch).unwrap();
        let rb = b.update(&batch).unwrap();
        assert_eq!(
            (
                ra.new_nodes,
                ra.inserted,
                ra.replaced,
                ra.outside,
                ra.voxels
            ),
            (
                rb.new_nodes,
                rb.inserted,
                rb.replaced,
                rb.outside,
                rb.voxels
            ),
            "cycle {c}"
        );
        let e = b.evict_to_budget().unwrap();
        evicted += e.evicted_tiles;
        peak = peak.max(b.memory().bytes);
    }
    (peak, evicted)
}

#[test]
fn a_graph_fed_past_its_budget_stays_under_it_and_equals_the_unbudgeted_one() {
    let config = OGraphConfig::default();
    let dir = tempfile::tempdir().unwrap();
    let mut a = OGraph::new(config.clone()).unwrap();
    let mut b = OGraph::new(config.clone()).unwrap();
    // A budget of a third of what the unbudgeted graph holds after the drive (measured on a
    // first pass), more than the tiles one update touches.
    let mut probe = OGraph::new(config.clone()).unwrap();
    let mut probe_b = OGraph::new(config.clone()).unwrap();
    feed(&mut probe, &mut probe_b, 0, 12);
    let full = probe.memory().bytes;
    let budget = full / 3;
    b.set_memory_budget(Some(MemoryBudget {
        bytes: budget,
        spill_dir: dir.path().to_path_buf(),
    }))
    .unwrap();
    let (peak, evicted) = feed(&mut a, &mut b, 0, 12);
    assert!(
        evicted > 0,
        "the budget never evicted (full graph {full} B)"
    );
    assert!(b.has_evicted());
    assert!(peak <= budget, "{peak} B held, budget {budget} B");
    let (ma, mb) = (a.memory(), b.memory());
    assert_eq!(
        (ma.nodes, ma.voxels, ma.columns),
        (mb.nodes, mb.voxels, mb.columns)
    );
    assert!(mb.evicted_voxels > 0 && mb.evicted_bytes > 0);
    assert!(mb.bytes < ma.bytes);
    // Evicted voxels read back bit for bit (f32 compared as stored: PartialEq on the
    // records, and the saved files byte for byte).
    assert_eq!(a.voxels().unwrap(), b.voxels().unwrap());
    let set = FeatureSet::ohm();
    assert_eq!(a.samples(&set).unwrap(), b.samples(&set).unwrap());
    for n in a.nodes().iter().step_by(7) {
        assert_eq!(a.submap(n.id).unwrap(), b.submap(n.id).unwrap());
    }
    for (k, _) in a.voxels().unwrap().iter().step_by(11) {
        assert_eq!(a.training_label(k).unwrap(), b.training_label(k).unwrap());
        assert_eq!(a.get(k).unwrap(), b.get(k).unwrap());
    }
    assert!(a == b);
    let file = dir.path().join("b.og");
    b.save(&file).unwrap();
    assert_eq!(std::fs::read(&file).unwrap(), a.to_bytes().unwrap());
    assert_eq!(b.to_bytes().unwrap(), a.to_bytes().unwrap());
    let loaded = OGraph::load(&file).unwrap();
    assert_eq!(loaded.voxels().unwrap(), a.voxels().unwrap());
    // Continuing after evictions keeps both equal (revisits read tiles back).
    feed(&mut a, &mut b, 12, 3);
    assert_eq!(a.voxels().unwrap(), b.voxels().unwrap());
    // The spill file is unlinked as soon as it is open (on Unix; elsewhere removed when the
    // graph drops it), so a killed process leaves none behind. No budget: everything back in
    // memory, no spill file.
    let files = || std::fs::read_dir(dir.path()).unwrap().count();
    #[cfg(unix)]
    assert_eq!(files(), 1, "only b.og: the open spill file has no name");
    b.set_memory_budget(None).unwrap();
    assert!(!b.has_evicted());
    assert_eq!(files(), 1);
    assert_eq!(a.voxels().unwrap(), b.voxels().unwrap());
}

/// NTR growth after many incremental updates against a recomputation from scratch over the
/// whole graph (`set_ntr_growth` with the same values recomputes everything).
#[test]
fn growth_around_each_change_equals_growth_over_the_whole_graph() {
    let config = OGraphConfig {
        ntr_growth_m: 0.5,
        ntr_growth_max_permeability: 1.0,
        ..OGraphConfig::default()
    };
    let mut a = OGraph::new(config.clone()).unwrap();
    let mut b = OGraph::new(config.clone()).unwrap();
    feed(&mut a, &mut b, 0, 8);
    let mut full = a.clone();
    full.set_ntr_growth(config.ntr_growth_m, config.ntr_growth_max_permeability)
        .unwrap();
    assert!(a.grown_ntr() > 0, "the drive grows some NTR");
    assert_eq!(a.grown_ntr(), full.grown_ntr());
    for (k, _) in a.voxels().unwrap() {
        assert_eq!(
            a.training_label(&k).unwrap(),
            full.training_label(&k).unwrap(),
            "{k:?}"
        );
    }
}

#[test]
fn a_budget_of_zero_bytes_is_refused_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let mut g = OGraph::new(OGraphConfig::default()).unwrap();
    let e = g
        .set_memory_budget(Some(MemoryBudget {
            bytes: 0,
            spill_dir: dir.path().to_path_buf(),
        }))
        .unwrap_err();
    assert!(matches!(e, OGraphError::InvalidConfig { .. }), "{e}");
    assert!(e.to_string().contains("memory_budget"), "{e}");
    assert_eq!(g.memory_budget(), None);
}
