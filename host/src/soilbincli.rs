//! `shovel sim soilbin`: the soil-bin simulation from a preset or a file, at any moisture of a
//! calibration's continuous moisture model, with its trace, summary and the analytic cross-check.
//!
//! A soil-bin file names a preset and changes it:
//!
//! ```toml
//! preset = "coarse"                 # or "study" (shovel_sim::soilbin::SoilBin::{coarse, study})
//! moisture_pct_wet = 9.56           # with `calibration`: the soil–soil parameters at this moisture
//! calibration = "../data/calibration/repose/parameters.toml"   # relative to this file
//! bond_calibration = "../data/calibration/ucs/parameters.toml"   # the bonds, likewise
//! [bin]                             # any SoilBin field (docs/soilbin.md)
//! travel_time = 2.0
//! ```

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use crate::stats::{self, MeanCi};
use anyhow::{anyhow, bail, Context, Result};
use serde::{Deserialize, Serialize};
use shovel_sim::calibrate::moisture::MoistureModel;
use shovel_sim::earthmoving::{cohesion_from_unconfined, narrow_tine, wide_blade, Soil, Tool};
use shovel_sim::soilbin::shear::{run_shear, ShearResult, ShearTest};
use shovel_sim::soilbin::{
    run_soil_bin_with, Checkpointing, ResumableRun, RunEnd, RunPoint, SoilBin, SoilBinResult, Stage, ToolSample,
};

/// The bundled soil-strength assumptions of the analytic estimate (the analytic surrogate's plan).
const ANALYTIC_PLAN: &str = include_str!("../../examples/surrogate/analytic.toml");

/// Moisture the analytic strengths are read at when the run names none: the study's calibrated
/// set (% wet basis).
const UNSTATED_MOISTURE_PCT_WET: f64 = 8.0;

/// A soil-bin file: a preset, the moisture and calibration to take the soil from, and changes.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SoilBinFile {
    /// `coarse` (default) or `study`.
    pub preset: Option<String>,
    /// Moisture of the soil simulated (% wet basis); needs `calibration`.
    pub moisture_pct_wet: Option<f64>,
    /// A calibration's parameters.toml (its `[moisture_model]`), relative to this file.
    pub calibration: Option<PathBuf>,
    /// A bond (UCF) calibration's parameters.toml: the bonds at the moisture, scaled from its
    /// particles to the bin's ([`shovel_sim::calibrate::ucs::UcsBond::scaled`]); relative to this file. Needs the moisture.
    pub bond_calibration: Option<PathBuf>,
    /// Changes to the preset: any field of the soil bin.
    #[serde(default)]
    pub bin: Option<toml::Table>,
    /// A direct shear test of the bin's soil to run after the cut (its c and φ go into the
    /// analytic cross-check): fields of [`ShearTest`] that change its defaults.
    #[serde(default)]
    pub shear: Option<toml::Table>,
}

/// What a run's inputs resolve to: the bin and where its soil came from.
#[derive(Debug, Clone)]
pub struct Resolved {
    /// The soil bin to run.
    pub bin: SoilBin,
    /// Moisture of the soil (% wet basis), when taken from a calibration.
    pub moisture_pct_wet: Option<f64>,
    /// The calibration used.
    pub calibration: Option<PathBuf>,
    /// The soil–soil parameters applied from the moisture model.
    pub applied: Vec<(String, f64)>,
    /// The bond calibration used.
    pub bond_calibration: Option<PathBuf>,
    /// The bond parameters applied from it, after scaling to the bin's particles.
    pub applied_bond: Vec<(String, f64)>,
    /// Its verified UCF (N) and the unconfined compressive strength that stands for (Pa) at the
    /// moisture, when it records its column ([`CalibrationFile::unconfined_strength_at`]).
    pub bond_unconfined: Option<Unconfined>,
    /// The direct shear test to run on the bin's soil, if any.
    pub shear: Option<ShearTest>,
}

/// The preset named `name`.
pub fn preset(name: &str) -> Result<SoilBin> {
    match name {
        "coarse" => Ok(SoilBin::coarse()),
        "study" => Ok(SoilBin::study()),
        other => bail!("preset {other:?}: expected \"coarse\" or \"study\""),
    }
}

/// What the soil bin reads of a calibration's parameters.toml.
#[derive(Debug, Clone, Deserialize)]
pub struct CalibrationFile {
    /// The continuous moisture model.
    pub moisture_model: MoistureModel,
    /// Mean particle radius of the calibration's virtual test (m); absent in files written before
    /// it was recorded.
    pub particle_radius: Option<f64>,
    /// A UCF calibration's column diameter (m); absent in other calibrations and in files
    /// written before it was recorded.
    #[serde(default)]
    pub column_diameter: Option<f64>,
    /// The calibrated sets (what the bin reads of them).
    #[serde(default)]
    pub set: Vec<CalibratedSet>,
}

/// Parameters as applied to a bin: (name, value).
pub type Applied = Vec<(String, f64)>;

/// A verified UCF (N) and the unconfined compressive strength it stands for (Pa).
pub type Unconfined = (f64, f64);

/// What the soil bin reads of one calibrated set.
#[derive(Debug, Clone, Deserialize)]
pub struct CalibratedSet {
    /// Its moisture (% wet basis).
    pub moisture_pct_wet: f64,
    /// Its verified response (the mean of its verification runs).
    pub verified: f64,
}

impl CalibrationFile {
    /// A UCF calibration's verified UCF at `moisture` (N, linear between its sets, the end sets'
    /// beyond them) and the unconfined compressive strength it stands for (Pa, over the column's
    /// area); `None` without a recorded column or sets.
    pub fn unconfined_strength_at(&self, moisture: f64) -> Option<Unconfined> {
        let d = self.column_diameter?;
        let mut sets: Vec<(f64, f64)> = self.set.iter().map(|s| (s.moisture_pct_wet, s.verified)).collect();
        if sets.is_empty() {
            return None;
        }
        sets.sort_by(|a, b| a.0.total_cmp(&b.0));
        let (xs, ys): (Vec<f64>, Vec<f64>) = sets.into_iter().unzip();
        let ucf = crate::conditions::interp(&xs, &ys, moisture);
        Some((ucf, ucf / (0.25 * std::f64::consts::PI * d * d)))
    }
}

