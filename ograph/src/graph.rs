//! The OGraph: key-pose nodes along the trajectory, each with a sparse cylindrical submap.

use std::time::Instant;

use colmap::Label;
use nalgebra::Point3;
use rustc_hash::{FxHashMap, FxHashSet};
use serde::{Deserialize, Serialize};
use voxmap::{FeatureName, Voxel, VoxelKey};

use crate::batch::{MapBatch, RESOLUTION_TOLERANCE};
use crate::config::{OGraphConfig, VoxelFilter};
use crate::error::{OGraphError, Result};
use crate::spill::tile_of;
#[cfg(feature = "persistence")]
use crate::spill::{MemoryBudget, Spill, tile_columns};

/// Identifier of a node: its index in creation (time) order.
pub type NodeId = u32;

/// The stored voxels of one `(x, y)` column, sorted by `z`.
pub(crate) type Column = Vec<(i32, GraphVoxel)>;

/// A key pose of the trajectory.
///
/// # Frames
/// `position` in the world frame, metres.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Node {
    /// The node's id (creation order).
    pub id: NodeId,
    /// Robot (`base_link`) position when the node was created.
    pub position: Point3<f64>,
    /// Time of that pose, seconds.
    pub time: f64,
    /// The graph cycle (update number, from 1) that created the node.
    pub created_cycle: u64,
    /// The last cycle in which a batch voxel fell into the node's region.
    pub updated_cycle: u64,
}

/// One voxel of the graph: every layer of the newest distribution, its collision belief and
/// label, and (in `voxel.observed`) whether the lidar ever saw it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GraphVoxel {
    /// Every map layer; an unobserved voxel (touched only by the robot) has
    /// `observed == false` and the features of [`Voxel::unobserved`].
    pub voxel: Voxel,
    /// `p(TR)` from the collision map (0.5 prior where no state touched it).
    pub collision_probability: f32,
    /// The collision map's label.
    pub label: Label,
}

impl GraphVoxel {
    /// Whether the lidar saw this voxel.
    pub fn observed(&self) -> bool {
        self.voxel.observed
    }
}

/// What one [`OGraph::update`] did and cost.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct UpdateReport {
    /// The cycle number of this update (from 1).
    pub cycle: u64,
    /// Nodes created by this update.
    pub new_nodes: usize,
    /// Nodes in the graph after the update.
    pub nodes: usize,
    /// Nodes whose region received at least one batch voxel.
    pub nodes_updated: usize,
    /// Voxels in the batch.
    pub batch_voxels: usize,
    /// Batch voxels new to the graph.
    pub inserted: usize,
    /// Batch voxels that replaced a stored voxel (newest wins).
    pub replaced: usize,
    /// Batch voxels outside every node's region (not stored).
    pub outside: usize,
    /// Voxels in the graph after the update.
    pub voxels: usize,
    /// Tiles read back from the spill file because the update reached them (memory budget).
    pub reloaded_tiles: usize,
    /// Wall time of the update, seconds.
    pub seconds: f64,
}

/// What [`OGraph::evict_to_budget`] did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct EvictionReport {
    /// Tiles dropped from memory.
    pub evicted_tiles: usize,
    /// Of which written to the spill file (the others' records were still current).
    pub written_tiles: usize,
    /// Voxels dropped from memory.
    pub evicted_voxels: usize,
    /// [`GraphMemory::bytes`] before.
    pub bytes_before: usize,
    /// [`GraphMemory::bytes`] after.
    pub bytes_after: usize,
}

/// Memory held by the graph.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct GraphMemory {
    /// Nodes.
    pub nodes: usize,
    /// Edges.
    pub edges: usize,
    /// Distinct voxels stored (in memory and evicted).
    pub voxels: usize,
    /// Voxel columns (distinct `(x, y)`) stored (in memory and evicted).
    pub columns: usize,
    /// Approximate bytes held in memory (allocations counted at capacity).
    pub bytes: usize,
    /// Voxels evicted to the spill file (memory budget; 0 without one).
    pub evicted_voxels: usize,
    /// Bytes of the evicted voxels' records in the spill file.
    pub evicted_bytes: u64,
}

/// A grid hash of node positions in the horizontal plane: finding the nodes near a point
/// visits only the cells around it, never every node.
#[derive(Clone, Debug, Default)]
struct NodeGrid {
    cell: f64,
    cells: FxHashMap<[i32; 2], Vec<NodeId>>,
}

impl NodeGrid {
    fn new(cell: f64) -> Self {
        Self {
            cell,
            cells: FxHashMap::default(),
        }
    }

    fn cell_of(&self, x: f64, y: f64) -> [i32; 2] {
        [
            (x / self.cell).floor() as i32,
            (y / self.cell).floor() as i32,
        ]
    }

    fn insert(&mut self, id: NodeId, p: &Point3<f64>) {
        let c = self.cell_of(p.x, p.y);
        self.cells.entry(c).or_default().push(id);
    }

    /// Calls `f` with every node in the cells that can hold a node within horizontal
    /// distance `radius` of `(x, y)` (a superset: callers check the distance).
    fn for_each_near(&self, x: f64, y: f64, radius: f64, mut f: impl FnMut(NodeId)) {
        let rings = (radius / self.cell).ceil() as i32;
        let [cx, cy] = self.cell_of(x, y);
        for dx in -rings..=rings {
            for dy in -rings..=rings {
                if let Some(ids) = self.cells.get(&[cx + dx, cy + dy]) {
                    ids.iter().for_each(|&id| f(id));
                }
            }
        }
    }
}

/// The voxel at height `z` of a column.
fn find_z(col: &Column, z: i32) -> Option<&GraphVoxel> {
    col.binary_search_by_key(&z, |(vz, _)| *vz)
        .ok()
        .map(|i| &col[i].1)
}

