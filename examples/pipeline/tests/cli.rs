//! The command line (docs/reference/cli.md), end to end on hand-written recordings.
#![allow(clippy::unwrap_used, missing_docs)]

use crate::common::{TINY, assert_fails_with, bin, read_json, run_ok, write_recording, write_tiny};

#[test]
fn map_writes_the_voxel_csv() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    write_recording(&rec);
    let out = dir.path().join("map.csv");
    let o = bin()
        .args(["map", "--recording"])
        .arg(&rec)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let table = voxmap::read_voxel_csv(&out, 0.1).unwrap();
    assert!(table.keys.len() > 100);
    let hits = table
        .features
        .names()
        .iter()
        .position(|f| *f == voxmap::FeatureName::HitCount)
        .unwrap();
    let c = table.features.len();
    // Every wall voxel (x index 30) has hits, and twice as many as one sweep gives.
    let wall: Vec<usize> = (0..table.keys.len())
        .filter(|&r| table.keys[r].x == 30)
        .collect();
    assert!(!wall.is_empty());
    let total_hits: f32 = wall.iter().map(|&r| table.values[r * c + hits]).sum();
    assert_eq!(total_hits, 200.0);

    // With --labels only the labelled voxels remain, with their labels.
    let out2 = dir.path().join("labelled.csv");
    let o = bin()
        .args(["map", "--labels", "--recording"])
        .arg(&rec)
        .arg("--out")
        .arg(&out2)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let t = voxmap::read_voxel_csv(&out2, 0.1).unwrap();
    let labels: Vec<u8> = t.labels.unwrap().iter().map(|l| l.label).collect();
    assert_eq!(t.keys.len(), 2);
    assert_eq!(labels, vec![1, 0]);
}

#[test]
fn bench_map_prints_one_json_line() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    write_recording(&rec);
    let o = bin()
        .args([
            "bench",
            "map",
            "--layers",
            "occupancy",
            "--threads",
            "1",
            "--recording",
        ])
        .arg(&rec)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8(o.stdout).unwrap();
    assert_eq!(text.lines().count(), 1);
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(v["rays"], 200);
    assert!(v["rays_per_s"].as_f64().unwrap() > 0.0);
    assert!(v["voxels"].as_u64().unwrap() > 0);
}

#[test]
fn bad_input_is_one_line_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    write_recording(&rec);
    let out = dir.path().join("o.csv");
    let out = out.to_str().unwrap();
    let r = rec.to_str().unwrap();
    assert_fails_with(
        &["map", "--recording", "/no/such/dir", "--out", out],
        "/no/such/dir",
    );
    assert_fails_with(&["map", "--bogus"], "--bogus");
    assert_fails_with(
        &["map", "--recording", r, "--out", out, "--max-range=-3"],
        "max_range",
    );
    // A corrupt scan, a bad pose file, a bad collision flag.
    std::fs::write(
        rec.join("scans/000001.ply"),
        b"ply\nformat binary_little_endian 1.0\nelement vertex 10\nproperty double x\nend_header\n",
    )
    .unwrap();
    assert_fails_with(&["map", "--recording", r, "--out", out], "000001.ply");
    write_recording(&rec);
    std::fs::write(
        rec.join("poses.tum"),
        "1 0 0 0 0 0 0 1\n0.5 0 0 0 0 0 0 1\n",
    )
    .unwrap();
    assert_fails_with(&["map", "--recording", r, "--out", out], "poses.tum");
    write_recording(&rec);
    std::fs::write(rec.join("collisions.csv"), "time,state\n1,stuck\n").unwrap();
    assert_fails_with(&["map", "--recording", r, "--out", out], "collisions.csv");
    write_recording(&rec);
    std::fs::write(rec.join("recording.toml"), "format_version = 1\n").unwrap();
    assert_fails_with(&["map", "--recording", r, "--out", out], "recording.toml");
}

/// The online runs train against the clock: run them one at a time so that they do not starve
/// each other of the CPU.
static ONLINE: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn online_lock() -> std::sync::MutexGuard<'static, ()> {
    ONLINE.lock().unwrap_or_else(|e| e.into_inner())
}

