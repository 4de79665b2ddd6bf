//! `run`'s outputs: `report.json` (docs/reference/outputs.md) and a self-contained `report.html` (an SVG
//! plot of MCC per cycle, the costmap image and a top view of the TE map, embedded).

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result};
use serde::Serialize;
use trav_net::{ConfusionMatrix, CycleReport, Scores, SelectionCheck};
use voxmap::VoxelKey;

use ograph::OGraph;
pub use trav_pipeline::estimator::prob_color;
use trav_pipeline::frontend::GraphCycle;
pub use trav_pipeline::frontend::SourceErrors;
use trav_pipeline::memory::{GraphSize, ProcessMemory};

/// One training cycle of the online learner, scored on the held-out set.
#[derive(Clone, Debug, Serialize)]
pub struct CycleRow {
    /// Training cycle number (from 0).
    pub cycle: usize,
    /// Data time of the newest graph cycle trained on, seconds since the start.
    pub t_s: f64,
    /// Graph nodes at that time.
    pub nodes: usize,
    /// Samples (cubes) trained on.
    pub train_samples: usize,
    /// Samples kept for replay after the cycle (`online.replay_capacity`).
    pub replay_kept: usize,
    /// Bytes of the samples the cycle trained on (the learner's replay memory).
    pub replay_bytes: usize,
    /// Wall time of the training cycle, seconds.
    pub train_s: f64,
    /// MCC on the held-out set after the cycle.
    pub mcc: f64,
    /// F1 (TR) on the held-out set after the cycle.
    pub f1: f64,
    /// Labelled voxels scored.
    pub n: u64,
    /// Confusion matrix on the held-out set (positive = TR).
    pub confusion: ConfusionMatrix,
    /// Epochs run.
    pub epochs: usize,
    /// Optimiser steps.
    pub steps: usize,
    /// Learning rate of the cycle.
    pub lr: f64,
    /// Last epoch's training loss.
    pub train_loss: f64,
    /// Whether the time budget cut the cycle short.
    pub timed_out: bool,
    /// Graph cycles merged into this training cycle (more than one after an overrun).
    pub merged: usize,
    /// Wall time since the start of the run when the cycle was scored, seconds.
    pub wall_s: f64,
    /// An error that made the cycle fail.
    pub error: Option<String>,
    /// The cycle's held-out predictions by voxel source (simulator test sets only, empty
    /// otherwise): which objects a model gets wrong, cycle by cycle.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub by_source: Vec<SourceErrors>,
    /// `online.selection = "prequential"`: the previous cycle's model checked at the start of
    /// this cycle against the published one on the new samples (absent otherwise).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub check: Option<SelectionCheck>,
}

impl CycleRow {
    /// The row of a learner's cycle report: `scores` on the held-out set, or `None` for a
    /// failed cycle (MCC and F1 NaN, its error kept).
    pub fn new(
        r: &CycleReport,
        t_s: f64,
        nodes: usize,
        scores: Option<&Scores>,
        wall_s: f64,
    ) -> Self {
        Self {
            cycle: r.cycle,
            t_s,
            nodes,
            train_samples: r.samples,
            replay_kept: r.replay_kept,
            replay_bytes: r.replay_bytes,
            train_s: r.seconds,
            mcc: scores.map_or(f64::NAN, |s| s.mcc),
            f1: scores.map_or(f64::NAN, |s| s.f1),
            n: scores.map_or(0, |s| s.n),
            confusion: scores.map(|s| s.confusion).unwrap_or_default(),
            epochs: r.epochs,
            steps: r.steps,
            lr: r.lr,
            train_loss: r.train_loss.unwrap_or(f64::NAN),
            timed_out: r.timed_out,
            merged: r.merged_submissions,
            wall_s,
            error: r.error.clone(),
            by_source: Vec::new(),
            check: r.check.clone(),
        }
    }
}

/// MCC, F1 and the number of voxels scored.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Metrics {
    /// Matthews correlation coefficient.
    pub mcc: f64,
    /// F1 of the TR class.
    pub f1: f64,
    /// Labelled voxels scored.
    pub n: u64,
    /// Confusion matrix (positive = TR).
    pub confusion: ConfusionMatrix,
}