/// The moisture model (and particle radius) of a calibration's parameters.toml.
pub fn load_calibration(path: &Path) -> Result<CalibrationFile> {
    let text = std::fs::read_to_string(path).with_context(|| format!("{}: cannot read", path.display()))?;
    toml::from_str(&text).map_err(|e| anyhow!("{}: {}", path.display(), e.message().trim()))
}

/// The moisture model of `calibration` at `moisture`, its errors naming the file.
fn model_at(calibration: &Path, moisture: f64) -> Result<(CalibrationFile, Vec<(String, f64)>)> {
    let c = load_calibration(calibration)?;
    let values = c
        .moisture_model
        .at(moisture)
        .map_err(|e| anyhow!("{}: {e}", calibration.display()))?;
    Ok((c, values))
}

/// Applies the moisture model of `calibration` at `moisture` to the bin's soil–soil contact.
pub fn apply_moisture(bin: &mut SoilBin, calibration: &Path, moisture: f64) -> Result<Vec<(String, f64)>> {
    let (_, values) = model_at(calibration, moisture)?;
    for (name, v) in &values {
        bin.set_soil_parameter(name, *v)
            .map_err(|e| anyhow!("{}: {e}", calibration.display()))?;
    }
    Ok(values)
}

/// Applies the moisture model of a bond calibration at `moisture` to the bin's bonds, scaled from
/// the calibration's particle radius to the bin's; returns the bond's fields as applied and the
/// calibration's unconfined strength there ([`CalibrationFile::unconfined_strength_at`]).
pub fn apply_bond_calibration(
    bin: &mut SoilBin,
    calibration: &Path,
    moisture: f64,
) -> Result<(Applied, Option<Unconfined>)> {
    let (c, values) = model_at(calibration, moisture)?;
    let at = calibration.display();
    let Some(radius) = c.particle_radius else {
        bail!("{at}: no particle_radius: the bonds cannot be scaled to the bin's particles (rerun `shovel calibrate` on the plan, which resumes from its runs.h5, to record it)");
    };
    let Some(mut bond) = bin.bond else {
        bail!("{at}: the bin has no bonds to calibrate (soilbin.bond)");
    };
    for (name, v) in &values {
        bond.set(name, *v).map_err(|e| anyhow!("{at}: {e}"))?;
    }
    let bond = bond.scaled(bin.particle_radius / radius);
    bin.bond = Some(bond);
    let applied = vec![
        ("normal_stiffness".into(), bond.normal_stiffness),
        ("shear_stiffness".into(), bond.shear_stiffness),
        ("critical_normal_stress".into(), bond.critical_normal_stress),
        ("critical_shear_stress".into(), bond.critical_shear_stress),
        ("disk_radius".into(), bond.disk_radius),
    ];
    Ok((applied, c.unconfined_strength_at(moisture)))
}

/// Resolves a soil-bin file (or, with `None`, the preset alone) with the command line's choices.
/// Its errors name the file.
pub fn resolve(
    file: Option<&Path>,
    preset_name: Option<&str>,
    moisture: Option<f64>,
    calibration: Option<&Path>,
    bond_calibration: Option<&Path>,
) -> Result<Resolved> {
    resolve_file(file, preset_name, moisture, calibration, bond_calibration).map_err(|e| match file {
        Some(p) if !format!("{e:#}").contains(&p.display().to_string()) => e.context(p.display().to_string()),
        _ => e,
    })
}

fn resolve_file(
    file: Option<&Path>,
    preset_name: Option<&str>,
    moisture: Option<f64>,
    calibration: Option<&Path>,
    bond_calibration: Option<&Path>,
) -> Result<Resolved> {
    let (f, dir, text) = match file {
        Some(p) => {
            let (f, text): (SoilBinFile, String) = crate::overlay::read_toml(p)?;
            (f, p.parent().map(Path::to_path_buf).unwrap_or_default(), text)
        }
        None => (SoilBinFile::default(), PathBuf::new(), String::new()),
    };
    let name = preset_name.or(f.preset.as_deref()).unwrap_or("coarse");
    let mut bin = preset(name)?;
    if let Some(over) = &f.bin {
        let where_ = file.map_or("soil bin".to_string(), |p| p.display().to_string());
        bin = crate::overlay::apply(&bin, over, &where_, "bin", Some(&text))?;
        // Tool STL paths are relative to the file.
        if let Some(stl) = &bin.tool.stl {
            if stl.is_relative() {
                bin.tool.stl = Some(dir.join(stl));
            }
        }
    }
    let calibration = calibration
        .map(Path::to_path_buf)
        .or_else(|| f.calibration.as_ref().map(|c| dir.join(c)));
    let moisture = moisture.or(f.moisture_pct_wet);
    let applied = match (&calibration, moisture) {
        (Some(c), Some(m)) => apply_moisture(&mut bin, c, m)?,
        (None, Some(_)) => {
            bail!("a moisture needs a calibration (parameters.toml) to take the soil parameters from")
        }
        (Some(c), None) => bail!(
            "calibration {}: give the moisture (moisture_pct_wet or --moisture) to take its parameters at",
            c.display()
        ),
        _ => Vec::new(),
    };
    let bond_calibration = bond_calibration
        .map(Path::to_path_buf)
        .or_else(|| f.bond_calibration.as_ref().map(|c| dir.join(c)));
    let (applied_bond, bond_unconfined) = match (&bond_calibration, moisture) {
        (Some(c), Some(m)) => apply_bond_calibration(&mut bin, c, m)?,
        (Some(c), None) => bail!(
            "bond calibration {}: give the moisture (moisture_pct_wet or --moisture) to take its bonds at",
            c.display()
        ),
        (None, _) => (Vec::new(), None),
    };
    bin.validate().map_err(|e| anyhow!("{e}"))?;
    let shear = match &f.shear {
        None => None,
        Some(over) => {
            let where_ = file.map_or("soil bin".to_string(), |p| p.display().to_string());
            let t: ShearTest = crate::overlay::apply(&ShearTest::default(), over, &where_, "shear", Some(&text))?;
            t.validate(&bin).map_err(|e| anyhow!("{e}"))?;
            Some(t)
        }
    };
    Ok(Resolved {
        bin,
        moisture_pct_wet: moisture,
        calibration,
        applied,
        bond_calibration,
        applied_bond,
        bond_unconfined,
        shear,
    })
}