/// `set` grown by `k` in both horizontal directions (Chebyshev distance), one axis at a time.
pub(crate) fn dilate(set: &FxHashSet<[i32; 2]>, k: i32) -> FxHashSet<[i32; 2]> {
    let mut along_x = FxHashSet::default();
    for c in set {
        for d in -k..=k {
            along_x.insert([c[0] + d, c[1]]);
        }
    }
    let mut out = FxHashSet::default();
    for c in &along_x {
        for d in -k..=k {
            out.insert([c[0], c[1] + d]);
        }
    }
    out
}

/// The online data graph (paper §III-D): nodes at key poses at least `d_node` apart, edges in
/// trajectory order, and the sparse submap of every node: the voxels in its padded cylinder,
/// with all their layers, collision probability and observed flag.
///
/// Node submaps overlap (nodes are 0.5 m apart, cylinders 2.2 m in radius). The voxel-wise
/// newest-wins update gives every node holding a voxel the same, newest value, so the graph
/// stores each voxel once, in a column store keyed by `(x, y)`, and a node's submap is the
/// set of stored voxels in its cylinder ([`submap`](Self::submap)). Only voxels inside some
/// node's cylinder are stored: the graph never holds a global dense map, and an update costs
/// time proportional to the batch.
///
/// # Examples
/// ```
/// use ograph::{BatchVoxel, MapBatch, OGraph, OGraphConfig};
/// use colmap::Label;
/// use voxmap::{Voxel, VoxelKey, na::Point3};
///
/// let mut graph = OGraph::new(OGraphConfig::default())?;
/// // The robot drove 2 m along x; one ground voxel under it was seen and driven over.
/// let poses: Vec<_> = (0..=8).map(|i| (0.5 * i as f64, Point3::new(0.25 * i as f64, 0.0, 0.0))).collect();
/// let key = VoxelKey::new(5, 0, -3);
/// let mut ground = Voxel::unobserved(key.center(0.1));
/// ground.observed = true;
/// ground.sample_count = 12;
/// let voxel = BatchVoxel { voxel: Some(ground), collision_probability: 0.8, label: Label::Traversable };
/// let batch = MapBatch::new(0.1, 4.0, vec![(key, voxel)], poses)?;
/// let report = graph.update(&batch)?;
/// assert_eq!(report.new_nodes, 5); // at x = 0, 0.5, 1.0, 1.5, 2.0
/// assert_eq!(graph.get(&key)?.unwrap().label, Label::Traversable);
/// assert_eq!(graph.submap(0)?.len(), 1);
/// # Ok::<(), ograph::OGraphError>(())
/// ```
#[derive(Clone, Debug)]
pub struct OGraph {
    pub(crate) config: OGraphConfig,
    pub(crate) nodes: Vec<Node>,
    pub(crate) edges: Vec<(NodeId, NodeId)>,
    pub(crate) columns: FxHashMap<[i32; 2], Column>,
    pub(crate) voxel_count: usize,
    pub(crate) cycle: u64,
    pub(crate) last_node: Option<NodeId>,
    pub(crate) last_time: Option<f64>,
    grid: NodeGrid,
    /// Unlabelled voxels that object-level growth labels NTR (derived from the stored voxels
    /// and `ntr_growth_m`, recomputed around every change).
    grown: FxHashSet<VoxelKey>,
    /// The last cycle that wrote into each tile of columns (the eviction order; tiles of a
    /// loaded graph are absent: cycle 0).
    tile_cycle: FxHashMap<[i32; 2], u64>,
    /// The spill file and the evicted tiles, with a memory budget.
    #[cfg(feature = "persistence")]
    pub(crate) spill: Option<Spill>,
}

impl PartialEq for OGraph {
    /// Equal content, whether in memory or evicted (the spatial index is derived from the
    /// nodes); a spill file that cannot be read makes the graphs unequal.
    fn eq(&self, other: &Self) -> bool {
        self.config == other.config
            && self.nodes == other.nodes
            && self.edges == other.edges
            && self.voxel_count == other.voxel_count
            && self.cycle == other.cycle
            && self.last_node == other.last_node
            && self.last_time == other.last_time
            && if self.has_evicted() || other.has_evicted() {
                matches!((self.voxels(), other.voxels()), (Ok(a), Ok(b)) if a == b)
            } else {
                self.columns == other.columns
            }
    }
}

impl OGraph {
    /// An empty graph.
    ///
    /// # Errors
    /// As [`OGraphConfig::validate`].
    pub fn new(config: OGraphConfig) -> Result<Self> {
        config.validate()?;
        let cell = config.region_radius_m().max(config.node_distance_m);
        Ok(Self {
            config,
            nodes: Vec::new(),
            edges: Vec::new(),
            columns: FxHashMap::default(),
            voxel_count: 0,
            cycle: 0,
            last_node: None,
            last_time: None,
            grid: NodeGrid::new(cell),
            grown: FxHashSet::default(),
            tile_cycle: FxHashMap::default(),
            #[cfg(feature = "persistence")]
            spill: None,
        })
    }

    /// Rebuilds a graph from stored parts (persistence), re-deriving the spatial index.
    #[cfg(feature = "persistence")]
    #[allow(clippy::too_many_arguments)] // the stored fields, one by one
    pub(crate) fn from_parts(
        config: OGraphConfig,
        nodes: Vec<Node>,
        edges: Vec<(NodeId, NodeId)>,
        columns: FxHashMap<[i32; 2], Column>,
        cycle: u64,
        last_node: Option<NodeId>,
        last_time: Option<f64>,
    ) -> Result<Self> {
        let mut g = Self::new(config)?;
        for n in &nodes {
            g.grid.insert(n.id, &n.position);
        }
        g.voxel_count = columns.values().map(Vec::len).sum();
        g.nodes = nodes;
        g.edges = edges;
        g.columns = columns;
        g.cycle = cycle;
        g.last_node = last_node;
        g.last_time = last_time;
        g.grown = g.grow_ntr();
        Ok(g)
    }

