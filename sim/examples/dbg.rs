use shovel_sim::*;
fn main() {
    let mut t = MaterialTable::new();
    let p = t.add(Material::new("soil", 1e7, 0.3, 2500.0)).unwrap();
    let w = t.add(Material::new("steel", 7.9e10, 0.3, 7800.0)).unwrap();
    t.set_interaction(p, w, Interaction::new(0.5, 0.5, 0.1)).unwrap();
    t.set_interaction(p, p, Interaction::new(0.5, 0.5, 0.1)).unwrap();
    let th = f64::atan(0.05);
    let mut sim = Simulation::new(
        t,
        SimOptions {
            gravity: Vec3::new(9.81 * th.sin(), 0.0, -9.81 * th.cos()),
            ..SimOptions::default()
        },
    )
    .unwrap();
    let r = 1e-3;
    sim.add_particle(ParticleSpec::new(Vec3::new(0.0, 0.0, r - 1e-8), r, p))
        .unwrap();
    sim.add_plane(Plane::new(Vec3::ZERO, Vec3::new(0.0, 0.0, 1.0), w).unwrap())
        .unwrap();
    for k in 0..40 {
        sim.run(2000).unwrap();
        let q = sim.particles();
        println!(
            "{k} t {:.3} x {:.4e} vx {:.3e} w {:.3e}",
            sim.time(),
            q.positions()[0].x,
            q.velocities()[0].x,
            q.angular_velocities()[0].y
        );
    }
}