/// The analytic earthmoving estimate beside the DEM draft.
#[derive(Debug, Clone, Serialize)]
pub struct CrossCheck {
    /// Moisture the soil strengths were read at (% wet basis).
    pub moisture_pct_wet: f64,
    /// Where the strengths come from.
    pub strengths: String,
    /// McKyes wide blade over the report width (N): what a periodic slice stands for.
    pub wide_blade_n: f64,
    /// Godwin–O'Dogherty narrow tine at the report width (N): edges included.
    pub narrow_tine_n: f64,
    /// The DEM's scaled mean draft over the estimate that matches its geometry (wide blade for a
    /// periodic slice, narrow tine for a full-width bin).
    pub dem_over_analytic: f64,
    /// The same estimate with the DEM soil's own strength, when its bonds come from a UCF
    /// calibration that recorded its column.
    pub own_strength: Option<OwnStrength>,
    /// The same estimate with the c and φ of a direct shear test of the bin's soil, when one ran.
    pub sheared: Option<Sheared>,
}

/// The analytic estimate with the Mohr–Coulomb c and φ that a direct shear test of the bin's own
/// soil measured ([`shovel_sim::soilbin::shear`]); the soil–metal friction and adhesion stay the
/// table's (the test does not measure them).
#[derive(Debug, Clone, Serialize)]
pub struct Sheared {
    /// Cohesion fitted (Pa), with its standard error.
    pub cohesion_pa: f64,
    /// Standard error of the cohesion (Pa).
    pub cohesion_se_pa: Option<f64>,
    /// Cohesion the estimate takes (Pa): the fitted one, or 0 when that is negative.
    pub cohesion_used_pa: f64,
    /// Internal friction angle fitted (degrees).
    pub friction_angle_deg: f64,
    /// R² of the Mohr–Coulomb line.
    pub r2: f64,
    /// McKyes wide blade with them (N).
    pub wide_blade_n: f64,
    /// Godwin–O'Dogherty narrow tine with them (N).
    pub narrow_tine_n: f64,
    /// The DEM's scaled mean draft over the matching one.
    pub dem_over_analytic: f64,
}

/// The analytic estimate with the cohesion of the bin's bonded soil: the bond calibration's
/// verified UCF at the moisture over its column's area is the unconfined compressive strength
/// q_u, and c = q_u (1 − sin φ) / (2 cos φ) with the table's φ (Mohr–Coulomb); the other
/// strengths are the table's.
#[derive(Debug, Clone, Serialize)]
pub struct OwnStrength {
    /// The bond calibration read.
    pub bond_calibration: String,
    /// Its verified UCF at the moisture (N).
    pub ucf_n: f64,
    /// The unconfined compressive strength it stands for (Pa).
    pub unconfined_strength_pa: f64,
    /// The Mohr–Coulomb cohesion taken (Pa).
    pub cohesion_pa: f64,
    /// McKyes wide blade with it (N).
    pub wide_blade_n: f64,
    /// Godwin–O'Dogherty narrow tine with it (N).
    pub narrow_tine_n: f64,
    /// The DEM's scaled mean draft over the matching one.
    pub dem_over_analytic: f64,
}

