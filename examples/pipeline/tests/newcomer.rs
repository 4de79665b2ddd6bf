//! The command line as a newcomer meets it: each place where a first user got stuck or was
//! misled, with the error text, the exit code or the changed behaviour it now has.
#![allow(clippy::unwrap_used, missing_docs)]

use std::path::Path;

use crate::common::{assert_fails_with, bin, read_json, run_ok, write_recording, write_tiny};

fn stderr_of(args: &[&str]) -> (Option<i32>, String) {
    let o = bin().args(args).output().unwrap();
    (
        o.status.code(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

fn simulate_tiny(cfg: &Path, out: &Path, extra: &[&str]) -> (Option<i32>, String) {
    let mut args = vec![
        "simulate",
        "--minutes",
        "0.05",
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    stderr_of(&args)
}

#[test]
fn simulate_refuses_a_non_empty_directory_and_force_replaces_only_a_recording() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = write_tiny(dir.path());
    let rec = dir.path().join("rec");
    // The same defaults as `run` (scene dense, seed 0): no scene or seed flag needed; the
    // summary says how much was written.
    let (code, err) = simulate_tiny(&cfg, &rec, &[]);
    assert_eq!(code, Some(0), "{err}");
    assert!(err.contains(" written"), "{err}");
    assert!(err.contains(" kB") || err.contains(" MB"), "{err}");
    let first: Vec<_> = std::fs::read_dir(rec.join("scans")).unwrap().collect();
    let scans = first.len();
    assert!(scans > 0);
    // Again into the same recording: refused, nothing lost.
    let (code, err) = simulate_tiny(&cfg, &rec, &[]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("already holds a recording") && err.contains("--force"),
        "{err}"
    );
    assert_eq!(std::fs::read_dir(rec.join("scans")).unwrap().count(), scans);
    // --force replaces it: a shorter run leaves fewer scans, none of the old ones.
    let (code, err) = stderr_of(&[
        "simulate",
        "--minutes",
        "0.02",
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        rec.to_str().unwrap(),
        "--force",
    ]);
    assert_eq!(code, Some(0), "{err}");
    let now = std::fs::read_dir(rec.join("scans")).unwrap().count();
    assert!(now < scans, "{now} scans after --force, {scans} before");
    // A directory that is not a recording is never deleted, even with --force.
    let other = dir.path().join("other");
    std::fs::create_dir_all(&other).unwrap();
    std::fs::write(other.join("notes.txt"), "keep me").unwrap();
    let (code, err) = simulate_tiny(&cfg, &other, &["--force"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("not a recording"), "{err}");
    assert!(other.join("notes.txt").exists());
}

#[test]
fn map_fails_when_the_scans_do_not_belong_to_the_poses() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    write_recording(&rec);
    // The same poses 100 s later: no point of either scan lies within them.
    let poses: String = (0..=10)
        .map(|i| {
            format!(
                "{:.6} 0 0 0 0 0 0 1\n",
                1_700_000_100.0 + 0.1 * f64::from(i)
            )
        })
        .collect();
    std::fs::write(rec.join("poses.tum"), poses).unwrap();
    let out = dir.path().join("map.csv");
    assert_fails_with(
        &[
            "map",
            "--recording",
            rec.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        "do not belong together",
    );
    assert!(!out.exists());
    // `run --recording` streams the same recording and fails at its end, naming the problem.
    let cfg = write_tiny(dir.path());
    assert_fails_with(
        &[
            "run",
            "--recording",
            rec.to_str().unwrap(),
            "--no-test",
            "--quiet",
            "--config",
            cfg.to_str().unwrap(),
            "--out",
            dir.path().join("run").to_str().unwrap(),
        ],
        "do not belong together",
    );
}

#[test]
fn clap_errors_keep_their_hints_on_one_line_and_negative_numbers_are_values() {
    // Valid values.
    assert_fails_with(&["simulate", "--scene", "jungle", "--out", "x"], "dense");
    // "a similar argument exists".
    assert_fails_with(&["map", "--recordin", "x", "--out", "y"], "--recording");
    // A negative number is a value, and the error is about the value.
    let (code, err) = stderr_of(&["run", "--minutes", "-1"]);
    assert_eq!(code, Some(2));
    assert!(err.contains("--minutes -1"), "{err}");
    assert!(!err.contains("unexpected argument"), "{err}");
    let (code, err) = stderr_of(&["simulate", "--minutes", "-2", "--out", "x"]);
    assert_eq!(code, Some(2));
    assert!(err.contains("--minutes -2"), "{err}");
}

#[test]
fn a_file_where_a_directory_is_expected_says_so_once() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("f.txt");
    std::fs::write(&file, "x").unwrap();
    let f = file.to_str().unwrap();
    let csv = dir.path().join("v.csv");
    std::fs::write(&csv, "x,y,z,label,permeability\n0.05,0.05,0.05,1,0.5\n").unwrap();
    let c = csv.to_str().unwrap();
    assert_fails_with(&["eval", "--model", f, "--data", c], "is a file");
    assert_fails_with(&["run", "--recording", f, "--no-test"], "is a file");
    assert_fails_with(&["run", "--out", f], "is a file");
    assert_fails_with(
        &["predict", "--model", f, "--data", c, "--out", "o.csv"],
        "is a file",
    );
    // A directory where a file is expected: the OS error once, not twice.
    let rec = dir.path().join("rec");
    write_recording(&rec);
    let d = dir.path().to_str().unwrap();
    for args in [
        vec!["map", "--recording", rec.to_str().unwrap(), "--out", d],
        vec!["costmap", "--te-cloud", d, "--robot", "0,0,0", "--out", d],
        vec!["eval", "--model", d, "--data", d],
    ] {
        let (code, err) = stderr_of(&args);
        assert_eq!(code, Some(2), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{err}");
        assert!(err.matches("os error").count() <= 1, "doubled: {err}");
    }
}

#[test]
fn train_and_eval_reject_values_that_used_to_give_empty_models() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("v.csv");
    std::fs::write(&csv, "x,y,z,label,permeability\n0.05,0.05,0.05,1,0.5\n").unwrap();
    let c = csv.to_str().unwrap();
    let out = dir.path().join("m");
    let o = out.to_str().unwrap();
    assert_fails_with(
        &["train", "--data", c, "--epochs", "0", "--out", o],
        "--epochs 0",
    );
    assert!(!out.exists());
    assert_fails_with(
        &["train", "--data", c, "--validation", "1.5", "--out", o],
        "--validation 1.5",
    );
    assert_fails_with(
        &["train", "--data", c, "--batch-size", "0", "--out", o],
        "--batch-size 0",
    );
    for lr in ["0", "-0.001", "NaN", "inf"] {
        assert_fails_with(
            &["train", "--data", c, &format!("--lr={lr}"), "--out", o],
            &format!("--lr {lr}"),
        );
    }
    assert!(!out.exists());
    for t in ["2", "0", "-0.5", "NaN"] {
        assert_fails_with(
            &["eval", "--model", o, "--data", c, "--threshold", t],
            &format!("--threshold {t}"),
        );
    }
}

#[test]
fn a_resolution_mismatch_is_named_as_one() {
    let dir = tempfile::tempdir().unwrap();
    // Centres of a 0.05 m grid.
    let csv = dir.path().join("fine.csv");
    std::fs::write(
        &csv,
        "x,y,z,label,permeability\n0.025,0.025,0.025,1,0.5\n0.075,0.025,0.025,0,0.5\n",
    )
    .unwrap();
    let out = dir.path().join("m");
    assert_fails_with(
        &[
            "train",
            "--data",
            csv.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        "finer resolution",
    );
}

#[test]
fn train_validates_on_held_out_cubes_and_eval_names_the_f1_class() {
    let dir = tempfile::tempdir().unwrap();
    let text = four_cubes_csv();
    let csv = dir.path().join("v.csv");
    std::fs::write(&csv, text).unwrap();
    let c = csv.to_str().unwrap();
    let model = dir.path().join("m");
    let m = model.to_str().unwrap();
    let o = bin()
        .args([
            "train",
            "--data",
            c,
            "--features",
            "permeability,occupancy_prob",
            "--epochs",
            "2",
            "--base-width",
            "4",
            "--levels",
            "2",
            "--validation",
            "0.25",
            "--quiet",
            "--out",
            m,
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    let json = &err[err.find('{').unwrap()..];
    let v: serde_json::Value = serde_json::from_str(json.trim()).unwrap();
    // 4 cubes, a quarter held out.
    assert_eq!(v["cubes"], 3, "{v}");
    assert_eq!(v["validation"]["cubes"], 1, "{v}");
    assert_eq!(v["validation"]["n"], 120, "{v}");
    assert_eq!(v["epochs"], 2, "{v}");
    let text = run_ok(&["eval", "--model", m, "--data", c]);
    let e: serde_json::Value = serde_json::from_str(text.trim()).unwrap();
    assert_eq!(e["f1_class"], "TR");
    assert_eq!(e["n"], 480);
    let conf = &e["confusion"];
    let sum: u64 = [
        "true_positive",
        "true_negative",
        "false_positive",
        "false_negative",
    ]
    .iter()
    .map(|k| conf[k].as_u64().unwrap())
    .sum();
    assert_eq!(sum, 480);
}

/// Four well-separated 3.2 m cubes of 0.1 m voxels, 120 voxels each, a plane at z = 0.05 with
/// TR on the left half and NTR on the right.
fn four_cubes_csv() -> String {
    let mut text = String::from("x,y,z,label,permeability,occupancy_prob\n");
    for cube in 0..4 {
        let x0 = f64::from(cube) * 6.4;
        for i in 0..12 {
            for j in 0..10 {
                let (x, y) = (x0 + 0.05 + 0.1 * f64::from(i), 0.05 + 0.1 * f64::from(j));
                let tr = i < 6;
                let perm = if tr { 0.9 } else { 0.1 };
                text.push_str(&format!(
                    "{x:.3},{y:.3},0.050,{},{perm},0.7\n",
                    u8::from(tr)
                ));
            }
        }
    }
    text
}

#[test]
fn train_takes_its_batch_size_patience_and_seed() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("v.csv");
    std::fs::write(&csv, four_cubes_csv()).unwrap();
    let c = csv.to_str().unwrap();
    let train = |name: &str, extra: &[&str]| -> (serde_json::Value, String, std::path::PathBuf) {
        let model = dir.path().join(name);
        let mut args = vec![
            "train",
            "--data",
            c,
            "--features",
            "permeability,occupancy_prob",
            "--base-width",
            "4",
            "--levels",
            "2",
            "--quiet",
            "--out",
            model.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        let o = bin().args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr).into_owned();
        assert!(o.status.success(), "{err}");
        let json = &err[err.find("trained; ").unwrap() + 9..];
        (serde_json::from_str(json.trim()).unwrap(), err, model)
    };
    let predict = |model: &std::path::Path| -> String {
        let out = model.with_extension("csv");
        run_ok(&[
            "predict",
            "--model",
            model.to_str().unwrap(),
            "--data",
            c,
            "--all-voxels",
            "--out",
            out.to_str().unwrap(),
        ]);
        std::fs::read_to_string(out).unwrap()
    };
    // 4 cubes in batches of 3: ceil(4 / 3) = 2 steps an epoch; a patience longer than the
    // epochs never stops early.
    let flags = ["--epochs", "3", "--batch-size", "3", "--patience", "10"];
    let (a, err, ma) = train("a", &[&flags[..], &["--seed", "5"]].concat());
    assert_eq!(
        (a["cubes"].as_u64(), a["epochs"].as_u64()),
        (Some(4), Some(3)),
        "{a}"
    );
    assert_eq!(a["steps"], 6, "{a}");
    assert_eq!(a["early_stopped"], false, "{a}");
    assert!(
        err.contains("warning: 4 training cubes at --batch-size 3 make 2 optimiser step(s)"),
        "{err}"
    );
    let (one, _, _) = train(
        "one",
        &["--epochs", "3", "--batch-size", "1", "--patience", "10"],
    );
    assert_eq!(one["steps"], 12, "{one}");
    // The same data, flags and seed train the same model; another seed another one.
    let (_, _, mb) = train("b", &[&flags[..], &["--seed", "5"]].concat());
    let (_, _, mc) = train("c", &[&flags[..], &["--seed", "6"]].concat());
    let (pa, pb, pc) = (predict(&ma), predict(&mb), predict(&mc));
    assert_eq!(pa, pb);
    assert_ne!(pa, pc);
}

#[test]
fn threads_is_one_global_flag_and_bench_map_takes_a_resolution() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    write_recording(&rec);
    let r = rec.to_str().unwrap();
    let coarse: serde_json::Value = serde_json::from_str(&run_ok(&[
        "--threads",
        "1",
        "bench",
        "map",
        "--recording",
        r,
        "--resolution",
        "0.2",
    ]))
    .unwrap();
    assert_eq!(coarse["threads"], 1);
    let fine: serde_json::Value = serde_json::from_str(&run_ok(&[
        "bench",
        "map",
        "--recording",
        r,
        "--threads",
        "1",
    ]))
    .unwrap();
    assert_eq!(fine["threads"], 1);
    // The same rays in voxels of twice the side: fewer voxels.
    assert_eq!(coarse["rays"], fine["rays"]);
    assert!(
        coarse["voxels"].as_u64().unwrap() < fine["voxels"].as_u64().unwrap(),
        "{coarse} vs {fine}"
    );
}

#[test]
fn run_without_a_test_set_scores_nothing_and_says_so_with_its_provenance() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = write_tiny(dir.path());
    let out = dir.path().join("out");
    let o = out.to_str().unwrap();
    run_ok(&[
        "run",
        "--minutes",
        "0.4",
        "--no-test",
        "--quiet",
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        o,
    ]);
    let v = read_json(&out.join("report.json"));
    assert_eq!(v["test"]["kind"], "none", "{}", v["test"]);
    assert!(v["final"].is_null(), "{}", v["final"]);
    assert!(v["random_model"].is_null());
    for c in v["cycles"].as_array().unwrap() {
        assert!(c["mcc"].is_null(), "{c}");
    }
    let p = &v["provenance"];
    assert_eq!(p["version"], env!("CARGO_PKG_VERSION"));
    let args: Vec<&str> = p["command_line"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a.as_str().unwrap())
        .collect();
    assert!(args.contains(&"--no-test"), "{args:?}");
    assert!(p["threads"].as_u64().unwrap() >= 1);
    assert!(p["started_utc"].as_str().unwrap().ends_with('Z'));
    // The configuration as run: the tiny file laid over the defaults.
    assert_eq!(p["config"]["sim"]["lidar_columns"], 240);
    assert_eq!(p["config"]["graph"]["cycle_period_s"], 10.0);
    // The model and the graph are written as with a test set.
    assert!(out.join("model").is_dir());
    assert!(out.join("graph.og").is_file());
}

/// Four 120-voxel cubes of every feature column, half TR: a CSV any feature set can train on.
fn write_all_features_csv(path: &Path) {
    let set = voxmap::FeatureSet::new(voxmap::FeatureName::ALL.to_vec());
    let cols = set.column_names();
    let mut text = format!("x,y,z,label,{}\n", cols.join(","));
    for cube in 0..4 {
        for i in 0..12 {
            for j in 0..10 {
                let x = 6.4 * f64::from(cube) + 0.05 + 0.1 * f64::from(i);
                let y = 0.05 + 0.1 * f64::from(j);
                let values: Vec<String> = (0..cols.len())
                    .map(|k| format!("{}", 0.1 * (k + i as usize) as f64))
                    .collect();
                text.push_str(&format!(
                    "{x:.3},{y:.3},0.050,{},{}\n",
                    u8::from(i < 6),
                    values.join(",")
                ));
            }
        }
    }
    std::fs::write(path, text).unwrap();
}

#[test]
fn train_and_run_share_one_feature_default_and_a_mismatch_names_the_fix() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("all.csv");
    write_all_features_csv(&csv);
    let c = csv.to_str().unwrap();
    let cfg = write_tiny(dir.path());
    let train = |features: Option<&str>, out: &Path| {
        let mut args = vec![
            "train",
            "--data",
            c,
            "--epochs",
            "1",
            "--base-width",
            "4",
            "--levels",
            "2",
            "--quiet",
            "--out",
            out.to_str().unwrap(),
        ];
        if let Some(f) = features {
            args.extend(["--features", f]);
        }
        run_ok(&args);
    };
    // A model from `train` with its defaults loads as `run`'s base model with its defaults:
    // the run starts (and fails only later, on the missing recording).
    let default_model = dir.path().join("default");
    train(None, &default_model);
    let (code, err) = stderr_of(&[
        "run",
        "--base-model",
        default_model.to_str().unwrap(),
        "--recording",
        dir.path().join("none").to_str().unwrap(),
        "--no-test",
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        dir.path().join("o1").to_str().unwrap(),
    ]);
    assert_eq!(code, Some(2));
    assert!(err.contains("recording directory does not exist"), "{err}");
    // A model on the paper's `ohm` features: the error names the config key that fixes it.
    let ohm_model = dir.path().join("ohm");
    train(Some("ohm"), &ohm_model);
    assert_fails_with(
        &[
            "run",
            "--base-model",
            ohm_model.to_str().unwrap(),
            "--no-test",
            "--config",
            cfg.to_str().unwrap(),
            "--out",
            dir.path().join("o2").to_str().unwrap(),
        ],
        "`features` in --config",
    );
}

#[test]
fn config_prints_a_complete_default_configuration_the_commands_accept() {
    let dir = tempfile::tempdir().unwrap();
    let text = run_ok(&["config"]);
    assert!(
        text.contains("\n[online.train]\n") && text.contains("(paper: "),
        "{text}"
    );
    assert_eq!(run_ok(&["config", "run"]), text);
    // Every line is a comment, a header or a key: the file is the configuration.
    let file = dir.path().join("default.toml");
    std::fs::write(&file, &text).unwrap();
    let out = dir.path().join("rec");
    run_ok(&[
        "simulate",
        "--config",
        file.to_str().unwrap(),
        "--minutes",
        "0.01",
        "--out",
        out.to_str().unwrap(),
    ]);
    let costmap = run_ok(&["config", "costmap"]);
    let c: costmap::CostmapConfig = toml::from_str(&costmap).unwrap();
    assert_eq!(c, costmap::CostmapConfig::default());
    assert_fails_with(&["config", "bogus"], "possible values");
    // A misspelt key in a section whose struct would ignore it is an error naming it.
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "[online.train]\nlearning_rate = 0.1\n").unwrap();
    assert_fails_with(
        &[
            "simulate",
            "--config",
            bad.to_str().unwrap(),
            "--minutes",
            "0.01",
            "--out",
            dir.path().join("rec2").to_str().unwrap(),
        ],
        "online.train.learning_rate",
    );
}

#[test]
fn the_readme_tiny_config_runs_without_a_warning() {
    let tiny = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/examples/tiny.toml");
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let o = bin()
        .args(["run", "--minutes", "1", "--config"])
        .arg(&tiny)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(!err.to_lowercase().contains("warning"), "{err}");
    assert!(out.join("report.json").is_file());
}

#[test]
fn costmap_takes_its_config_and_flags_and_fails_on_an_empty_window() {
    let dir = tempfile::tempdir().unwrap();
    // A 2 × 2 m traversable patch at z = 0.05 around the origin.
    let mut text = String::from("x,y,z,prob\n");
    for i in -10..10 {
        for j in -10..10 {
            let (x, y) = (0.05 + 0.1 * f64::from(i), 0.05 + 0.1 * f64::from(j));
            text.push_str(&format!("{x:.2},{y:.2},0.05,0.9\n"));
        }
    }
    let te = dir.path().join("te.csv");
    std::fs::write(&te, text).unwrap();
    let t = te.to_str().unwrap();
    let out = dir.path().join("cm");
    let o = out.to_str().unwrap();
    // A robot 3 m above the cloud: the ±1 m window holds no voxel.
    assert_fails_with(
        &["costmap", "--te-cloud", t, "--robot", "0,0,3", "--out", o],
        "none of its 400 points lies in the window",
    );
    assert!(!out.exists(), "no files for an empty window");
    // A wider window finds it.
    run_ok(&[
        "costmap",
        "--te-cloud",
        t,
        "--robot",
        "0,0,3",
        "--window",
        "2,2,4",
        "--out",
        o,
    ]);
    let yaml = std::fs::read_to_string(out.join("costmap.yaml")).unwrap();
    assert!(yaml.contains("mode: trinary"), "{yaml}");
    // 4 × 4 m at 0.1 m: the origin is the window's corner, -2.0 exactly as text.
    assert!(yaml.contains("origin: [-2.0, -2.0"), "{yaml}");
    // Flags: scale mode (an RGBA PNG named in the YAML), resolution and z_max.
    run_ok(&[
        "costmap",
        "--te-cloud",
        t,
        "--robot",
        "0,0,0",
        "--pgm-mode",
        "scale",
        "--window",
        "1.5,1.5,1",
        "--out",
        o,
    ]);
    let yaml = std::fs::read_to_string(out.join("costmap.yaml")).unwrap();
    assert!(
        yaml.contains("mode: scale") && yaml.contains("costmap_scale.png"),
        "{yaml}"
    );
    // A config file from `config costmap`, edited, and a bad one.
    let cfg = dir.path().join("cm.toml");
    let default = run_ok(&["config", "costmap"]);
    std::fs::write(
        &cfg,
        default.replace("\nresolution = 0.1\n", "\nresolution = 0.2\n"),
    )
    .unwrap();
    let e = bin()
        .args(["costmap", "--te-cloud", t, "--robot", "0,0,0", "--config"])
        .arg(&cfg)
        .args(["--out", o])
        .output()
        .unwrap();
    assert!(e.status.success(), "{}", String::from_utf8_lossy(&e.stderr));
    let yaml = std::fs::read_to_string(out.join("costmap.yaml")).unwrap();
    assert!(yaml.contains("resolution: 0.2"), "{yaml}");
    std::fs::write(&cfg, "resolution = 0.1\nz_max = \"high\"\n").unwrap();
    assert_fails_with(
        &[
            "costmap",
            "--te-cloud",
            t,
            "--robot",
            "0,0,0",
            "--config",
            cfg.to_str().unwrap(),
            "--out",
            o,
        ],
        "cm.toml: line 2:",
    );
    assert_fails_with(
        &[
            "costmap",
            "--te-cloud",
            t,
            "--robot",
            "0,0,0",
            "--window",
            "0,1,1",
            "--out",
            o,
        ],
        "--window",
    );
    // The PLY TE cloud `run` and `predict` write reads as the CSV does.
    let voxels: Vec<costmap::TeVoxel> = (-10..10)
        .flat_map(|i| {
            (-10..10).map(move |j| costmap::TeVoxel::new(voxmap::VoxelKey::new(i, j, 0), 0.9))
        })
        .collect();
    let ply = dir.path().join("te.ply");
    trav_pipeline::estimator::write_te_cloud(&ply, &voxels, 0.1).unwrap();
    let summary = |cloud: &str| {
        let o = bin()
            .args([
                "costmap",
                "--te-cloud",
                cloud,
                "--robot",
                "0,0,0",
                "--out",
                o,
            ])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let text = String::from_utf8_lossy(&o.stderr).into_owned();
        text[text.find(':').unwrap()..].to_string()
    };
    assert_eq!(summary(ply.to_str().unwrap()), summary(t));
}
