use shovel_sim::calibrate::ucs::*;

#[test]
fn explore() {
    let t = UcsTest::quick();
    let c = compact_column(&t).unwrap();
    println!(
        "compact: n={} h={:.3}mm travel={:.3}mm phi={:.3} steps={} dt={:e} wall={:.1}s warn={:?}",
        c.particles_inserted,
        c.compaction_height * 1e3,
        c.compaction_travel * 1e3,
        c.solid_fraction,
        c.steps,
        c.time_step,
        c.wall_time_s,
        c.warnings
    );
    let r = run_ucs_on(&t, &c).unwrap();
    println!("ucf={:.2} disp={:.3}mm strain={:.4} k={:?} bonds {} {} {} {} steps {} {} wall {:.1} qs {:?} stop {:?} H={:.2}mm", r.ucf, r.displacement_at_peak*1e3, r.strain_at_peak, r.stiffness, r.bonds_formed, r.bonds_intact_start, r.bonds_broken_at_peak, r.bonds_broken_end, r.steps, r.compression_steps, r.wall_time_s, r.quasi_static, r.stop_reason, r.column_height*1e3);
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
