//! Crash-safe runs: `run` killed with SIGKILL at many moments (integration, graph, resume-state
//! and checkpoint writes, the final outputs) leaves only complete files, and `run --resume`
//! continues and finishes; a write that fails (a full disk, a read-only directory) is a clear
//! error and keeps the last good files. The full disk is `ulimit -f` (files limited in size,
//! any user) and, where the user may mount (root), a 12 MB tmpfs; the read-only directory is
//! `chmod 555` (a user without `CAP_DAC_OVERRIDE`) and, as root, a tmpfs remounted read-only.
//!
//! `CRASH_KILLS` (default 8) sets the number of kills; a deeper run: `CRASH_KILLS=40 cargo
//! test -p trav-pipeline --test lib crash::`.
#![allow(clippy::unwrap_used, missing_docs)]

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The tiny run of the CLI tests, without a held-out set (`--no-test`) or navigation, 2 s
/// training budgets: 30 s of data in three 10 s graph cycles, about 3 s of wall time.
const CONFIG: &str = r#"
[sim]
size = [12.0, 12.0]
lidar_columns = 240
[graph]
cycle_period_s = 10.0
cube_voxels = 16
min_cube_voxels = 20
min_cubes_per_cycle = 2
[online]
cycle_period_s = 2.0
min_samples = 2
[net]
base_width = 4
levels = 2
convs_per_level = 1
[nav]
enabled = false
"#;

fn run_args(config: &Path, out: &Path, resume: bool) -> Vec<String> {
    let mut args: Vec<String> = [
        "run",
        "--minutes",
        "0.5",
        "--no-test",
        "--config",
        &config.display().to_string(),
        "--out",
        &out.display().to_string(),
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    if resume {
        args.push("--resume".into());
    }
    args
}

/// Whether `name` is a temporary file of an interrupted write (never read by anything):
/// `.NAME.tmp-PID` (the pipeline's and the costmap's writes), `NAME.tmp-PID` (ograph's),
/// `.model.tmp-…` and `.model.old-…` (trav-net's).
fn is_temporary(name: &str) -> bool {
    name.contains(".tmp-") || name.contains(".old-")
}

/// Loads every output in `out` that exists with the reader a later command uses; returns the
/// names checked. Panics naming the file that does not load.
fn check_outputs(out: &Path) -> Vec<String> {
    let mut checked = Vec::new();
    let device = trav_net::default_cpu_device();
    for e in std::fs::read_dir(out).unwrap() {
        let e = e.unwrap();
        let name = e.file_name().to_string_lossy().into_owned();
        let path = e.path();
        if is_temporary(&name) {
            continue;
        }
        let ok: Result<(), String> = match name.as_str() {
            "graph.og" => ograph::OGraph::load(&path)
                .map(|_| ())
                .map_err(|e| e.to_string()),
            "model" => trav_net::Ensemble::load(&path, &device)
                .map(|_| ())
                .map_err(|e| e.to_string()),
            "report.json" => std::fs::read_to_string(&path)
                .map_err(|e| e.to_string())
                .and_then(|t| {
                    serde_json::from_str::<serde_json::Value>(&t)
                        .map(|_| ())
                        .map_err(|e| e.to_string())
                }),
            "report.html" => std::fs::read_to_string(&path)
                .map_err(|e| e.to_string())
                .and_then(|t| {
                    if t.trim_end().ends_with("</html>") {
                        Ok(())
                    } else {
                        Err("does not end with </html>".into())
                    }
                }),
            "te_cloud.ply" => trav_pipeline::estimator::read_te_cloud(&path)
                .map(|_| ())
                .map_err(|e| format!("{e:#}")),
            "costmap.png" => std::fs::File::open(&path)
                .map_err(|e| e.to_string())
                .and_then(|f| {
                    let mut r = png::Decoder::new(std::io::BufReader::new(f))
                        .read_info()
                        .map_err(|e| e.to_string())?;
                    let mut buf = vec![0; r.output_buffer_size().unwrap_or(0)];
                    r.next_frame(&mut buf)
                        .map(|_| ())
                        .map_err(|e| e.to_string())
                }),
            "costmap.pgm" => check_pgm(&std::fs::read(&path).unwrap()),
            "costmap.npy" => check_npy(&std::fs::read(&path).unwrap()),
            "costmap.yaml" => {
                let t = std::fs::read_to_string(&path).unwrap();
                if t.starts_with("image: costmap.pgm\n") && t.contains("free_thresh:") {
                    Ok(())
                } else {
                    Err(format!("incomplete: {t:?}"))
                }
            }
            n if n.starts_with("resume-") => trav_pipeline::resume::ResumeState::load(&path)
                .map(|_| ())
                .map_err(|e| format!("{e:#}")),
            other => Err(format!("an unexpected file {other}")),
        };
        if let Err(e) = ok {
            panic!("{}: does not load: {e}", path.display());
        }
        checked.push(name);
    }
    checked.sort();
    checked
}

/// A binary PGM whose pixel count matches its header.
fn check_pgm(b: &[u8]) -> Result<(), String> {
    let text = String::from_utf8_lossy(&b[..b.len().min(64)]).into_owned();
    let mut it = text.split_ascii_whitespace();
    let (Some("P5"), Some(w), Some(h), Some("255")) = (it.next(), it.next(), it.next(), it.next())
    else {
        return Err("bad PGM header".into());
    };
    let (w, h): (usize, usize) = (w.parse().unwrap(), h.parse().unwrap());
    let header = format!("P5\n{w} {h}\n255\n").len();
    if b.len() == header + w * h {
        Ok(())
    } else {
        Err(format!("{} bytes, header says {}", b.len(), header + w * h))
    }
}

/// A numpy 1.0 `<f4` array whose data length matches its shape.
fn check_npy(b: &[u8]) -> Result<(), String> {
    if b.len() < 10 || &b[..6] != b"\x93NUMPY" {
        return Err("bad npy magic".into());
    }
    let hlen = usize::from(u16::from_le_bytes([b[8], b[9]]));
    let header = String::from_utf8_lossy(&b[10..(10 + hlen).min(b.len())]).into_owned();
    let shape = header
        .split("'shape': (")
        .nth(1)
        .and_then(|s| s.split(')').next())
        .ok_or("no shape")?;
    let cells: usize = shape
        .split(',')
        .filter(|s| !s.trim().is_empty())
        .map(|s| s.trim().parse::<usize>().unwrap())
        .product();
    if b.len() == 10 + hlen + 4 * cells {
        Ok(())
    } else {
        Err(format!("{} bytes for {cells} cells", b.len()))
    }
}

/// Runs `run` to its end; returns its stderr.
fn run_to_end(config: &Path, out: &Path, resume: bool) -> String {
    let o = crate::common::bin()
        .args(run_args(config, out, resume))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "run (resume {resume}) failed: {err}");
    err
}