#[test]
fn simulate_map_train_eval_costmap_happy_path() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = write_tiny(dir.path());
    let rec = dir.path().join("rec");
    let (c, r) = (cfg.to_str().unwrap(), rec.to_str().unwrap());
    run_ok(&[
        "simulate",
        "--scene",
        "sparse",
        "--seed",
        "2",
        "--minutes",
        "0.2",
        "--config",
        c,
        "--out",
        r,
    ]);
    for f in [
        "recording.toml",
        "poses.tum",
        "collisions.csv",
        "labels.csv",
        "scans/000000.ply",
    ] {
        assert!(rec.join(f).exists(), "{f}");
    }
    let csv = dir.path().join("labelled.csv");
    run_ok(&[
        "map",
        "--labels",
        "--recording",
        r,
        "--out",
        csv.to_str().unwrap(),
    ]);
    let model = dir.path().join("model");
    let m = model.to_str().unwrap();
    run_ok(&[
        "train",
        "--data",
        csv.to_str().unwrap(),
        "--epochs",
        "2",
        "--base-width",
        "4",
        "--levels",
        "2",
        "--out",
        m,
    ]);
    assert!(model.join("checkpoint.json").exists());
    let text = run_ok(&["eval", "--model", m, "--data", csv.to_str().unwrap()]);
    assert_eq!(text.lines().count(), 1);
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let table = voxmap::read_voxel_csv(&csv, 0.1).unwrap();
    assert_eq!(v["n"].as_u64().unwrap() as usize, table.keys.len());
    let mcc = v["mcc"].as_f64().unwrap();
    assert!((-1.0..=1.0).contains(&mcc) && (0.0..=1.0).contains(&v["f1"].as_f64().unwrap()));
    // The log-loss is the mean cross-entropy of `predict`'s p(TR) (every row) against the
    // file's labels, computed here from the two files.
    let every = dir.path().join("every.csv");
    run_ok(&[
        "predict",
        "--model",
        m,
        "--data",
        csv.to_str().unwrap(),
        "--all-voxels",
        "--out",
        every.to_str().unwrap(),
    ]);
    let label_of: std::collections::HashMap<voxmap::VoxelKey, u8> = table
        .keys
        .iter()
        .zip(table.labels.as_ref().unwrap())
        .map(|(k, l)| (*k, l.label))
        .collect();
    let predicted = costmap::read_te_cloud_csv(&every).unwrap();
    assert_eq!(predicted.len(), table.keys.len());
    let cross_entropy: f64 = predicted
        .iter()
        .map(|p| {
            let y = label_of[&voxmap::VoxelKey::from_point(&p.position, 0.1)];
            let q = f64::from(p.prob).clamp(1e-7, 1.0 - 1e-7);
            if y == 1 { -q.ln() } else { -(1.0 - q).ln() }
        })
        .sum::<f64>()
        / predicted.len() as f64;
    let log_loss = v["log_loss"].as_f64().unwrap();
    // The TE cloud's p(TR) is written to 6 decimals.
    assert!(
        (log_loss - cross_entropy).abs() < 1e-4 * (1.0 + cross_entropy),
        "eval's log-loss {log_loss}, from predict's output {cross_entropy}"
    );

    // `predict`: the TE cloud of the map's voxels with returns (every row with --all-voxels),
    // p(TR) in [0, 1], which `costmap` reads.
    let c = table.features.len();
    let col = |name: &str| {
        table
            .features
            .names()
            .iter()
            .position(|n| n.as_str() == name)
            .unwrap()
    };
    let (samples, secondary) = (col("mean_count"), col("secondary_sample_count"));
    let with_returns = (0..table.keys.len())
        .filter(|&i| table.values[i * c + samples] > 0.0 || table.values[i * c + secondary] > 0.0)
        .count();
    assert!(with_returns > 0);
    let te_pred = dir.path().join("pred.csv");
    run_ok(&[
        "predict",
        "--model",
        m,
        "--data",
        csv.to_str().unwrap(),
        "--out",
        te_pred.to_str().unwrap(),
    ]);
    let points = costmap::read_te_cloud_csv(&te_pred).unwrap();
    assert_eq!(points.len(), with_returns);
    assert!(points.iter().all(|p| (0.0..=1.0).contains(&p.prob)));
    let all = dir.path().join("all.ply");
    run_ok(&[
        "predict",
        "--model",
        m,
        "--recording",
        r,
        "--all-voxels",
        "--out",
        all.to_str().unwrap(),
    ]);
    assert!(std::fs::read(&all).unwrap().starts_with(b"ply\n"));
    let cm_pred = dir.path().join("cm-pred");
    run_ok(&[
        "costmap",
        "--te-cloud",
        te_pred.to_str().unwrap(),
        "--robot",
        "0,0,0",
        "--out",
        cm_pred.to_str().unwrap(),
    ]);
    assert!(cm_pred.join("costmap.png").exists());

    // A TE cloud: flat traversable ground and one lethal post at x = 1 m.
    let te = dir.path().join("te.csv");
    let mut s = String::from("x,y,z,prob\n");
    for i in -20..20 {
        for j in -20..20 {
            s.push_str(&format!(
                "{},{},-0.25,0.9\n",
                0.1 * i as f64 + 0.05,
                0.1 * j as f64 + 0.05
            ));
        }
    }
    for k in 0..8 {
        s.push_str(&format!("1.05,0.05,{},0.05\n", -0.15 + 0.1 * k as f64));
    }
    std::fs::write(&te, s).unwrap();
    let out = dir.path().join("cm");
    run_ok(&[
        "costmap",
        "--te-cloud",
        te.to_str().unwrap(),
        "--robot",
        "0,0,0",
        "--out",
        out.to_str().unwrap(),
    ]);
    for f in ["costmap.png", "costmap.pgm", "costmap.yaml", "costmap.npy"] {
        assert!(out.join(f).exists(), "{f}");
    }
    // The npy grid: 100 x 100 float32 cells; the post's cell is lethal, the robot's cell finite.
    let npy = std::fs::read(out.join("costmap.npy")).unwrap();
    let header_len = u16::from_le_bytes([npy[8], npy[9]]) as usize;
    let data = &npy[10 + header_len..];
    assert_eq!(data.len(), 100 * 100 * 4);
    let cell = |col: usize, row: usize| {
        f32::from_le_bytes(
            data[(row * 100 + col) * 4..(row * 100 + col) * 4 + 4]
                .try_into()
                .unwrap(),
        )
    };
    assert!(cell(60, 50).is_infinite());
    assert!(cell(50, 50).is_finite());
}

