//! The conditions of a measured run, sample by sample: what a prediction needs (speed, depth,
//! moisture) and what a diagnosis tests the residual against (bridge temperature, position).
//! Read from a campaign file (the tractor's ground speed, the run sheet's depth and moisture
//! readings along the track) or from a CSV of conditions.

use crate::soil::{Moisture, MoistureBasis};
use crate::store::{self, DensityRow, DepthRow, MoistureRow, SpeedRow};
use anyhow::{bail, Context, Result};
use serde::Serialize;
use std::path::Path;

/// Where a condition came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Source {
    /// The tractor's GBSD messages logged with the run.
    Gbsd,
    /// Readings along the track in the run sheet, interpolated by position.
    Track,
    /// The run sheet's set-point, held for the whole run.
    Setpoint,
    /// A column of a conditions CSV.
    Csv,
    /// Not known.
    None,
}

/// A run's conditions at every sample.
#[derive(Clone, Debug)]
pub struct RunConditions {
    /// Run id.
    pub run_id: String,
    /// Sample times, s from the run start.
    pub time: Vec<f64>,
    /// Measured draft, N (NaN where lost; empty for a conditions CSV without it).
    pub draft: Vec<f64>,
    /// Bridge temperature, °C (NaN where unknown).
    pub bridge_temp: Vec<f64>,
    /// Travel speed, m/s.
    pub speed: Vec<f64>,
    /// Position along the track from its start mark, m.
    pub position: Vec<f64>,
    /// Working depth, m.
    pub depth: Vec<f64>,
    /// Soil moisture, % wet basis (NaN when the run has no moisture readings).
    pub moisture_pct_wet: Vec<f64>,
    /// Sources of speed, depth and moisture.
    pub sources: [Source; 3],
    /// Output rate, Hz.
    pub rate_hz: f64,
    /// Bulk density cores (position m, depth m, kg/m³).
    pub bulk_density: Vec<(f64, f64, f64)>,
}

/// Linear interpolation in a table sorted by `x`, held constant beyond its ends.
pub fn interp(xs: &[f64], ys: &[f64], x: f64) -> f64 {
    match xs.len() {
        0 => f64::NAN,
        1 => ys[0],
        _ => {
            let i = xs.partition_point(|&v| v <= x);
            if i == 0 {
                ys[0]
            } else if i >= xs.len() {
                ys[xs.len() - 1]
            } else {
                let (x0, x1) = (xs[i - 1], xs[i]);
                let w = if x1 > x0 { (x - x0) / (x1 - x0) } else { 0.0 };
                ys[i - 1] + (ys[i] - ys[i - 1]) * w
            }
        }
    }
}

/// Sorts (x, y) pairs by x and splits them.
fn table(mut rows: Vec<(f64, f64)>) -> (Vec<f64>, Vec<f64>) {
    rows.retain(|r| r.0.is_finite() && r.1.is_finite());
    rows.sort_by(|a, b| a.0.total_cmp(&b.0));
    rows.into_iter().unzip()
}

fn attr_f64(g: &hdf5::Group, name: &str) -> Option<f64> {
    g.attr(name).ok()?.read_scalar::<f64>().ok()
}

fn read_table<T: hdf5::H5Type>(g: &hdf5::Group, name: &str) -> Result<Vec<T>> {
    match g.dataset(name) {
        Ok(ds) => ds.read_raw::<T>().with_context(|| format!("reading table `{name}`")),
        // Files written before the table existed.
        Err(_) => Ok(Vec::new()),
    }
}

/// The run ids of a campaign file.
pub fn runs(path: &Path) -> Result<Vec<String>> {
    store::list_runs(path)
}