/// The analytic estimate at the bin's speed, depth and `moisture`, with the bundled strengths and,
/// given the bin's bond calibration with its verified UCF and unconfined strength at the moisture
/// ([`Resolved::bond_unconfined`]), with its soil's own cohesion, and given a direct shear test of
/// its soil, with the c and φ measured.
pub fn cross_check(
    bin: &SoilBin,
    r: &SoilBinResult,
    moisture: f64,
    bond_unconfined: Option<(&Path, Unconfined)>,
    shear: Option<&ShearResult>,
) -> Result<CrossCheck> {
    let plan: crate::surrogate::Plan = toml::from_str(ANALYTIC_PLAN).context("bundled analytic plan")?;
    let crate::surrogate::SourcePlan::Analytic(s) = plan.source else {
        bail!("the bundled analytic plan has no analytic source");
    };
    let at = |t: &[f64]| crate::conditions::interp(&s.moisture_pct_wet, t, moisture);
    let soil = Soil {
        bulk_density_kg_per_m3: 0.5 * (bin.bulk_density + bin.bulk_density_bottom.unwrap_or(bin.bulk_density)),
        internal_friction_rad: at(&s.internal_friction_deg).to_radians(),
        cohesion_pa: at(&s.cohesion_pa),
        adhesion_pa: at(&s.adhesion_pa),
        soil_metal_friction_rad: at(&s.soil_metal_friction_deg).to_radians(),
        surcharge_pa: 0.0,
    };
    let tool = Tool {
        width_m: r.report_width,
        rake_angle_rad: bin.tool.rake_angle_deg.to_radians(),
    };
    // The conditions the steady part actually ran at (a profile replaces speed and depth), and
    // the bed's mean target density.
    let steady: Vec<_> = r.samples.iter().filter(|x| x.edge_x >= bin.steady_after()).collect();
    let mean = |f: &dyn Fn(&shovel_sim::soilbin::ToolSample) -> f64, or: f64| {
        if steady.is_empty() {
            or
        } else {
            steady.iter().map(|x| f(x)).sum::<f64>() / steady.len() as f64
        }
    };
    let (v, d) = (mean(&|x| x.speed, bin.speed), mean(&|x| x.depth, bin.working_depth));
    // Wide blade and narrow tine for a soil, and the one matching the bin's geometry.
    let estimate = |soil: &Soil| -> Result<(f64, f64, f64)> {
        let wide = wide_blade(&tool, soil, d, v).map_err(|e| anyhow!("analytic wide blade: {e}"))?;
        let narrow = narrow_tine(&tool, soil, d, v).map_err(|e| anyhow!("analytic narrow tine: {e}"))?;
        let matching = if bin.periodic_sides { wide } else { narrow };
        Ok((wide.horizontal_n, narrow.horizontal_n, matching.horizontal_n))
    };
    let (wide, narrow, matching) = estimate(&soil)?;
    let own_strength = match bond_unconfined {
        None => None,
        Some((path, (ucf, q_u))) => {
            let c = cohesion_from_unconfined(q_u, soil.internal_friction_rad);
            let (wide, narrow, matching) = estimate(&Soil { cohesion_pa: c, ..soil })?;
            Some(OwnStrength {
                bond_calibration: path.display().to_string(),
                ucf_n: ucf,
                unconfined_strength_pa: q_u,
                cohesion_pa: c,
                wide_blade_n: wide,
                narrow_tine_n: narrow,
                dem_over_analytic: r.draft_scaled / matching,
            })
        }
    };
    let sheared = match shear.and_then(|s| s.mohr_coulomb) {
        None => None,
        Some(m) => {
            let used = m.cohesion_pa.max(0.0);
            let (wide, narrow, matching) = estimate(&Soil {
                cohesion_pa: used,
                internal_friction_rad: m.friction_angle_deg.to_radians(),
                ..soil
            })?;
            Some(Sheared {
                cohesion_pa: m.cohesion_pa,
                cohesion_se_pa: m.cohesion_se_pa,
                cohesion_used_pa: used,
                friction_angle_deg: m.friction_angle_deg,
                r2: m.r2,
                wide_blade_n: wide,
                narrow_tine_n: narrow,
                dem_over_analytic: r.draft_scaled / matching,
            })
        }
    };
    Ok(CrossCheck {
        sheared,
        moisture_pct_wet: moisture,
        strengths: format!(
            "examples/surrogate/analytic.toml (assumed sandy-loam strengths): {}",
            s.notes
        ),
        wide_blade_n: wide,
        narrow_tine_n: narrow,
        dem_over_analytic: r.draft_scaled / matching,
        own_strength,
    })
}

/// The summary written as `summary.json` and printed with `--json`.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// Moisture of the soil (% wet basis), when taken from a calibration.
    pub moisture_pct_wet: Option<f64>,
    /// The calibration the soil came from.
    pub calibration: Option<String>,
    /// The soil–soil parameters applied from it.
    pub applied_parameters: Vec<(String, f64)>,
    /// The bond calibration the bonds came from.
    pub bond_calibration: Option<String>,
    /// The bond parameters applied from it, scaled to the bin's particles.
    pub applied_bond_parameters: Vec<(String, f64)>,
    /// The result, without its samples (those are trace.csv).
    pub result: SoilBinResult,
    /// 95 % confidence interval of the slice's mean draft (N) over the steady samples, widened for
    /// their autocorrelation ([`stats::mean_ci_autocorr`]): block failures make neighbouring
    /// samples far from independent. `None` without two steady samples.
    pub draft_ci95: Option<MeanCi>,
    /// The same interval scaled to the report width (N): `[lo, hi]`.
    pub draft_scaled_ci95: Option<[f64; 2]>,
    /// The analytic estimate.
    pub cross_check: Option<CrossCheck>,
    /// The direct shear test of the bin's soil, when one ran (its curves are `shear.csv`).
    pub shear: Option<ShearResult>,
    /// The bin that ran.
    pub bin: SoilBin,
    /// shovel version.
    pub version: String,
}

/// Relative 95 % half-width of the mean draft beyond which a run is warned about.
const MEAN_DRAFT_PRECISION: f64 = 0.10;

/// The 95 % interval of the mean draft over the steady samples; warns (in the result) when it is
/// wider than ±[`MEAN_DRAFT_PRECISION`] of the mean.
pub(crate) fn draft_ci(r: &mut SoilBinResult) -> Option<MeanCi> {
    let x: Vec<f64> = r.steady().map(|s| s.draft).collect();
    let ci = stats::mean_ci_autocorr(&x, 0.95);
    if !ci.lo.is_finite() || !ci.hi.is_finite() {
        return None;
    }
    let rel = ci.half_width() / ci.mean.abs();
    if rel > MEAN_DRAFT_PRECISION && rel.is_finite() {
        r.warnings.push(format!(
            "the mean draft is known to ±{:.0} % only (95 %): the {} steady samples are worth {:.1} \
             independent ones (lag-1 autocorrelation {:.2}); a longer cut (travel_time) narrows it as \
             the square root (a wider slice need not: bonded soil fails in slabs across the width)",
            100.0 * rel,
            ci.n,
            ci.n_eff,
            ci.lag1
        ));
    }
    Some(ci)
}

/// Runs the direct shear test `t` of `bin`'s soil, saying how far it got on stderr if `progress`.
fn run_shear_test(bin: &SoilBin, t: &ShearTest, progress: bool) -> Result<ShearResult> {
    if progress {
        eprintln!(
            "shear test: a {:.0} mm box at {} normal stresses",
            1e3 * t.side_for(bin),
            t.normal_stresses.len()
        );
    }
    let tick = |done: usize, total: usize| {
        if progress && done > 0 {
            eprintln!("shear test: {done} of {total} done");
        }
    };
    run_shear(bin, t, tick).map_err(|e| anyhow!("shear test: {e}"))
}

