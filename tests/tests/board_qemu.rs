//! The firmware node as a Cortex-M4F image on an emulated MCU (QEMU mps2-an386): built for
//! thumbv7em-none-eabihf, booted, and its CAN frames decoded on the host with the same code.
//! Runs where the target and qemu-system-arm are installed (`.ci/run` installs both); elsewhere it
//! says so and passes without checking anything.

use shovel::decode::RunDecoder;
use shovel_tests::*;
use std::process::Command;

fn available() -> Result<(), String> {
    let t = Command::new("rustup")
        .args(["target", "list", "--installed"])
        .output()
        .map_err(|e| e.to_string())?;
    if !String::from_utf8_lossy(&t.stdout).contains("thumbv7em-none-eabihf") {
        return Err("target thumbv7em-none-eabihf not installed".into());
    }
    Command::new("qemu-system-arm")
        .arg("--version")
        .output()
        .map_err(|_| "qemu-system-arm not installed".to_string())?;
    Ok(())
}

#[test]
fn node_runs_on_an_emulated_cortex_m4_and_its_frames_decode_on_the_host() {
    if let Err(why) = available() {
        eprintln!("board_qemu: not run here: {why}");
        return;
    }
    let board = root().join("firmware/board");
    // The board crate is its own workspace with its own target dir, so this does not wait on the
    // test run's build lock.
    let out = ok(Command::new(env!("CARGO"))
        .args(["run", "--release", "-q"])
        .current_dir(&board)
        .env_remove("RUSTFLAGS"));
    let text = String::from_utf8_lossy(&out.stdout);
    let mut dec = RunDecoder::new();
    let mut done = None;
    for line in text.lines() {
        if let Some(rest) = line.strip_prefix("done ") {
            done = Some(rest.to_string());
            continue;
        }
        match shovel::candump::parse_line(line) {
            Ok(shovel::candump::Line::Frame { t_ns, frame, .. }) => dec.push(t_ns, &frame).expect("protocol"),
            other => panic!("bad line from the board: {line} ({other:?})"),
        }
    }
    let done = done.expect("the image did not finish");
    let run = dec.finish();
    assert_eq!(done, format!("run 1 samples {}", run.samples.len()));
    assert!(run.samples.len() > 250, "{}", run.samples.len());
    assert_eq!(run.stats.lost_a + run.stats.lost_b + run.stats.duplicated, 0);
    assert_eq!(run.meta.output_rate_hz, Some(200));
    // The built-in test signal, 2400 + 300 sin(2π·1.3·t), seen through the anti-alias filter: sample
    // k is the filter output 10(k+1) conversions after the load started, delayed by its 31.5-tap
    // group delay (64 taps at 2 kHz).
    let delay = 31.5 / 2000.0;
    let mut worst: f64 = 0.0;
    for (k, s) in run.samples.iter().enumerate().skip(20) {
        let t = 10.0 * (k as f64 + 1.0) / 2000.0 - delay;
        let want = 2400.0 + 300.0 * (2.0 * std::f64::consts::PI * 1.3 * t).sin();
        worst = worst.max((s.draft - want).abs());
        assert!((s.temp - 22.0).abs() < 0.05, "temperature {}", s.temp);
    }
    eprintln!(
        "board_qemu: {} samples, draft within {worst:.3} N of the test signal",
        run.samples.len()
    );
    assert!(worst < 6.0, "draft off the test signal by up to {worst:.2} N");
}