/// Whether `dir` holds a temporary file: a write is under way (or was cut).
fn writing(dir: &Path) -> bool {
    std::fs::read_dir(dir).is_ok_and(|d| {
        d.filter_map(|e| e.ok())
            .any(|e| is_temporary(&e.file_name().to_string_lossy()))
    })
}

/// Starts `run` and kills it with SIGKILL after `delay` or, with `in_write`, at the first
/// write under way after `delay` (a temporary file seen in `out`). Returns `Ok(())` if it was
/// killed, `Err(elapsed)` if it had finished by itself after `elapsed`.
fn run_and_kill(
    config: &Path,
    out: &Path,
    resume: bool,
    delay: Duration,
    in_write: bool,
) -> Result<(), Duration> {
    let start = Instant::now();
    let mut child = crate::common::bin()
        .args(run_args(config, out, resume))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    loop {
        if child.try_wait().unwrap().is_some() {
            return Err(start.elapsed());
        }
        if start.elapsed() >= delay && (!in_write || writing(out)) {
            break;
        }
        std::thread::sleep(Duration::from_micros(500));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    Ok(())
}

#[test]
fn a_run_killed_at_any_moment_leaves_complete_files_and_resumes_to_the_end() {
    let kills: usize = std::env::var("CRASH_KILLS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(8);
    let root = tempfile::tempdir().unwrap();
    let config = root.path().join("tiny.toml");
    std::fs::write(&config, CONFIG).unwrap();

    // The wall time of a whole run sets the range of kill moments.
    let reference = root.path().join("reference");
    let t = Instant::now();
    run_to_end(&config, &reference, false);
    let wall = t.elapsed();
    let complete = check_outputs(&reference);
    assert!(
        complete.contains(&"report.json".to_string()),
        "{complete:?}"
    );

    let mut rng = ChaCha8Rng::seed_from_u64(16);
    let (mut killed, mut resumed, mut with_state, mut twice, mut mid_write) = (0, 0, 0, 0, 0);
    let mut wall = wall;
    for i in 0..kills {
        let out = root.path().join(format!("kill-{i}"));
        // Stratified over the run's wall time (and a little past it, for the final outputs
        // on a slower machine), jittered.
        // Every third kill waits for a write (graph, resume state, model, final outputs).
        let f = (i as f64 + rng.random::<f64>()) / kills as f64;
        let delay = wall.mul_f64(f);
        if let Err(elapsed) = run_and_kill(&config, &out, false, delay, i % 3 == 2) {
            // Finished first: runs are faster now than the reference was (a loaded machine).
            wall = wall.min(elapsed);
            check_outputs(&out);
            continue;
        }
        killed += 1;
        check_outputs(&out);
        if writing(&out) {
            mid_write += 1;
        }
        if !out.join("graph.og").exists() {
            // Killed before the first graph cycle: nothing to resume; --resume says so.
            let o = crate::common::bin()
                .args(run_args(&config, &out, true))
                .output()
                .unwrap();
            let err = String::from_utf8_lossy(&o.stderr);
            assert_eq!(o.status.code(), Some(2), "{err}");
            assert!(err.contains("--resume needs the graph"), "{err}");
            continue;
        }
        // Every other kill: kill the resumed run too, so files are replaced over versions of
        // an earlier process, then resume again.
        let delay = wall.mul_f64(rng.random::<f64>());
        if i % 2 == 1 && run_and_kill(&config, &out, true, delay, i % 4 == 1).is_ok() {
            twice += 1;
            check_outputs(&out);
        }
        let err = run_to_end(&config, &out, true);
        resumed += 1;
        if err.contains("with the collision-map log and the local map") {
            with_state += 1;
        }
        let files = check_outputs(&out);
        for name in [
            "graph.og",
            "model",
            "report.json",
            "te_cloud.ply",
            "costmap.npy",
        ] {
            assert!(
                files.contains(&name.to_string()),
                "{name} missing: {files:?}"
            );
        }
    }
    eprintln!(
        "crash: run {:.2} s; {kills} kills, {killed} while running ({mid_write} during a write), \
         {twice} resumed runs killed too, {resumed} resumed to the end ({with_state} with the \
         saved log and local map)",
        wall.as_secs_f64()
    );
    assert!(killed >= kills / 2, "most kills hit a running process");
    assert!(mid_write >= 1, "a kill hit a write");
    assert!(resumed >= 1, "at least one kill after the first checkpoint");
    assert!(with_state == resumed, "every resume found its resume state");
}

/// The files of `dir` (recursively, temporaries excluded) and their bytes.
fn snapshot(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let e = e.unwrap();
        let p = e.path();
        if is_temporary(&e.file_name().to_string_lossy()) {
            continue;
        }
        if p.is_dir() {
            out.extend(snapshot(&p));
        } else {
            out.push((p.clone(), std::fs::read(&p).unwrap()));
        }
    }
    out.sort();
    out
}

#[test]
fn a_full_disk_is_a_clear_error_and_keeps_the_last_good_files() {
    let root = tempfile::tempdir().unwrap();
    let config = root.path().join("tiny.toml");
    std::fs::write(&config, CONFIG).unwrap();
    let out = root.path().join("out");
    run_to_end(&config, &out, false);
    let before = snapshot(&out);

    // The same run again into the same directory, with files limited to 64 blocks of 512
    // bytes (32 kB): the first larger write fails with EFBIG as on a full disk (SIGXFSZ
    // ignored, so the write returns the error instead of killing the process).
    let args: Vec<String> = run_args(&config, &out, false)
        .into_iter()
        .map(|a| format!("'{a}'"))
        .collect();
    let script = format!(
        "ulimit -f 64 && trap '' XFSZ && exec '{}' {}",
        env!("CARGO_BIN_EXE_trav-pipeline"),
        args.join(" ")
    );
    let o = Command::new("sh").arg("-c").arg(&script).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    let errors: Vec<&str> = err.lines().filter(|l| l.starts_with("error: ")).collect();
    assert_eq!(errors.len(), 1, "one error line: {err}");
    assert!(
        err.trim_end().ends_with(errors[0]),
        "the error is the last line: {err}"
    );
    assert!(err.contains("File too large"), "{err}");
    assert!(
        err.contains(&out.display().to_string()),
        "names the file: {err}"
    );

    // Every file is the previous complete version, or (a small one written before the
    // failure: the model's manifest, say) a new complete one; none is left half-written.
    let after = snapshot(&out);
    let unchanged: Vec<&PathBuf> = after
        .iter()
        .filter(|f| before.contains(f))
        .map(|(p, _)| p)
        .collect();
    check_outputs(&out);
    for big in ["graph.og", "te_cloud.ply", "report.json"] {
        assert!(
            unchanged.contains(&&out.join(big)),
            "{big} is the last good version"
        );
    }
    let leftovers: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| is_temporary(n))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
}