#[test]
fn bench_conv_prints_one_json_line() {
    let text = run_ok(&[
        "bench",
        "conv",
        "--case",
        "plane",
        "--n",
        "300",
        "--cin",
        "4",
        "--cout",
        "4",
        "--threads",
        "1",
    ]);
    assert_eq!(text.lines().count(), 1);
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(v["case"], "plane");
    assert_eq!(v["n"], 300);
    for k in [
        "pairs",
        "generic_fwd_ms",
        "generic_fwd_bwd_ms",
        "fast_fwd_ms",
        "fast_fwd_bwd_ms",
    ] {
        assert!(v[k].as_f64().unwrap() > 0.0, "{k}");
    }
}

fn check_report_schema(v: &serde_json::Value) {
    let cycles = v["cycles"].as_array().unwrap();
    assert!(!cycles.is_empty(), "{v}");
    for c in cycles {
        for k in ["t_s", "nodes", "train_samples", "train_s", "mcc", "f1"] {
            assert!(c[k].is_number(), "cycle field {k}: {c}");
        }
    }
    for k in ["mcc", "f1"] {
        assert!(v["final"][k].is_number(), "final {k}");
    }
    assert!(v["timing"].is_object());
    assert!(v["timing"]["wall_s"].as_f64().unwrap() > 0.0);
}

