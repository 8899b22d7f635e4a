//! Every file a user hands the tool, broken at random, gives `Ok` or an error naming the file, and
//! never a panic:
//! uploaded runs (bytes), CSV traces and condition tables, run sheets, surrogate files, scenes,
//! soil-bin files and calibration plans. The text formats are broken the way files get broken —
//! a value replaced by something out of range or of the wrong type, a line dropped or repeated,
//! the text cut short — starting from the bundled, valid files.

use proptest::prelude::*;
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn bundled(rel: &str) -> String {
    std::fs::read_to_string(root().join(rel)).unwrap_or_else(|e| panic!("{rel}: {e}"))
}

/// Values that break a field: out of range, not finite, the wrong type, too large for an integer.
const BAD: &[&str] = &[
    "-1",
    "0",
    "-0.0",
    "nan",
    "inf",
    "-inf",
    "1e308",
    "-1e308",
    "1e-320",
    "18446744073709551616",
    "-9223372036854775808",
    "4294967295",
    "\"\"",
    "\"x\"",
    "[]",
    "[1, 2]",
    "[nan]",
    "{}",
    "true",
    "1979-05-27",
];

/// How one text file is broken.
#[derive(Debug, Clone)]
enum Break {
    /// The value of the `n`-th `key = value` line (modulo their count) replaced by `BAD[k]`.
    Value(usize, usize),
    /// The `n`-th line (modulo the count) dropped.
    Drop(usize),
    /// The `n`-th line repeated.
    Repeat(usize),
    /// The text cut after this fraction of its characters (per mille).
    Cut(usize),
}

fn arb_break() -> impl Strategy<Value = Break> {
    prop_oneof![
        4 => (any::<usize>(), 0..BAD.len()).prop_map(|(n, k)| Break::Value(n, k)),
        1 => any::<usize>().prop_map(Break::Drop),
        1 => any::<usize>().prop_map(Break::Repeat),
        1 => (0usize..1000).prop_map(Break::Cut),
    ]
}

fn apply(text: &str, breaks: &[Break]) -> String {
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    for b in breaks {
        if lines.is_empty() {
            break;
        }
        match *b {
            Break::Value(n, k) => {
                let kv: Vec<usize> = (0..lines.len())
                    .filter(|&i| {
                        let l = lines[i].trim_start();
                        !l.starts_with('#') && l.contains(" = ")
                    })
                    .collect();
                if let Some(&i) = kv.get(n % kv.len().max(1)) {
                    let key = lines[i].split(" = ").next().unwrap_or("").to_string();
                    lines[i] = format!("{key} = {}", BAD[k]);
                }
            }
            Break::Drop(n) => {
                let i = n % lines.len();
                lines.remove(i);
            }
            Break::Repeat(n) => {
                let i = n % lines.len();
                let l = lines[i].clone();
                lines.insert(i, l);
            }
            Break::Cut(per_mille) => {
                let all = lines.join("\n");
                let keep = all.chars().count() * per_mille / 1000;
                lines = all
                    .chars()
                    .take(keep)
                    .collect::<String>()
                    .lines()
                    .map(str::to_string)
                    .collect();
            }
        }
    }
    lines.join("\n") + "\n"
}