/// A model's scores on one held-out scene.
#[derive(Clone, Debug, Serialize)]
pub struct SceneMetrics {
    /// The scene (as in [`TestInfo::name`]).
    pub scene: String,
    /// Its scores.
    #[serde(flatten)]
    pub metrics: Metrics,
}

/// The held-out test set.
#[derive(Clone, Debug, Serialize)]
pub struct TestInfo {
    /// What the scores are on: `synthetic` (held-out simulator scenes), `recording`
    /// (`--test-recording`), `csv` (`--test-csv`) or `none` (`--no-test`: no scores).
    pub kind: String,
    /// Where it came from.
    pub name: String,
    /// Labelled voxels.
    pub voxels: usize,
    /// Of which TR.
    pub traversable: usize,
    /// Cubes.
    pub cubes: usize,
    /// Wall time to build it, seconds.
    pub build_s: f64,
}

/// `report.json`.
#[derive(Clone, Debug, Serialize)]
pub struct Report {
    /// The data the robot learned from.
    pub source: String,
    /// The compute device the network trained and predicted on (`--device`): `cpu (flex)` or
    /// `wgpu (ADAPTER)`, the adapter as its driver names it.
    pub device: String,
    /// BM × CA strategy.
    pub strategy: String,
    /// Feature set.
    pub features: Vec<String>,
    /// Held-out test set.
    pub test: TestInfo,
    /// Scores of a randomly initialised, untrained model (the reference MCC must beat);
    /// `null` without a test set.
    pub random_model: Option<Metrics>,
    /// The base model the learner started from (strategies bm1-*; `null` for a random start):
    /// where it came from and its scores before any adaptation.
    pub base_model: Option<BaseModelInfo>,
    /// Training cycles.
    pub cycles: Vec<CycleRow>,
    /// Graph cycles (every δt of data time).
    pub graph_cycles: Vec<GraphCycle>,
    /// Memory: the process's peak and final resident set size, the graph's size and budget.
    pub memory: MemorySummary,
    /// Scores of the final model; `null` without a test set.
    pub final_: Option<Metrics>,
    /// The final model's held-out predictions by what occupies each voxel (the ground or an
    /// object kind; simulator test sets only, empty otherwise).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub final_by_source: Vec<SourceErrors>,
    /// The final model's scores on each held-out scene (several test scenes only; `final_` is
    /// over all of them).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub final_by_scene: Vec<SceneMetrics>,
    /// Timings, seconds, and throughput.
    pub timing: serde_json::Value,
    /// Output files and sizes.
    pub outputs: serde_json::Value,
    /// Point-to-point navigation with the learned and the geometric costmap (`None` when
    /// `[nav]` is off).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub navigation: Option<crate::nav::Navigation>,
    /// What produced the report: version, command line, configuration, start, threads.
    pub provenance: Provenance,
}

/// `report.json` `base_model`.
#[derive(Clone, Debug, Serialize)]
pub struct BaseModelInfo {
    /// `--base-model`'s directory, or `builtin` (the crate's built-in base model).
    pub source: String,
    /// Its held-out scores before the first training cycle (`null` without a test set).
    pub scores: Option<Metrics>,
}

/// The memory figures of a run (`report.json` `memory`; per graph cycle in
/// [`GraphCycle::rss_bytes`], [`GraphCycle::peak_rss_bytes`] and [`GraphCycle::graph`]).
#[derive(Clone, Debug, Serialize)]
pub struct MemorySummary {
    /// The process's peak resident set size over the whole run, bytes (Linux `VmHWM` at the
    /// end of the run; `None` elsewhere).
    pub peak_rss_bytes: Option<u64>,
    /// The process's resident set size at the end of the run, bytes (`VmRSS`).
    pub rss_bytes: Option<u64>,
    /// The largest resident set size measured at the end of a graph cycle, bytes.
    pub max_cycle_rss_bytes: Option<u64>,
    /// The final graph's size (bytes in memory and evicted, per node, per square metre).
    pub graph: GraphSize,
    /// The graph's memory budget, bytes (`memory.graph_budget_mb`; `None`: no budget).
    pub graph_budget_bytes: Option<usize>,
}

impl MemorySummary {
    /// The figures now, for the final `graph` and the run's graph cycles.
    pub fn at_end(graph: &OGraph, cycles: &[GraphCycle]) -> Self {
        let process = ProcessMemory::now();
        Self {
            peak_rss_bytes: process.map(|m| m.peak_rss_bytes),
            rss_bytes: process.map(|m| m.rss_bytes),
            max_cycle_rss_bytes: cycles.iter().filter_map(|c| c.rss_bytes).max(),
            graph: GraphSize::of(graph),
            graph_budget_bytes: graph.memory_budget(),
        }
    }
}