#[test]
fn a_read_only_output_directory_is_a_clear_error_and_keeps_the_files() {
    use std::os::unix::fs::PermissionsExt;
    let root = tempfile::tempdir().unwrap();
    let config = root.path().join("tiny.toml");
    std::fs::write(&config, CONFIG).unwrap();
    let out = root.path().join("out");
    run_to_end(&config, &out, false);
    let before = snapshot(&out);
    std::fs::set_permissions(&out, std::fs::Permissions::from_mode(0o555)).unwrap();
    // A privileged user (root, CAP_DAC_OVERRIDE) writes into a read-only directory anyway:
    // there the full-disk test above covers the failing write.
    let probe = out.join("probe");
    if std::fs::write(&probe, b"x").is_ok() {
        std::fs::remove_file(&probe).unwrap();
        std::fs::set_permissions(&out, std::fs::Permissions::from_mode(0o755)).unwrap();
        eprintln!("skipped: this user writes into read-only directories (root)");
        return;
    }
    let o = crate::common::bin()
        .args(run_args(&config, &out, false))
        .output()
        .unwrap();
    std::fs::set_permissions(&out, std::fs::Permissions::from_mode(0o755)).unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("Permission denied"), "{err}");
    assert!(
        err.contains(&out.display().to_string()),
        "names the file: {err}"
    );
    assert_eq!(
        snapshot(&out),
        before,
        "every file is the last good version"
    );
}

