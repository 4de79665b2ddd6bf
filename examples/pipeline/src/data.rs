//! Network inputs: labelled voxels tiled into cubes, graph samples converted, feature sets
//! checked, and scoring of a model on a labelled set.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use trav_net::{ConfusionMatrix, Ensemble, Sample, Scores};
use voxmap::{FeatureName, FeatureSet, Voxel, VoxelKey};

/// Edge of the cubes that tile a labelled voxel set, voxels (32 voxels, 3.2 m, as the paper's training cubes).
pub const CUBE_VOXELS: i32 = 32;

/// Row indices of `keys` grouped by cube `floor(key / cube)`, cubes in key order.
fn group_by_cube<'a>(
    keys: impl Iterator<Item = &'a VoxelKey>,
    cube: i32,
) -> BTreeMap<[i32; 3], Vec<usize>> {
    let mut cubes: BTreeMap<[i32; 3], Vec<usize>> = BTreeMap::new();
    for (i, k) in keys.enumerate() {
        cubes
            .entry([
                k.x.div_euclid(cube),
                k.y.div_euclid(cube),
                k.z.div_euclid(cube),
            ])
            .or_default()
            .push(i);
    }
    cubes
}

/// A voxel with its features and an optional label (1 TR, 0 NTR).
pub type LabelledVoxel = (VoxelKey, Voxel, Option<u8>);

/// Tiles voxels into axis-aligned cubes of `cube` voxels (cube `floor(key / cube)`), one
/// sample per non-empty cube, voxel coordinates relative to the cube's minimum corner. Cubes
/// with fewer than `min_voxels` voxels or without a label when `need_label` are left out.
pub fn tile(
    voxels: &[LabelledVoxel],
    set: &FeatureSet,
    cube: i32,
    min_voxels: usize,
    need_label: bool,
) -> Vec<Sample> {
    tile_indexed(voxels, set, cube, min_voxels, need_label)
        .into_iter()
        .map(|(s, _)| s)
        .collect()
}

/// [`tile`], with each sample's rows: the indices into `voxels` of its voxels, in its order.
pub fn tile_indexed(
    voxels: &[LabelledVoxel],
    set: &FeatureSet,
    cube: i32,
    min_voxels: usize,
    need_label: bool,
) -> Vec<(Sample, Vec<usize>)> {
    let cubes = group_by_cube(voxels.iter().map(|(k, _, _)| k), cube);
    let names = set.names();
    let mut out = Vec::with_capacity(cubes.len());
    for (c, rows) in cubes {
        let o = [c[0] * cube, c[1] * cube, c[2] * cube];
        let mut s = Sample {
            coords: Vec::with_capacity(rows.len()),
            features: Vec::with_capacity(rows.len() * names.len()),
            n_features: names.len(),
            labels: Vec::with_capacity(rows.len()),
            mask: Vec::with_capacity(rows.len()),
        };
        for &i in &rows {
            let (k, v, l) = &voxels[i];
            s.coords.push([k.x - o[0], k.y - o[1], k.z - o[2]]);
            s.features.extend(names.iter().map(|&f| v.feature(f)));
            s.labels.push(f32::from(l.unwrap_or(0)));
            s.mask.push(l.is_some());
        }
        if s.len() >= min_voxels && (!need_label || s.labelled() > 0) {
            out.push((s, rows));
        }
    }
    out
}

/// A graph training cube as a network sample.
pub fn from_graph_sample(s: ograph::TrainingSample, n_features: usize) -> Sample {
    Sample {
        coords: s.coords,
        features: s.features,
        n_features,
        labels: s.labels,
        mask: s.label_mask,
    }
}

