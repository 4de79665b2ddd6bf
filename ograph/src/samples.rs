//! Training samples: cubes of voxels centred on nodes, for any feature set.

use colmap::Label;
use serde::{Deserialize, Serialize};
use voxmap::{FeatureSet, VoxelKey};

use crate::error::Result;
use crate::graph::{NodeId, OGraph};

/// One training cube: the voxels of a node's submap inside the cube of `cube_voxels` edge
/// centred on the node, as integer coordinates, a feature matrix, labels and a label mask.
///
/// # Shapes
/// `coords`: `[n, 3]`, each in `0..cube_voxels`, relative to `origin`; `features`:
/// `[n, feature_set.len()]` row-major; `labels`, `label_mask`, `observed`: `[n]`.
/// Rows are sorted by key.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainingSample {
    /// The node the cube is centred on (the sample id).
    pub node_id: NodeId,
    /// The key of the cube's minimum corner voxel (the node's voxel is at `cube_voxels / 2`).
    pub origin: VoxelKey,
    /// Voxel coordinates relative to `origin`.
    pub coords: Vec<[i32; 3]>,
    /// Row-major features, one row per voxel, columns in the feature set's order.
    pub features: Vec<f32>,
    /// Training targets: 1 TR, 0 NTR (0 also where unlabelled; see `label_mask`).
    pub labels: Vec<f32>,
    /// Whether each voxel is labelled (TR or NTR).
    pub label_mask: Vec<bool>,
    /// Whether the lidar saw each voxel (`false`: only the robot box touched it).
    pub observed: Vec<bool>,
    /// The cycle that created the node.
    pub created_cycle: u64,
    /// The last cycle that changed a voxel of the node's region.
    pub updated_cycle: u64,
}

impl TrainingSample {
    /// Number of voxels.
    pub fn len(&self) -> usize {
        self.coords.len()
    }

    /// Whether the cube holds no voxel.
    pub fn is_empty(&self) -> bool {
        self.coords.is_empty()
    }

    /// Number of labelled voxels.
    pub fn labelled(&self) -> usize {
        self.label_mask.iter().filter(|m| **m).count()
    }

    /// Whether the node was created or its region changed after cycle `k` (train these first).
    pub fn changed_since(&self, k: u64) -> bool {
        self.updated_cycle > k
    }

    /// Whether the node was created after cycle `k`.
    pub fn new_since(&self, k: u64) -> bool {
        self.created_cycle > k
    }
}

/// The training cubes of the graph at one cycle, in node id order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainingSet {
    /// The feature columns of every sample.
    pub feature_set: FeatureSet,
    /// Edge of the cubes, voxels.
    pub cube_voxels: u32,
    /// The graph cycle the samples were taken at.
    pub cycle: u64,
    /// The samples, in node id order.
    pub samples: Vec<TrainingSample>,
    /// Nodes whose cube had too few voxels or labels to be a sample.
    pub skipped_nodes: usize,
    /// `min_cubes_per_cycle` of the graph's configuration.
    pub min_cubes: usize,
}

impl TrainingSet {
    /// Whether there are enough cubes for a training cycle (`min_cubes_per_cycle`).
    pub fn is_ready(&self) -> bool {
        self.samples.len() >= self.min_cubes
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// Whether there is no sample.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// The samples changed since cycle `k` first, then the others, each group in node id
    /// order (the online learner trains new and changed nodes first, then replays).
    pub fn changed_first(&self, k: u64) -> Vec<&TrainingSample> {
        let (mut changed, rest): (Vec<_>, Vec<_>) =
            self.samples.iter().partition(|s| s.changed_since(k));
        changed.extend(rest);
        changed
    }
}

impl OGraph {
    /// The training cube of node `id` with the features of `set`, or `None` if it has fewer
    /// than `min_cube_voxels` voxels or `min_labelled_voxels` labels.
    ///
    /// # Errors
    /// [`OGraphError::UnknownNode`](crate::OGraphError::UnknownNode) if there is no such node;
    /// as [`OGraph::get`] for an evicted tile.
    pub fn sample(&self, id: NodeId, set: &FeatureSet) -> Result<Option<TrainingSample>> {
        let node = *self.node(id)?;
        let n = self.config.cube_voxels as i32;
        let centre = VoxelKey::from_point(&node.position, self.config.resolution);
        let origin = centre.offset(-n / 2, -n / 2, -n / 2);
        let last = origin.offset(n - 1, n - 1, n - 1);
        let mut s = TrainingSample {
            node_id: id,
            origin,
            coords: Vec::new(),
            features: Vec::new(),
            labels: Vec::new(),
            label_mask: Vec::new(),
            observed: Vec::new(),
            created_cycle: node.created_cycle,
            updated_cycle: node.updated_cycle,
        };
        let names = set.names();
        let filter = self.config.sample_filter;
        self.for_each_in_region(&node, Some((origin, last)), |k, v| {
            if filter.is_some_and(|f| !f.keeps(&v.voxel)) {
                return;
            }
            s.coords
                .push([k.x - origin.x, k.y - origin.y, k.z - origin.z]);
            s.features.extend(names.iter().map(|&f| v.voxel.feature(f)));
            let label = self.training_label_of(&k, v);
            s.labels.push(if label == Label::Traversable {
                1.0
            } else {
                0.0
            });
            s.label_mask.push(label != Label::Unlabelled);
            s.observed.push(v.voxel.observed);
        })?;
        let enough = s.len() >= self.config.min_cube_voxels
            && s.labelled() >= self.config.min_labelled_voxels;
        Ok(enough.then_some(s))
    }

    /// Every node's training cube with the features of `set`, in node id order (deterministic:
    /// the same graph gives the same samples, bit for bit).
    ///
    /// # Examples
    /// ```
    /// let graph = ograph::OGraph::new(ograph::OGraphConfig::default())?;
    /// let set = graph.samples(&voxmap::FeatureSet::ohm())?;
    /// assert!(set.is_empty() && !set.is_ready());
    /// # Ok::<(), ograph::OGraphError>(())
    /// ```
    ///
    /// # Errors
    /// As [`OGraph::get`] for an evicted tile.
    pub fn samples(&self, set: &FeatureSet) -> Result<TrainingSet> {
        let mut samples = Vec::new();
        let mut skipped = 0;
        for node in &self.nodes {
            match self.sample(node.id, set)? {
                Some(s) => samples.push(s),
                None => skipped += 1,
            }
        }
        Ok(TrainingSet {
            feature_set: set.clone(),
            cube_voxels: self.config.cube_voxels,
            cycle: self.cycle,
            samples,
            skipped_nodes: skipped,
            min_cubes: self.config.min_cubes_per_cycle,
        })
    }
}