/// `shovel sim shear`: the direct shear test of the resolved bin's soil (its file's `[shear]`
/// table, or the defaults); writes `shear.json` (without the curves) and `shear.csv` into `out`
/// when given, and returns the result without the curves.
pub fn shear(res: &Resolved, out: Option<&Path>, progress: bool) -> Result<ShearResult> {
    let t = res.shear.clone().unwrap_or_default();
    t.validate(&res.bin).map_err(|e| anyhow!("{e}"))?;
    let mut r = run_shear_test(&res.bin, &t, progress)?;
    if let Some(dir) = out {
        std::fs::create_dir_all(dir).with_context(|| format!("{}: cannot create", dir.display()))?;
        crate::fsutil::write_atomic(&dir.join("shear.csv"), shear_csv(&r).as_bytes())?;
    }
    clear_curves(&mut r);
    if let Some(dir) = out {
        crate::fsutil::write_atomic(&dir.join("shear.json"), serde_json::to_string_pretty(&r)?.as_bytes())?;
    }
    Ok(r)
}

/// Drops a shear test's curves (they go to `shear.csv`, not into the JSON).
fn clear_curves(t: &mut ShearResult) {
    for r in &mut t.runs {
        r.curve.clear();
    }
}

/// Prints a shear test: each normal stress's peak, the Mohr–Coulomb line, the warnings.
pub fn print_shear(t: &ShearResult) {
    println!(
        "shear box           {:.0} mm side, 2 × {:.0} mm, {} particles at {:.0} kg/m^3, {} bonds",
        1e3 * t.side,
        1e3 * t.half_height,
        t.particles,
        t.bulk_density,
        t.bonds_formed
    );
    for r in &t.runs {
        println!(
            "  σn {:>7.0} Pa      peak τ {:.0} Pa at σ {:.0} Pa, δ {:.1} mm{}",
            r.target_normal_stress,
            r.peak_shear_stress,
            r.normal_stress_at_peak,
            1e3 * r.displacement_at_peak,
            if r.peak_at_end { " (no peak: the end)" } else { "" }
        );
    }
    match &t.mohr_coulomb {
        Some(m) => println!(
            "  Mohr–Coulomb      c = {:.2} kPa{}, φ = {:.1}°, R² {:.3}",
            1e-3 * m.cohesion_pa,
            m.cohesion_se_pa
                .map_or(String::new(), |s| format!(" (se {:.2})", 1e-3 * s)),
            m.friction_angle_deg,
            m.r2
        ),
        None => println!("  Mohr–Coulomb      none"),
    }
    println!(
        "  time              {:.1} s wall, steps of {:.2e} s",
        t.wall_time_s, t.time_step
    );
    for w in &t.warnings {
        eprintln!("warning: shear test: {w}");
    }
}

impl Summary {
    /// The summary without the trace and the shear curves (those are CSV files).
    pub fn lean(&self) -> Summary {
        let mut lean = self.clone();
        lean.result.samples.clear();
        if let Some(t) = &mut lean.shear {
            clear_curves(t);
        }
        lean
    }
}

/// The shear test's curves as CSV, one row per sample of each normal stress (SI units).
pub fn shear_csv(t: &ShearResult) -> String {
    let mut s = String::from(
        "target_normal_stress_pa,displacement_m,shear_stress_pa,normal_stress_pa,dilation_m,bonds_intact\n",
    );
    for r in &t.runs {
        for x in &r.curve {
            s.push_str(&format!(
                "{},{:.6e},{:.4},{:.4},{:.6e},{}\n",
                r.target_normal_stress, x.displacement, x.shear_stress, x.normal_stress, x.dilation, x.bonds_intact
            ));
        }
    }
    s
}

/// The trace as CSV (SI units, names with units).
pub fn trace_csv(samples: &[ToolSample]) -> String {
    let mut s = String::from("time_s,edge_x_m,depth_m,speed_m_per_s,draft_n,vertical_n,lateral_n,bonds_intact\n");
    for x in samples {
        s.push_str(&format!(
            "{:.6},{:.6},{:.6},{:.6},{:.4},{:.4},{:.4},{}\n",
            x.time, x.edge_x, x.depth, x.speed, x.draft, x.vertical, x.lateral, x.bonds_intact
        ));
    }
    s
}

/// The trace so far of a run in parts, rewritten at every checkpoint of the cut and removed
/// when the run finishes: `DIR/trace.partial.csv`, the format of `trace.csv`.
pub const PARTIAL_TRACE: &str = "trace.partial.csv";

/// The checkpoint file of a run with `--out DIR`: `DIR/soilbin.ckpt`.
pub const CHECKPOINT: &str = "soilbin.ckpt";

/// Wall time between checkpoints during the cut unless asked otherwise.
pub const DEFAULT_CHECKPOINT_EVERY: Duration = Duration::from_secs(600);

/// How a long run is split into parts (with `--out`): a checkpoint every `every` of wall time
/// during the cut (and after each layer of the bed and at the cut's start), and a stop at the
/// first checkpoint after `stop_after`.
#[derive(Debug, Clone, Copy, Default)]
pub struct Parts {
    /// Wall time between checkpoints during the cut ([`DEFAULT_CHECKPOINT_EVERY`] when not given).
    pub every: Option<Duration>,
    /// Stop at the first checkpoint after this wall time.
    pub stop_after: Option<Duration>,
}

/// A run stopped at its checkpoint, to go on with the same command.
#[derive(Debug, Clone, Serialize)]
pub struct Stopped {
    /// The checkpoint to resume from.
    pub checkpoint: PathBuf,
    /// `bed` or `cut`.
    pub stage: &'static str,
    /// Simulated time reached (s).
    pub time_s: f64,
    /// Simulated time the run ends at (s).
    pub end_time_s: f64,
    /// Layers of the bed built, of `layers`.
    pub layers_done: usize,
    /// Layers of the bed.
    pub layers: usize,
    /// Samples of the cut recorded.
    pub samples: usize,
}