#[test]
fn run_end_to_end_beats_a_random_model() {
    let _serial = online_lock();
    let dir = tempfile::tempdir().unwrap();
    let cfg = write_tiny(dir.path());
    let out = dir.path().join("out");
    run_ok(&[
        "run",
        "--quiet",
        "--scene",
        "dense",
        "--seed",
        "1",
        "--minutes",
        "0.5",
        "--test-scenes",
        "2",
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    for f in [
        "report.json",
        "report.html",
        "te_cloud.ply",
        "costmap.png",
        "costmap.pgm",
        "costmap.yaml",
        "costmap.npy",
        "graph.og",
        "model",
    ] {
        assert!(out.join(f).exists(), "{f}");
    }
    let v = read_json(&out.join("report.json"));
    check_report_schema(&v);
    assert_eq!(v["device"], "cpu (flex)");
    assert_eq!(v["graph_cycles"].as_array().unwrap().len(), 3);
    // Two held-out scenes (seeds 1001, 1002), scored together: the final confusion matrix is
    // the sum of the scenes', the final MCC the formula's on it, and every scored voxel has a
    // source in the by-source tallies.
    let scenes = v["final_by_scene"].as_array().unwrap();
    assert_eq!(scenes.len(), 2);
    for (s, seed) in scenes.iter().zip(["seed 1001", "seed 1002"]) {
        assert!(s["scene"].as_str().unwrap().contains(seed), "{s}");
        assert!(v["test"]["name"].as_str().unwrap().contains(seed));
    }
    let count = |c: &serde_json::Value, k: &str| c[k].as_u64().unwrap() as f64;
    let pooled: Vec<f64> = [
        "true_positive",
        "true_negative",
        "false_positive",
        "false_negative",
    ]
    .iter()
    .map(|k| scenes.iter().map(|s| count(&s["confusion"], k)).sum())
    .collect();
    let fin = &v["final"]["confusion"];
    for (k, p) in [
        "true_positive",
        "true_negative",
        "false_positive",
        "false_negative",
    ]
    .iter()
    .zip(&pooled)
    {
        assert_eq!(count(fin, k), *p, "final confusion {k}");
    }
    let [tp, tn, fp, fn_] = [pooled[0], pooled[1], pooled[2], pooled[3]];
    let den = ((tp + fp) * (tp + fn_) * (tn + fp) * (tn + fn_)).sqrt();
    let want = if den > 0.0 {
        (tp * tn - fp * fn_) / den
    } else {
        0.0
    };
    let got = v["final"]["mcc"].as_f64().unwrap();
    assert!((got - want).abs() < 1e-9, "final MCC {got} vs {want}");
    let tallied: u64 = v["final_by_source"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["voxels"].as_u64().unwrap())
        .sum();
    assert_eq!(tallied, v["final"]["n"].as_u64().unwrap());
    // So does each cycle's tally, over its own predictions.
    for c in v["cycles"].as_array().unwrap() {
        let by = c["by_source"].as_array().unwrap();
        let voxels: u64 = by.iter().map(|e| e["voxels"].as_u64().unwrap()).sum();
        let tr: u64 = by.iter().map(|e| e["tr"].as_u64().unwrap()).sum();
        let conf = &c["confusion"];
        assert_eq!(voxels, c["n"].as_u64().unwrap(), "cycle {c}");
        assert_eq!(
            tr as f64,
            count(conf, "true_positive") + count(conf, "false_positive"),
            "cycle {c}"
        );
    }
    // The self-supervised labels against the simulator's ground truth: the robot box labels
    // the ground it drove over, so TR labels fall on TR truth far more often than on NTR.
    let q = &v["graph_cycles"][2]["label_quality"];
    let (tr_tr, tr_ntr) = (q["tr_tr"].as_u64().unwrap(), q["tr_ntr"].as_u64().unwrap());
    assert!(tr_tr > 10 * tr_ntr.max(1), "label quality {q}");
    let mcc = v["final"]["mcc"].as_f64().unwrap();
    let random = v["random_model"]["mcc"].as_f64().unwrap();
    // Training is time-budgeted and runs beside the simulator, so how many steps each cycle gets
    // depends on the machine. The learned model must beat a random guess (MCC 0) and the
    // untrained network at its best held-out cycle; the final model is reported as well.
    let best = v["cycles"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|c| c["mcc"].as_f64())
        .fold(f64::NEG_INFINITY, f64::max);
    assert!((-1.0..=1.0).contains(&mcc), "final MCC {mcc}");
    // The final model is the newest published one: the same scores on the same held-out set
    // as the last cycle that published (a stale or untrained final model would differ).
    let last = v["cycles"]
        .as_array()
        .unwrap()
        .iter()
        .rev()
        .find_map(|c| c["mcc"].as_f64())
        .unwrap();
    assert!(
        (mcc - last).abs() < 1e-9,
        "final MCC {mcc} vs last cycle {last}"
    );
    assert_eq!(
        v["final"]["confusion"],
        v["cycles"]
            .as_array()
            .unwrap()
            .iter()
            .rev()
            .find(|c| c["mcc"].is_f64())
            .unwrap()["confusion"]
    );
    assert!(
        best > 0.0 && best > random,
        "best cycle MCC {best} (final {mcc}) should beat a random guess and the untrained model ({random})"
    );
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(html.contains("<svg") && html.matches("data:image/png;base64,").count() == 2);
    // The checkpoint loads and scores the same held-out set.
    let ply = std::fs::read(out.join("te_cloud.ply")).unwrap();
    assert!(ply.starts_with(b"ply\nformat binary_little_endian 1.0\n"));
}

#[test]
fn run_on_a_recording_follows_the_in_process_path() {
    let _serial = online_lock();
    let dir = tempfile::tempdir().unwrap();
    let cfg = write_tiny(dir.path());
    let c = cfg.to_str().unwrap();
    let rec = dir.path().join("rec");
    let r = rec.to_str().unwrap();
    run_ok(&[
        "simulate",
        "--scene",
        "dense",
        "--seed",
        "4",
        "--minutes",
        "0.35",
        "--config",
        c,
        "--out",
        r,
    ]);
    let csv = dir.path().join("test.csv");
    run_ok(&[
        "map",
        "--labels",
        "--recording",
        r,
        "--out",
        csv.to_str().unwrap(),
    ]);
    let t = csv.to_str().unwrap();
    let a = dir.path().join("a");
    let b = dir.path().join("b");
    run_ok(&[
        "run",
        "--quiet",
        "--scene",
        "dense",
        "--seed",
        "4",
        "--minutes",
        "0.35",
        "--test-csv",
        t,
        "--config",
        c,
        "--out",
        a.to_str().unwrap(),
    ]);
    run_ok(&[
        "run",
        "--quiet",
        "--recording",
        r,
        "--test-csv",
        t,
        "--config",
        c,
        "--out",
        b.to_str().unwrap(),
    ]);
    let (va, vb) = (
        read_json(&a.join("report.json")),
        read_json(&b.join("report.json")),
    );
    let path = |v: &serde_json::Value| -> Vec<(u64, u64, u64)> {
        v["graph_cycles"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| {
                (
                    c["cycle"].as_u64().unwrap(),
                    c["nodes"].as_u64().unwrap(),
                    (c["t_s"].as_f64().unwrap() * 10.0).round() as u64,
                )
            })
            .collect()
    };
    assert_eq!(path(&va).len(), 3, "{va}");
    assert_eq!(path(&va), path(&vb));
    let voxels = |v: &serde_json::Value| -> Vec<f64> {
        v["graph_cycles"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c["voxels"].as_f64().unwrap())
            .collect()
    };
    for (x, y) in voxels(&va).iter().zip(voxels(&vb)) {
        assert!((x - y).abs() <= 0.01 * x, "graph voxels {x} vs {y}");
    }
}

#[test]
fn bad_commands_are_one_line_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let out = d.join("o");
    let o = out.to_str().unwrap();
    assert_fails_with(&["run", "--strategy", "bm2-ca0", "--out", o], "bm2-ca0");
    // A bm1 strategy without --base-model starts from the built-in model, which does not
    // fit a network of another width: refused before any work.
    let tiny = write_tiny(d);
    assert_fails_with(
        &[
            "run",
            "--strategy",
            "bm1-ca0",
            "--config",
            tiny.to_str().unwrap(),
            "--out",
            o,
        ],
        "the built-in base model does not fit this configuration (its network has base width 8",
    );
    assert_fails_with(
        &["run", "--recording", "/no/such/rec", "--out", o],
        "/no/such/rec",
    );
    assert_fails_with(
        &["run", "--base-model", "/no/such/model", "--out", o],
        "/no/such/model",
    );
    assert_fails_with(
        &["run", "--test-csv", "/no/such.csv", "--test-seed", "3"],
        "--test-seed",
    );
    assert_fails_with(&["run", "--minutes=-1"], "minutes");
    assert_fails_with(&["run", "--test-scenes", "0", "--out", o], "--test-scenes");
    assert_fails_with(
        &["run", "--test-csv", "/no/such.csv", "--test-scenes", "2"],
        "--test-scenes",
    );
    let bad_cfg = d.join("bad.toml");
    std::fs::write(&bad_cfg, "[sim]\nbogus = 3\n").unwrap();
    assert_fails_with(
        &["run", "--config", bad_cfg.to_str().unwrap(), "--out", o],
        "bad.toml",
    );
    assert_fails_with(
        &[
            "simulate",
            "--scene",
            "jungle",
            "--seed",
            "1",
            "--minutes",
            "1",
            "--out",
            o,
        ],
        "jungle",
    );
    assert_fails_with(
        &[
            "simulate",
            "--scene",
            "dense",
            "--seed",
            "1",
            "--minutes",
            "0",
            "--out",
            o,
        ],
        "minutes",
    );
    assert_fails_with(
        &["train", "--data", "/no/such.csv", "--out", o],
        "/no/such.csv",
    );
    let unlabelled = d.join("u.csv");
    std::fs::write(&unlabelled, "x,y,z,hit_count\n0.05,0.05,0.05,3\n").unwrap();
    let u = unlabelled.to_str().unwrap();
    assert_fails_with(&["train", "--data", u, "--out", o], "label");
    let no_feature = d.join("nf.csv");
    std::fs::write(&no_feature, "x,y,z,label,hit_count\n0.05,0.05,0.05,1,3\n").unwrap();
    assert_fails_with(
        &["train", "--data", no_feature.to_str().unwrap(), "--out", o],
        "permeability",
    );
    assert_fails_with(
        &["eval", "--model", "/no/such/model", "--data", u],
        "/no/such/model",
    );
    let empty_model = d.join("m");
    std::fs::create_dir_all(&empty_model).unwrap();
    assert_fails_with(
        &[
            "eval",
            "--model",
            empty_model.to_str().unwrap(),
            "--data",
            u,
        ],
        "checkpoint.json",
    );
    assert_fails_with(
        &[
            "costmap",
            "--te-cloud",
            "/no/such.csv",
            "--robot",
            "0,0,0",
            "--out",
            o,
        ],
        "/no/such.csv",
    );
    assert_fails_with(
        &["costmap", "--te-cloud", u, "--robot", "0,0", "--out", o],
        "x,y,z",
    );
    let bad_te = d.join("te.csv");
    std::fs::write(&bad_te, "x,y,z,prob\n0,0,0,1.5\n").unwrap();
    assert_fails_with(
        &[
            "costmap",
            "--te-cloud",
            bad_te.to_str().unwrap(),
            "--robot",
            "0,0,0",
            "--out",
            o,
        ],
        "te.csv",
    );
    assert_fails_with(&["bench", "conv", "--case", "cube"], "cube");
    assert_fails_with(
        &["bench", "conv", "--case", "dense", "--n", "0"],
        "must be positive",
    );
}

#[test]
fn the_default_start_is_the_builtin_base_model_where_it_fits() {
    let _serial = online_lock();
    let dir = tempfile::tempdir().unwrap();
    // TINY without its narrower network (so the built-in model fits), and no training cycle:
    // the final model is the one the run started from.
    let fits = dir.path().join("fits.toml");
    let text = TINY.split("[net]").next().unwrap();
    std::fs::write(
        &fits,
        text.replace("min_samples = 2", "min_samples = 100000000"),
    )
    .unwrap();
    // 0.2 minutes with `config` into `dir/name`: the report and stderr.
    let run = |config: &std::path::Path, name: &str| {
        let out = dir.path().join(name);
        let o = bin()
            .args(["run", "--minutes", "0.2", "--config"])
            .arg(config)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr).into_owned();
        assert!(o.status.success(), "{err}");
        (read_json(&out.join("report.json")), err, out)
    };
    let (r, _, out) = run(&fits, "builtin");
    assert_eq!(r["strategy"], "bm1-ca1");
    assert_eq!(r["base_model"]["source"], "builtin");
    assert_eq!(r["cycles"].as_array().unwrap().len(), 0);
    // Scored before the run and, as the final model, after it: the same figures.
    assert_eq!(r["base_model"]["scores"], r["final"]);
    assert!(r["final"]["n"].as_u64().unwrap() > 0);
    assert_ne!(r["final"]["confusion"], r["random_model"]["confusion"]);
    let saved = read_json(&out.join("model/checkpoint.json"));
    assert_eq!(saved["metadata"]["note"], "offline");
    assert_eq!(saved["config"]["base_width"], 8);

    // TINY's width-4 network: the built-in model does not fit, the start is random, and the
    // run says why.
    let tiny = write_tiny(dir.path());
    let (r, err, _) = run(&tiny, "random");
    assert!(
        err.contains("note: the built-in base model does not fit this configuration (its network has base width 8, 4 levels"),
        "{err}"
    );
    assert_eq!(r["strategy"], "bm0-ca1");
    assert!(r["base_model"].is_null());
}

