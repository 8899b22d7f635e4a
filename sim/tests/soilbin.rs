//! The soil bin on a reduced bed (a few hundred 8 mm spheres in a periodic slice, seconds in a
//! debug build): the layered compaction reaches its target density, bonds form and break, the
//! tool meets nothing before the bed and a resistance in it, the periodic slice has no net
//! lateral force, the draft rises with depth, a bonded cut is the same on one and two threads, and
//! bad input is refused by name.

use shovel_sim::soilbin::{
    cut, cut_with, prepare_bed, run_soil_bin, run_soil_bin_with, ProfilePoint, SoilBin, SoilBinError, Stage,
};

mod common;

use common::tiny_bin as tiny;

#[test]
fn a_reduced_bed_is_compacted_bonded_and_cut() {
    let mut bin = tiny();
    // Depth rising from 30 to 60 mm along the cut: the draft must follow it.
    bin.profile = vec![
        ProfilePoint {
            time: 0.0,
            speed: 0.2,
            depth: 0.03,
        },
        ProfilePoint {
            time: 0.9,
            speed: 0.2,
            depth: 0.06,
        },
    ];
    bin.steady_after = Some(0.03);
    let mut reports: Vec<(Stage, f64, f64)> = Vec::new();
    let r = run_soil_bin_with(&bin, |stage, t, end| reports.push((stage, t, end)), |_| Ok(())).unwrap();
    // Progress comes while the bed is built too, then through the cut, in simulated time, towards
    // one end time (the bonds' time, a 0.02 s rest, the travel).
    let bed = reports.iter().filter(|r| r.0 == Stage::Bed).count();
    assert!(
        bed >= 3 && reports[..bed].iter().all(|r| r.0 == Stage::Bed),
        "{reports:?}"
    );
    assert!(reports.windows(2).all(|w| w[1].1 >= w[0].1), "times go forward");
    let end = bin.bond_time + 0.02 + bin.travel_time;
    assert!(reports.iter().all(|r| (r.2 - end).abs() < 1e-3), "one end time {end}");
    assert!((reports[bed - 1].1 - (bin.bond_time + 0.02)).abs() < 1e-3);
    assert!((reports.last().unwrap().1 - end).abs() < 1e-3);
    println!(
        "{} particles (planned {}), surface {:.4} m, density profile {:?}, bonds {} -> {}, dt {:e}, {} steps, {:.1} s wall",
        r.particles,
        bin.particle_count(),
        r.surface_z,
        r.bulk_density_profile,
        r.bonds_formed,
        r.bonds_intact_end,
        r.time_step,
        r.steps,
        r.wall_time_s
    );
    println!("warnings: {:?}", r.warnings);
    // The planned amount of soil went in.
    let planned = bin.particle_count() as f64;
    assert!((r.particles as f64 - planned).abs() <= 0.02 * planned + 2.0);
    // Compacted to the target height: surface near the bed depth, mean density near the target
    // (the soil springs back a little when the lid lifts; the slab at the floor packs less).
    assert!((r.surface_z - bin.depth).abs() < 0.1 * bin.depth, "{}", r.surface_z);
    let below = &r.bulk_density_profile[1..];
    let mean: f64 = below.iter().sum::<f64>() / below.len() as f64;
    assert!((mean / bin.bulk_density - 1.0).abs() < 0.1, "mean bulk density {mean}");
    // Bonds formed, and the cut broke some.
    assert!(r.bonds_formed > r.particles, "{} bonds", r.bonds_formed);
    assert!(r.bonds_intact_end < r.bonds_formed);
    // Nothing touches the tool before its edge reaches the bed (less one radius).
    let before: Vec<_> = r.samples.iter().filter(|s| s.edge_x < -bin.particle_radius).collect();
    assert!(!before.is_empty());
    assert!(before.iter().all(|s| s.draft == 0.0 && s.vertical == 0.0));
    // In the bed, a resistance: positive mean draft, and the periodic slice pushes no net sideways.
    assert!(r.steady_samples >= 20, "{}", r.steady_samples);
    assert!(r.mean_draft > 0.0, "{}", r.mean_draft);
    let lateral: f64 = r.samples.iter().map(|s| s.lateral).sum::<f64>() / r.samples.len() as f64;
    println!(
        "mean draft {:.2} N (sd {:.2}), vertical {:.2} N, lateral {lateral:.3} N",
        r.mean_draft, r.draft_std, r.mean_vertical
    );
    assert!(lateral.abs() < 0.1 * r.mean_draft, "{lateral}");
    // Per-width scaling.
    assert!((r.draft_per_width - r.mean_draft / r.tool_width).abs() < 1e-9 * r.draft_per_width.abs());
    assert!((r.draft_scaled - r.draft_per_width * r.report_width).abs() < 1e-9 * r.draft_scaled.abs());
    // Followed the depth profile.
    assert!(r
        .samples
        .iter()
        .all(|s| s.depth >= 0.03 - 1e-12 && s.depth <= 0.06 + 1e-12));
    // Two cuts of one prepared bed at 25 and 70 mm: the deeper pulls harder.
    let mut flat = bin.clone();
    flat.profile.clear();
    let bed = prepare_bed(&flat).unwrap();
    let at = |d: f64| {
        let mut b = flat.clone();
        b.working_depth = d;
        cut(&bed, &b).unwrap().mean_draft
    };
    let (shallow, deep) = (at(0.025), at(0.07));
    println!("draft at 25 mm {shallow:.2} N, at 70 mm {deep:.2} N");
    assert!(deep > 1.5 * shallow, "{shallow} {deep}");
    // A cut of another bed is refused.
    let mut other = flat.clone();
    other.bulk_density = 1500.0;
    assert!(cut(&bed, &other).is_err());
}

