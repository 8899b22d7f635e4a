//! Helpers shared by the integration tests: the `shovel` binary, the Python venv with h5py,
//! python-can and cantools, and processes on a virtual bus.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};

/// The workspace root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace root")
        .to_path_buf()
}

/// The `shovel` binary built alongside this test (cargo builds the workspace's binaries before
/// running any test).
pub fn shovel_bin() -> PathBuf {
    let exe = std::env::current_exe().expect("test exe");
    let dir = exe.parent().and_then(Path::parent).expect("target dir");
    let bin = dir.join("shovel");
    assert!(
        bin.exists(),
        "{} not built: run the suite with `cargo test --workspace`",
        bin.display()
    );
    bin
}

/// A `shovel` command.
pub fn shovel() -> Command {
    Command::new(shovel_bin())
}

/// The Python interpreter with h5py, python-can and cantools (`SHOVEL_PYTHON` or `.venv/bin/python`).
pub fn python() -> Command {
    let py = std::env::var_os("SHOVEL_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| root().join(".venv/bin/python"));
    assert!(
        py.exists(),
        "{} missing: run `.ci/run` once (it creates the venv) or set SHOVEL_PYTHON",
        py.display()
    );
    Command::new(py)
}

/// Runs a command and returns its output, panicking with its stderr if it fails.
pub fn ok(cmd: &mut Command) -> Output {
    let out = cmd.output().expect("spawn");
    assert!(
        out.status.success(),
        "{cmd:?} failed ({}):\nstdout:\n{}\nstderr:\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Runs a command that must fail; returns its stderr.
pub fn fails(cmd: &mut Command) -> String {
    let out = cmd.output().expect("spawn");
    assert!(
        !out.status.success(),
        "{cmd:?} should have failed; stdout: {}",
        String::from_utf8_lossy(&out.stdout)
    );
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Parses JSON stdout.
pub fn json(out: &Output) -> serde_json::Value {
    serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("bad JSON ({e}): {}", String::from_utf8_lossy(&out.stdout)))
}

/// A `shovel bus serve` process on a free loopback port; killed on drop.
pub struct Hub {
    child: Child,
    /// `host:port`.
    pub addr: String,
}

impl Hub {
    /// Starts the hub and waits for its address line.
    pub fn start() -> Hub {
        let mut child = shovel()
            .args(["bus", "serve", "--addr", "127.0.0.1:0"])
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("start hub");
        let mut line = String::new();
        BufReader::new(child.stdout.take().expect("stdout"))
            .read_line(&mut line)
            .expect("hub address");
        let addr = line
            .trim()
            .strip_prefix("vbus listening on ")
            .expect("address line")
            .to_string();
        Hub { child, addr }
    }

    /// The bus spec of channel `ch`.
    pub fn bus(&self, ch: &str) -> String {
        format!("vbus://{}/{ch}", self.addr)
    }
}

impl Drop for Hub {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A fresh temporary directory.
pub fn tempdir() -> tempfile::TempDir {
    tempfile::tempdir().expect("tempdir")
}

/// Writes the bundled field trace (first `seconds` of it) and its sheet into `dir`; returns
/// (trace, sheet) paths.
pub fn field_files(dir: &Path, seconds: f64) -> (PathBuf, PathBuf) {
    let full = std::fs::read_to_string(root().join("data/field-run.csv")).expect("bundled trace");
    let mut out = String::new();
    for (i, l) in full.lines().enumerate() {
        if i > 0 {
            let t: f64 = l.split(',').next().and_then(|t| t.parse().ok()).expect("time");
            if t > seconds {
                break;
            }
        }
        out.push_str(l);
        out.push('\n');
    }
    let trace = dir.join("trace.csv");
    std::fs::write(&trace, out).expect("write trace");
    let sheet = dir.join("sheet.toml");
    std::fs::copy(root().join("data/field-run.toml"), &sheet).expect("copy sheet");
    (trace, sheet)
}

/// Records a run from a simulated unit (separate processes: hub, unit, logger); returns the log
/// path and the flash image of the unit.
pub fn record_run(hub: &Hub, dir: &Path, seconds: f64, speed: f64) -> (PathBuf, PathBuf) {
    let (trace, sheet) = field_files(dir, seconds);
    let log = dir.join("original.log");
    let flash = dir.join("flash.bin");
    let logger = shovel()
        .args([
            "log",
            "--quiet",
            "--json",
            "--until-run-end",
            "--duration",
            "120",
            "--bus",
            &hub.bus("can0"),
            "--out",
        ])
        .arg(&log)
        .arg("--sheet")
        .arg(&sheet)
        .args(["--run-id", "original"])
        .stdout(Stdio::piped())
        .spawn()
        .expect("logger");
    std::thread::sleep(std::time::Duration::from_millis(300));
    ok(shovel()
        .args([
            "daq",
            "simulate",
            "--autostart",
            "--speed",
            &speed.to_string(),
            "--bus",
            &hub.bus("can0"),
            "--trace",
        ])
        .arg(&trace)
        .arg("--flash")
        .arg(&flash));
    let out = logger.wait_with_output().expect("logger output");
    assert!(out.status.success(), "logger failed");
    (log, flash)
}

/// Powers the simulated unit up again on its flash image, serving uploads for up to a minute
/// (`extra` adds options such as `--drop-every N`). Kill the child when done.
pub fn serve_journal(hub: &Hub, dir: &Path, flash: &Path, extra: &[&str]) -> Child {
    let child = shovel()
        .args([
            "daq",
            "simulate",
            "--linger",
            "60",
            "--bus",
            &hub.bus("can0"),
            "--trace",
        ])
        .arg(dir.join("trace.csv"))
        .arg("--flash")
        .arg(flash)
        .args(extra)
        .spawn()
        .expect("start the unit");
    std::thread::sleep(std::time::Duration::from_millis(300));
    child
}