#[test]
fn an_interrupted_run_resumes_from_its_graph_and_checkpoint() {
    let _serial = online_lock();
    let dir = tempfile::tempdir().unwrap();
    let cfg = write_tiny(dir.path());
    let c = cfg.to_str().unwrap();
    let out = dir.path().join("out");
    let o = out.to_str().unwrap();
    assert_fails_with(&["run", "--resume", "--config", c, "--out", o], "graph.og");
    run_ok(&[
        "run",
        "--quiet",
        "--seed",
        "5",
        "--minutes",
        "0.2",
        "--config",
        c,
        "--out",
        o,
    ]);
    let first = read_json(&out.join("report.json"));
    let last = first["graph_cycles"]
        .as_array()
        .unwrap()
        .last()
        .unwrap()
        .clone();
    run_ok(&[
        "run",
        "--quiet",
        "--resume",
        "--seed",
        "5",
        "--minutes",
        "0.4",
        "--config",
        c,
        "--out",
        o,
    ]);
    let second = read_json(&out.join("report.json"));
    check_report_schema(&second);
    assert_eq!(second["strategy"], "bm1-ca1");
    let cycles = second["graph_cycles"].as_array().unwrap();
    assert!(!cycles.is_empty());
    // The graph continues: cycle numbers, data time and node counts go on from the first run.
    assert_eq!(
        cycles[0]["cycle"].as_u64().unwrap(),
        last["cycle"].as_u64().unwrap() + 1
    );
    assert!(cycles[0]["t_s"].as_f64().unwrap() > last["t_s"].as_f64().unwrap());
    assert!(cycles[0]["nodes"].as_u64().unwrap() >= last["nodes"].as_u64().unwrap());
}