    /// The configuration in use.
    pub fn config(&self) -> &OGraphConfig {
        &self.config
    }

    /// Changes which voxels enter training cubes ([`OGraphConfig::sample_filter`]), e.g. for a
    /// graph loaded from a file written with another setting. Stored voxels are unchanged.
    pub fn set_sample_filter(&mut self, filter: Option<VoxelFilter>) {
        self.config.sample_filter = filter;
    }

    /// Changes object-level NTR growth ([`OGraphConfig::ntr_growth_m`] and
    /// [`ntr_growth_max_permeability`](OGraphConfig::ntr_growth_max_permeability)), e.g. for a graph
    /// loaded from a file written with another setting. Stored voxels are unchanged.
    ///
    /// # Errors
    /// [`OGraphError::InvalidConfig`] for a negative or non-finite distance or a permeability
    /// outside `[0, 1]`; nothing changes.
    pub fn set_ntr_growth(&mut self, metres: f64, max_permeability: f64) -> Result<()> {
        let config = OGraphConfig {
            ntr_growth_m: metres,
            ntr_growth_max_permeability: max_permeability,
            ..self.config.clone()
        };
        self.regrow_with(config)
    }

    /// Changes which collision NTR labels train
    /// ([`OGraphConfig::collision_ntr_max_permeability`]), e.g. for a graph loaded from a file
    /// written with another setting. Stored labels are unchanged; growth is recomputed from the
    /// seeds the new limit keeps.
    ///
    /// # Errors
    /// [`OGraphError::InvalidConfig`] for a value outside `[0, 1]`; nothing changes.
    pub fn set_collision_ntr_max_permeability(&mut self, max_permeability: f64) -> Result<()> {
        let config = OGraphConfig {
            collision_ntr_max_permeability: max_permeability,
            ..self.config.clone()
        };
        self.regrow_with(config)
    }

    /// Validates `config`, takes it and recomputes NTR growth over the whole graph (which reads
    /// every voxel: evicted tiles come back first); nothing changes on an invalid config.
    fn regrow_with(&mut self, config: OGraphConfig) -> Result<()> {
        config.validate()?;
        self.reload_all()?;
        self.config = config;
        self.grown = self.grow_ntr();
        Ok(())
    }

    /// The label a voxel trains with: its stored label, or NTR where object-level growth
    /// ([`OGraphConfig::ntr_growth_m`]) reaches an unlabelled voxel, or unlabelled for an NTR
    /// voxel more permeable than [`OGraphConfig::collision_ntr_max_permeability`];
    /// `Unlabelled` for a key the graph does not store.
    ///
    /// # Errors
    /// [`OGraphError::Io`] if an evicted voxel cannot be read back.
    pub fn training_label(&self, key: &VoxelKey) -> Result<Label> {
        Ok(match self.get(key)? {
            Some(v) => self.training_label_of(key, &v),
            None => Label::Unlabelled,
        })
    }

    /// Number of unlabelled voxels that object-level growth labels NTR.
    pub fn grown_ntr(&self) -> usize {
        self.grown.len()
    }

    /// [`training_label`](Self::training_label) of a stored voxel already at hand (`v` is the
    /// voxel of `key`, e.g. from [`for_each_voxel_unsorted`](Self::for_each_voxel_unsorted)): no lookup.
    pub fn training_label_of(&self, key: &VoxelKey, v: &GraphVoxel) -> Label {
        match v.label {
            Label::Unlabelled if self.grown.contains(key) => Label::NonTraversable,
            Label::NonTraversable if !self.keeps_ntr(v) => Label::Unlabelled,
            label => label,
        }
    }

    /// Whether a stored NTR label passes the collision permeability gate.
    fn keeps_ntr(&self, v: &GraphVoxel) -> bool {
        let limit = self.config.collision_ntr_max_permeability;
        limit >= 1.0 || f64::from(v.voxel.feature(FeatureName::Permeability)) <= limit
    }

    /// Object-level NTR growth over the stored voxels: from every NTR voxel with returns (in
    /// key order), a search through unlabelled voxels with returns and at most
    /// `ntr_growth_max_permeability` in the upper half ball of radius `ntr_growth_m` around it
    /// (26-neighbourhood).
    fn grow_ntr(&self) -> FxHashSet<VoxelKey> {
        let mut grown = FxHashSet::default();
        let mut seeds: Vec<VoxelKey> = self
            .iter_resident()
            .filter(|(_, v)| self.is_growth_seed(v))
            .map(|(k, _)| k)
            .collect();
        seeds.sort_unstable();
        self.grow_from(&seeds, &mut grown);
        grown
    }

    /// Whether growth starts from `v`: an NTR voxel with returns whose label trains.
    fn is_growth_seed(&self, v: &GraphVoxel) -> bool {
        v.label == Label::NonTraversable
            && VoxelFilter::WithReturns.keeps(&v.voxel)
            && self.keeps_ntr(v)
    }

    /// NTR growth's reach in whole voxels (0: off).
    fn growth_reach_voxels(&self) -> i32 {
        let reach = self.config.ntr_growth_m / self.config.resolution;
        if reach <= 0.0 {
            0
        } else {
            (reach + 1e-6).ceil() as i32
        }
    }

