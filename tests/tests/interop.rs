//! Third-party tools on our files and our bus: python-can's socketcand interface on the vbus hub,
//! cantools with our DBC, python-can's log reader, and can-utils' `log2long` as a validator.

use shovel_tests::*;
use std::io::{BufRead, BufReader};
use std::process::Stdio;

#[test]
fn python_can_receives_a_replayed_trace_and_cantools_decodes_it_to_the_hdf5_values() {
    let dir = tempdir();
    let d = dir.path();
    let hub = Hub::start();
    let (log, _) = record_run(&hub, d, 2.0, 8.0);
    let sheet = log.with_extension("toml");
    let campaign = d.join("c.h5");
    ok(shovel()
        .arg("ingest")
        .arg(&log)
        .arg("--sheet")
        .arg(&sheet)
        .arg("--campaign")
        .arg(&campaign));
    let n = std::fs::read_to_string(&log).unwrap().lines().count();

    // python-can joins the hub through its socketcand interface.
    let (host, port) = hub.addr.rsplit_once(':').unwrap();
    let rx_log = d.join("python-can.log");
    let mut py = python()
        .arg(root().join("tests/python/socketcand_rx.py"))
        .args([host, port, "can0", &n.to_string()])
        .arg(&rx_log)
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut out = BufReader::new(py.stdout.take().unwrap());
    let mut line = String::new();
    out.read_line(&mut line).unwrap();
    assert_eq!(line.trim(), "ready");
    ok(shovel()
        .arg("replay")
        .arg(&log)
        .args(["--bus", &hub.bus("can0"), "--speed", "10"]));
    line.clear();
    out.read_line(&mut line).unwrap();
    assert!(py.wait().unwrap().success());
    assert_eq!(
        line.trim(),
        n.to_string(),
        "python-can received {} of {n} frames",
        line.trim()
    );

    // What python-can received, decoded by cantools with our DBC, equals the HDF5 values.
    ok(python()
        .arg(root().join("tests/python/decode_with_dbc.py"))
        .arg(root().join("firmware/shovel-daq.dbc"))
        .arg(&rx_log)
        .arg(&campaign)
        .arg("original"));
    // python-can's own log (with ` R` suffixes) is a valid candump log for our reader too.
    let text = std::fs::read_to_string(&rx_log).unwrap();
    assert!(text.lines().all(|l| shovel::candump::parse_line(l).is_ok()));
}

#[test]
fn our_candump_logs_pass_can_utils_log2long() {
    let dir = tempdir();
    let hub = Hub::start();
    let (log, _) = record_run(&hub, dir.path(), 1.0, 8.0);
    let input = std::fs::File::open(&log).unwrap();
    let out = std::process::Command::new("log2long")
        .stdin(input)
        .output()
        .expect("log2long from Debian's can-utils (installed by .ci/run)");
    assert!(out.status.success(), "log2long rejected the log");
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        text.lines().count(),
        std::fs::read_to_string(&log).unwrap().lines().count()
    );
    assert!(text.contains("18FF1081   [8]"), "{}", text.lines().next().unwrap_or(""));
}

#[test]
fn dbc_decodes_every_firmware_frame_to_the_same_physical_values() {
    // `cargo test` builds the workspace's examples next to its binaries.
    let exe = shovel_bin().with_file_name("examples").join("dbc_vectors");
    let vectors = ok(&mut std::process::Command::new(&exe));
    let mut py = python()
        .arg(root().join("tests/python/check_dbc.py"))
        .current_dir(root())
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    use std::io::Write;
    py.stdin.take().unwrap().write_all(&vectors.stdout).unwrap();
    let out = py.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "cantools disagrees with the firmware:\n{}",
        String::from_utf8_lossy(&out.stdout)
    );
}