/// `bench nav` with the geometric baseline only: one JSON line whose counts add up, the same
/// line (less the wall time) from a second run with the same seeds and thread count, and a
/// report file holding every goal.
#[test]
fn bench_nav_is_deterministic_and_counts_goals_by_class() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("nav.toml");
    std::fs::write(
        &cfg,
        "[sim]\nsize = [16.0, 16.0]\n[nav]\ngoal_distance_m = [3.0, 4.0]\ngoal_edge_margin_m = 1.5\n\
         goal_timeout_s = 15.0\nlidar_columns = 120\nreturn_to_start = false\n",
    )
    .unwrap();
    let bench = |out: &std::path::Path| {
        let o = bin()
            .args([
                "--threads",
                "1",
                "bench",
                "nav",
                "--quiet",
                "--scenes",
                "sparse",
            ])
            .args(["--seeds", "5", "--goals", "2", "--config"])
            .arg(&cfg)
            .arg("--out")
            .arg(out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let text = String::from_utf8(o.stdout).unwrap();
        assert_eq!(text.lines().count(), 1, "{text}");
        let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
        v.as_object_mut().unwrap().remove("wall_s");
        v
    };
    let (first, second) = (dir.path().join("a.json"), dir.path().join("b.json"));
    let a = bench(&first);
    let b = bench(&second);
    assert_eq!(
        a, b,
        "bench nav is deterministic for a seed and thread count"
    );
    assert_eq!(a["goals"]["all"], 2, "{a}");
    let geometric = &a["sources"]["geometric"];
    assert!(
        a["sources"].get("learned").is_none(),
        "no model, no learned source: {a}"
    );
    let all = &geometric["all"];
    assert_eq!(all["goals"], 2);
    let by_class: u64 = ["vegetation_blocked", "open", "unreachable"]
        .iter()
        .filter_map(|k| geometric.get(*k))
        .map(|c| c["goals"].as_u64().unwrap())
        .sum();
    assert_eq!(by_class, 2, "{a}");
    // The collision tally counts every collision of the report, once by hit and once by
    // belief.
    let tally = &a["collisions"]["geometric"];
    let per_goal = all["collisions_per_goal"].as_f64().unwrap();
    for key in ["by_hit", "by_belief"] {
        let n: u64 = tally[key]
            .as_object()
            .unwrap()
            .values()
            .map(|v| v.as_u64().unwrap())
            .sum();
        assert!((n as f64 - 2.0 * per_goal).abs() < 1e-9, "{key}: {a}");
    }
    assert!(all["rigid_collisions_per_goal"].as_f64().unwrap() <= per_goal);
    let rate = all["rate"].as_f64().unwrap();
    let ci = all["ci95"].as_array().unwrap();
    assert!(
        ci[0].as_f64().unwrap() <= rate && rate <= ci[1].as_f64().unwrap(),
        "{a}"
    );
    let report = read_json(&first);
    let rows = report["runs"][0]["report"]["sources"][0]["goals"]
        .as_array()
        .unwrap();
    assert_eq!(rows.len(), 2);
    assert_eq!(
        rows.iter().filter(|r| r["success"] == true).count() as u64,
        all["reached"].as_u64().unwrap()
    );
    // Bad flags: one line, exit 2.
    let o = bin()
        .args(["bench", "nav", "--goals", "0"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--goals 0"));
    let o = bin()
        .args(["bench", "nav", "--model"])
        .arg(dir.path().join("missing"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("does not exist"));
}

/// After training, `run` drives the robot to the same goals with the learned and with the
/// geometric (rigid-world) costmap and reports each goal (`navigation` in report.json).
#[test]
fn run_navigates_with_the_learned_and_the_geometric_costmap() {
    let _serial = online_lock();
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("nav.toml");
    std::fs::write(
        &cfg,
        format!(
            "{TINY}[nav]\ngoals = 2\ngoal_distance_m = [3.0, 4.0]\ngoal_edge_margin_m = 1.5\n\
             goal_timeout_s = 20.0\nlidar_columns = 240\n"
        ),
    )
    .unwrap();
    let out = dir.path().join("out");
    run_ok(&[
        "run",
        "--quiet",
        "--scene",
        "sparse",
        "--seed",
        "2",
        "--minutes",
        "0.3",
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let v = read_json(&out.join("report.json"));
    let nav = &v["navigation"];
    let goals = nav["goals"].as_array().unwrap();
    assert_eq!(goals.len(), 2, "{nav}");
    // The closed loop: the last goal is the start.
    assert_eq!(goals[1], nav["start"]);
    let sources = nav["sources"].as_array().unwrap();
    let names: Vec<&str> = sources
        .iter()
        .map(|s| s["source"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["learned", "geometric"]);
    for s in sources {
        let rows = s["goals"].as_array().unwrap();
        assert_eq!(rows.len(), 2);
        for (row, goal) in rows.iter().zip(goals) {
            assert_eq!(&row["target"], goal);
            let success = row["success"].as_bool().unwrap();
            assert_eq!(success, row["failure"].is_null(), "{row}");
            assert!(row["time_s"].as_f64().unwrap() <= 20.0 + 0.2, "{row}");
            assert!(row["distance_m"].as_f64().unwrap() >= 0.0);
            // Every collision has its event; the rigid ones are among them.
            let events = row["collision_events"].as_array().unwrap();
            assert_eq!(events.len() as u64, row["collisions"].as_u64().unwrap());
            let rigid = events.iter().filter(|e| e["rigid"] == true).count() as u64;
            assert_eq!(rigid, row["rigid_collisions"].as_u64().unwrap(), "{row}");
            assert!(row["blocked_s"].as_f64().unwrap() >= 0.0, "{row}");
        }
        let reached = rows.iter().filter(|r| r["success"] == true).count() as u64;
        assert_eq!(s["totals"]["reached"].as_u64().unwrap(), reached);
        // Every goal classified by the ground truth, the same for both sources, counted.
        let legs = nav["legs"].as_array().unwrap();
        let by_kind = s["totals"]["by_kind"].as_object().unwrap();
        for (row, leg) in rows.iter().zip(legs) {
            assert_eq!(row["kind"], leg["kind"]);
            assert!(
                ["vegetation_blocked", "open", "unreachable"]
                    .contains(&row["kind"].as_str().unwrap())
            );
        }
        let counted: u64 = by_kind.values().map(|k| k["goals"].as_u64().unwrap()).sum();
        assert_eq!(counted, 2);
    }
    assert!(v["timing"]["navigation_s"].as_f64().unwrap() > 0.0);
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(html.contains("Point-to-point navigation"));
}

#[test]
fn bench_strategies_runs_the_four_strategies_on_the_same_data() {
    let _serial = online_lock();
    let dir = tempfile::tempdir().unwrap();
    let cfg = write_tiny(dir.path());
    let c = cfg.to_str().unwrap();
    let base = dir.path().join("base");
    run_ok(&[
        "run",
        "--quiet",
        "--minutes",
        "0.3",
        "--config",
        c,
        "--out",
        base.to_str().unwrap(),
    ]);
    let root = dir.path().join("strategies");
    let model = base.join("model");
    let text = run_ok(&[
        "bench",
        "strategies",
        "--quiet",
        "--seeds",
        "1,2",
        "--minutes",
        "0.3",
        "--base-model",
        model.to_str().unwrap(),
        "--config",
        c,
        "--out",
        root.to_str().unwrap(),
    ]);
    // The table: a header, a separator and the four strategies in the paper's order.
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 6, "{text}");
    for (line, s) in lines[2..]
        .iter()
        .zip(["bm0-ca0", "bm0-ca1", "bm1-ca0", "bm1-ca1"])
    {
        assert!(line.starts_with(&format!("| {s} | 2 |")), "{line}");
    }
    let v = read_json(&root.join("strategies.json"));
    let runs = v["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 8);
    for seed in [1, 2] {
        let of_seed: Vec<serde_json::Value> = runs
            .iter()
            .filter(|r| r["seed"] == seed)
            .map(|r| {
                read_json(&std::path::Path::new(r["out"].as_str().unwrap()).join("report.json"))
            })
            .collect();
        assert_eq!(of_seed.len(), 4);
        // Each run ran its strategy, on the same data and the same held-out set as the others.
        for (report, run) in of_seed
            .iter()
            .zip(runs.iter().filter(|r| r["seed"] == seed))
        {
            assert_eq!(report["strategy"], run["strategy"]);
            assert_eq!(report["final"]["mcc"], run["mcc"]);
        }
        let nodes = |r: &serde_json::Value| -> Vec<u64> {
            r["graph_cycles"]
                .as_array()
                .unwrap()
                .iter()
                .map(|g| g["nodes"].as_u64().unwrap())
                .collect()
        };
        for r in &of_seed[1..] {
            assert_eq!(nodes(r), nodes(&of_seed[0]));
            assert_eq!(r["test"]["voxels"], of_seed[0]["test"]["voxels"]);
            assert_eq!(r["source"], of_seed[0]["source"]);
        }
    }
    // Each row's mean is the mean of its runs' final MCC.
    for row in v["rows"].as_array().unwrap() {
        let of: Vec<f64> = runs
            .iter()
            .filter(|r| r["strategy"] == row["strategy"])
            .map(|r| r["mcc"].as_f64().unwrap())
            .collect();
        let mean = of.iter().sum::<f64>() / of.len() as f64;
        assert!((row["mcc_mean"].as_f64().unwrap() - mean).abs() < 1e-12);
    }
    // bm1-* needs the base model.
    let o = bin()
        .args([
            "bench",
            "strategies",
            "--quiet",
            "--config",
            c,
            "--out",
            root.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--base-model"));
}

#[test]
fn base_model_simulates_maps_and_trains_in_one_command() {
    let _serial = online_lock();
    let dir = tempfile::tempdir().unwrap();
    let cfg = write_tiny(dir.path());
    let c = cfg.to_str().unwrap();
    let out = dir.path().join("base");
    run_ok(&[
        "base-model",
        "--worlds",
        "2",
        "--minutes",
        "0.2",
        "--epochs",
        "2",
        "--base-width",
        "4",
        "--config",
        c,
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(out.join("model/checkpoint.json").exists());
    let v = read_json(&out.join("base_model.json"));
    let worlds = v["worlds"].as_array().unwrap();
    assert_eq!(worlds.len(), 2);
    for (w, (scene, seed)) in worlds.iter().zip([("dense", 101), ("sparse", 102)]) {
        assert_eq!(w["scene"], scene);
        assert_eq!(w["seed"], seed);
        assert_eq!(w["world"], "varied");
        assert_eq!(w["world_seed"], seed - 100);
    }
    assert!(!out.join("data/world_0").exists(), "recordings are removed");
    // The same world through `simulate` (drift off) and `map --labels` gives the same CSV.
    let nodrift = dir.path().join("nodrift.toml");
    std::fs::write(&nodrift, TINY.replace("[sim]\n", "[sim]\ndrift = false\n")).unwrap();
    let rec = dir.path().join("rec");
    run_ok(&[
        "simulate",
        "--scene",
        "dense",
        "--seed",
        "101",
        "--minutes",
        "0.2",
        "--world",
        "varied",
        "--world-seed",
        "1",
        "--config",
        nodrift.to_str().unwrap(),
        "--out",
        rec.to_str().unwrap(),
    ]);
    let csv = dir.path().join("world_0.csv");
    run_ok(&[
        "map",
        "--recording",
        rec.to_str().unwrap(),
        "--labels",
        "--out",
        csv.to_str().unwrap(),
    ]);
    assert_eq!(
        std::fs::read_to_string(&csv).unwrap(),
        std::fs::read_to_string(out.join("data/world_0.csv")).unwrap()
    );
    assert_eq!(
        worlds[0]["labelled_voxels"].as_u64().unwrap() as usize,
        std::fs::read_to_string(&csv).unwrap().lines().count() - 1
    );
    // The model scores a labelled CSV and starts a run as its base.
    let e = run_ok(&[
        "eval",
        "--model",
        out.join("model").to_str().unwrap(),
        "--data",
        csv.to_str().unwrap(),
    ]);
    assert!(e.contains("\"mcc\""), "{e}");
    assert_fails_with(&["base-model", "--worlds", "0", "--out", "x"], "--worlds 0");
    assert_fails_with(
        &["base-model", "--world", "untuned", "--out", "x"],
        "held out",
    );
}

/// `--device wgpu` / `--device cuda` in a build without that backend: one line naming the flag
/// and the feature to build with, exit 2, before any work.
#[cfg(not(feature = "wgpu"))]
#[test]
fn a_device_this_build_lacks_is_an_error_naming_the_feature() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = write_tiny(dir.path());
    let (c, out) = (cfg.to_str().unwrap(), dir.path().join("out"));
    let model = dir.path().join("model");
    std::fs::create_dir_all(&model).unwrap();
    let (o, m) = (out.to_str().unwrap(), model.to_str().unwrap());
    let needle = "--device wgpu: this trav-pipeline is built without the wgpu backend; build it with the `wgpu` feature";
    assert_fails_with(
        &["run", "--device", "wgpu", "--config", c, "--out", o],
        needle,
    );
    assert_fails_with(
        &["train", "--device", "wgpu", "--data", c, "--out", o],
        needle,
    );
    assert_fails_with(
        &["eval", "--device", "wgpu", "--model", m, "--data", c],
        needle,
    );
    assert_fails_with(
        &[
            "bench", "conv", "--case", "plane", "--n", "10", "--device", "wgpu",
        ],
        needle,
    );
    #[cfg(not(feature = "cuda"))]
    assert_fails_with(
        &["bench", "conv", "--case", "plane", "--device", "cuda"],
        "--device cuda: this trav-pipeline is built without the cuda backend; build it with the `cuda` feature",
    );
    assert_fails_with(
        &["bench", "conv", "--case", "plane", "--device", "tpu"],
        "--device",
    );
    assert!(!out.exists(), "nothing written");
}
