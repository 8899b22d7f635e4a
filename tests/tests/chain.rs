//! The field chain across separate processes on a virtual bus: simulated unit, logger, replayer,
//! uploader, ingest; and the HDF5 files read back by h5py.

use shovel_tests::*;
use std::process::Stdio;

fn ingest(trace: &std::path::Path, sheet: &std::path::Path, campaign: &std::path::Path) -> serde_json::Value {
    json(&ok(shovel()
        .arg("ingest")
        .arg(trace)
        .arg("--sheet")
        .arg(sheet)
        .arg("--campaign")
        .arg(campaign)
        .arg("--json")))
}

fn with_run_id(src: &std::path::Path, dst: &std::path::Path, id: &str) {
    let text = std::fs::read_to_string(src).unwrap();
    let mut v: toml::Table = text.parse().unwrap();
    v.insert("run_id".into(), toml::Value::String(id.into()));
    std::fs::write(dst, toml::to_string(&v).unwrap()).unwrap();
}

#[test]
fn replayed_trace_logs_to_the_same_hdf5_and_upload_matches_live() {
    let dir = tempdir();
    let d = dir.path();
    let hub = Hub::start();
    // 1. A simulated unit streams a run; the logger records it (the "original trace").
    let (original, flash) = record_run(&hub, d, 4.0, 4.0);
    let sheet = original.with_extension("toml");
    let campaign = d.join("campaign.h5");
    let s0 = ingest(&original, &sheet, &campaign);
    let samples = s0["samples"].as_u64().unwrap();
    assert!(samples >= 790, "{s0}");
    assert_eq!(s0["link"]["lost_a"], 0);

    // 2. The replayer puts the original trace back on the bus; a second logger records it.
    let replayed = d.join("replayed.log");
    // A sheet the operator already completed is kept, not replaced by an empty template.
    let sheet2 = d.join("replayed.toml");
    std::fs::write(&sheet2, "# completed by the operator\n").unwrap();
    let logger = shovel()
        .args(["log", "--quiet", "--json", "--bus", &hub.bus("can0"), "--out"])
        .arg(&replayed)
        .args(["--frames", &s0["link"]["frames_total"].to_string(), "--duration", "60"])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(300));
    ok(shovel()
        .arg("replay")
        .arg(&original)
        .args(["--bus", &hub.bus("can0"), "--speed", "4"]));
    assert!(logger.wait_with_output().unwrap().status.success());
    assert_eq!(
        std::fs::read_to_string(&sheet2).unwrap(),
        "# completed by the operator\n"
    );
    with_run_id(&sheet, &sheet2, "replayed");
    let s1 = ingest(&replayed, &sheet2, &campaign);
    assert_eq!(s1["samples"], s0["samples"]);

    // 3. The unit powers up again and serves its journal; the run is uploaded and ingested.
    let mut unit = serve_journal(&hub, d, &flash, &[]);
    let list = json(&ok(shovel().args([
        "upload",
        "--list",
        "--json",
        "--bus",
        &hub.bus("can0"),
    ])));
    let run = list[0]["run"].as_u64().unwrap();
    let shr = d.join("run.shr");
    ok(shovel()
        .args([
            "upload",
            "--json",
            "--bus",
            &hub.bus("can0"),
            "--run",
            &run.to_string(),
            "--out",
        ])
        .arg(&shr));
    let _ = unit.kill();
    let _ = unit.wait();
    let sheet3 = d.join("run.toml");
    with_run_id(&sheet, &sheet3, "uploaded");
    let s2 = ingest(&shr, &sheet3, &campaign);
    assert_eq!(s2["samples"], s0["samples"]);

    // 4. h5py: every channel equal sample for sample across the three runs; layout as documented.
    ok(python()
        .arg(root().join("tests/python/check_hdf5.py"))
        .arg(&campaign)
        .args(["original", "replayed", "uploaded"]));
}

