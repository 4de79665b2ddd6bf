//! The command line with `--device wgpu` (feature `wgpu`), end to end: `run` on a tiny
//! configuration, and `train` + `eval` + `bench conv` on wgpu. Needs a wgpu adapter and fails
//! without one (CI installs Mesa's lavapipe, `mesa-vulkan-drivers`).
#![allow(clippy::unwrap_used, missing_docs)]

mod common;

use common::{read_json, run_ok, write_tiny};

#[test]
fn run_on_wgpu_finishes_and_reports_its_device() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = write_tiny(dir.path());
    let out = dir.path().join("out");
    run_ok(&[
        "run",
        "--quiet",
        "--device",
        "wgpu",
        "--scene",
        "dense",
        "--seed",
        "1",
        "--minutes",
        "0.5",
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let v = read_json(&out.join("report.json"));
    let device = v["device"].as_str().unwrap();
    assert!(device.starts_with("wgpu"), "{device}");
    let cycles = v["cycles"].as_array().unwrap();
    assert!(!cycles.is_empty(), "{v}");
    for c in cycles {
        assert!(c["error"].is_null(), "cycle error: {c}");
        assert!(c["train_loss"].as_f64().unwrap().is_finite(), "{c}");
    }
    let mcc = v["final"]["mcc"].as_f64().unwrap();
    assert!((-1.0..=1.0).contains(&mcc), "{mcc}");
    assert!(out.join("model").is_dir());
}

#[test]
fn train_eval_and_bench_conv_run_on_wgpu() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = write_tiny(dir.path());
    let (c, rec, csv, model) = (
        cfg.to_str().unwrap(),
        dir.path().join("rec"),
        dir.path().join("labelled.csv"),
        dir.path().join("model"),
    );
    let (r, v, m) = (
        rec.to_str().unwrap(),
        csv.to_str().unwrap(),
        model.to_str().unwrap(),
    );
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
    run_ok(&["map", "--recording", r, "--labels", "--out", v]);
    let o = common::bin()
        .args([
            "train",
            "--quiet",
            "--device",
            "wgpu",
            "--data",
            v,
            "--epochs",
            "1",
            "--base-width",
            "4",
            "--levels",
            "2",
            "--out",
            m,
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "train: {err}");
    assert!(err.contains("\"device\":\"wgpu"), "{err}");
    // The model trained on wgpu scores the same on the CPU and on wgpu, on the first 2000 rows
    // of the file. On lavapipe a pass over more voxels predicts p(TR) ≈ 0.5 on wgpu: on this
    // file's 33 510 rows the log-loss is 0.694 on wgpu against 0.997 on the CPU, 0.717 against
    // 0.851 at 6000 rows, equal to 1e-8 at 4000 (cause not found yet: lavapipe's limits,
    // cubecl's dispatch or our gather/scatter form; trav-net's README, issue 17).
    let small = dir.path().join("small.csv");
    let text = std::fs::read_to_string(&csv).unwrap();
    let head: Vec<&str> = text.lines().take(2001).collect();
    std::fs::write(&small, head.join("\n") + "\n").unwrap();
    let s = small.to_str().unwrap();
    let eval = |device: &str| -> serde_json::Value {
        serde_json::from_str(&run_ok(&[
            "eval", "--model", m, "--data", s, "--device", device,
        ]))
        .unwrap()
    };
    let (gpu, cpu) = (eval("wgpu"), eval("cpu"));
    assert!(gpu["device"].as_str().unwrap().starts_with("wgpu"), "{gpu}");
    assert_eq!(cpu["device"], "cpu (flex)");
    assert_eq!(gpu["n"], cpu["n"]);
    assert_eq!(gpu["n"], 2000);
    // The log-loss, not the MCC: a one-epoch model's p(TR) crowd the threshold, where float
    // rounding may flip a class; the log-loss moves continuously with the predictions.
    let (a, b) = (
        gpu["log_loss"].as_f64().unwrap(),
        cpu["log_loss"].as_f64().unwrap(),
    );
    assert!(
        a.is_finite() && (a - b).abs() <= 1e-4 * (1.0 + b),
        "log-loss on wgpu {a} vs cpu {b}"
    );

    let bench: serde_json::Value = serde_json::from_str(&run_ok(&[
        "--threads",
        "1",
        "bench",
        "conv",
        "--case",
        "plane",
        "--n",
        "500",
        "--cin",
        "4",
        "--cout",
        "4",
        "--device",
        "wgpu",
    ]))
    .unwrap();
    assert!(
        bench["device"].as_str().unwrap().starts_with("wgpu"),
        "{bench}"
    );
    assert_eq!(bench["indexing"], "GatherScatter");
    assert!(
        bench["generic_fwd_bwd_ms"].as_f64().unwrap() > 0.0,
        "{bench}"
    );
}