#[test]
fn bad_soil_bins_are_refused_by_name() {
    let mut b = tiny();
    b.working_depth = 0.2;
    let e = run_soil_bin(&b).unwrap_err().to_string();
    assert!(e.contains("soilbin.working_depth"), "{e}");
    let mut b = tiny();
    b.tool.rake_angle_deg = 0.0;
    assert!(run_soil_bin(&b)
        .unwrap_err()
        .to_string()
        .contains("soilbin.tool.rake_angle_deg"));
    let mut b = tiny();
    b.profile = vec![
        ProfilePoint {
            time: 0.5,
            speed: 0.2,
            depth: 0.03,
        },
        ProfilePoint {
            time: 0.5,
            speed: 0.2,
            depth: 0.03,
        },
    ];
    assert!(run_soil_bin(&b)
        .unwrap_err()
        .to_string()
        .contains("soilbin.profile[1].time"));
    let mut b = tiny();
    b.tool.stl = Some("/nonexistent/shovel.stl".into());
    let e = run_soil_bin(&b).unwrap_err().to_string();
    assert!(e.contains("soilbin.start_x") && e.contains("tool.stl"), "{e}");
    b.start_x = Some(-0.02);
    b.steady_after = Some(0.05);
    b.tool.width = Some(0.06);
    let e = run_soil_bin(&b).unwrap_err();
    assert!(matches!(e, SoilBinError::Stl(_)), "{e}");
    assert!(e.to_string().contains("/nonexistent/shovel.stl"), "{e}");
    // A periodic slice narrower than three neighbour cells, and a NaN option.
    let mut b = tiny();
    b.width = 0.04;
    assert!(run_soil_bin(&b).unwrap_err().to_string().contains("soilbin.width"));
    let mut b = tiny();
    b.steady_after = Some(f64::NAN);
    assert!(run_soil_bin(&b)
        .unwrap_err()
        .to_string()
        .contains("soilbin.steady_after"));
    // A fixed base reaching into the cut, and a negative one.
    let mut b = tiny();
    b.fixed_base = 0.06;
    let e = run_soil_bin(&b).unwrap_err().to_string();
    assert!(e.contains("soilbin.fixed_base") && e.contains("deepest cut"), "{e}");
    b.fixed_base = -0.01;
    assert!(run_soil_bin(&b).unwrap_err().to_string().contains("soilbin.fixed_base"));
    // A profile replaces the working depth: a shallow one leaves room for the same base, and a
    // profile too deep is named as itself.
    b.fixed_base = 0.06;
    b.profile = vec![ProfilePoint {
        time: 0.0,
        speed: 0.2,
        depth: 0.03,
    }];
    assert!(b.validate().is_ok(), "{:?}", b.validate());
    b.fixed_base = 0.0;
    b.profile[0].depth = 0.11;
    let e = b.validate().unwrap_err().to_string();
    assert!(e.contains("soilbin.profile[0].depth"), "{e}");
    // A preparation that cannot end before the bonds form.
    let mut b = tiny();
    b.bond_time = 0.05;
    let e = run_soil_bin(&b).unwrap_err();
    assert!(matches!(e, SoilBinError::PreparationTooLong { .. }), "{e}");
    // The study preset describes the study's bed: 1 m × 1 m × 0.4 m of 5 mm spheres, which the
    // study reports as 460 000 particles at a solid fraction of about 0.60 (ours: 1450 kg/m³ over
    // 2500 kg/m³, 0.58).
    let study = SoilBin::study();
    study.validate().unwrap();
    let n = study.particle_count() as f64;
    assert!((n / 460_000.0 - 1.0).abs() < 0.05, "{n}");
    // A trace too long to keep, and absurd layer counts, are refused before the bed is built.
    let mut b = tiny();
    b.travel_time = 1e300;
    assert!(b.validate().unwrap_err().to_string().contains("soilbin.travel_time"));
    let mut b = tiny();
    b.layers = usize::MAX;
    assert!(b.validate().unwrap_err().to_string().contains("soilbin.layers"));
    // A TOML with a misspelt field.
    let e = toml::from_str::<SoilBin>("working_dept = 0.1").unwrap_err().to_string();
    assert!(e.contains("working_dept"), "{e}");
}