#[test]
fn ingest_is_idempotent_atomic_and_refuses_duplicates_and_foreign_files() {
    let dir = tempdir();
    let d = dir.path();
    let hub = Hub::start();
    let (log, _) = record_run(&hub, d, 1.0, 8.0);
    let sheet = log.with_extension("toml");
    let campaign = d.join("c.h5");
    assert_eq!(ingest(&log, &sheet, &campaign)["outcome"], "added");
    let before = std::fs::read(&campaign).unwrap();
    assert_eq!(ingest(&log, &sheet, &campaign)["outcome"], "unchanged");
    assert_eq!(
        std::fs::read(&campaign).unwrap(),
        before,
        "a second identical ingest must not touch the file"
    );

    // The same run id with other data: refused, file untouched; with --replace: replaced.
    let other = d.join("other.log");
    let text = std::fs::read_to_string(&log).unwrap();
    let cut: String = text
        .lines()
        .take(text.lines().count() / 2)
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::write(&other, cut).unwrap();
    let err = fails(
        shovel()
            .arg("ingest")
            .arg(&other)
            .arg("--sheet")
            .arg(&sheet)
            .arg("--campaign")
            .arg(&campaign),
    );
    assert!(err.contains("already in the campaign"), "{err}");
    assert_eq!(std::fs::read(&campaign).unwrap(), before);
    ok(shovel()
        .arg("ingest")
        .arg(&other)
        .arg("--sheet")
        .arg(&sheet)
        .arg("--campaign")
        .arg(&campaign)
        .arg("--replace"));

    // An HDF5 file that is not ours is refused and left as it was.
    let foreign = d.join("foreign.h5");
    ok(python()
        .args([
            "-c",
            "import h5py,sys; h5py.File(sys.argv[1],'w').create_dataset('x', data=[1,2,3])",
        ])
        .arg(&foreign));
    let fb = std::fs::read(&foreign).unwrap();
    let err = fails(
        shovel()
            .arg("ingest")
            .arg(&log)
            .arg("--sheet")
            .arg(&sheet)
            .arg("--campaign")
            .arg(&foreign),
    );
    assert!(err.contains("not a shovel campaign file"), "{err}");
    assert_eq!(std::fs::read(&foreign).unwrap(), fb);
    // No temporary file is left behind.
    let leftovers: Vec<_> = std::fs::read_dir(d)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains(".tmp-"))
        .collect();
    assert!(leftovers.is_empty());
}

#[test]
fn injected_loss_duplication_and_reordering_are_counted_exactly() {
    let dir = tempdir();
    let d = dir.path();
    let hub = Hub::start();
    let (log, _) = record_run(&hub, d, 2.0, 8.0);
    let sheet = log.with_extension("toml");
    let lines: Vec<String> = std::fs::read_to_string(&log)
        .unwrap()
        .lines()
        .map(str::to_string)
        .collect();
    // Sample frames A are PGN FF10, B FF11.
    let is = |l: &str, pgn: &str| l.contains(&format!("18{pgn}81#"));
    let a_lines: Vec<usize> = (0..lines.len()).filter(|&i| is(&lines[i], "FF10")).collect();
    let b_lines: Vec<usize> = (0..lines.len()).filter(|&i| is(&lines[i], "FF11")).collect();
    let mut drop = std::collections::BTreeSet::new();
    for k in [10, 11, 12, 50] {
        drop.insert(a_lines[k]); // 4 A frames lost
    }
    for k in [11, 200] {
        drop.insert(b_lines[k]); // 2 B frames lost; sample 11 now has no frame: a gap
    }
    let dup = [a_lines[100], b_lines[150], a_lines[151]];
    // Reorder: swap the payloads of two consecutive A frames, keeping the time stamps in order.
    let (r1, r2) = (a_lines[300], a_lines[301]);
    let payload = |l: &str| l.split_once(' ').unwrap().1.to_string();
    let stamp = |l: &str| l.split_once(' ').unwrap().0.to_string();
    let mut out = Vec::new();
    for (i, l) in lines.iter().enumerate() {
        if drop.contains(&i) {
            continue;
        }
        let l = if i == r1 {
            format!("{} {}", stamp(l), payload(&lines[r2]))
        } else if i == r2 {
            format!("{} {}", stamp(l), payload(&lines[r1]))
        } else {
            l.clone()
        };
        out.push(l.clone());
        if dup.contains(&i) {
            out.push(l);
        }
    }
    let bad = d.join("injected.log");
    std::fs::write(&bad, out.join("\n") + "\n").unwrap();
    let s = json(&ok(shovel()
        .arg("ingest")
        .arg(&bad)
        .arg("--sheet")
        .arg(&sheet)
        .arg("--campaign")
        .arg(d.join("c.h5"))
        .arg("--json")));
    let link = &s["link"];
    assert_eq!(link["lost_a"], 4, "{link}");
    assert_eq!(link["lost_b"], 2, "{link}");
    assert_eq!(link["duplicated"], 3, "{link}");
    // A301 now arrives before B300 and A300: two late frames.
    assert_eq!(link["reordered"], 2, "{link}");
    assert_eq!(link["samples_missing"], 1, "{link}");
    ok(python()
        .arg(root().join("tests/python/check_gaps.py"))
        .arg(d.join("c.h5"))
        .args(["original", "11", "1"]));
}