/// A tmpfs mounted for the test, unmounted when dropped; `None` where this user cannot mount
/// (not root, or a container without `CAP_SYS_ADMIN`).
struct Tmpfs(PathBuf);

impl Tmpfs {
    fn mount(at: &Path, size: &str) -> Option<Self> {
        std::fs::create_dir_all(at).unwrap();
        let ok = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(at)
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
        ok.then(|| Self(at.to_path_buf()))
    }

    fn remount_read_only(&self) {
        let s = Command::new("mount")
            .args(["-o", "remount,ro"])
            .arg(&self.0)
            .status()
            .unwrap();
        assert!(s.success());
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

#[test]
fn a_small_tmpfs_that_fills_up_or_turns_read_only_keeps_the_last_good_files() {
    let root = tempfile::tempdir().unwrap();
    let config = root.path().join("tiny.toml");
    std::fs::write(&config, CONFIG).unwrap();

    // Full: 12 MB hold the first cycles' graph and resume state (and their temporary copies)
    // but not the last ones.
    let Some(small) = Tmpfs::mount(&root.path().join("small"), "12m") else {
        eprintln!("skipped: this user cannot mount a tmpfs");
        return;
    };
    let out = small.0.join("out");
    let o = crate::common::bin()
        .args(run_args(&config, &out, false))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    eprintln!("tmpfs 12m: {}", err.trim_end().lines().last().unwrap_or(""));
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("No space left on device"), "{err}");
    assert!(
        err.contains(&out.display().to_string()),
        "names the file: {err}"
    );
    let files = check_outputs(&out);
    assert!(
        files.contains(&"graph.og".to_string()),
        "the last good graph: {files:?}"
    );
    // The last good graph and its resume state resume (on a disk with room).
    let roomy = root.path().join("roomy");
    std::fs::create_dir_all(&roomy).unwrap();
    std::fs::copy(out.join("graph.og"), roomy.join("graph.og")).unwrap();
    for (_, state) in trav_pipeline::resume::state_files(&out) {
        std::fs::copy(&state, roomy.join(state.file_name().unwrap())).unwrap();
    }
    let resumed = run_to_end(&config, &roomy, true);
    assert!(
        resumed.contains("with the collision-map log and the local map"),
        "{resumed}"
    );
    drop(small);

    // Read-only: a complete run, then the file system remounted read-only under a second run.
    let Some(disk) = Tmpfs::mount(&root.path().join("ro"), "64m") else {
        panic!("mounted once, not twice");
    };
    let out = disk.0.join("out");
    run_to_end(&config, &out, false);
    let before = snapshot(&out);
    disk.remount_read_only();
    let o = crate::common::bin()
        .args(run_args(&config, &out, false))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    eprintln!(
        "tmpfs read-only: {}",
        err.trim_end().lines().last().unwrap_or("")
    );
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("Read-only file system"), "{err}");
    assert!(
        err.contains(&out.display().to_string()),
        "names the file: {err}"
    );
    assert_eq!(
        snapshot(&out),
        before,
        "every file is the last good version"
    );
}