/// What produced a report, so that a figure can be traced to its build and settings.
#[derive(Clone, Debug, Serialize)]
pub struct Provenance {
    /// `trav-pipeline` version.
    pub version: String,
    /// The command line, one argument per entry.
    pub command_line: Vec<String>,
    /// Start of the run, UTC, ISO 8601.
    pub started_utc: String,
    /// Start of the run, seconds since the Unix epoch.
    pub started_unix_s: f64,
    /// Threads of the global pool (`--threads`; all cores by default).
    pub threads: usize,
    /// Cores the machine offers this process.
    pub machine_cores: usize,
    /// The complete configuration after `--config` and the flags (`trav-pipeline config` has
    /// every key's meaning).
    pub config: serde_json::Value,
}

impl Provenance {
    /// Everything but the configuration, now.
    pub fn start() -> Self {
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0.0, |d| d.as_secs_f64());
        Self {
            version: env!("CARGO_PKG_VERSION").to_string(),
            command_line: std::env::args().collect(),
            started_utc: iso8601_utc(now),
            started_unix_s: now,
            threads: rayon::current_num_threads(),
            machine_cores: std::thread::available_parallelism().map_or(1, |n| n.get()),
            config: serde_json::Value::Null,
        }
    }

    /// With the configuration `config`.
    pub fn with_config(mut self, config: &impl Serialize) -> Self {
        self.config = serde_json::to_value(config).unwrap_or(serde_json::Value::Null);
        self
    }
}

/// `2026-12-17T23:48:47Z` for Unix seconds `t` (proleptic Gregorian, UTC).
pub fn iso8601_utc(t: f64) -> String {
    let secs = t.floor() as i64;
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // Howard Hinnant's civil_from_days.
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

impl Report {
    /// Writes `report.json` (with `final` as the key of [`Report::final_`]).
    pub fn write_json(&self, path: &Path) -> Result<()> {
        let mut v = serde_json::to_value(self)?;
        if let Some(o) = v.as_object_mut()
            && let Some(f) = o.remove("final_")
        {
            o.insert("final".into(), f);
        }
        let text = serde_json::to_string_pretty(&v)?;
        write_atomic(path, text.as_bytes())
    }
}

/// Writes a file through a temporary file and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    trav_pipeline::durable::write_atomic(path, bytes)
}

/// Standard base64 (RFC 4648, with padding).
pub fn base64(bytes: &[u8]) -> String {
    const A: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut s = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for c in bytes.chunks(3) {
        let b = [c[0], *c.get(1).unwrap_or(&0), *c.get(2).unwrap_or(&0)];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for i in 0..4 {
            if i <= c.len() {
                s.push(A[((n >> (18 - 6 * i)) & 63) as usize] as char);
            } else {
                s.push('=');
            }
        }
    }
    s
}

