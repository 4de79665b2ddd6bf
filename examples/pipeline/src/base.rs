//! The built-in base model: a network pre-trained on the ground truth of simulated worlds of
//! forest-sim's `varied` family, shipped inside the crate, from which `trav-pipeline run`
//! starts by default (strategy `bm1-ca1`) and adapts online.
//!
//! It was made by one command, `trav-pipeline base-model` with the flags in
//! [`provenance`]'s `command` (the worlds, their seeds, the training and its loss are there
//! too); `examples/pipeline/base-model/README.md` says how to rebuild it. It reads the
//! default feature set (`ohm_ratio`) of 0.1 m voxels through the default online network
//! (base width 8, 4 levels, 2 convolutions a level); [`fits`] says whether a configuration
//! can start from it.
//!
//! ```
//! use trav_pipeline::base;
//! let model = base::builtin(&trav_net::default_cpu_device())?;
//! assert_eq!(model.feature_names, base::feature_names());
//! # Ok::<(), anyhow::Error>(())
//! ```

use anyhow::{Context, Result};
use trav_net::burn::tensor::Device;
use trav_net::{TravModel, TravNetConfig};

/// The model's `checkpoint.json` (trav-net's checkpoint layout).
const MANIFEST: &[u8] = include_bytes!("../base-model/checkpoint.json");
/// The model's `weights.bpk`.
const WEIGHTS: &[u8] = include_bytes!("../base-model/weights.bpk");
/// What `base-model` wrote beside the model: the command, the worlds and the training.
const PROVENANCE: &str = include_str!("../base-model/base_model.json");

/// The name the built-in model goes by in errors and reports.
pub const NAME: &str = "builtin";

/// The built-in base model, on `device`.
///
/// # Errors
/// None in a correct build (the embedded checkpoint is checked as any checkpoint is loaded:
/// its hash, its shapes).
pub fn builtin(device: &Device) -> Result<TravModel> {
    TravModel::from_bytes(MANIFEST, WEIGHTS.to_vec(), NAME, device)
        .context("the built-in base model")
}

/// `base-model`'s record of how the built-in model was made (JSON: `command`, `worlds`,
/// `features`, `base_width`, `resolution_m`, `train`).
pub fn provenance() -> &'static str {
    PROVENANCE
}

/// The manifest's fields [`fits`] compares, read once from the embedded `checkpoint.json`.
#[derive(serde::Deserialize)]
struct Manifest {
    config: TravNetConfig,
    feature_names: Vec<String>,
}

fn manifest() -> Manifest {
    // The embedded manifest is the one `builtin` decodes; the crate's tests load it.
    serde_json::from_slice(MANIFEST).expect("the built-in base model's checkpoint.json parses")
}

/// The feature columns the built-in model reads, in order.
pub fn feature_names() -> Vec<String> {
    manifest().feature_names
}

/// The voxel size (m) of the maps the built-in model was trained on.
pub fn resolution_m() -> f64 {
    #[derive(serde::Deserialize)]
    struct P {
        resolution_m: f64,
    }
    serde_json::from_str::<P>(PROVENANCE)
        .expect("the built-in base model's base_model.json has resolution_m")
        .resolution_m
}

/// Whether a learner reading `features` of `resolution` m voxels through network `net` can
/// start from the built-in model: `Err` says which of the three differs (the model fixes the
/// features and the network, and it knows objects at the size it was trained at).
pub fn fits(features: &[String], net: &TravNetConfig, resolution: f64) -> Result<(), String> {
    let m = manifest();
    if features != m.feature_names.as_slice() {
        return Err(format!(
            "it reads the features {}, the configuration {}",
            m.feature_names.join(","),
            features.join(",")
        ));
    }
    let shape = |c: &TravNetConfig| (c.base_width, c.levels, c.convs_per_level);
    if shape(net) != shape(&m.config) {
        let (w, l, c) = shape(&m.config);
        let (nw, nl, nc) = shape(net);
        return Err(format!(
            "its network has base width {w}, {l} levels, {c} convolutions a level; the \
             configuration's base width {nw}, {nl} levels, {nc} convolutions a level"
        ));
    }
    let r = resolution_m();
    if (resolution - r).abs() > 1e-9 {
        return Err(format!(
            "it was trained on {r} m voxels, the map's are {resolution} m"
        ));
    }
    Ok(())
}
