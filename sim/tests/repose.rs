use shovel_sim::calibrate::repose::*;

#[test]
#[ignore]
fn scratch() {
    let mut t = ReposeTest::quick();
    if let Ok(v) = std::env::var("MUS") {
        t.soil_soil.static_friction = v.parse().unwrap();
    }
    if let Ok(v) = std::env::var("MUR") {
        t.soil_soil.rolling_friction = v.parse().unwrap();
    }
    if let Ok(v) = std::env::var("GAM") {
        t.soil_soil.surface_energy = v.parse().unwrap();
    }
    let r = run_repose(&t).unwrap();
    println!(
        "angle {:.2} H {:.4} R {:.4} n {} lost {} phi {:.3} lift {:.4} t {:.3} steps {} dt {:.3e} wall {:.2}",
        r.angle_deg,
        r.heap_height,
        r.base_radius,
        r.particles,
        r.particles_lost,
        r.fill_solid_fraction,
        r.lift_height,
        r.simulated_time,
        r.steps,
        r.time_step,
        r.wall_time_s
    );
    for f in &r.flanks {
        println!("{:?}", f);
    }
    for w in &r.warnings {
        println!("W {w}");
    }
    for p in &r.profiles {
        println!(
            "{:?}",
            p.points
                .iter()
                .map(|q| (q.bin, (q.top * 1e3).round()))
                .collect::<Vec<_>>()
        );
    }
}