/// Reads a run's conditions from a campaign file.
///
/// Speed comes from the logged GBSD messages (else the set-point), position from their distance
/// (else speed × time), depth and moisture from the run sheet's readings along the track
/// interpolated by position (else the depth set-point; moisture NaN). Moisture on the dry basis is
/// converted to wet.
pub fn read(path: &Path, run_id: &str) -> Result<RunConditions> {
    let view = store::read_run(path, run_id)?;
    let f = hdf5::File::open(path).with_context(|| format!("{}: cannot open as HDF5", path.display()))?;
    let g = f
        .group(&format!("runs/{run_id}"))
        .with_context(|| format!("{}: no run `{run_id}`", path.display()))?;
    let ctx = |what: &str| format!("{}: run `{run_id}`: {what}", path.display());
    let rate_hz = attr_f64(&g, "output_rate_hz").unwrap_or(f64::NAN);
    let speed_sp = attr_f64(&g, "speed_m_per_s").context(ctx("no attribute `speed_m_per_s`"))?;
    let depth_sp = attr_f64(&g, "depth_setpoint_m").context(ctx("no attribute `depth_setpoint_m`"))?;
    let gbsd: Vec<SpeedRow> = read_table(&g, "ground_speed").with_context(|| ctx("ground_speed"))?;
    let depth_rows: Vec<DepthRow> = read_table(&g, "depth").with_context(|| ctx("depth"))?;
    let moist_rows: Vec<MoistureRow> = read_table(&g, "moisture").with_context(|| ctx("moisture"))?;
    let dens_rows: Vec<DensityRow> = read_table(&g, "bulk_density").with_context(|| ctx("bulk_density"))?;
    let time = view.time;
    let n = time.len();

    let (speed, position, speed_src) = if gbsd.len() >= 2 {
        let (ts, vs) = table(gbsd.iter().map(|r| (r.time, r.speed_m_per_s)).collect());
        let (td, xs) = table(gbsd.iter().map(|r| (r.time, r.distance_m)).collect());
        // Distance at the run's first sample is the track's start mark.
        let x0 = interp(&td, &xs, time.first().copied().unwrap_or(0.0));
        let speed = time.iter().map(|&t| interp(&ts, &vs, t)).collect();
        let pos: Vec<f64> = time.iter().map(|&t| interp(&td, &xs, t) - x0).collect();
        (speed, pos, Source::Gbsd)
    } else {
        let t0 = time.first().copied().unwrap_or(0.0);
        (
            vec![speed_sp; n],
            time.iter().map(|&t| (t - t0) * speed_sp).collect(),
            Source::Setpoint,
        )
    };
    let (depth, depth_src) = if depth_rows.is_empty() {
        (vec![depth_sp; n], Source::Setpoint)
    } else {
        let (xs, ds) = table(depth_rows.iter().map(|r| (r.position_m, r.depth_m)).collect());
        (position.iter().map(|&x| interp(&xs, &ds, x)).collect(), Source::Track)
    };
    let mut wet = Vec::with_capacity(moist_rows.len());
    for (i, r) in moist_rows.iter().enumerate() {
        let basis: MoistureBasis = r
            .basis
            .as_str()
            .parse()
            .map_err(|e: String| anyhow::anyhow!("{}: moisture[{i}].basis: {e}", ctx("moisture")))?;
        let m = Moisture {
            value_pct: r.value_pct,
            basis,
        }
        .to_basis(MoistureBasis::Wet);
        wet.push((r.position_m, m.value_pct));
    }
    let (moisture, moist_src) = if wet.is_empty() {
        (vec![f64::NAN; n], Source::None)
    } else {
        let (xs, ms) = table(wet);
        (position.iter().map(|&x| interp(&xs, &ms, x)).collect(), Source::Track)
    };
    Ok(RunConditions {
        run_id: run_id.to_string(),
        time,
        draft: view.draft_force,
        bridge_temp: view.bridge_temp,
        speed,
        position,
        depth,
        moisture_pct_wet: moisture,
        sources: [speed_src, depth_src, moist_src],
        rate_hz,
        bulk_density: dens_rows
            .iter()
            .map(|d| (d.position_m, d.depth_m, d.value_kg_per_m3))
            .collect(),
    })
}