    /// Adds to `grown` every voxel growth reaches from `seeds` (resident voxels only).
    fn grow_from(&self, seeds: &[VoxelKey], grown: &mut FxHashSet<VoxelKey>) {
        let reach = self.config.ntr_growth_m / self.config.resolution;
        if reach <= 0.0 {
            return;
        }
        // In voxel units; the tolerance keeps a distance of exactly `ntr_growth_m` inside
        // (0.3 / 0.1 is 2.9999999999999996 in floating point).
        let r2 = reach * reach + 1e-6;
        let returns = |v: &GraphVoxel| VoxelFilter::WithReturns.keeps(&v.voxel);
        let max_perm = self.config.ntr_growth_max_permeability;
        let solid =
            |v: &GraphVoxel| f64::from(v.voxel.feature(FeatureName::Permeability)) <= max_perm;
        let mut seen: FxHashSet<VoxelKey> = FxHashSet::default();
        let mut stack: Vec<VoxelKey> = Vec::new();
        for &seed in seeds {
            seen.clear();
            stack.clear();
            stack.push(seed);
            while let Some(k) = stack.pop() {
                for dx in -1..=1 {
                    for dy in -1..=1 {
                        for dz in -1..=1 {
                            let n = k.offset(dx, dy, dz);
                            let d = [n.x - seed.x, n.y - seed.y, n.z - seed.z];
                            let d2 = d.iter().map(|&c| f64::from(c) * f64::from(c)).sum::<f64>();
                            if d[2] < 0 || d2 > r2 || seen.contains(&n) {
                                continue;
                            }
                            let Some(v) = self.get_resident(&n) else {
                                continue;
                            };
                            if v.label != Label::Unlabelled || !returns(v) || !solid(v) {
                                continue;
                            }
                            seen.insert(n);
                            grown.insert(n);
                            stack.push(n);
                        }
                    }
                }
            }
        }
    }

    /// Recomputes growth after an update wrote into the columns `changed`: the same set as a
    /// recomputation over the whole graph ([`grow_ntr`](Self::grow_ntr)), at a cost
    /// proportional to the change. Growth never leaves the ball of radius `R` (the reach)
    /// around its seed, so a voxel's grown state depends only on voxels within `2R` of it:
    /// the grown voxels within `2R` of a change are dropped and grown again from every seed
    /// within `3R` of a change (their columns are resident: [`update`](Self::update) brought
    /// back every tile within `4R`).
    fn regrow_around(&mut self, changed: &FxHashSet<[i32; 2]>) {
        let r = self.growth_reach_voxels();
        if r == 0 || changed.is_empty() {
            return;
        }
        let zone = dilate(changed, 2 * r);
        self.grown.retain(|k| !zone.contains(&[k.x, k.y]));
        let seed_columns = dilate(&zone, r);
        self.grow_from_columns(&seed_columns);
    }