#[test]
fn stiff_bonds_get_a_step_within_their_period_and_survive_forming() {
    // Inside the pair's stability limit at 0.2 of the Rayleigh time (86 µs), but a particle held by
    // several such bonds is not: at that step 13 of the bed's ~1 600 bonds survived forming.
    let mut bin = tiny();
    let bond = bin.bond.as_mut().unwrap();
    bond.normal_stiffness = 6.4e9;
    bond.shear_stiffness = 6.4e9;
    bond.critical_normal_stress = 1e6;
    bond.critical_shear_stress = 1e6;
    bin.travel_time = 0.1;
    let r = run_soil_bin(&bin).unwrap();
    let pi = std::f64::consts::PI;
    let (radius, rho, g, nu) = (
        bin.particle_radius,
        bin.soil.density,
        bin.soil.shear_modulus,
        bin.soil.poisson_ratio,
    );
    let rayleigh = pi * radius * (rho / g).sqrt() / (0.1631 * nu + 0.8766);
    // The axial bond period of two equal spheres: k = Sn·π·RB², reduced mass m/2 (reference §3.5).
    let k = 6.4e9 * pi * 4e-3_f64.powi(2);
    let m = rho * 4.0 / 3.0 * pi * radius.powi(3);
    let period = 2.0 * pi / (2.0 * k / m).sqrt();
    println!(
        "dt {:e} s (bed {:e} s), Rayleigh/5 {:e} s, period/20 {:e} s; {} particles, {} bonds",
        r.time_step,
        r.bed_time_step,
        0.2 * rayleigh,
        period / 20.0,
        r.particles,
        r.bonds_formed
    );
    assert!(period / 20.0 < 0.2 * rayleigh, "the case must need the cap");
    assert!((r.time_step / (period / 20.0) - 1.0).abs() < 1e-9, "{}", r.time_step);
    // Before the bonds the Rayleigh rule alone: the bed is prepared in fewer, longer steps.
    assert!(
        (r.bed_time_step / (0.2 * rayleigh) - 1.0).abs() < 1e-9,
        "{}",
        r.bed_time_step
    );
    let cut_start = bin.bond_time + 0.02;
    let prep_steps = (r.steps - r.cut_steps) as f64;
    assert!(
        prep_steps < cut_start / r.bed_time_step + 0.02 / r.time_step + 2.0,
        "{prep_steps} steps to the cut"
    );
    // The step shortens before the bonds form, not after: none is lost to the long step.
    assert_eq!(r.samples[0].bonds_intact, r.bonds_formed);
    assert!(
        r.bonds_formed > 2 * r.particles,
        "{} bonds for {} particles",
        r.bonds_formed,
        r.particles
    );
}

