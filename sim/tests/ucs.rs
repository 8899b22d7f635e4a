use shovel_sim::calibrate::ucs::*;

#[test]
fn explore() {
    let mut t = UcsTest::quick();
    if std::env::var("REL").is_ok() {
        t.compaction_end = CompactionEnd::Release;
    }
    let r = run_ucs(&t).unwrap();
    println!("ucf={:.2} disp={:.3}mm strain={:.4} k={:?} bonds {} {} {} {} before {} steps {} {} wall {:.1} qs {:?} stop {:?} H={:.2}mm Hc={:.2} phi={:.3} dt={:e}", r.ucf, r.displacement_at_peak*1e3, r.strain_at_peak, r.stiffness, r.bonds_formed, r.bonds_intact_start, r.bonds_broken_at_peak, r.bonds_broken_end, r.bonds_broken_before, r.steps, r.compression_steps, r.wall_time_s, r.quasi_static, r.stop_reason, r.column_height*1e3, r.compaction_height*1e3, r.solid_fraction, r.time_step);
    for w in &r.warnings {
        println!("warn {w}");
    }
    for s in r.curve.iter().step_by(5) {
        println!(
            "{:.4} {:.2} {:.2} {} {}",
            s.displacement * 1e3,
            s.force_top,
            s.force_bottom,
            s.bonds_intact,
            s.bonds_broken
        );
    }
}
