//! Bad input at the command line: a clear error naming the file, line and field, a non-zero exit,
//! and nothing lost.

use shovel::candump::write_line;
use shovel_firmware::protocol::{Message, RunMeta, SampleA, SampleB, UNIT_SA};
use shovel_tests::*;

fn good_log(n: u16) -> String {
    let mut s = String::new();
    let meta = RunMeta::Ident {
        session: 1,
        run: 1,
        output_rate_hz: 200,
        filter_kind: 1,
    };
    write_line(
        &mut s,
        1_000_000_000,
        "can0",
        &Message::RunMeta(meta).encode(UNIT_SA).into(),
        None,
    );
    for i in 0..n {
        let t = 1_000_000_000 + i64::from(i) * 5_000_000 + 1000;
        let a = SampleA {
            seq: i as u8,
            index: i,
            draft_raw: 40_000,
            vertical_raw: -1000,
        };
        let b = SampleB {
            seq: i as u8,
            index: i,
            lateral_raw: 5,
            temp_raw: 2000,
            flags: 0,
        };
        write_line(&mut s, t, "can0", &Message::SampleA(a).encode(UNIT_SA).into(), None);
        write_line(
            &mut s,
            t + 10,
            "can0",
            &Message::SampleB(b).encode(UNIT_SA).into(),
            None,
        );
    }
    s
}

fn setup(log_text: &str) -> (tempfile::TempDir, std::path::PathBuf, std::path::PathBuf) {
    let dir = tempdir();
    let log = dir.path().join("run.log");
    std::fs::write(&log, log_text).unwrap();
    let sheet = dir.path().join("run.toml");
    std::fs::copy(root().join("data/field-run.toml"), &sheet).unwrap();
    (dir, log, sheet)
}

fn ingest_err(log: &std::path::Path, sheet: &std::path::Path, campaign: &std::path::Path) -> String {
    fails(
        shovel()
            .arg("ingest")
            .arg(log)
            .arg("--sheet")
            .arg(sheet)
            .arg("--campaign")
            .arg(campaign),
    )
}

#[test]
fn bad_log_lines_name_file_and_line_and_leave_the_campaign_intact() {
    let (dir, log, sheet) = setup(&good_log(50));
    let campaign = dir.path().join("c.h5");
    ok(shovel()
        .arg("ingest")
        .arg(&log)
        .arg("--sheet")
        .arg(&sheet)
        .arg("--campaign")
        .arg(&campaign));
    let before = std::fs::read(&campaign).unwrap();
    let cases: [(&str, &str, &str); 4] = [
        ("(1.5) can0 123#0", "data must be hex", ":4:"),
        ("(0.5) can0 123#00", "time goes backwards", ":4:"),
        ("(9.0) can0 18FF1081#0011", "DLC 2, expected 8", ":4:"),
        (
            "(9.0) can0 18FF0281#FF00000000000000",
            "field Page has undefined value 255",
            ":4:",
        ),
    ];
    for (bad, msg, line) in cases {
        let mut lines: Vec<&str> = good_log(50).leak().lines().collect();
        lines.insert(3, bad);
        let path = dir.path().join("bad.log");
        std::fs::write(&path, lines.join("\n")).unwrap();
        let mut s2 = std::fs::read_to_string(&sheet).unwrap();
        s2 = s2.replace("demo-field-run", "bad-run");
        let sheet2 = dir.path().join("bad.toml");
        std::fs::write(&sheet2, s2).unwrap();
        let err = ingest_err(&path, &sheet2, &campaign);
        assert!(
            err.contains(msg) && err.contains(&format!("bad.log{line}")),
            "{bad}: {err}"
        );
        assert_eq!(
            std::fs::read(&campaign).unwrap(),
            before,
            "a failed ingest changed the campaign"
        );
    }
}

#[test]
fn impossible_run_sheet_fields_are_named() {
    let (dir, log, sheet) = setup(&good_log(10));
    let text = std::fs::read_to_string(&sheet).unwrap();
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, text.replace("value_pct = 9.41", "value_pct = 140")).unwrap();
    let err = ingest_err(&log, &bad, &dir.path().join("c.h5"));
    assert!(
        err.contains("moisture[0].value_pct") && err.contains("bad.toml:"),
        "{err}"
    );
    std::fs::write(&bad, text.replace("operator = \"demo\"\n", "")).unwrap();
    let err = ingest_err(&log, &bad, &dir.path().join("c.h5"));
    assert!(err.contains("operator"), "{err}");
    assert!(
        !dir.path().join("c.h5").exists(),
        "nothing may be written for a bad sheet"
    );
}