#[test]
fn a_bonded_cut_is_identical_on_one_and_two_threads() {
    let run = |threads| {
        let mut b = tiny();
        b.travel_time = 0.25;
        b.start_x = Some(-0.01);
        b.threads = threads;
        run_soil_bin(&b).unwrap()
    };
    let (a, b) = (run(1), run(2));
    // Over a thousand bonds, advanced in parallel on two threads, some breaking.
    assert!(a.bonds_formed > 1024, "{}", a.bonds_formed);
    assert!(a.bonds_intact_end < a.bonds_formed);
    assert_eq!(a.samples.len(), b.samples.len());
    for (x, y) in a.samples.iter().zip(&b.samples) {
        assert_eq!(x.draft.to_bits(), y.draft.to_bits(), "at {} s", x.time);
        assert_eq!(x.vertical.to_bits(), y.vertical.to_bits());
        assert_eq!(x.bonds_intact, y.bonds_intact);
    }
}

#[test]
fn a_fixed_base_stays_put_under_the_cut_while_the_soil_above_it_moves() {
    let mut bin = tiny();
    bin.fixed_base = 0.02;
    bin.travel_time = 0.5;
    let bed = prepare_bed(&bin).unwrap();
    // Every sample of the cut: the base (centres below 20 mm) at rest where it first was.
    let mut base: Option<Vec<(u32, [f64; 3])>> = None;
    let mut moved_above = 0.0f64;
    let mut first_above: Vec<(u32, [f64; 3])> = Vec::new();
    let r = cut_with(
        &bed,
        &bin,
        |_, _| {},
        |sim| {
            let p = sim.particles();
            let at = |i: usize| {
                let x = p.positions()[i];
                [x.x, x.y, x.z]
            };
            let now: Vec<(u32, [f64; 3])> = (0..p.len())
                .filter(|&i| p.inv_masses()[i] == 0.0)
                .map(|i| (p.ids()[i], at(i)))
                .collect();
            for &(id, _) in &now {
                let i = p.index_of(id).unwrap();
                assert!(at(i)[2] < 0.02 && p.velocities()[i].norm() == 0.0, "particle {id}");
            }
            match &base {
                None => {
                    // Every particle below 20 mm is held, and only those.
                    let below = (0..p.len()).filter(|&i| p.positions()[i].z < 0.02).count();
                    assert_eq!(now.len(), below);
                    first_above = (0..p.len())
                        .filter(|&i| p.positions()[i].z > 0.06)
                        .map(|i| (p.ids()[i], at(i)))
                        .collect();
                    base = Some(now);
                }
                Some(b) => {
                    let (mut a, mut c) = (b.clone(), now);
                    a.sort_by_key(|e| e.0);
                    c.sort_by_key(|e| e.0);
                    assert_eq!(a, c, "the base moved");
                    for (id, x0) in &first_above {
                        let x = p.positions()[p.index_of(*id).unwrap()];
                        moved_above = moved_above.max((x.x - x0[0]).hypot(x.z - x0[2]));
                    }
                }
            }
            Ok(())
        },
    )
    .unwrap();
    let n = base.unwrap().len();
    println!("{n} particles fixed; soil above 60 mm moved up to {moved_above:.4} m");
    assert_eq!(r.fixed_particles, n);
    assert!(n >= 10, "{n}");
    assert!(
        moved_above > 0.01,
        "the tool moved the soil above the base: {moved_above}"
    );
}

#[test]
fn a_fixed_base_too_thin_to_hold_a_particle_is_warned_about() {
    let mut bin = tiny();
    bin.fixed_base = 0.001;
    bin.travel_time = 0.05;
    let r = run_soil_bin(&bin).unwrap();
    assert_eq!(r.fixed_particles, 0);
    assert!(
        r.warnings.iter().any(|w| w.contains("holds no particle")),
        "{:?}",
        r.warnings
    );
}
