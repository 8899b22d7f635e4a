//! Checkpoint and restart of a soil-bin run on a reduced two-layer bed: a run stopped after a
//! layer, at the cut's start, inside the cut, or killed by a failing output resumes to the
//! uninterrupted run's trace bit for bit; a checkpoint of another bin or a damaged one is refused
//! by file.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use shovel_sim::output::OutputError;
use shovel_sim::soilbin::{
    run_soil_bin, Checkpointing, ResumableRun, RunEnd, RunPoint, SoilBin, SoilBinError, SoilBinResult, Stage,
};

mod common;

/// The soil-bin tests' reduced bed in two layers and a short cut that reaches the soil, with
/// bonds stiff enough that the bed and the cut run on different steps (a checkpoint of either
/// restores its own).
fn tiny() -> SoilBin {
    let mut b = common::tiny_bin();
    let bond = b.bond.as_mut().unwrap();
    bond.normal_stiffness = 6.4e9;
    bond.shear_stiffness = 6.4e9;
    b.layers = 2;
    b.layer_settle_time = 0.1;
    b.travel_time = 0.3;
    b.start_x = Some(-0.01);
    b.steady_after = Some(0.01);
    b
}

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("shovel-soilbin-restart-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn plan(path: &Path, every: Duration, stop_now: bool) -> Checkpointing {
    Checkpointing {
        path: path.to_path_buf(),
        every,
        stop_at: stop_now.then(Instant::now),
    }
}

fn assert_same_trace(a: &SoilBinResult, b: &SoilBinResult) {
    // The reference cut works the soil: there is something to compare.
    assert!(a.mean_draft > 0.0 && a.bonds_intact_end < a.bonds_formed, "{a:?}");
    assert!(a.time_step < a.bed_time_step, "{} / {}", a.time_step, a.bed_time_step);
    // Everything but the wall time, to the last bit (Debug of f64 round-trips).
    let text = |r: &SoilBinResult| {
        format!(
            "{:?}",
            SoilBinResult {
                wall_time_s: 0.0,
                ..r.clone()
            }
        )
    };
    assert_eq!(text(a), text(b));
}

fn go(bin: &SoilBin, ckpt: Checkpointing) -> (Option<RunPoint>, RunEnd, Vec<RunPoint>) {
    let run = ResumableRun::open(bin, ckpt).unwrap();
    let from = run.resumed_at();
    let mut saved = Vec::new();
    let end = run.run(|_, _, _| {}, |_| Ok(()), |p, _| saved.push(*p)).unwrap();
    (from, end, saved)
}

#[test]
fn a_run_stopped_at_every_kind_of_checkpoint_resumes_to_the_same_trace() {
    let bin = tiny();
    let reference = run_soil_bin(&bin).unwrap();
    let d = dir("walk");
    let path = d.join("soilbin.ckpt");
    // Each part stops at its first checkpoint: after layer 1, after layer 2, at the cut's start,
    // at the cut's first sample; then the rest in one part.
    let mut stops = Vec::new();
    let mut from = None;
    for _ in 0..4 {
        let (resumed, end, saved) = go(&bin, plan(&path, Duration::from_secs(3600), true));
        assert_eq!(resumed, from, "each part resumes where the last stopped");
        let RunEnd::Stopped(p) = end else {
            panic!("did not stop")
        };
        assert_eq!(saved, vec![p], "one checkpoint, the one it stopped at");
        stops.push((p.stage, p.layers_done, p.samples));
        from = Some(p);
    }
    assert_eq!(
        stops,
        vec![
            (Stage::Bed, 1, 0),
            (Stage::Bed, 2, 0),
            (Stage::Cut, 2, 0),
            (Stage::Cut, 2, 1)
        ]
    );
    let (resumed, end, _) = go(&bin, plan(&path, Duration::from_secs(3600), false));
    assert_eq!(resumed, from);
    let RunEnd::Finished(r) = end else {
        panic!("stopped again")
    };
    assert_same_trace(&reference, &r);
    // The caller removes the last checkpoint once it has saved the result.
    assert!(path.exists());
    let _ = std::fs::remove_dir_all(d);
}

#[test]
fn a_run_killed_inside_the_cut_resumes_from_its_last_sample_bit_for_bit() {
    let bin = tiny();
    let reference = run_soil_bin(&bin).unwrap();
    let d = dir("kill");
    let path = d.join("soilbin.ckpt");
    // A checkpoint at every sample; the frame writer fails at the 12th sample, as a full disk
    // would: the run ends with that error and the checkpoint of the 11th sample stays.
    let run = ResumableRun::open(&bin, plan(&path, Duration::ZERO, false)).unwrap();
    let mut n = 0;
    let mut last = None;
    let e = run
        .run(
            |_, _, _| {},
            |_| {
                n += 1;
                if n == 12 {
                    Err(OutputError::Io {
                        path: "frame.vtp".into(),
                        source: std::io::Error::other("disk full"),
                    })
                } else {
                    Ok(())
                }
            },
            |p, _| last = Some(*p),
        )
        .unwrap_err();
    assert!(matches!(e, SoilBinError::Output(_)), "{e}");
    assert_eq!(last.map(|p| (p.stage, p.samples)), Some((Stage::Cut, 11)));
    let (resumed, end, _) = go(&bin, plan(&path, Duration::ZERO, false));
    assert_eq!(resumed, last);
    let RunEnd::Finished(r) = end else { panic!("stopped") };
    assert_same_trace(&reference, &r);
    let _ = std::fs::remove_dir_all(d);
}

#[test]
fn a_checkpoint_of_another_bin_or_a_damaged_one_is_refused_by_file() {
    let bin = tiny();
    let d = dir("refuse");
    let path = d.join("soilbin.ckpt");
    let (_, end, _) = go(&bin, plan(&path, Duration::from_secs(3600), true));
    assert!(matches!(end, RunEnd::Stopped(_)));
    let good = std::fs::read(&path).unwrap();

    // Another bin: refused, naming the file and the fields that differ.
    let mut other = bin.clone();
    other.working_depth = 0.04;
    other.seed = 7;
    let e =
        ResumableRun::open(&other, plan(&path, Duration::ZERO, false)).expect_err("another bin's checkpoint accepted");
    let msg = e.to_string();
    assert!(msg.starts_with(&path.display().to_string()), "{msg}");
    assert!(msg.contains("seed") && msg.contains("working_depth"), "{msg}");
    // The thread count does not change results, so it may differ.
    let mut threads = bin.clone();
    threads.threads = 2;
    assert!(ResumableRun::open(&threads, plan(&path, Duration::ZERO, false))
        .unwrap()
        .resumed_at()
        .is_some());

    // Damaged anywhere (the CRC covers the whole file), or cut short: refused by file.
    for k in [9, good.len() / 2, good.len() - 1] {
        let mut bad = good.clone();
        bad[k] ^= 0x10;
        std::fs::write(&path, &bad).unwrap();
        let e = ResumableRun::open(&bin, plan(&path, Duration::ZERO, false))
            .err()
            .unwrap_or_else(|| panic!("byte {k} flipped accepted"));
        assert!(e.to_string().contains("soilbin.ckpt"), "{e}");
    }
    std::fs::write(&path, &good[..good.len() / 3]).unwrap();
    let e = ResumableRun::open(&bin, plan(&path, Duration::ZERO, false)).expect_err("truncated accepted");
    assert!(e.to_string().contains("truncated"), "{e}");
    let _ = std::fs::remove_dir_all(d);
}