#[test]
fn corrupted_upload_is_refused() {
    // A real uploaded run: journal records of a small run written by the firmware's journal.
    use shovel_firmware::journal::{encode_record, encode_samples, RecordKind, StoredSample};
    let mut bytes = Vec::new();
    let mut buf = [0u8; 600];
    let mut meta = Vec::new();
    meta.extend_from_slice(
        &Message::RunMeta(RunMeta::Ident {
            session: 1,
            run: 1,
            output_rate_hz: 200,
            filter_kind: 1,
        })
        .encode(UNIT_SA)
        .data,
    );
    let n = encode_record(RecordKind::RunStart, 1, 1, 1, &meta, &mut buf).unwrap();
    bytes.extend_from_slice(&buf[..n]);
    let samples = [StoredSample {
        draft_raw: 100,
        vertical_raw: 2,
        lateral_raw: 3,
        temp_raw: 4,
        flags: 0,
    }; 8];
    let mut p = [0u8; 512];
    let pl = encode_samples(0, &samples, &mut p).unwrap();
    let n = encode_record(RecordKind::Samples, 1, 1, 2, &p[..pl], &mut buf).unwrap();
    bytes.extend_from_slice(&buf[..n]);
    let (dir, _, sheet) = setup("");
    let shr = dir.path().join("run.shr");
    std::fs::write(&shr, &bytes).unwrap();
    ok(shovel()
        .arg("ingest")
        .arg(&shr)
        .arg("--sheet")
        .arg(&sheet)
        .arg("--campaign")
        .arg(dir.path().join("ok.h5")));
    let mut bad = bytes.clone();
    let k = bad.len() - 10;
    bad[k] ^= 0x40;
    std::fs::write(&shr, &bad).unwrap();
    let err = ingest_err(&shr, &sheet, &dir.path().join("c.h5"));
    assert!(err.contains("run.shr") && err.contains("CRC"), "{err}");
}

#[test]
fn bad_bus_and_unknown_trace_kinds_are_clear() {
    let err = fails(shovel().args(["log", "--bus", "can0", "--out", "/tmp/x.log"]));
    assert!(err.contains("expected vbus:"), "{err}");
    let err = fails(shovel().args([
        "log",
        "--bus",
        "socketcan:can0",
        "--out",
        "/tmp/x.log",
        "--duration",
        "1",
    ]));
    assert!(err.contains("SocketCAN"), "{err}");
    let (dir, _, sheet) = setup("");
    let f = dir.path().join("trace.xyz");
    std::fs::write(&f, "x").unwrap();
    let err = ingest_err(&f, &sheet, &dir.path().join("c.h5"));
    assert!(err.contains("unknown trace kind"), "{err}");
}

#[test]
fn log_refuses_to_overwrite_an_existing_log_and_keeps_it() {
    let dir = tempdir();
    let log = dir.path().join("field.log");
    std::fs::write(&log, "(1.000000) can0 123#00\n").unwrap();
    // Checked before the bus is opened: nothing listens on port 1.
    let err = fails(
        shovel()
            .args([
                "log",
                "--quiet",
                "--bus",
                "vbus://127.0.0.1:1/can0",
                "--duration",
                "1",
                "--out",
            ])
            .arg(&log),
    );
    assert!(
        err.contains("field.log") && err.contains("exists") && err.contains("--force"),
        "{err}"
    );
    assert_eq!(std::fs::read_to_string(&log).unwrap(), "(1.000000) can0 123#00\n");
}

#[test]
fn soil_commands_compute_the_mass_balance_and_refuse_impossible_input() {
    let out = ok(shovel().args(["soil", "water", "--mass-g", "1000", "--from-pct", "5", "--to-pct", "12"]));
    let text = String::from_utf8_lossy(&out.stdout);
    // Dry mass 950 g is conserved: 950 / (1 − 0.12) = 1079.545 g, so 79.545 g of water.
    assert!(
        text.contains("target mass 1079.545 g") && text.contains("water to add 79.545 g"),
        "{text}"
    );
    let out = ok(shovel().args(["soil", "moisture", "--wet-g", "120", "--dry-g", "100"]));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("16.667 % wet basis") && text.contains("20.000 % dry basis"),
        "{text}"
    );
    let err = fails(shovel().args(["soil", "moisture", "--wet-g", "100", "--dry-g", "120"]));
    assert!(err.contains("dry"), "{err}");
    let err = fails(shovel().args(["soil", "water", "--mass-g", "-1", "--from-pct", "5", "--to-pct", "12"]));
    assert!(err.contains("mass"), "{err}");
}

