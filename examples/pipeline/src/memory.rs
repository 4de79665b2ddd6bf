//! Memory figures of the running process and of the graph, for the run report: resident set
//! size now and at its peak (Linux `/proc/self/status`: `VmRSS`, `VmHWM`; `None` elsewhere),
//! and the graph's size ([`ograph::GraphMemory`]) with bytes per node and per square metre.

use ograph::{GraphMemory, OGraph};
use serde::Serialize;

/// The process's resident memory, bytes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct ProcessMemory {
    /// Resident set size now (`VmRSS`).
    pub rss_bytes: u64,
    /// The largest resident set size so far (`VmHWM`, the high-water mark).
    pub peak_rss_bytes: u64,
}

impl ProcessMemory {
    /// The figures now; `None` where `/proc/self/status` does not give them (not Linux).
    pub fn now() -> Option<Self> {
        let status = std::fs::read_to_string("/proc/self/status").ok()?;
        Self::parse(&status)
    }

    /// The figures of a `/proc/PID/status` text (`VmRSS:` and `VmHWM:` in kB).
    ///
    /// # Examples
    /// ```
    /// use trav_pipeline::memory::ProcessMemory;
    ///
    /// let m = ProcessMemory::parse("Name:\tx\nVmHWM:\t  2048 kB\nVmRSS:\t  1024 kB\n").unwrap();
    /// assert_eq!((m.rss_bytes, m.peak_rss_bytes), (1 << 20, 2 << 20));
    /// ```
    pub fn parse(status: &str) -> Option<Self> {
        let field = |name: &str| -> Option<u64> {
            let line = status.lines().find(|l| l.starts_with(name))?;
            let rest = line[name.len()..].trim_start_matches(':').trim();
            let kb: u64 = rest.strip_suffix("kB")?.trim().parse().ok()?;
            kb.checked_mul(1024)
        };
        Some(Self {
            rss_bytes: field("VmRSS")?,
            peak_rss_bytes: field("VmHWM")?,
        })
    }
}

/// The graph's size: counts, bytes held, the ground area its voxel columns cover, and the
/// bytes per node and per square metre of that area.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct GraphSize {
    /// Nodes.
    pub nodes: usize,
    /// Voxels stored (in memory and evicted to disk).
    pub voxels: usize,
    /// Voxel columns (distinct `(x, y)`) stored.
    pub columns: usize,
    /// Bytes the graph holds in memory ([`OGraph::memory`]).
    pub bytes: usize,
    /// Bytes of voxels evicted to the graph's spill file (0 without a memory budget).
    pub evicted_bytes: u64,
    /// Ground area the stored columns cover (columns × resolution²), square metres.
    pub area_m2: f64,
    /// Bytes in memory and evicted per node (0 without nodes).
    pub bytes_per_node: f64,
    /// Bytes in memory and evicted per square metre of `area_m2` (0 without columns).
    pub bytes_per_m2: f64,
}

impl GraphSize {
    /// The size of `graph` now.
    pub fn of(graph: &OGraph) -> Self {
        let m: GraphMemory = graph.memory();
        let res = graph.config().resolution;
        let area_m2 = m.columns as f64 * res * res;
        let total = m.bytes as f64 + m.evicted_bytes as f64;
        Self {
            nodes: m.nodes,
            voxels: m.voxels,
            columns: m.columns,
            bytes: m.bytes,
            evicted_bytes: m.evicted_bytes,
            area_m2,
            bytes_per_node: if m.nodes == 0 {
                0.0
            } else {
                total / m.nodes as f64
            },
            bytes_per_m2: if m.columns == 0 { 0.0 } else { total / area_m2 },
        }
    }
}