impl Stopped {
    fn new(checkpoint: PathBuf, p: &RunPoint, layers: usize) -> Self {
        Stopped {
            checkpoint,
            stage: match p.stage {
                Stage::Bed => "bed",
                Stage::Cut => "cut",
            },
            time_s: p.time,
            end_time_s: p.end_time,
            layers_done: p.layers_done,
            layers,
            samples: p.samples,
        }
    }

    /// Where the run stands, in words.
    pub fn describe(&self) -> String {
        let at = if self.stage == "bed" {
            format!("the bed, {} of {} layers built", self.layers_done, self.layers)
        } else {
            let n = self.samples;
            format!("the cut, {n} sample{} recorded", if n == 1 { "" } else { "s" })
        };
        format!("{at}, {:.3} of {:.3} s simulated", self.time_s, self.end_time_s)
    }

    /// Prints where the run stopped and how to go on.
    pub fn print(&self) {
        println!(
            "stopped at {}; checkpoint {} (run the same command again to go on)",
            self.describe(),
            self.checkpoint.display()
        );
    }
}

/// Removes `path` unless it is not there.
fn remove_if_there(path: &Path) -> Result<()> {
    match std::fs::remove_file(path) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
            Err(e).with_context(|| format!("{}: cannot remove", path.display()))
        }
        _ => Ok(()),
    }
}

/// How [`run`] ended.
#[derive(Debug)]
pub enum Ran {
    /// The run finished.
    Finished(Box<Summary>),
    /// It stopped at a checkpoint (`Parts::stop_after`).
    Stopped(Stopped),
}

/// Runs a resolved bin with a progress bar (when `progress`), writes `trace.csv` and
/// `summary.json` into `out` (when given) and, every `vtk_interval` seconds of the cut (when
/// given; rounded to whole record intervals), a ParaView frame into `out/vtk/` (`soilbin.pvd`:
/// the particles with their bond counts, and the tool); returns the summary. With `out` the run
/// checkpoints into `out/soilbin.ckpt` as `parts` says and resumes from a checkpoint found there.
pub fn run(res: &Resolved, out: Option<&Path>, vtk_interval: Option<f64>, parts: Parts, progress: bool) -> Result<Ran> {
    let mut frames = match (vtk_interval, out) {
        (None, _) => None,
        (Some(dt), _) if !(dt.is_finite() && dt > 0.0) => bail!("--vtk {dt}: expected a positive interval in seconds"),
        (Some(_), None) => bail!("--vtk needs --out (the frames go into OUT/vtk/)"),
        // Frames go with the recorded samples: every `every`-th, from the cut's first.
        (Some(dt), Some(dir)) => Some((
            shovel_sim::output::VtkFrames::create(dir.join("vtk"), "soilbin")?,
            ((dt / res.bin.record_interval).round() as u64).max(1),
        )),
    };
    if out.is_none() {
        let flag = match (parts.stop_after, parts.every) {
            (Some(_), _) => Some("--stop-after"),
            (None, Some(_)) => Some("--checkpoint-every"),
            _ => None,
        };
        if let Some(flag) = flag {
            bail!("{flag} needs --out (the checkpoint goes into OUT/{CHECKPOINT})");
        }
    }
    let resumable = match out {
        None => None,
        Some(dir) => {
            std::fs::create_dir_all(dir).with_context(|| format!("{}: cannot create", dir.display()))?;
            let plan = Checkpointing {
                path: dir.join(CHECKPOINT),
                every: parts.every.unwrap_or(DEFAULT_CHECKPOINT_EVERY),
                // A stop beyond what the clock can hold is no stop.
                stop_at: parts.stop_after.and_then(|d| Instant::now().checked_add(d)),
            };
            let path = plan.path.clone();
            let run = ResumableRun::open(&res.bin, plan).map_err(|e| anyhow!("soil bin: {e}"))?;
            Some((run, path))
        }
    };
    let mut sample = 0u64;
    let resumed = resumable.as_ref().and_then(|(r, p)| Some((r.resumed_at()?, p)));
    if let Some((at, path)) = resumed {
        let s = Stopped::new(path.clone(), &at, res.bin.layers);
        eprintln!("resuming from {}: {}", path.display(), s.describe());
        if let Some((f, _)) = &mut frames {
            f.keep_until(at.time)?;
        }
        sample = at.samples as u64;
    } else if let Some(dir) = out {
        // A partial trace left by an earlier run would stand for this one until its cut.
        remove_if_there(&dir.join(PARTIAL_TRACE))?;
    }
    let bar = if progress {
        indicatif::ProgressBar::with_draw_target(Some(1000), indicatif::ProgressDrawTarget::stderr())
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:40} {msg}  {elapsed_precise}  ETA {eta_precise}")
            .context("progress bar template")?,
    );
    let bar2 = bar.clone();
    let particles = res.bin.particle_count();
    bar.set_message(format!("{particles} particles: filling the bed"));
    if let Some((at, _)) = resumed {
        // Where the resumed run is, so the ETA is measured from here, not from zero.
        bar.set_message(format!("resumed at {:.2} of {:.2} s", at.time, at.end_time));
        bar.set_position((1000.0 * at.time / at.end_time) as u64);
        bar.reset_eta();
    }
    let report = move |stage, t: f64, end: f64| {
        bar2.set_message(match stage {
            Stage::Bed => format!("{particles} particles: building the bed, {t:.2} of {end:.2} s"),
            Stage::Cut => format!("cutting, {t:.2} of {end:.2} s"),
        });
        bar2.set_position((1000.0 * t / end) as u64);
    };
    let frame = |sim: &shovel_sim::Simulation| {
        sample += 1;
        match &mut frames {
            Some((f, every)) if (sample - 1).is_multiple_of(*every) => f.write(sim).map(drop),
            _ => Ok(()),
        }
    };
    let failed = |e: shovel_sim::soilbin::SoilBinError| anyhow!("soil bin: {e}");
    let mut r = match resumable {
        None => run_soil_bin_with(&res.bin, report, frame).map_err(failed)?,
        Some((run, path)) => {
            let partial = path.with_file_name(PARTIAL_TRACE);
            let mut partial_failed = false;
            let bar3 = bar.clone();
            let layers = res.bin.layers;
            let keep = |p: &RunPoint, samples: &[ToolSample]| {
                // A long run says that it is saving (above the bar; also when stderr is a log).
                if progress {
                    let what = Stopped::new(path.clone(), p, layers).describe();
                    bar3.suspend(|| eprintln!("checkpoint: {what} ({})", path.display()));
                }
                // A trace to look at while a long cut runs; failing to write it is not fatal,
                // but a stale one is removed.
                if p.stage == Stage::Cut && !samples.is_empty() && !partial_failed {
                    if let Err(e) = crate::fsutil::write_atomic(&partial, trace_csv(samples).as_bytes()) {
                        bar3.suspend(|| eprintln!("warning: {e:#}"));
                        let _ = std::fs::remove_file(&partial);
                        partial_failed = true;
                    }
                }
            };
            match run.run(report, frame, keep).map_err(failed)? {
                RunEnd::Finished(r) => r,
                RunEnd::Stopped(p) => {
                    bar.finish_and_clear();
                    return Ok(Ran::Stopped(Stopped::new(path, &p, res.bin.layers)));
                }
            }
        }
    };
    bar.finish_and_clear();
    let ci = draft_ci(&mut r);
    let moisture = res.moisture_pct_wet.unwrap_or(UNSTATED_MOISTURE_PCT_WET);
    let shear = match &res.shear {
        None => None,
        Some(t) => Some(run_shear_test(&res.bin, t, progress)?),
    };
    let check = cross_check(
        &res.bin,
        &r,
        moisture,
        res.bond_calibration.as_deref().zip(res.bond_unconfined),
        shear.as_ref(),
    );
    if let Err(e) = &check {
        eprintln!("warning: no analytic cross-check: {e:#}");
    }
    let summary = Summary {
        moisture_pct_wet: res.moisture_pct_wet,
        calibration: res.calibration.as_ref().map(|p| p.display().to_string()),
        applied_parameters: res.applied.clone(),
        bond_calibration: res.bond_calibration.as_ref().map(|p| p.display().to_string()),
        applied_bond_parameters: res.applied_bond.clone(),
        cross_check: check.ok(),
        shear,
        draft_scaled_ci95: ci.map(|c| [c.lo, c.hi].map(|x| r.scaled(x))),
        draft_ci95: ci,
        result: r,
        bin: res.bin.clone(),
        version: env!("CARGO_PKG_VERSION").into(),
    };
    if let Some(dir) = out {
        crate::fsutil::write_atomic(&dir.join("trace.csv"), trace_csv(&summary.result.samples).as_bytes())?;
        if let Some(t) = &summary.shear {
            crate::fsutil::write_atomic(&dir.join("shear.csv"), shear_csv(t).as_bytes())?;
        }
        let lean = summary.lean();
        crate::fsutil::write_atomic(
            &dir.join("summary.json"),
            serde_json::to_string_pretty(&lean)?.as_bytes(),
        )?;
        // Only now, with the result saved, are the last checkpoint and partial trace of no use.
        for name in [CHECKPOINT, PARTIAL_TRACE] {
            if let Err(e) = remove_if_there(&dir.join(name)) {
                eprintln!("warning: the finished run's {e:#}");
            }
        }
    }
    Ok(Ran::Finished(Box::new(summary)))
}