/// A PNG top view of a TE map: per voxel column the mean p(TR), coloured; the robot in blue.
/// `pixels` per cell side.
pub fn top_view_png(voxels: &[(VoxelKey, f32)], robot: VoxelKey, pixels: u32) -> Result<Vec<u8>> {
    let (mut x0, mut y0, mut x1, mut y1) = (robot.x, robot.y, robot.x, robot.y);
    for (k, _) in voxels {
        x0 = x0.min(k.x);
        y0 = y0.min(k.y);
        x1 = x1.max(k.x);
        y1 = y1.max(k.y);
    }
    let (w, h) = ((x1 - x0 + 1) as usize, (y1 - y0 + 1) as usize);
    let mut sum = vec![(0.0f32, 0u32); w * h];
    for (k, p) in voxels {
        let c = &mut sum[(k.y - y0) as usize * w + (k.x - x0) as usize];
        c.0 += p;
        c.1 += 1;
    }
    let px = pixels.max(1) as usize;
    let (iw, ih) = (w * px, h * px);
    let mut img = vec![0u8; iw * ih * 3];
    for row in 0..ih {
        // Top row = maximum y.
        let cy = h - 1 - row / px;
        for col in 0..iw {
            let cx = col / px;
            let (s, n) = sum[cy * w + cx];
            let mut rgb = if n == 0 {
                [60, 60, 60]
            } else {
                prob_color(s / n as f32)
            };
            let (dx, dy) = (cx as i32 + x0 - robot.x, cy as i32 + y0 - robot.y);
            if dx * dx + dy * dy <= 9 {
                rgb = [0, 170, 255];
            }
            img[(row * iw + col) * 3..(row * iw + col) * 3 + 3].copy_from_slice(&rgb);
        }
    }
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, iw as u32, ih as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut writer = enc.write_header().context("top view PNG")?;
        writer.write_image_data(&img).context("top view PNG")?;
    }
    Ok(out)
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// An SVG line plot of MCC and F1 per training cycle over data time, with the random model's MCC.
pub fn mcc_svg(rows: &[CycleRow], random_mcc: f64) -> String {
    let (w, h, ml, mr, mt, mb) = (640.0, 300.0, 50.0, 20.0, 20.0, 40.0);
    let ok: Vec<&CycleRow> = rows
        .iter()
        .filter(|r| r.error.is_none() && r.mcc.is_finite())
        .collect();
    let t_max = ok.iter().map(|r| r.t_s).fold(1.0f64, f64::max);
    let y_min = ok
        .iter()
        .map(|r| r.mcc)
        .chain([random_mcc, -0.2])
        .filter(|v| v.is_finite())
        .fold(0.0f64, f64::min)
        .max(-1.0);
    let x = |t: f64| ml + (w - ml - mr) * t / t_max;
    let y = |v: f64| mt + (h - mt - mb) * (1.0 - (v - y_min) / (1.0 - y_min));
    let mut s = format!(
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="sans-serif" font-size="11">"#
    );
    let _ = write!(
        s,
        r##"<rect x="{ml}" y="{mt}" width="{}" height="{}" fill="none" stroke="#888"/>"##,
        w - ml - mr,
        h - mt - mb
    );
    let mut v = (y_min * 5.0).ceil() / 5.0;
    while v <= 1.0 + 1e-9 {
        let _ = write!(
            s,
            r##"<line x1="{ml}" x2="{x2}" y1="{yv:.1}" y2="{yv:.1}" stroke="#ddd"/><text x="{tx}" y="{ty:.1}" text-anchor="end">{v:.1}</text>"##,
            x2 = w - mr,
            yv = y(v),
            tx = ml - 4.0,
            ty = y(v) + 4.0
        );
        v += 0.2;
    }
    for i in 0..=4 {
        let t = t_max * f64::from(i) / 4.0;
        let _ = write!(
            s,
            r#"<text x="{:.1}" y="{}" text-anchor="middle">{t:.0}</text>"#,
            x(t),
            h - mb + 15.0
        );
    }
    let _ = write!(
        s,
        r#"<text x="{}" y="{}" text-anchor="middle">data time (s)</text>"#,
        ml + (w - ml - mr) / 2.0,
        h - 6.0
    );
    if random_mcc.is_finite() {
        let _ = write!(
            s,
            r##"<line x1="{ml}" x2="{x2}" y1="{yv:.1}" y2="{yv:.1}" stroke="#999" stroke-dasharray="4 3"/><text x="{tx}" y="{ty:.1}" fill="#777">random model</text>"##,
            x2 = w - mr,
            yv = y(random_mcc),
            tx = ml + 4.0,
            ty = y(random_mcc) - 3.0
        );
    }
    for (name, color, get) in [
        (
            "MCC",
            "#1f5fbf",
            (|r: &CycleRow| r.mcc) as fn(&CycleRow) -> f64,
        ),
        ("F1", "#e08a1e", |r: &CycleRow| r.f1),
    ] {
        let pts: Vec<String> = ok
            .iter()
            .filter(|r| get(r).is_finite())
            .map(|r| format!("{:.1},{:.1}", x(r.t_s), y(get(r))))
            .collect();
        let _ = write!(
            s,
            r#"<polyline fill="none" stroke="{color}" stroke-width="2" points="{}"/>"#,
            pts.join(" ")
        );
        for p in &pts {
            let (px, py) = p.split_once(',').unwrap_or(("0", "0"));
            let _ = write!(s, r#"<circle cx="{px}" cy="{py}" r="3" fill="{color}"/>"#);
        }
        let ly = if name == "MCC" { mt + 14.0 } else { mt + 28.0 };
        let _ = write!(
            s,
            r#"<text x="{}" y="{ly}" fill="{color}">{name}</text>"#,
            w - mr - 40.0
        );
    }
    s.push_str("</svg>");
    s
}

/// The self-contained HTML report.
pub fn html(report: &Report, costmap_png: &[u8], top_view: &[u8]) -> String {
    let mut h = String::new();
    let f = |v: f64| {
        if v.is_finite() {
            format!("{v:.3}")
        } else {
            "–".into()
        }
    };
    let _ = write!(
        h,
        r#"<!DOCTYPE html><html><head><meta charset="utf-8"><title>trav-pipeline run</title>
<style>body{{font-family:sans-serif;margin:2em;max-width:1000px}}table{{border-collapse:collapse}}td,th{{border:1px solid #ccc;padding:2px 8px;text-align:right}}th{{background:#f3f3f3}}img{{image-rendering:pixelated;border:1px solid #ccc;max-width:100%}}</style></head><body>
<h1>trav-pipeline run</h1>
<p>Data: {}<br>Strategy: {} · features: {}<br>Held-out test set: {} ({} labelled voxels, {} TR, {} cubes)</p>
<h2>Final: MCC {} · F1 {} (random model: MCC {})</h2>
<h3>MCC per training cycle on the held-out set</h3>
{}
<h3>Costmap around the final robot pose</h3>
<p><img alt="costmap" src="data:image/png;base64,{}"><br>green: traversable (darker = costlier), blue: virtual, red: lethal, grey: unknown, yellow: robot.</p>
<h3>Top view of the TE map (mean p(TR) per column)</h3>
<p><img alt="TE map" src="data:image/png;base64,{}"><br>red: p(TR) = 0, green: p(TR) = 1, dark grey: no voxel, blue: robot.</p>
<h3>Training cycles</h3><table><tr><th>cycle</th><th>t (s)</th><th>nodes</th><th>samples</th><th>train (s)</th><th>epochs</th><th>steps</th><th>merged</th><th>MCC</th><th>F1</th></tr>"#,
        esc(&report.source),
        esc(&report.strategy),
        esc(&report.features.join(", ")),
        esc(&report.test.name),
        report.test.voxels,
        report.test.traversable,
        report.test.cubes,
        f(report.final_.map_or(f64::NAN, |m| m.mcc)),
        f(report.final_.map_or(f64::NAN, |m| m.f1)),
        f(report.random_model.map_or(f64::NAN, |m| m.mcc)),
        mcc_svg(
            &report.cycles,
            report.random_model.map_or(f64::NAN, |m| m.mcc)
        ),
        base64(costmap_png),
        base64(top_view),
    );
    for r in &report.cycles {
        let _ = write!(
            h,
            "<tr><td>{}</td><td>{:.0}</td><td>{}</td><td>{}</td><td>{:.1}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            r.cycle,
            r.t_s,
            r.nodes,
            r.train_samples,
            r.train_s,
            r.epochs,
            r.steps,
            r.merged,
            r.error.as_deref().map_or_else(|| f(r.mcc), esc),
            f(r.f1)
        );
    }
    h.push_str("</table>");
    if report
        .graph_cycles
        .iter()
        .any(|g| g.label_quality.is_some() || g.prequential.is_some())
    {
        h.push_str(
            "<h3>Graph cycles: online validation and label quality</h3>\
             <p>Online MCC: the newest model on the self-supervised labels of the cycle's new \
             nodes, before training on them. Label columns: the self-supervised labels of the \
             graph's voxels with returns against the ground truth of the training data.</p>\
             <table><tr><th>graph cycle</th><th>t (s)</th><th>nodes</th><th>online MCC \
             (model cycle)</th><th>TR: truth TR</th><th>TR: truth NTR</th><th>NTR: truth TR</th>\
             <th>NTR: truth NTR</th><th>no truth (TR / NTR)</th><th>free space (TR / NTR)</th>\
             <th>label MCC</th></tr>",
        );
        for g in &report.graph_cycles {
            let online = g.prequential.as_ref().map_or_else(
                || "–".to_string(),
                |p| format!("{} ({})", f(p.mcc), p.model_cycle),
            );
            let _ = write!(
                h,
                "<tr><td>{}</td><td>{:.0}</td><td>{}</td><td>{}</td>",
                g.cycle, g.t_s, g.nodes, online
            );
            match &g.label_quality {
                Some(q) => {
                    let _ = write!(
                        h,
                        "<td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{} / {}</td><td>{} / {}</td><td>{}</td></tr>",
                        q.tr_tr,
                        q.tr_ntr,
                        q.ntr_tr,
                        q.ntr_ntr,
                        q.tr_none,
                        q.ntr_none,
                        q.tr_free,
                        q.ntr_free,
                        f(q.mcc)
                    );
                }
                None => h.push_str("<td colspan=\"7\">no ground truth</td></tr>"),
            }
        }
        h.push_str("</table>");
    }
    if !report.final_by_scene.is_empty() {
        h.push_str(
            "<h3>Final model by held-out scene</h3><table><tr><th>scene</th><th>MCC</th>\
             <th>F1</th><th>voxels</th></tr>",
        );
        for s in &report.final_by_scene {
            let _ = write!(
                h,
                "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
                esc(&s.scene),
                f(s.metrics.mcc),
                f(s.metrics.f1),
                s.metrics.n
            );
        }
        h.push_str("</table>");
    }
    if !report.final_by_source.is_empty() {
        h.push_str(
            "<h3>Final model by source</h3><p>Held-out voxels by what occupies them in the \
             simulator and their true class.</p><table><tr><th>source</th><th>truth</th>\
             <th>voxels</th><th>predicted TR</th><th>errors</th></tr>",
        );
        for e in &report.final_by_source {
            let _ = write!(
                h,
                "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
                esc(&e.source),
                e.truth,
                e.voxels,
                e.tr,
                e.errors()
            );
        }
        h.push_str("</table>");
    }
    if let Some(n) = &report.navigation {
        h.push_str(&n.html());
    }
    h.push_str("<h3>Timing (s)</h3><table>");
    if let Some(o) = report.timing.as_object() {
        for (k, v) in o {
            let _ = write!(
                h,
                "<tr><th>{}</th><td>{}</td></tr>",
                esc(k),
                esc(&v.to_string())
            );
        }
    }
    h.push_str("</table></body></html>\n");
    h
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn source_errors_count_each_source_and_class() {
        let rows = [
            ("trunk", 0, true),
            ("ground", 1, true),
            ("trunk", 0, false),
            ("trunk", 0, true),
            ("ground", 1, false),
            ("bush", 1, true),
        ];
        let t = SourceErrors::tally(rows);
        let got: Vec<_> = t
            .iter()
            .map(|e| {
                (
                    e.source.as_str(),
                    e.truth.as_str(),
                    e.voxels,
                    e.tr,
                    e.errors(),
                )
            })
            .collect();
        assert_eq!(
            got,
            [
                ("bush", "TR", 1, 1, 0),
                ("ground", "TR", 2, 1, 1),
                ("trunk", "NTR", 3, 2, 2),
            ]
        );
    }

    #[test]
    fn iso8601_matches_known_dates() {
        // `date -u -d @T +%FT%TZ`.
        for (t, want) in [
            (0.0, "1970-01-01T00:00:00Z"),
            (951_782_400.0, "2000-02-29T00:00:00Z"),
            (1_700_000_000.5, "2023-11-14T22:13:20Z"),
            (1_798_156_127.0, "2026-12-24T23:48:47Z"),
            (-86_400.0, "1969-12-31T00:00:00Z"),
        ] {
            assert_eq!(iso8601_utc(t), want, "{t}");
        }
    }

    #[test]
    fn base64_matches_rfc4648_vectors() {
        for (i, o) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ] {
            assert_eq!(base64(i.as_bytes()), o);
        }
    }

    #[test]
    fn top_view_is_a_png_of_the_map_extent() {
        let v = vec![(VoxelKey::new(0, 0, 0), 1.0), (VoxelKey::new(9, 4, 2), 0.0)];
        let png = top_view_png(&v, VoxelKey::new(0, 0, 0), 2).unwrap();
        assert_eq!(&png[1..4], b"PNG");
        // IHDR width and height: 10 x 5 cells at 2 px.
        assert_eq!(u32::from_be_bytes(png[16..20].try_into().unwrap()), 20);
        assert_eq!(u32::from_be_bytes(png[20..24].try_into().unwrap()), 10);
    }
}