/// Reads conditions from a CSV with a header: `time` (s) and `speed_m_per_s`, `depth_m`,
/// `moisture_pct_wet` (each optional when a default is given), optionally `draft_force` and
/// `bridge_temp`. Position is integrated from speed. Errors name the file, line and column.
pub fn read_csv(path: &Path, defaults: [Option<f64>; 3]) -> Result<RunConditions> {
    let text = std::fs::read_to_string(path).with_context(|| format!("{}: cannot read", path.display()))?;
    let name = path.display().to_string();
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
    let (_, header) = lines.next().with_context(|| format!("{name}: empty file"))?;
    let cols: Vec<String> = header.split(',').map(|c| c.trim().to_string()).collect();
    let find = |c: &str| cols.iter().position(|h| h == c);
    let Some(tcol) = find("time") else {
        bail!("{name}:1: no `time` column (columns: {})", cols.join(", "));
    };
    let wanted = ["speed_m_per_s", "depth_m", "moisture_pct_wet"];
    let idx: Vec<Option<usize>> = wanted.iter().map(|c| find(c)).collect();
    for (i, c) in wanted.iter().enumerate() {
        if idx[i].is_none() && defaults[i].is_none() {
            bail!("{name}:1: no `{c}` column and no default given for it");
        }
    }
    let (dcol, tempcol) = (find("draft_force"), find("bridge_temp"));
    let mut rows: Vec<Vec<f64>> = Vec::new();
    for (i, l) in lines {
        let vals: Vec<&str> = l.split(',').collect();
        if vals.len() != cols.len() {
            bail!("{name}:{}: {} fields, the header has {}", i + 1, vals.len(), cols.len());
        }
        let mut row = Vec::with_capacity(vals.len());
        for (j, v) in vals.iter().enumerate() {
            let x: f64 = v.trim().parse().ok().filter(|x: &f64| x.is_finite()).ok_or_else(|| {
                anyhow::anyhow!(
                    "{name}:{}: column `{}`: not a finite number: `{}`",
                    i + 1,
                    cols[j],
                    v.trim()
                )
            })?;
            row.push(x);
        }
        if let Some(prev) = rows.last() {
            if row[tcol] <= prev[tcol] {
                bail!("{name}:{}: time does not increase", i + 1);
            }
        }
        rows.push(row);
    }
    if rows.is_empty() {
        bail!("{name}: no data rows");
    }
    let col = |c: Option<usize>, d: f64| -> Vec<f64> { rows.iter().map(|r| c.map_or(d, |c| r[c])).collect() };
    let time = col(Some(tcol), 0.0);
    let speed = col(idx[0], defaults[0].unwrap_or(f64::NAN));
    let mut position = vec![0.0; time.len()];
    for i in 1..time.len() {
        position[i] = position[i - 1] + 0.5 * (speed[i] + speed[i - 1]) * (time[i] - time[i - 1]);
    }
    let rate_hz = if time.len() > 1 {
        (time.len() - 1) as f64 / (time[time.len() - 1] - time[0])
    } else {
        f64::NAN
    };
    let src = |c: Option<usize>| if c.is_some() { Source::Csv } else { Source::Setpoint };
    Ok(RunConditions {
        run_id: path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default(),
        draft: dcol.map_or_else(Vec::new, |c| col(Some(c), 0.0)),
        bridge_temp: col(tempcol, f64::NAN),
        speed,
        position,
        depth: col(idx[1], defaults[1].unwrap_or(f64::NAN)),
        moisture_pct_wet: col(idx[2], defaults[2].unwrap_or(f64::NAN)),
        sources: [src(idx[0]), src(idx[1]), src(idx[2])],
        rate_hz,
        time,
        bulk_density: Vec::new(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interp_holds_ends_and_interpolates() {
        let xs = [0.0, 1.0, 3.0];
        let ys = [10.0, 20.0, 0.0];
        assert_eq!(interp(&xs, &ys, -1.0), 10.0);
        assert_eq!(interp(&xs, &ys, 0.5), 15.0);
        assert_eq!(interp(&xs, &ys, 2.0), 10.0);
        assert_eq!(interp(&xs, &ys, 9.0), 0.0);
        assert!(interp(&[], &[], 1.0).is_nan());
    }

    #[test]
    fn csv_errors_name_line_and_column() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.csv");
        std::fs::write(&p, "time,speed_m_per_s,depth_m\n0,0.2,0.15\n0.1,x,0.15\n").unwrap();
        let e = read_csv(&p, [None, None, Some(8.0)]).unwrap_err().to_string();
        assert!(e.contains("c.csv:3") && e.contains("speed_m_per_s"), "{e}");
        let e = read_csv(&p, [None, None, None]).unwrap_err().to_string();
        assert!(e.contains("moisture_pct_wet"), "{e}");
        // `nan` and `inf` parse as floats; they are not conditions.
        for bad in ["nan", "inf", "-infinity"] {
            std::fs::write(&p, format!("time,speed_m_per_s,depth_m\n0,0.2,0.15\n{bad},0.2,0.15\n")).unwrap();
            let e = read_csv(&p, [None, None, Some(8.0)]).unwrap_err().to_string();
            assert!(e.contains("c.csv:3") && e.contains("column `time`"), "{e}");
        }
    }

    #[test]
    fn csv_position_integrates_speed() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.csv");
        std::fs::write(&p, "time,speed_m_per_s\n0,0.2\n1,0.4\n2,0.4\n").unwrap();
        let c = read_csv(&p, [None, Some(0.15), Some(9.0)]).unwrap();
        // Trapezoids: 0.5·(0.2 + 0.4)·1 s, then 0.4 m/s for 1 s.
        let want = [0.0, 0.3, 0.7];
        assert!(
            c.position.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-12),
            "{:?}",
            c.position
        );
        assert_eq!(c.sources[1], Source::Setpoint);
        assert_eq!(c.depth[2], 0.15);
    }
}