/// A bundled TOML file with its relative paths made absolute (so a copy in a temporary directory
/// finds what the original does).
fn absolute_paths(text: &str, dir: &Path) -> String {
    text.lines()
        .map(|l| match l.split_once("= \"../") {
            Some((k, rest)) => format!("{k}= \"{}/../{rest}", dir.display()),
            None => l.to_string(),
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// A CSV-like table: a header of known and unknown column names, rows of numbers and junk.
fn arb_csv(known: &'static [&'static str]) -> impl Strategy<Value = String> {
    let name = prop_oneof![
        4 => proptest::sample::select(known).prop_map(str::to_string),
        1 => "[a-z_/]{0,8}",
    ];
    let cell = prop_oneof![
        6 => (-1e4f64..1e4).prop_map(|x| format!("{x}")),
        1 => proptest::sample::select(&["", "nan", "inf", "-inf", "1e400", "x", "0x10", " 1 "][..]).prop_map(str::to_string),
    ];
    (
        proptest::collection::vec(name, 0..7),
        proptest::collection::vec(proptest::collection::vec(cell, 0..8), 0..12),
        any::<bool>(),
    )
        .prop_map(|(header, rows, increasing)| {
            let mut s = header.join(",") + "\n";
            for (i, r) in rows.iter().enumerate() {
                let mut r = r.clone();
                // Mostly a time that increases, so parsing gets past the first row.
                if increasing && !r.is_empty() {
                    r[0] = format!("{}", i as f64 * 0.005);
                }
                s += &(r.join(",") + "\n");
            }
            s
        })
}

const TRACE_COLUMNS: &[&str] = &[
    "time",
    "draft_force",
    "vertical_force",
    "lateral_force",
    "bridge_temp",
    "depth",
    "ground_speed",
];
const CONDITION_COLUMNS: &[&str] = &[
    "time",
    "speed_m_per_s",
    "depth_m",
    "moisture_pct_wet",
    "draft_force",
    "bulk_density_kg_per_m3",
];

/// A refusal must say which file it is about.
fn names<T, E: std::fmt::Display>(r: Result<T, E>, file: &str) -> Result<Option<T>, TestCaseError> {
    match r {
        Ok(v) => Ok(Some(v)),
        Err(e) => {
            let text = format!("{e:#}");
            prop_assert!(text.contains(file), "the error does not name `{}`: {}", file, text);
            Ok(None)
        }
    }
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// Bundled file `rel`, its relative paths made absolute, broken by `breaks`, written as `name` in
/// a temporary directory (kept alive by the first element).
fn broken_copy(rel: &str, breaks: &[Break], name: &str) -> (tempfile::TempDir, PathBuf) {
    let src = root().join(rel);
    let text = apply(&absolute_paths(&bundled(rel), src.parent().unwrap()), breaks);
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), name, &text);
    (dir, p)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, ..ProptestConfig::default() })]

    #[test]
    fn an_uploaded_run_of_any_bytes_is_decoded_or_refused(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
        let _ = shovel::upload::decode_run_bytes(&bytes);
    }

    #[test]
    fn a_csv_trace_is_read_or_refused(text in arb_csv(TRACE_COLUMNS)) {
        let dir = tempfile::tempdir().unwrap();
        names(shovel::ingest::read_csv(&write(dir.path(), "t.csv", &text)), "t.csv")?;
    }

    #[test]
    fn a_conditions_table_is_read_or_refused(text in arb_csv(CONDITION_COLUMNS), m in proptest::option::of(-5.0f64..30.0)) {
        let dir = tempfile::tempdir().unwrap();
        names(shovel::conditions::read_csv(&write(dir.path(), "c.csv", &text), [None, None, m]), "c.csv")?;
    }

    #[test]
    fn a_broken_run_sheet_is_read_or_refused(breaks in proptest::collection::vec(arb_break(), 1..4)) {
        let text = apply(&bundled("data/field-run.toml"), &breaks);
        if let Some(sheet) = names(shovel::runsheet::RunSheet::from_str(&text, "sheet.toml"), "sheet.toml")? {
            let _ = sheet.check();
            let _ = sheet.to_toml();
        }
    }

    #[test]
    fn a_broken_surrogate_file_is_loaded_or_refused(
        which in 0usize..2,
        breaks in proptest::collection::vec(arb_break(), 1..4),
    ) {
        let file = ["data/surrogate/analytic.toml", "data/surrogate/soilbin.toml"][which];
        let text = apply(&bundled(file), &breaks);
        if let Some(s) = names(shovel::surrogate::Surrogate::parse(&text, "s.toml"), "s.toml")? {
            let _ = s.predict(0.2, 0.1, 9.56);
        }
    }

    #[test]
    fn a_broken_scene_is_loaded_or_refused(
        which in 0usize..3,
        breaks in proptest::collection::vec(arb_break(), 1..4),
    ) {
        let file = ["sim/scenes/drop.toml", "sim/scenes/bed.toml", "sim/scenes/blade.toml"][which];
        let text = apply(&absolute_paths(&bundled(file), &root().join("sim/scenes")), &breaks);
        names(shovel_sim::scene::Scene::parse(&text, "scene.toml"), "scene.toml")?;
    }

    #[test]
    fn a_broken_soil_bin_file_is_resolved_or_refused(
        which in 0usize..3,
        breaks in proptest::collection::vec(arb_break(), 1..4),
    ) {
        let file = ["examples/soilbin/coarse.toml", "examples/soilbin/surrogate-run.toml", "examples/soilbin/surrogate-run-bonded.toml"][which];
        let (_dir, p) = broken_copy(file, &breaks, "bin.toml");
        names(shovel::soilbincli::resolve(Some(&p), None, None, None, None), "bin.toml")?;
    }

    #[test]
    fn a_broken_calibration_plan_is_loaded_or_refused(
        which in 0usize..4,
        breaks in proptest::collection::vec(arb_break(), 1..4),
    ) {
        let file = ["examples/calibrate/analytic.toml", "examples/calibrate/repose.toml", "examples/calibrate/ucs.toml", "examples/calibrate/ucs-demo.toml"][which];
        let (_dir, p) = broken_copy(file, &breaks, "plan.toml");
        names(shovel::calibrate::Plan::load(&p), "plan.toml")?;
    }
}