/// Prints the human-readable summary.
pub fn print(s: &Summary) {
    let r = &s.result;
    if let Some(m) = s.moisture_pct_wet {
        println!(
            "soil                {m} % moisture from {}",
            s.calibration.as_deref().unwrap_or("?")
        );
    }
    if let Some(b) = &s.bond_calibration {
        let v: Vec<String> = s
            .applied_bond_parameters
            .iter()
            .map(|(n, x)| format!("{n} {x:.3e}"))
            .collect();
        println!("bonds from          {b}: {}", v.join(", "));
    }
    println!(
        "bed                 {} particles, surface {:.3} m, bulk density {} kg/m^3 (surface → floor)",
        r.particles,
        r.surface_z,
        r.bulk_density_profile
            .iter()
            .map(|d| format!("{d:.0}"))
            .collect::<Vec<_>>()
            .join(" / ")
    );
    println!(
        "bonds               {} formed, {} intact at the end",
        r.bonds_formed, r.bonds_intact_end
    );
    if r.steady_samples == 0 {
        // No mean to print: the warnings below say how to get a steady window.
        println!("draft               none: no steady samples");
    } else {
        println!(
            "draft               {:.2} N mean (sd {:.2}) over {} steady samples, {:.1} N/m of width",
            r.mean_draft, r.draft_std, r.steady_samples, r.draft_per_width
        );
        match (&s.draft_ci95, s.draft_scaled_ci95) {
            (Some(c), Some([lo, hi])) => {
                println!(
                    "draft at {:.3} m     {:.1} N, 95 % CI [{lo:.1}, {hi:.1}] ({:.1} independent samples)",
                    r.report_width, r.draft_scaled, c.n_eff
                );
            }
            _ => println!("draft at {:.3} m     {:.1} N", r.report_width, r.draft_scaled),
        }
    }
    if let Some(c) = &s.cross_check {
        println!(
            "analytic            wide blade {:.1} N, narrow tine {:.1} N at {} % (DEM/analytic {:.2})",
            c.wide_blade_n, c.narrow_tine_n, c.moisture_pct_wet, c.dem_over_analytic
        );
        if let Some(o) = &c.own_strength {
            println!(
                "  own strength      wide blade {:.1} N, narrow tine {:.1} N with c = {:.1} kPa from UCF {:.1} N \
                 (q_u {:.1} kPa; DEM/analytic {:.2})",
                o.wide_blade_n,
                o.narrow_tine_n,
                1e-3 * o.cohesion_pa,
                o.ucf_n,
                1e-3 * o.unconfined_strength_pa,
                o.dem_over_analytic
            );
        }
        if let Some(h) = &c.sheared {
            println!(
                "  sheared           wide blade {:.1} N, narrow tine {:.1} N with the shear test's c = {:.2} kPa, \
                 φ = {:.1}° (R² {:.3}; DEM/analytic {:.2})",
                h.wide_blade_n,
                h.narrow_tine_n,
                1e-3 * h.cohesion_pa,
                h.friction_angle_deg,
                h.r2,
                h.dem_over_analytic
            );
        }
    }
    if let Some(t) = &s.shear {
        print_shear(t);
    }
    if r.bed_time_step == r.time_step {
        println!(
            "time                {} steps of {:.2e} s ({} cutting), {:.1} s wall",
            r.steps, r.time_step, r.cut_steps, r.wall_time_s
        );
    } else {
        println!(
            "time                {} steps of {:.2e} s, {:.2e} s before the bonds ({} cutting), {:.1} s wall",
            r.steps, r.time_step, r.bed_time_step, r.cut_steps, r.wall_time_s
        );
    }
    for w in &r.warnings {
        eprintln!("warning: {w}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shovel_sim::generate::Rng;
    use shovel_sim::soilbin::ToolSample;

    /// A steady trace of `n` samples: `level` plus AR(1) noise of lag-1 correlation `rho` and
    /// standard deviation `sd`, after 20 samples before the steady part.
    fn result(n: usize, level: f64, sd: f64, rho: f64) -> SoilBinResult {
        let mut rng = Rng::new(7);
        let mut e = sd * rng.normal();
        let samples = (0..n + 20)
            .map(|i| {
                e = rho * e + sd * (1.0 - rho * rho).sqrt() * rng.normal();
                ToolSample {
                    time: i as f64 * 0.01,
                    edge_x: i as f64 * 0.002,
                    depth: 0.05,
                    speed: 0.2,
                    draft: level + e,
                    vertical: 0.0,
                    lateral: 0.0,
                    bonds_intact: 0,
                }
            })
            .collect();
        SoilBinResult {
            samples,
            mean_draft: level,
            draft_std: sd,
            mean_vertical: 0.0,
            steady_samples: n,
            steady_after_x: 20.0 * 0.002,
            tool_width: 0.06,
            draft_per_width: level / 0.06,
            draft_scaled: level * 5.0,
            report_width: 0.3,
            particles: 0,
            bonds_formed: 0,
            fixed_particles: 0,
            bonds_intact_end: 0,
            surface_z: 0.1,
            bulk_density_profile: Vec::new(),
            time_step: 1e-5,
            bed_time_step: 1e-5,
            steps: 0,
            cut_steps: 0,
            wall_time_s: 0.0,
            warnings: Vec::new(),
        }
    }

    #[test]
    fn block_failures_widen_the_mean_drafts_interval_by_the_correlation_time_and_are_warned() {
        // AR(1), ρ = 0.8: τ = (1 + ρ)/(1 − ρ) = 9, so 4 000 samples are worth 444 independent ones.
        // The truncated sum of autocorrelations scatters by about ±17 % (1 sd) on 4 000 samples.
        let mut r = result(4000, 150.0, 90.0, 0.8);
        let ci = draft_ci(&mut r).unwrap();
        assert_eq!(ci.n, 4000, "only the steady part");
        assert!((ci.n_eff / 444.4 - 1.0).abs() < 0.3, "n_eff {}", ci.n_eff);
        // ±1.96 · 90/√444 = ±8.4 N, 5.6 % of the mean: no warning.
        assert!((ci.half_width() / 8.37 - 1.0).abs() < 0.15, "{}", ci.half_width());
        assert!(r.warnings.is_empty(), "{:?}", r.warnings);
        // 81 such samples (the coarse preset's steady part) are worth 9: warned, naming the count.
        let mut r = result(81, 150.0, 90.0, 0.8);
        let ci = draft_ci(&mut r).unwrap();
        assert!(ci.half_width() > 0.1 * 150.0);
        assert_eq!(r.warnings.len(), 1);
        assert!(
            r.warnings[0].contains("81 steady samples are worth"),
            "{}",
            r.warnings[0]
        );
        // A quiet independent trace is neither widened nor warned.
        let mut r = result(400, 150.0, 3.0, 0.0);
        let ci = draft_ci(&mut r).unwrap();
        assert!(ci.n_eff > 360.0 && r.warnings.is_empty());
    }

    #[test]
    fn every_committed_angle_of_repose_calibration_loads_as_a_soil_bin_calibration() {
        // The sized chain's set too: the soil bin can be pointed at either.
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/calibration");
        for name in ["repose", "repose-sized"] {
            let c = load_calibration(&root.join(name).join("parameters.toml")).unwrap();
            assert_eq!(c.particle_radius, Some(0.002), "{name}");
            let at = c.moisture_model.at(9.56).unwrap();
            let get = |k: &str| at.iter().find(|(n, _)| n == k).map(|x| x.1).unwrap();
            // Rolling friction falls with moisture across 0.04–0.13 in both chains.
            let (mr, lo, hi) = (get("rolling_friction"), 0.04, 0.13);
            assert!(mr > lo && mr < hi, "{name}: {mr}");
            assert!(
                get("static_friction") > 0.2 && get("surface_energy") > 0.0,
                "{name}: {at:?}"
            );
        }
    }
}