    /// Grows NTR from the seeds in those of `columns` in memory into `grown`. The union over
    /// seeds does not depend on their order, so growing part by part (a streamed load's
    /// strips) gives [`grow_ntr`](Self::grow_ntr)'s set when every column within the reach of
    /// a seed is in memory at its turn.
    pub(crate) fn grow_from_columns<'a>(
        &mut self,
        columns: impl IntoIterator<Item = &'a [i32; 2]>,
    ) {
        if self.growth_reach_voxels() == 0 {
            return;
        }
        let mut seeds: Vec<VoxelKey> = Vec::new();
        for c in columns {
            if let Some(col) = self.columns.get(c) {
                seeds.extend(
                    col.iter()
                        .filter(|(_, v)| self.is_growth_seed(v))
                        .map(|(z, _)| VoxelKey::new(c[0], c[1], *z)),
                );
            }
        }
        seeds.sort_unstable();
        let mut grown = std::mem::take(&mut self.grown);
        self.grow_from(&seeds, &mut grown);
        self.grown = grown;
    }

    /// Every node, in id (creation) order.
    pub fn nodes(&self) -> &[Node] {
        &self.nodes
    }

    /// The node `id`.
    ///
    /// # Errors
    /// [`OGraphError::UnknownNode`] if there is no such node.
    pub fn node(&self, id: NodeId) -> Result<&Node> {
        self.nodes.get(id as usize).ok_or(OGraphError::UnknownNode {
            id,
            nodes: self.nodes.len(),
        })
    }

    /// The edges `(from, to)`: the node the robot was at when it allocated `to`, in
    /// trajectory order.
    pub fn edges(&self) -> &[(NodeId, NodeId)] {
        &self.edges
    }

    /// Number of updates done (the current cycle number).
    pub fn cycle(&self) -> u64 {
        self.cycle
    }

    /// Number of distinct voxels stored.
    pub fn voxel_count(&self) -> usize {
        self.voxel_count
    }

    /// The time of the newest pose taken in, seconds.
    pub fn last_time(&self) -> Option<f64> {
        self.last_time
    }

    /// The stored voxel of `key`, if any (read back from the spill file if its tile was
    /// evicted).
    ///
    /// # Errors
    /// [`OGraphError::Io`] or [`OGraphError::CorruptFile`] if an evicted tile cannot be read
    /// back.
    pub fn get(&self, key: &VoxelKey) -> Result<Option<GraphVoxel>> {
        if let Some(v) = self.get_resident(key) {
            return Ok(Some(*v));
        }
        let loaded = self.load_evicted(std::iter::once(tile_of([key.x, key.y])))?;
        Ok(loaded
            .get(&[key.x, key.y])
            .and_then(|col| find_z(col, key.z))
            .copied())
    }

    /// The voxel of `key` if its column is in memory.
    fn get_resident(&self, key: &VoxelKey) -> Option<&GraphVoxel> {
        find_z(self.columns.get(&[key.x, key.y])?, key.z)
    }

    /// The voxels in memory, in no particular order.
    fn iter_resident(&self) -> impl Iterator<Item = (VoxelKey, &GraphVoxel)> + '_ {
        self.columns.iter().flat_map(|(c, col)| {
            col.iter()
                .map(move |(z, v)| (VoxelKey::new(c[0], c[1], *z), v))
        })
    }

    /// Calls `f` on every stored voxel, in no particular order: those in memory, then each
    /// evicted tile's, read back one tile at a time (for statistics over the whole graph
    /// without copying it; [`voxels`](Self::voxels) gives them sorted).
    ///
    /// # Errors
    /// As [`get`](Self::get).
    pub fn for_each_voxel_unsorted(&self, mut f: impl FnMut(VoxelKey, &GraphVoxel)) -> Result<()> {
        for (k, v) in self.iter_resident() {
            f(k, v);
        }
        for tile in self.evicted_tiles() {
            for (c, col) in self.load_evicted(std::iter::once(tile))? {
                for (z, v) in &col {
                    f(VoxelKey::new(c[0], c[1], *z), v);
                }
            }
        }
        Ok(())
    }

    /// Every stored voxel, sorted by key (evicted ones read back).
    ///
    /// # Errors
    /// As [`get`](Self::get).
    pub fn voxels(&self) -> Result<Vec<(VoxelKey, GraphVoxel)>> {
        let loaded = self.load_evicted(self.evicted_tiles())?;
        let mut cols: Vec<(&[i32; 2], &Column)> = self.columns.iter().chain(&loaded).collect();
        cols.sort_unstable_by_key(|(c, _)| **c);
        Ok(cols
            .into_iter()
            .flat_map(|(c, col)| col.iter().map(|(z, v)| (VoxelKey::new(c[0], c[1], *z), *v)))
            .collect())
    }

    /// Whether some tile is evicted.
    pub fn has_evicted(&self) -> bool {
        #[cfg(feature = "persistence")]
        if let Some(s) = &self.spill {
            return !s.evicted.is_empty();
        }
        false
    }

    /// The evicted tiles, sorted.
    pub(crate) fn evicted_tiles(&self) -> Vec<[i32; 2]> {
        #[cfg(feature = "persistence")]
        if let Some(s) = &self.spill {
            let mut t: Vec<[i32; 2]> = s.evicted.keys().copied().collect();
            t.sort_unstable();
            return t;
        }
        Vec::new()
    }

    /// The columns of those of `tiles` that are evicted, read back (not made resident).
    #[cfg_attr(
        not(feature = "persistence"),
        allow(unused_variables, clippy::unnecessary_wraps)
    )]
    pub(crate) fn load_evicted(
        &self,
        tiles: impl IntoIterator<Item = [i32; 2]>,
    ) -> Result<FxHashMap<[i32; 2], Column>> {
        #[allow(unused_mut)]
        let mut out = FxHashMap::default();
        #[cfg(feature = "persistence")]
        if let Some(s) = &self.spill {
            for t in tiles {
                if let Some(r) = s.evicted.get(&t) {
                    out.extend(s.read(r)?);
                }
            }
        }
        Ok(out)
    }

    /// Makes those of `tiles` that are evicted resident again (their records stay current:
    /// evicting them unchanged writes nothing); returns how many were.
    #[cfg_attr(
        not(feature = "persistence"),
        allow(unused_variables, clippy::unnecessary_wraps)
    )]
    fn make_resident(&mut self, tiles: impl IntoIterator<Item = [i32; 2]>) -> Result<usize> {
        #[allow(unused_mut)]
        let mut n = 0;
        #[cfg(feature = "persistence")]
        if let Some(s) = &mut self.spill {
            for t in tiles {
                if let Some(r) = s.evicted.get(&t).copied() {
                    let cols = s.read(&r)?;
                    s.evicted.remove(&t);
                    s.clean.insert(t, r);
                    self.columns.extend(cols);
                    n += 1;
                }
            }
        }
        Ok(n)
    }

    /// Brings every evicted tile back into memory.
    ///
    /// # Errors
    /// As [`get`](Self::get).
    pub fn reload_all(&mut self) -> Result<()> {
        let tiles = self.evicted_tiles();
        self.make_resident(tiles).map(|_| ())
    }

    /// The ids of the nodes whose region (padded cylinder) contains the centre of `key`,
    /// in id order. Uses the spatial index.
    pub fn nodes_containing(&self, key: &VoxelKey) -> Vec<NodeId> {
        let c = key.center(self.config.resolution);
        let mut ids = Vec::new();
        self.grid
            .for_each_near(c.x, c.y, self.config.region_radius_m(), |id| {
                if self.in_region(&self.nodes[id as usize], &c) {
                    ids.push(id);
                }
            });
        ids.sort_unstable();
        ids
    }

    /// The node nearest to `p` (3D distance) within `max_distance`, via the spatial index.
    pub fn nearest_node(&self, p: &Point3<f64>, max_distance: f64) -> Option<NodeId> {
        let mut best: Option<(f64, NodeId)> = None;
        self.grid.for_each_near(p.x, p.y, max_distance, |id| {
            let d = (self.nodes[id as usize].position - p).norm();
            if d <= max_distance && best.is_none_or(|(bd, bid)| d < bd || (d == bd && id < bid)) {
                best = Some((d, id));
            }
        });
        best.map(|(_, id)| id)
    }

    /// Whether the point `c` lies in the padded cylinder of `node`.
    pub(crate) fn in_region(&self, node: &Node, c: &Point3<f64>) -> bool {
        let r = self.config.region_radius_m();
        let (lo, hi) = self.config.region_z_m();
        let (dx, dy) = (c.x - node.position.x, c.y - node.position.y);
        dx * dx + dy * dy <= r * r && c.z >= node.position.z + lo && c.z <= node.position.z + hi
    }

    /// Calls `f` on every stored voxel in `node`'s cylinder whose key lies in `clip`
    /// (inclusive), in key order; evicted tiles are read back for the call.
    ///
    /// # Errors
    /// As [`get`](Self::get).
    pub(crate) fn for_each_in_region(
        &self,
        node: &Node,
        clip: Option<(VoxelKey, VoxelKey)>,
        mut f: impl FnMut(VoxelKey, &GraphVoxel),
    ) -> Result<()> {
        let res = self.config.resolution;
        let r = self.config.region_radius_m();
        let (lo, hi) = self.config.region_z_m();
        let p = node.position;
        let kmin = VoxelKey::from_point(&Point3::new(p.x - r, p.y - r, p.z + lo), res);
        let kmax = VoxelKey::from_point(&Point3::new(p.x + r, p.y + r, p.z + hi), res);
        let (mut kmin, mut kmax) = (kmin, kmax);
        if let Some((a, b)) = clip {
            kmin = VoxelKey::new(kmin.x.max(a.x), kmin.y.max(a.y), kmin.z.max(a.z));
            kmax = VoxelKey::new(kmax.x.min(b.x), kmax.y.min(b.y), kmax.z.min(b.z));
        }
        let loaded = if self.has_evicted() {
            let (t0, t1) = (tile_of([kmin.x, kmin.y]), tile_of([kmax.x, kmax.y]));
            self.load_evicted(
                (t0[0]..=t1[0]).flat_map(|tx| (t0[1]..=t1[1]).map(move |ty| [tx, ty])),
            )?
        } else {
            FxHashMap::default()
        };
        for x in kmin.x..=kmax.x {
            let cx = (f64::from(x) + 0.5) * res - p.x;
            for y in kmin.y..=kmax.y {
                let cy = (f64::from(y) + 0.5) * res - p.y;
                if cx * cx + cy * cy > r * r {
                    continue;
                }
                let Some(col) = self.columns.get(&[x, y]).or_else(|| loaded.get(&[x, y])) else {
                    continue;
                };
                let start = col.partition_point(|(z, _)| *z < kmin.z);
                for (z, v) in &col[start..] {
                    if *z > kmax.z {
                        break;
                    }
                    let cz = (f64::from(*z) + 0.5) * res;
                    if cz >= p.z + lo && cz <= p.z + hi {
                        f(VoxelKey::new(x, y, *z), v);
                    }
                }
            }
        }
        Ok(())
    }

    /// The submap of node `id`: every stored voxel in its padded cylinder, sorted by key.
    ///
    /// # Errors
    /// [`OGraphError::UnknownNode`] if there is no such node; as [`get`](Self::get).
    pub fn submap(&self, id: NodeId) -> Result<Vec<(VoxelKey, GraphVoxel)>> {
        let node = *self.node(id)?;
        let mut out = Vec::new();
        self.for_each_in_region(&node, None, |k, v| out.push((k, *v)))?;
        Ok(out)
    }

    /// Folds a map batch into the graph (paper §III-D.2): (a) allocates new nodes for the
    /// batch's poses in time order, a node wherever the robot is at least `d_node` from every
    /// node; (b) updates every node whose region overlaps the batch, voxel-wise, newest wins.
    ///
    /// A batch voxel seen by the lidar replaces the stored voxel; one only the robot touched
    /// (`voxel: None`) updates the collision belief of a stored voxel, or enters as an
    /// unobserved voxel. Batch voxels outside every node's region are not stored.
    ///
    /// With a memory budget, the evicted tiles the batch reaches (and those around it as far
    /// as NTR growth looks) are read back first; [`evict_to_budget`](Self::evict_to_budget)
    /// evicts again.
    ///
    /// # Errors
    /// [`OGraphError::ResolutionMismatch`]; [`OGraphError::OutOfOrder`] if the batch's poses or
    /// end are older than the newest pose taken in; as [`get`](Self::get) for an evicted tile.
    /// On error the graph's content does not change.
    pub fn update(&mut self, batch: &MapBatch) -> Result<UpdateReport> {
        let start = Instant::now();
        let res = self.config.resolution;
        if (batch.resolution() - res).abs() > RESOLUTION_TOLERANCE {
            return Err(OGraphError::ResolutionMismatch {
                what: "map batch",
                expected: res,
                found: batch.resolution(),
            });
        }
        if let Some(last) = self.last_time {
            let first = batch.poses().first().map_or(batch.t_end(), |p| p.0);
            if first < last || batch.t_end() < last {
                return Err(OGraphError::OutOfOrder {
                    what: "map batch",
                    time: first.min(batch.t_end()),
                    last,
                });
            }
        }
        let reloaded_tiles = if self.has_evicted() {
            let mut tiles: FxHashSet<[i32; 2]> = batch
                .voxels()
                .iter()
                .map(|(k, _)| tile_of([k.x, k.y]))
                .collect();
            // Growth looks 4R around a change (regrow_around): that many columns, in tiles.
            let tile = crate::spill::TILE;
            let margin = (4 * self.growth_reach_voxels() + tile - 1) / tile;
            tiles = dilate(&tiles, margin);
            let mut tiles: Vec<[i32; 2]> = tiles.into_iter().collect();
            tiles.sort_unstable();
            self.make_resident(tiles)?
        } else {
            0
        };
        self.cycle += 1;
        let cycle = self.cycle;
        let nodes_before = self.nodes.len();
        for &(t, p) in batch.poses() {
            self.visit(t, p, cycle);
        }
        self.last_time = Some(
            self.last_time
                .map_or(batch.t_end(), |l| l.max(batch.t_end())),
        );

        let mut report = UpdateReport {
            cycle,
            new_nodes: self.nodes.len() - nodes_before,
            batch_voxels: batch.len(),
            reloaded_tiles,
            ..Default::default()
        };
        let mut written: FxHashSet<[i32; 2]> = FxHashSet::default();
        let r = self.config.region_radius_m();
        let (lo, hi) = self.config.region_z_m();
        let Self {
            nodes,
            columns,
            grid,
            voxel_count,
            ..
        } = self;
        let mut touched = vec![false; nodes.len()];
        let mut candidates: Vec<NodeId> = Vec::new();
        let mut inside: Vec<usize> = Vec::new();
        let voxels = batch.voxels();
        let mut i = 0;
        while i < voxels.len() {
            // One (x, y) column of the batch at a time (keys are sorted by x, y, z).
            let (kx, ky) = (voxels[i].0.x, voxels[i].0.y);
            let mut j = i;
            while j < voxels.len() && voxels[j].0.x == kx && voxels[j].0.y == ky {
                j += 1;
            }
            let (cx, cy) = ((f64::from(kx) + 0.5) * res, (f64::from(ky) + 0.5) * res);
            candidates.clear();
            grid.for_each_near(cx, cy, r, |id| {
                let p = nodes[id as usize].position;
                let (dx, dy) = (cx - p.x, cy - p.y);
                if dx * dx + dy * dy <= r * r {
                    candidates.push(id);
                }
            });
            if candidates.is_empty() {
                report.outside += j - i;
                i = j;
                continue;
            }
            inside.clear();
            for (idx, (key, _)) in voxels[i..j].iter().enumerate() {
                let cz = (f64::from(key.z) + 0.5) * res;
                let mut any = false;
                for &id in &candidates {
                    let nz = nodes[id as usize].position.z;
                    if cz >= nz + lo && cz <= nz + hi {
                        any = true;
                        touched[id as usize] = true;
                    }
                }
                if any {
                    inside.push(i + idx);
                }
            }
            report.outside += (j - i) - inside.len();
            if inside.is_empty() {
                i = j;
                continue;
            }
            written.insert([kx, ky]);
            let col = columns.entry([kx, ky]).or_default();
            for &at_batch in &inside {
                let (key, bv) = &voxels[at_batch];
                match col.binary_search_by_key(&key.z, |(z, _)| *z) {
                    Ok(at) => {
                        let g = &mut col[at].1;
                        if let Some(v) = bv.voxel {
                            g.voxel = v;
                        }
                        g.collision_probability = bv.collision_probability;
                        g.label = bv.label;
                        report.replaced += 1;
                    }
                    Err(at) => {
                        let voxel = bv
                            .voxel
                            .unwrap_or_else(|| Voxel::unobserved(key.center(res)));
                        // Columns are short (a few voxels): grow them exactly, no spare slots.
                        col.reserve_exact(1);
                        col.insert(
                            at,
                            (
                                key.z,
                                GraphVoxel {
                                    voxel,
                                    collision_probability: bv.collision_probability,
                                    label: bv.label,
                                },
                            ),
                        );
                        *voxel_count += 1;
                        report.inserted += 1;
                    }
                }
            }
            i = j;
        }
        for (node, t) in nodes.iter_mut().zip(&touched) {
            if *t {
                node.updated_cycle = cycle;
                report.nodes_updated += 1;
            }
        }
        report.nodes = self.nodes.len();
        report.voxels = self.voxel_count;
        self.regrow_around(&written);
        for c in &written {
            let tile = tile_of(*c);
            self.tile_cycle.insert(tile, cycle);
            #[cfg(feature = "persistence")]
            if let Some(s) = &mut self.spill {
                // Memory now differs from the tile's record: the next eviction writes it.
                s.clean.remove(&tile);
            }
        }
        report.seconds = start.elapsed().as_secs_f64();
        Ok(report)
    }

    /// Takes one robot position: allocates a node if it is at least `d_node` from every node.
    fn visit(&mut self, time: f64, p: Point3<f64>, cycle: u64) {
        let d = self.config.node_distance_m;
        let mut nearest: Option<(f64, NodeId)> = None;
        self.grid.for_each_near(p.x, p.y, d, |id| {
            let dist = (self.nodes[id as usize].position - p).norm();
            if dist < d && nearest.is_none_or(|(bd, bid)| dist < bd || (dist == bd && id < bid)) {
                nearest = Some((dist, id));
            }
        });
        match nearest {
            Some((_, id)) => self.last_node = Some(id),
            None => {
                let id = self.nodes.len() as NodeId;
                self.nodes.push(Node {
                    id,
                    position: p,
                    time,
                    created_cycle: cycle,
                    updated_cycle: cycle,
                });
                self.grid.insert(id, &p);
                if let Some(prev) = self.last_node {
                    self.edges.push((prev, id));
                }
                self.last_node = Some(id);
            }
        }
    }

    /// Bytes a resident column takes (its voxels at capacity and its slot in the map).
    fn column_bytes(col: &Column) -> usize {
        use std::mem::size_of;
        col.capacity() * size_of::<(i32, GraphVoxel)>()
    }

    /// Memory held: counts (in memory and evicted) and approximate bytes in memory.
    pub fn memory(&self) -> GraphMemory {
        use std::mem::size_of;
        let column_bytes: usize = self.columns.values().map(Self::column_bytes).sum();
        let index_bytes: usize = self
            .grid
            .cells
            .values()
            .map(|v| size_of::<[i32; 2]>() + size_of::<Vec<NodeId>>() + v.capacity() * 4)
            .sum();
        let slot = |entry: usize| entry + 1;
        let derived_bytes = self.grown.capacity() * slot(size_of::<VoxelKey>())
            + self.tile_cycle.capacity() * slot(size_of::<([i32; 2], u64)>());
        #[allow(unused_mut)]
        let (mut evicted_voxels, mut evicted_columns, mut evicted_bytes, mut spill_bytes) =
            (0usize, 0usize, 0u64, 0usize);
        #[cfg(feature = "persistence")]
        if let Some(s) = &self.spill {
            evicted_voxels = s.evicted.values().map(|r| r.voxels).sum();
            evicted_columns = s.evicted.values().map(|r| r.columns).sum();
            evicted_bytes = s.evicted_bytes();
            let entry = slot(size_of::<([i32; 2], crate::spill::TileRecord)>());
            spill_bytes = (s.evicted.capacity() + s.clean.capacity()) * entry;
        }
        let bytes = size_of::<Self>()
            + self.nodes.capacity() * size_of::<Node>()
            + self.edges.capacity() * size_of::<(NodeId, NodeId)>()
            + self.columns.capacity() * slot(size_of::<[i32; 2]>() + size_of::<Column>())
            + column_bytes
            + index_bytes
            + derived_bytes
            + spill_bytes;
        GraphMemory {
            nodes: self.nodes.len(),
            edges: self.edges.len(),
            voxels: self.voxel_count,
            columns: self.columns.len() + evicted_columns,
            bytes,
            evicted_voxels,
            evicted_bytes,
        }
    }

    /// Sets a memory budget: from the next [`evict_to_budget`](Self::evict_to_budget) on, the
    /// graph keeps at most `budget.bytes` in memory by evicting the tiles of voxel columns
    /// the updates have left alone longest to a spill file in `budget.spill_dir`; reads bring
    /// them back unchanged, and [`save`](Self::save) writes the same file as without a
    /// budget. `None` brings every evicted tile back and removes the spill file.
    ///
    /// # Errors
    /// [`OGraphError::InvalidConfig`] for a budget of 0 bytes; [`OGraphError::Io`] if the
    /// spill file cannot be created, or evicted tiles cannot be read back (with `None`).
    #[cfg(feature = "persistence")]
    pub fn set_memory_budget(&mut self, budget: Option<MemoryBudget>) -> Result<()> {
        match budget {
            None => {
                self.reload_all()?;
                self.spill = None;
            }
            Some(b) => {
                if b.bytes == 0 {
                    return Err(OGraphError::invalid_config(
                        "memory_budget",
                        0,
                        "must be more than 0 bytes",
                    ));
                }
                match &mut self.spill {
                    Some(s) if s.path().parent() == Some(b.spill_dir.as_path()) => {
                        s.budget = b.bytes;
                    }
                    _ => {
                        self.reload_all()?;
                        self.spill = Some(Spill::create(&b)?);
                    }
                }
            }
        }
        Ok(())
    }

    /// The memory budget in bytes, if one is set.
    pub fn memory_budget(&self) -> Option<usize> {
        #[cfg(feature = "persistence")]
        if let Some(s) = &self.spill {
            return Some(s.budget);
        }
        None
    }

    /// With a memory budget and more bytes in memory than it allows: evicts tiles, those the
    /// updates wrote into longest ago first (ties in tile order), until memory holds at most
    /// three quarters of the budget (so that eviction runs now and then, not every cycle), or
    /// only the tiles of the newest update are left. A tile whose record in the spill file is
    /// current is dropped without writing.
    ///
    /// # Errors
    /// [`OGraphError::Io`] if the spill file cannot be written; the tile that failed and those
    /// after it stay in memory.
    pub fn evict_to_budget(&mut self) -> Result<EvictionReport> {
        self.evict_within(|_| true)
    }

    /// [`evict_to_budget`](Self::evict_to_budget) choosing only among the tiles `evictable`
    /// accepts.
    #[cfg_attr(not(feature = "persistence"), allow(unused_variables))]
    fn evict_within(&mut self, evictable: impl Fn([i32; 2]) -> bool) -> Result<EvictionReport> {
        let before = self.memory().bytes;
        #[allow(unused_mut)]
        let mut report = EvictionReport {
            bytes_before: before,
            bytes_after: before,
            ..EvictionReport::default()
        };
        #[cfg(feature = "persistence")]
        {
            let Some(budget) = self.memory_budget() else {
                return Ok(report);
            };
            if before <= budget {
                return Ok(report);
            }
            let target = budget / 4 * 3;
            let mut tiles: FxHashMap<[i32; 2], usize> = FxHashMap::default();
            let slot = std::mem::size_of::<[i32; 2]>() + std::mem::size_of::<Column>() + 1;
            for (c, col) in &self.columns {
                let t = tile_of(*c);
                if evictable(t) {
                    *tiles.entry(t).or_default() += Self::column_bytes(col) + slot;
                }
            }
            let mut order: Vec<(u64, [i32; 2], usize)> = tiles
                .into_iter()
                .map(|(t, b)| (self.tile_cycle.get(&t).copied().unwrap_or(0), t, b))
                .filter(|(c, _, _)| *c < self.cycle || self.cycle == 0)
                .collect();
            order.sort_unstable();
            let mut bytes = before;
            let mut failure = None;
            for (_, tile, tile_bytes) in order {
                if bytes <= target {
                    break;
                }
                if let Err(e) = self.evict_tile(tile, &mut report) {
                    failure = Some(e);
                    break;
                }
                bytes = bytes.saturating_sub(tile_bytes);
            }
            if report.evicted_tiles > 0 {
                self.columns.shrink_to_fit();
            }
            report.bytes_after = self.memory().bytes;
            if let Some(e) = failure {
                return Err(e);
            }
        }
        Ok(report)
    }

    /// NTR growth's reach in strips of tiles (a tile column, [`TILE`](crate::TILE) voxel
    /// columns wide in x): growth from a seed reads no column more than this many strips
    /// away from the seed's.
    #[cfg(feature = "persistence")]
    pub(crate) fn growth_reach_strips(&self) -> i32 {
        (self.growth_reach_voxels() + crate::spill::TILE - 1) / crate::spill::TILE
    }

    /// A streamed load's eviction step: [`evict_to_budget`](Self::evict_to_budget) among the
    /// resident tiles whose strip (tile x) is at most `last_strip` (a loaded graph's tiles
    /// have no write cycle, so they go in tile order).
    #[cfg(feature = "persistence")]
    pub(crate) fn evict_strips_through(&mut self, last_strip: i32) -> Result<()> {
        self.evict_within(|t| t[0] <= last_strip).map(|_| ())
    }

    /// Drops one resident tile from memory, writing its record unless the spill file holds a
    /// current one.
    #[cfg(feature = "persistence")]
    fn evict_tile(&mut self, tile: [i32; 2], report: &mut EvictionReport) -> Result<()> {
        let Some(spill) = &mut self.spill else {
            return Ok(());
        };
        let columns: Vec<([i32; 2], Column)> = tile_columns(tile)
            .filter_map(|c| self.columns.get(&c).map(|col| (c, col.clone())))
            .collect();
        let record = match spill.clean.remove(&tile) {
            Some(r) => r,
            None => {
                let r = spill.write(&columns)?;
                report.written_tiles += 1;
                r
            }
        };
        for (c, _) in &columns {
            self.columns.remove(c);
        }
        spill.evicted.insert(tile, record);
        report.evicted_tiles += 1;
        report.evicted_voxels += record.voxels;
        Ok(())
    }
}