/// The feature set of a list of column names (a model's).
pub fn feature_set_of(names: &[String], what: &Path) -> Result<FeatureSet> {
    let set = names
        .iter()
        .map(|n| {
            FeatureName::from_name(n)
                .with_context(|| format!("{}: unknown feature `{n}`", what.display()))
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(FeatureSet::new(set))
}

/// Column names of a feature set, as the network stores them.
pub fn feature_names(set: &FeatureSet) -> Vec<String> {
    set.column_names()
        .iter()
        .map(|s| (*s).to_string())
        .collect()
}

/// Reads labelled voxel CSVs (files, or directories of `*.csv`), checking that each has labels
/// and every feature of `set`.
pub fn read_labelled_csvs(
    paths: &[PathBuf],
    set: &FeatureSet,
    resolution: f64,
) -> Result<Vec<(PathBuf, Vec<LabelledVoxel>)>> {
    let mut files = Vec::new();
    for p in paths {
        if p.is_dir() {
            let mut v: Vec<PathBuf> = std::fs::read_dir(p)
                .with_context(|| format!("{}: cannot list", p.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| f.extension().is_some_and(|e| e.eq_ignore_ascii_case("csv")))
                .collect();
            v.sort();
            if v.is_empty() {
                bail!("{}: no .csv files in the directory", p.display());
            }
            files.extend(v);
        } else {
            files.push(p.clone());
        }
    }
    let mut out = Vec::with_capacity(files.len());
    for f in files {
        out.push((f.clone(), read_labelled_csv(&f, set, resolution)?));
    }
    Ok(out)
}

/// Reads one labelled voxel CSV (see [`read_labelled_csvs`]).
pub fn read_labelled_csv(
    path: &Path,
    set: &FeatureSet,
    resolution: f64,
) -> Result<Vec<LabelledVoxel>> {
    let table = read_voxel_table(path, resolution)?;
    let Some(labels) = &table.labels else {
        bail!("{}: no `label` column (1 TR, 0 NTR)", path.display());
    };
    check_features(&table, set, path)?;
    Ok(table
        .voxels()
        .into_iter()
        .zip(labels)
        .map(|((k, v), l)| (k, v, Some(l.label)))
        .collect())
}

/// Reads the voxels of a voxel CSV (labelled or not), checking that it has every feature of
/// `set`.
pub fn read_voxel_csv_features(
    path: &Path,
    set: &FeatureSet,
    resolution: f64,
) -> Result<Vec<(VoxelKey, Voxel)>> {
    let table = read_voxel_table(path, resolution)?;
    check_features(&table, set, path)?;
    Ok(table.voxels())
}

fn read_voxel_table(path: &Path, resolution: f64) -> Result<voxmap::VoxelTable> {
    if !path.exists() {
        bail!("{}: no such file", path.display());
    }
    let table = voxmap::read_voxel_csv(path, resolution)?;
    if table.keys.is_empty() {
        bail!("{}: no voxels", path.display());
    }
    Ok(table)
}

fn check_features(table: &voxmap::VoxelTable, set: &FeatureSet, path: &Path) -> Result<()> {
    let missing: Vec<&str> = set
        .names()
        .iter()
        .filter(|n| !table.features.names().contains(n))
        .map(|n| n.as_str())
        .collect();
    if !missing.is_empty() {
        bail!(
            "{}: missing feature column(s) {}",
            path.display(),
            missing.join(", ")
        );
    }
    Ok(())
}

/// Scores an ensemble's mean p(TR) on the labelled voxels of `samples` at `threshold`.
pub fn score(model: &Ensemble, samples: &[Sample], threshold: f32) -> Result<Scores> {
    Ok(score_with_log_loss(model, samples, threshold)?.0)
}

/// [`score`] and the mean binary cross-entropy (log-loss, nats per labelled voxel, p(TR)
/// clamped to `[1e-7, 1 − 1e-7]`; 0 without labelled voxels) of the same predictions: a
/// threshold-free measure that moves continuously with the predictions.
pub fn score_with_log_loss(
    model: &Ensemble,
    samples: &[Sample],
    threshold: f32,
) -> Result<(Scores, f64)> {
    let mut cm = ConfusionMatrix::default();
    let (mut loss, mut n) = (0.0f64, 0u64);
    for s in samples {
        let p = model.predict(&s.coords, &s.features)?;
        cm = cm.merge(&ConfusionMatrix::from_predictions(
            &p.mean, &s.labels, &s.mask, threshold,
        )?);
        for ((&p, &y), _) in p
            .mean
            .iter()
            .zip(&s.labels)
            .zip(&s.mask)
            .filter(|(_, m)| **m)
        {
            let p = f64::from(p).clamp(1e-7, 1.0 - 1e-7);
            loss -= if y >= 0.5 { p.ln() } else { (1.0 - p).ln() };
            n += 1;
        }
    }
    Ok((cm.into(), if n > 0 { loss / n as f64 } else { 0.0 }))
}

/// Edge of the tiles a map is predicted in, voxels (25.6 m at 0.1 m): a local map or a test
/// scene is usually one tile. Each tile carries the network's receptive radius of context
/// around it ([`tile_with_context`]), so where the tiles fall does not change a prediction.
pub const PREDICT_TILE_VOXELS: i32 = 256;

/// Tiles `voxels` for prediction: one sample per non-empty cube `floor(key / core)` (the
/// tile's *core*), holding the core's voxels and, as context, every voxel within `context`
/// voxels of the core along each axis. Only the core's labelled voxels are in the mask, so
/// every voxel is scored and kept once. Coordinates are relative to a corner that is a
/// multiple of `stride` (the network's [`coarsest_stride`](trav_net::TravNetConfig::coarsest_stride)),
/// so a network whose [`receptive_radius`](trav_net::TravNetConfig::receptive_radius) is at
/// most `context` predicts every core voxel exactly as from the whole map in one pass: no
/// seams at the tile faces. Returns each sample with its rows (indices into `voxels`, in the
/// sample's order) and which of them are the core's. Cores without a label when
/// `need_label` are left out. `core` and `stride` below 1 count as 1, `context` below 0 as 0.
pub fn tile_with_context(
    voxels: &[LabelledVoxel],
    set: &FeatureSet,
    core: i32,
    context: i32,
    stride: i32,
    need_label: bool,
) -> Vec<ContextTile> {
    let names = set.names();
    context_tiles(voxels.iter().map(|(k, _, _)| k), core, context, stride)
        .into_iter()
        .filter_map(|(origin, rows, is_core)| {
            let mut s = Sample {
                coords: Vec::with_capacity(rows.len()),
                features: Vec::with_capacity(rows.len() * names.len()),
                n_features: names.len(),
                labels: Vec::with_capacity(rows.len()),
                mask: Vec::with_capacity(rows.len()),
            };
            for (&i, &c) in rows.iter().zip(&is_core) {
                let (k, v, l) = &voxels[i];
                s.coords
                    .push([k.x - origin[0], k.y - origin[1], k.z - origin[2]]);
                s.features.extend(names.iter().map(|&f| v.feature(f)));
                s.labels.push(f32::from(l.unwrap_or(0)));
                s.mask.push(c && l.is_some());
            }
            (!need_label || s.labelled() > 0).then_some(ContextTile {
                sample: s,
                rows,
                core: is_core,
            })
        })
        .collect()
}

/// One tile of [`tile_with_context`]: the sample (core and context voxels; only labelled core
/// voxels masked), its rows into the tiled voxels, and which rows are the core's.
#[derive(Clone, Debug)]
pub struct ContextTile {
    /// The network input.
    pub sample: Sample,
    /// Index into the tiled voxels of each of the sample's voxels.
    pub rows: Vec<usize>,
    /// Whether each of the sample's voxels belongs to the tile's core.
    pub core: Vec<bool>,
}

/// `(origin, rows, is_core)` of every non-empty core cube, cores in key order, rows in key
/// input order.
fn context_tiles<'a>(
    keys: impl Iterator<Item = &'a VoxelKey> + Clone,
    core: i32,
    context: i32,
    stride: i32,
) -> Vec<([i32; 3], Vec<usize>, Vec<bool>)> {
    let core = core.max(1);
    let stride = stride.max(1);
    // The context, rounded up to whole coarse cells: the origin stays on the stride grid.
    let margin = (context.max(0) + stride - 1) / stride * stride;
    let cores = group_by_cube(keys.clone(), core);
    let mut tiles: BTreeMap<[i32; 3], (Vec<usize>, Vec<bool>)> = cores
        .keys()
        .map(|&c| (c, (Vec::new(), Vec::new())))
        .collect();
    let range = |v: i32| {
        let lo = v.saturating_sub(margin).div_euclid(core);
        let hi = v.saturating_add(margin).div_euclid(core);
        lo..=hi
    };
    for (i, k) in keys.enumerate() {
        let own = [
            k.x.div_euclid(core),
            k.y.div_euclid(core),
            k.z.div_euclid(core),
        ];
        for cx in range(k.x) {
            for cy in range(k.y) {
                for cz in range(k.z) {
                    if let Some((rows, is_core)) = tiles.get_mut(&[cx, cy, cz]) {
                        rows.push(i);
                        is_core.push([cx, cy, cz] == own);
                    }
                }
            }
        }
    }
    tiles
        .into_iter()
        .map(|(c, (rows, is_core))| {
            let origin = [
                (c[0] * core - margin).div_euclid(stride) * stride,
                (c[1] * core - margin).div_euclid(stride) * stride,
                (c[2] * core - margin).div_euclid(stride) * stride,
            ];
            (origin, rows, is_core)
        })
        .collect()
}

/// The context a model's predictions need ([`tile_with_context`]): the largest receptive
/// radius and coarsest stride of its members.
pub fn model_context(model: &Ensemble) -> (i32, i32) {
    networks_context(model.members.iter().map(|m| &m.config))
}

/// The context `(radius, stride)` that serves every one of `networks`: the largest receptive
/// radius and the coarsest stride (`(0, 1)` for none).
pub fn networks_context<'a>(
    networks: impl IntoIterator<Item = &'a trav_net::TravNetConfig>,
) -> (i32, i32) {
    networks.into_iter().fold((0, 1), |(r, s), c| {
        (r.max(c.receptive_radius()), s.max(c.coarsest_stride()))
    })
}

/// p(TR) of every voxel (any keys), in input order, predicted in tiles of `core` voxels with
/// the model's receptive radius of context ([`tile_with_context`]): the same as one pass over
/// all of them.
pub fn predict_voxels(
    model: &Ensemble,
    voxels: &[(VoxelKey, Voxel)],
    set: &FeatureSet,
    core: i32,
) -> Result<Vec<f32>> {
    let (context, stride) = model_context(model);
    let names = set.names();
    let mut out = vec![0.0f32; voxels.len()];
    for (origin, rows, is_core) in
        context_tiles(voxels.iter().map(|(k, _)| k), core, context, stride)
    {
        let coords: Vec<[i32; 3]> = rows
            .iter()
            .map(|&i| {
                let k = voxels[i].0;
                [k.x - origin[0], k.y - origin[1], k.z - origin[2]]
            })
            .collect();
        let features: Vec<f32> = rows
            .iter()
            .flat_map(|&i| names.iter().map(move |&f| voxels[i].1.feature(f)))
            .collect();
        let p = model.predict(&coords, &features)?;
        for ((&i, &c), v) in rows.iter().zip(&is_core).zip(p.mean) {
            if c {
                out[i] = v;
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use voxmap::na::Point3;

    #[test]
    fn tiling_keeps_every_voxel_once_with_relative_coords() {
        let set = FeatureSet::new(vec![FeatureName::HitCount]);
        let mut voxels = Vec::new();
        for x in -40..40 {
            let mut v = Voxel::unobserved(Point3::origin());
            v.hit_count = (x + 100) as u32;
            voxels.push((
                VoxelKey::new(x, 3, -1),
                v,
                (x % 3 == 0).then_some(u8::from(x > 0)),
            ));
        }
        let s = tile(&voxels, &set, 32, 0, false);
        // x in -40..40 touches cubes -2, -1, 0, 1.
        assert_eq!(s.len(), 4);
        assert_eq!(s.iter().map(Sample::len).sum::<usize>(), 80);
        let first = &s[0];
        // Cube -2 spans x -64..-33: voxels -40..-33 at relative 24..31, y 3, z -1 -> 31.
        assert_eq!(first.coords[0], [24, 3, 31]);
        assert_eq!(first.features[0], 60.0);
        assert!(s.iter().all(|c| {
            c.coords
                .iter()
                .all(|p| p.iter().all(|&v| (0..32).contains(&v)))
        }));
        let labelled: usize = s.iter().map(Sample::labelled).sum();
        assert_eq!(labelled, (-40..40).filter(|x| x % 3 == 0).count());
        // Minimum size and label requirements drop cubes.
        assert_eq!(tile(&voxels, &set, 32, 20, true).len(), 2);
    }

    /// A ground plane with tree-like columns, features varying in space.
    fn forest_patch(n: i32) -> Vec<LabelledVoxel> {
        let mut out = Vec::new();
        for x in 0..n {
            for y in 0..n {
                let h = if (x * 7 + y * 3) % 23 == 0 { 12 } else { 1 };
                for z in 0..h {
                    let mut v = Voxel::unobserved(Point3::origin());
                    v.hit_count = (1 + (x * 5 + y * 11 + z * 3) % 17) as u32;
                    v.miss_count = ((x * 3 + y * 7 + z) % 9) as u32;
                    v.intensity_mean = ((x + 2 * y + 5 * z) % 13) as f32 * 0.1;
                    out.push((
                        VoxelKey::new(x - 40, y + 7, z - 3),
                        v,
                        Some(u8::from(h == 1)),
                    ));
                }
            }
        }
        out
    }

    #[test]
    fn context_tiles_keep_every_voxel_once_with_its_context() {
        let voxels = forest_patch(50);
        let set = FeatureSet::new(vec![FeatureName::HitCount, FeatureName::MissCount]);
        let (core, context, stride) = (16, 5, 4);
        let tiles = tile_with_context(&voxels, &set, core, context, stride, false);
        let mut cored = vec![0usize; voxels.len()];
        for t in &tiles {
            assert_eq!(t.rows.len(), t.sample.len());
            // The core cube of the tile: that of its first core voxel.
            let first = t.rows[t.core.iter().position(|&c| c).unwrap()];
            let k = voxels[first].0;
            let c = [
                k.x.div_euclid(core),
                k.y.div_euclid(core),
                k.z.div_euclid(core),
            ];
            // Every voxel within 8 (the context rounded up to the stride) of the core, and
            // no other, in the tile (brute force over all voxels).
            let within = |v: i32, c: i32| v >= c * core - 8 && v < (c + 1) * core + 8;
            let expected: Vec<usize> = (0..voxels.len())
                .filter(|&i| {
                    let k = voxels[i].0;
                    within(k.x, c[0]) && within(k.y, c[1]) && within(k.z, c[2])
                })
                .collect();
            let mut rows = t.rows.clone();
            rows.sort_unstable();
            assert_eq!(rows, expected);
            for ((&i, &is_core), (coord, &m)) in t
                .rows
                .iter()
                .zip(&t.core)
                .zip(t.sample.coords.iter().zip(&t.sample.mask))
            {
                let k = voxels[i].0;
                let own = [
                    k.x.div_euclid(core),
                    k.y.div_euclid(core),
                    k.z.div_euclid(core),
                ];
                assert_eq!(is_core, own == c);
                assert_eq!(m, is_core, "only (labelled) core voxels are scored");
                cored[i] += usize::from(is_core);
                // Relative coordinates on the stride grid: the offset is a multiple of it.
                for (a, b) in [k.x, k.y, k.z].iter().zip(coord) {
                    assert_eq!((a - b).rem_euclid(stride), 0);
                }
            }
        }
        assert!(
            cored.iter().all(|&n| n == 1),
            "every voxel in exactly one core"
        );
    }

    /// The seam test: predictions in small tiles with the receptive radius of context equal
    /// one pass over the whole map; without context they do not (the faces lose it).
    #[test]
    fn where_the_tiles_fall_does_not_change_a_prediction() {
        let set = FeatureSet::new(vec![
            FeatureName::HitCount,
            FeatureName::MissCount,
            FeatureName::IntensityMean,
        ]);
        let config = trav_net::TravNetConfig::new()
            .with_in_features(3)
            .with_base_width(4)
            .with_seed(5);
        let device = trav_net::default_cpu_device();
        let names = feature_names(&set);
        let model = Ensemble {
            members: vec![trav_net::TravModel::untrained(config, names, &device).unwrap()],
        };
        let voxels: Vec<(VoxelKey, Voxel)> = forest_patch(70)
            .into_iter()
            .map(|(k, v, _)| (k, v))
            .collect();
        let whole = predict_voxels(&model, &voxels, &set, 1 << 20).unwrap();
        let tiled = predict_voxels(&model, &voxels, &set, 16).unwrap();
        let worst = whole
            .iter()
            .zip(&tiled)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(worst < 1e-6, "tiled differs from one pass by {worst}");
        // Without context the tile faces see less: the test can tell.
        let (context, stride) = model_context(&model);
        assert_eq!((context, stride), (52, 8));
        let mut seamed = vec![0.0; voxels.len()];
        let with_labels: Vec<LabelledVoxel> = voxels.iter().map(|(k, v)| (*k, *v, None)).collect();
        for t in tile_with_context(&with_labels, &set, 16, 0, stride, false) {
            let p = model
                .predict(&t.sample.coords, &t.sample.features)
                .unwrap()
                .mean;
            for ((&i, &c), v) in t.rows.iter().zip(&t.core).zip(p) {
                if c {
                    seamed[i] = v;
                }
            }
        }
        let seam = whole
            .iter()
            .zip(&seamed)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(
            seam > 100.0 * worst.max(1e-7),
            "no seam without context: {seam}"
        );
    }
}