#[test]
fn negative_infinite_and_zero_numbers_on_time_and_speed_flags_are_refused_by_name() {
    let dir = tempdir();
    let log = dir.path().join("x.log");
    std::fs::write(&log, "(1.000000) can0 123#00\n").unwrap();
    let log_s = log.to_str().unwrap();
    // Each is refused by the argument parser, before any bus is opened (nothing listens on port 1).
    // A negative value needs `--flag=-1`: as a separate word clap takes it for a flag and refuses that.
    let cases: [(&[&str], &str); 7] = [
        (
            &[
                "log",
                "--bus",
                "vbus://127.0.0.1:1/can0",
                "--out",
                "/tmp/never.log",
                "--duration=-1",
            ],
            "--duration",
        ),
        (
            &[
                "log",
                "--bus",
                "vbus://127.0.0.1:1/can0",
                "--out",
                "/tmp/never.log",
                "--duration",
                "inf",
            ],
            "--duration",
        ),
        (
            &[
                "upload",
                "--bus",
                "vbus://127.0.0.1:1/can0",
                "--list",
                "--timeout",
                "nan",
            ],
            "--timeout",
        ),
        (
            &["replay", log_s, "--bus", "vbus://127.0.0.1:1/can0", "--speed", "0"],
            "--speed",
        ),
        (
            &["replay", log_s, "--bus", "vbus://127.0.0.1:1/can0", "-t", "--gap-ms=-5"],
            "--gap-ms",
        ),
        (
            &[
                "daq",
                "simulate",
                "--bus",
                "vbus://127.0.0.1:1/can0",
                "--trace",
                log_s,
                "--linger=-1",
            ],
            "--linger",
        ),
        (&["bench", "replay", "--rate", "0"], "--rate"),
    ];
    for (args, flag) in cases {
        let err = fails(shovel().args(args));
        assert!(err.contains(flag) && !err.contains("panicked"), "{args:?}: {err}");
    }
    // Positive but so slow that the pacing's durations would overflow.
    let err = fails(shovel().args(["replay", log_s, "--bus", "vbus://127.0.0.1:1/can0", "--speed", "1e-300"]));
    assert!(
        err.contains("expected a factor from 0.001 to 1000000") && !err.contains("panicked"),
        "{err}"
    );
    let err = fails(shovel().args(["bench", "replay", "--rate", "10", "--seconds", "0.01"]));
    assert!(err.contains("no frame to replay") && !err.contains("panicked"), "{err}");
}

#[test]
fn a_csv_column_named_like_a_run_table_or_repeated_is_refused_by_name_and_the_campaign_kept() {
    let dir = tempdir();
    let sheet = dir.path().join("run.toml");
    std::fs::copy(root().join("data/field-run.toml"), &sheet).unwrap();
    let campaign = dir.path().join("c.h5");
    std::fs::write(&campaign, b"not touched").unwrap();
    for (header, want) in [
        (
            "time,draft_force,depth",
            "column `depth`: the name of one of the run's own tables",
        ),
        ("time,draft_force,draft_force", "column `draft_force` appears twice"),
        ("time,draft_force,", "column 3: `` is not a channel name"),
        ("time,a/b", "column 2: `a/b` is not a channel name"),
    ] {
        let csv = dir.path().join("run.csv");
        let cols = header.split(',').count();
        let row = |t: f64| {
            std::iter::once(t.to_string())
                .chain((1..cols).map(|_| "1".into()))
                .collect::<Vec<_>>()
                .join(",")
        };
        std::fs::write(&csv, format!("{header}\n{}\n{}\n", row(0.0), row(0.005))).unwrap();
        let err = ingest_err(&csv, &sheet, &campaign);
        assert!(err.contains("run.csv:1:") && err.contains(want), "{header}: {err}");
        assert_eq!(std::fs::read(&campaign).unwrap(), b"not touched");
    }
}