#[test]
fn a_killed_logger_leaves_only_whole_lines() {
    let dir = tempdir();
    let d = dir.path();
    let hub = Hub::start();
    let (trace, _) = field_files(d, 3.0);
    let log = d.join("killed.log");
    let mut logger = shovel()
        .args(["log", "--quiet", "--bus", &hub.bus("can0"), "--out"])
        .arg(&log)
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(300));
    let mut unit = shovel()
        .args([
            "daq",
            "simulate",
            "--autostart",
            "--speed",
            "1",
            "--bus",
            &hub.bus("can0"),
            "--trace",
        ])
        .arg(&trace)
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(1800));
    // SIGKILL: no chance to flush.
    let _ = logger.kill();
    let _ = logger.wait();
    let _ = unit.kill();
    let _ = unit.wait();
    let text = std::fs::read_to_string(&log).unwrap();
    assert!(text.ends_with('\n'), "the last line is torn");
    let n = text.lines().count();
    assert!(
        n > 200,
        "only {n} lines after 1.5 s of logging: more than 100 ms was lost"
    );
    for (i, l) in text.lines().enumerate() {
        assert!(shovel::candump::parse_line(l).is_ok(), "line {} damaged: {l}", i + 1);
    }
    // The log stays readable by python-can.
    ok(python()
        .args([
            "-c",
            "import can,sys; n=sum(1 for _ in can.LogReader(sys.argv[1])); print(n)",
        ])
        .arg(&log));
}

#[test]
fn an_hdf5_run_replays_its_raw_frames_exactly() {
    let dir = tempdir();
    let d = dir.path();
    let hub = Hub::start();
    let (log, _) = record_run(&hub, d, 1.0, 8.0);
    let campaign = d.join("c.h5");
    ok(shovel()
        .arg("ingest")
        .arg(&log)
        .arg("--sheet")
        .arg(log.with_extension("toml"))
        .arg("--campaign")
        .arg(&campaign));
    let original: Vec<String> = std::fs::read_to_string(&log)
        .unwrap()
        .lines()
        .map(|l| l.split_once(' ').unwrap().1.to_string())
        .collect();
    let out = d.join("from-h5.log");
    let logger = shovel()
        .args(["log", "--quiet", "--bus", &hub.bus("can0"), "--out"])
        .arg(&out)
        .args(["--frames", &original.len().to_string(), "--duration", "60"])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(300));
    ok(shovel().arg("replay").arg(&campaign).args([
        "--run",
        "original",
        "--bus",
        &hub.bus("can0"),
        "-t",
        "-g",
        "0.05",
    ]));
    assert!(logger.wait_with_output().unwrap().status.success());
    let replayed: Vec<String> = std::fs::read_to_string(&out)
        .unwrap()
        .lines()
        .map(|l| l.split_once(' ').unwrap().1.to_string())
        .collect();
    assert_eq!(replayed, original, "interface, id and data of every frame in order");
}

