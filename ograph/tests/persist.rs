//! Save, load, continue; corrupt files.

use ograph::{OGraph, OGraphConfig, OGraphError};
use voxmap::FeatureSet;

use crate::common::{run_cycles, setup};

#[test]
fn load_then_continue_equals_never_stopping() {
    let config = OGraphConfig::default();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("graph.og");
    // Never stopping: 4 cycles.
    let (mut log_a, mut buf_a, mut a) = setup(&config);
    run_cycles(&mut log_a, &mut buf_a, &mut a, 0, 4, 20.0);
    // Stopping after 2 cycles: save, load, continue.
    let (mut log_b, mut buf_b, mut b) = setup(&config);
    run_cycles(&mut log_b, &mut buf_b, &mut b, 0, 2, 20.0);
    b.save(&path).unwrap();
    let mut loaded = OGraph::load(&path).unwrap();
    assert_eq!(loaded, b);
    let (lm, bm) = (loaded.memory(), b.memory());
    assert_eq!(
        (lm.nodes, lm.edges, lm.voxels, lm.columns),
        (bm.nodes, bm.edges, bm.voxels, bm.columns)
    );
    run_cycles(&mut log_b, &mut buf_b, &mut loaded, 2, 2, 20.0);
    assert_eq!(loaded, a);
    assert_eq!(
        loaded.samples(&FeatureSet::ohm()).unwrap(),
        a.samples(&FeatureSet::ohm()).unwrap()
    );
    // The spatial index was rebuilt.
    for n in a.nodes() {
        assert_eq!(loaded.nearest_node(&n.position, 0.01), Some(n.id));
    }
    // Overwriting is atomic: no temporary file left behind.
    a.save(&path).unwrap();
    assert_eq!(OGraph::load(&path).unwrap(), a);
    let names: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names.len(), 1, "{names:?}");
}

#[test]
fn corrupt_files_are_refused() {
    let config = OGraphConfig::default();
    let (mut log, mut buffer, mut graph) = setup(&config);
    run_cycles(&mut log, &mut buffer, &mut graph, 0, 1, 10.0);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("g.og");
    graph.save(&path).unwrap();
    let good = std::fs::read(&path).unwrap();
    let check = |bytes: &[u8], what: &str| {
        std::fs::write(&path, bytes).unwrap();
        match OGraph::load(&path) {
            Err(OGraphError::CorruptFile { message, .. }) => {
                assert!(message.contains(what), "{message}")
            }
            other => panic!("expected a corrupt-file error, got {other:?}"),
        }
    };
    let mut flipped = good.clone();
    let mid = flipped.len() / 2;
    flipped[mid] ^= 0x40;
    check(&flipped, "checksum");
    check(&good[..good.len() - 3], "truncated");
    check(b"not a graph", "header");
    let mut version = good.clone();
    version[8] = 99;
    check(&version, "version");
    // A missing file is an I/O error naming the path.
    let missing = dir.path().join("missing.og");
    let e = OGraph::load(&missing).unwrap_err();
    assert!(matches!(e, OGraphError::Io { .. }));
    assert!(e.to_string().contains("missing.og"));
    // Saving into a missing directory fails and leaves nothing.
    assert!(matches!(
        graph.save(&dir.path().join("no/such/dir.og")),
        Err(OGraphError::Io { .. })
    ));
    // The good bytes still load.
    std::fs::write(&path, &good).unwrap();
    assert_eq!(OGraph::load(&path).unwrap(), graph);
}