#[test]
fn ctrl_c_stops_the_logger_cleanly_with_a_run_sheet() {
    let dir = tempdir();
    let d = dir.path();
    let hub = Hub::start();
    let (trace, _) = field_files(d, 3.0);
    let log = d.join("stopped.log");
    let logger = shovel()
        .args(["log", "--quiet", "--json", "--bus", &hub.bus("can0"), "--out"])
        .arg(&log)
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(300));
    let mut unit = shovel()
        .args([
            "daq",
            "simulate",
            "--autostart",
            "--speed",
            "2",
            "--bus",
            &hub.bus("can0"),
            "--trace",
        ])
        .arg(&trace)
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(1500));
    // SAFETY: sending SIGINT to our own child process.
    unsafe { libc::kill(logger.id() as i32, libc::SIGINT) };
    let out = logger.wait_with_output().unwrap();
    let _ = unit.kill();
    let _ = unit.wait();
    assert!(out.status.success(), "Ctrl-C must be a clean stop");
    let summary = json(&out);
    let text = std::fs::read_to_string(&log).unwrap();
    assert_eq!(
        text.lines().count() as u64,
        summary["frames"].as_u64().unwrap(),
        "every frame counted is in the log"
    );
    // The sheet beside the log is a template the operator completes; it parses as TOML.
    let sheet = std::fs::read_to_string(log.with_extension("toml")).unwrap();
    let v: toml::Table = sheet.parse().unwrap();
    assert!(v["run_id"].as_str().unwrap().starts_with('s'), "{sheet}");
}

#[test]
fn csv_from_another_daq_is_ingested_with_its_own_time_axis() {
    let dir = tempdir();
    let d = dir.path();
    let (trace, sheet) = field_files(d, 1.0);
    let campaign = d.join("c.h5");
    let s = json(&ok(shovel()
        .arg("ingest")
        .arg(&trace)
        .arg("--sheet")
        .arg(&sheet)
        .arg("--campaign")
        .arg(&campaign)
        .arg("--json")));
    assert_eq!(s["samples"], 501);
    assert!((s["rate_hz"].as_f64().unwrap() - 500.0).abs() < 1e-6);
    ok(python().args(["-c", "import h5py,sys,numpy as np; g=h5py.File(sys.argv[1])['runs/demo-field-run']; t=g['time'][:]; assert abs(t[-1]-1.0)<1e-9 and len(t)==501; assert np.isnan(g['rx_time'][:]).all()"]).arg(&campaign));
}

#[test]
fn an_interrupted_upload_over_a_lossy_link_resumes_and_verifies() {
    let dir = tempdir();
    let d = dir.path();
    let hub = Hub::start();
    let (log, flash) = record_run(&hub, d, 3.0, 8.0);
    // The unit comes back on a link that loses every 23rd frame it sends.
    let mut unit = serve_journal(&hub, d, &flash, &["--drop-every", "23"]);
    let shr = d.join("run.shr");
    let up = |extra: &[&str]| {
        let mut c = shovel();
        c.args([
            "upload",
            "--json",
            "--timeout",
            "0.2",
            "--bus",
            &hub.bus("can0"),
            "--run",
            "1",
            "--out",
        ])
        .arg(&shr)
        .args(extra);
        c
    };
    let err = fails(&mut up(&["--stop-after-blocks", "5"]));
    assert!(err.contains("resumes at block 5"), "{err}");
    assert!(!shr.exists());
    let part = std::fs::metadata(d.join("run.shr.part")).unwrap().len();
    assert_eq!(part, 5 * 448, "five whole verified blocks are kept");
    let r = json(&ok(&mut up(&[])));
    let _ = unit.kill();
    let _ = unit.wait();
    assert_eq!(r["resumed_from_block"], 5, "{r}");
    assert!(
        r["retries"].as_u64().unwrap() > 0,
        "a lossy link must have needed re-requests: {r}"
    );
    // The resumed upload is the same run the live log recorded.
    let campaign = d.join("c.h5");
    let sheet = log.with_extension("toml");
    let live = json(&ok(shovel()
        .arg("ingest")
        .arg(&log)
        .arg("--sheet")
        .arg(&sheet)
        .arg("--campaign")
        .arg(&campaign)
        .arg("--json")));
    let sheet2 = d.join("up.toml");
    with_run_id(&sheet, &sheet2, "uploaded");
    let upl = json(&ok(shovel()
        .arg("ingest")
        .arg(&shr)
        .arg("--sheet")
        .arg(&sheet2)
        .arg("--campaign")
        .arg(&campaign)
        .arg("--json")));
    assert_eq!(live["samples"], upl["samples"]);
    assert_eq!(live["mean_draft_n"], upl["mean_draft_n"]);
}
