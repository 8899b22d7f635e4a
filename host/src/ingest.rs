//! Ingest: candump logs, uploaded runs and CSV time series from other DAQs, with their run sheet,
//! into the HDF5 campaign file.

use crate::candump::{self, Line};
use crate::decode::{DecodedRun, RunDecoder};
use crate::runsheet::RunSheet;
use crate::soil::MoistureBasis;
use crate::store::{self, Attr, Channel, ChannelData, FrameRow, GapRow, Outcome, RunRecord};
use anyhow::{bail, Context, Result};
use serde::Serialize;
use sha2::{Digest, Sha256};
use std::path::Path;

/// What was read from a trace before it is written.
pub struct Trace {
    /// The decoded run.
    pub run: DecodedRun,
    /// Raw frames (empty for uploads and CSV).
    pub frames: Vec<FrameRow>,
    /// Time of the first sample, ns since the epoch (host clock for logs, unit clock for uploads).
    pub t0_ns: i64,
    /// Where it came from, e.g. `candump:field.log`.
    pub source: String,
    /// Extra channels of a CSV (name, values).
    pub extra: Vec<(String, Vec<f64>)>,
    /// Output rate if the trace does not carry it (CSV).
    pub rate_hz: Option<f64>,
}

/// Reads a candump log. Errors name the file and line.
pub fn read_candump(path: &Path) -> Result<Trace> {
    let text = std::fs::read_to_string(path).with_context(|| format!("{}: cannot read", path.display()))?;
    parse_candump(&text, &path.display().to_string())
}

/// Parses candump text; `name` is used in error messages.
pub fn parse_candump(text: &str, name: &str) -> Result<Trace> {
    let mut dec = RunDecoder::new();
    let mut frames = Vec::with_capacity(text.len() / 40);
    let mut last_t = i64::MIN;
    for (i, line) in text.lines().enumerate() {
        let lineno = i + 1;
        match candump::parse_line(line) {
            Ok(Line::Frame { t_ns, frame, .. }) => {
                if t_ns < last_t {
                    bail!(
                        "{name}:{lineno}: time goes backwards ({} s after {} s)",
                        t_ns as f64 * 1e-9,
                        last_t as f64 * 1e-9
                    );
                }
                last_t = t_ns;
                let mut data = [0u8; 8];
                let n = frame.payload().len().min(8);
                data[..n].copy_from_slice(&frame.payload()[..n]);
                frames.push(FrameRow {
                    t_ns,
                    id: frame.id,
                    flags: frame.flags,
                    len: frame.len,
                    data,
                });
                dec.push(t_ns, &frame)
                    .map_err(|e| anyhow::anyhow!("{name}:{lineno}: {e}"))?;
            }
            Ok(Line::DropCount { dropped }) => dec.stats.host_dropped += dropped,
            Ok(Line::Blank) => {}
            Err(e) => bail!("{name}:{lineno}: {e}: `{}`", line.chars().take(80).collect::<String>()),
        }
    }
    let run = dec.finish();
    let t0_ns = run.samples.first().map(|s| s.rx_ns).unwrap_or(0);
    Ok(Trace {
        run,
        frames,
        t0_ns,
        source: format!("candump:{name}"),
        extra: Vec::new(),
        rate_hz: None,
    })
}

/// Reads a run uploaded from a unit's journal (`shovel upload` output).
pub fn read_upload(path: &Path) -> Result<Trace> {
    let bytes = std::fs::read(path).with_context(|| format!("{}: cannot read", path.display()))?;
    let name = path.display().to_string();
    let run = crate::upload::decode_run_bytes(&bytes).with_context(|| format!("{name}: not a valid uploaded run"))?;
    let t0_ns = i64::from(run.meta.start_time_s.unwrap_or(0)) * 1_000_000_000;
    Ok(Trace {
        run,
        frames: Vec::new(),
        t0_ns,
        source: format!("upload:{name}"),
        extra: Vec::new(),
        rate_hz: None,
    })
}

/// Names a run group holds besides the CSV's own columns (the channels a CSV does not supply and
/// the tables written for every run): an extra CSV column may not take one.
const RUN_TABLES: [&str; 9] = [
    "sample_index",
    "sample_flags",
    "rx_time",
    "frames",
    "gaps",
    "moisture",
    "bulk_density",
    "depth",
    "ground_speed",
];

/// Reads a CSV time series from another DAQ: a header row, a `time` column in seconds, and any of
/// `draft_force`, `vertical_force`, `lateral_force` (N), `bridge_temp` (°C); other numeric columns
/// are kept as extra channels. Errors name the file, line and column.
pub fn read_csv(path: &Path) -> Result<Trace> {
    let text = std::fs::read_to_string(path).with_context(|| format!("{}: cannot read", path.display()))?;
    let name = path.display().to_string();
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
    let (_, header) = lines.next().with_context(|| format!("{name}: empty file"))?;
    let cols: Vec<String> = header.split(',').map(|c| c.trim().to_string()).collect();
    for (k, c) in cols.iter().enumerate() {
        if c.is_empty() || c.contains('/') {
            bail!(
                "{name}:1: column {}: `{c}` is not a channel name (empty, or holds `/`)",
                k + 1
            );
        }
        if cols[..k].contains(c) {
            bail!("{name}:1: column `{c}` appears twice");
        }
    }
    let tcol = cols
        .iter()
        .position(|c| c == "time")
        .with_context(|| format!("{name}:1: no `time` column"))?;
    let mut values: Vec<Vec<f64>> = vec![Vec::new(); cols.len()];
    for (i, line) in lines {
        let fields: Vec<&str> = line.split(',').collect();
        if fields.len() != cols.len() {
            bail!(
                "{name}:{}: {} fields, the header has {}",
                i + 1,
                fields.len(),
                cols.len()
            );
        }
        for (c, f) in fields.iter().enumerate() {
            let f = f.trim();
            let v = if f.is_empty() || f.eq_ignore_ascii_case("nan") {
                f64::NAN
            } else {
                f.parse::<f64>()
                    .map_err(|_| anyhow::anyhow!("{name}:{}: column `{}`: `{f}` is not a number", i + 1, cols[c]))?
            };
            values[c].push(v);
        }
        let t = values[tcol].len();
        // A NaN time counts as not increasing.
        if t >= 2 && values[tcol][t - 1].partial_cmp(&values[tcol][t - 2]) != Some(std::cmp::Ordering::Greater) {
            bail!("{name}:{}: column `time`: time does not increase", i + 1);
        }
    }
    let time = &values[tcol];
    if time.len() < 2 {
        bail!("{name}: fewer than two samples");
    }
    let dt = (time[time.len() - 1] - time[0]) / (time.len() - 1) as f64;
    let get = |n: &str| cols.iter().position(|c| c == n).map(|i| values[i].clone());
    let n = time.len();
    let nan = vec![f64::NAN; n];
    let (d, v, l, tp) = (
        get("draft_force").unwrap_or_else(|| nan.clone()),
        get("vertical_force").unwrap_or_else(|| nan.clone()),
        get("lateral_force").unwrap_or_else(|| nan.clone()),
        get("bridge_temp").unwrap_or_else(|| nan.clone()),
    );
    let known = ["time", "draft_force", "vertical_force", "lateral_force", "bridge_temp"];
    let extra = cols
        .iter()
        .zip(&values)
        .filter(|(c, _)| !known.contains(&c.as_str()))
        .map(|(c, v)| (c.clone(), v.clone()))
        .collect();
    let samples = (0..n)
        .map(|i| crate::decode::Sample {
            draft: d[i],
            vertical: v[i],
            lateral: l[i],
            temp: tp[i],
            flags: 0,
            rx_ns: 0,
            have: 3,
        })
        .collect();
    // Sample index from the time column, so an irregular CSV keeps its own times exactly.
    let index: Vec<u64> = (0..n as u64).collect();
    let run = DecodedRun {
        samples,
        index,
        gaps: Vec::new(),
        meta: Default::default(),
        stats: Default::default(),
    };
    let mut tr = Trace {
        run,
        frames: Vec::new(),
        t0_ns: 0,
        source: format!("csv:{name}"),
        extra,
        rate_hz: Some(1.0 / dt),
    };
    tr.extra
        .insert(0, ("__time".into(), time.iter().map(|t| t - time[0]).collect()));
    Ok(tr)
}

/// Summary of an ingest, printed by `shovel ingest` (and as JSON).
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    /// The run's id.
    pub run_id: String,
    /// The campaign file.
    pub file: String,
    /// `added`, `replaced` or `unchanged`.
    pub outcome: String,
    /// Samples written.
    pub samples: usize,
    /// Output rate, Hz.
    pub rate_hz: f64,
    /// Duration, s.
    pub duration_s: f64,
    /// Link statistics.
    pub link: crate::decode::LinkStats,
    /// Mean draft over the samples that have it, N.
    pub mean_draft_n: f64,
    /// Mean moisture of the run sheet samples, percent, with its basis.
    pub mean_moisture_pct: Option<f64>,
    /// Basis of `mean_moisture_pct`.
    pub moisture_basis: Option<String>,
}

fn digest(trace_bytes: &[u8], sheet_text: &str) -> String {
    let mut h = Sha256::new();
    h.update(trace_bytes);
    h.update([0u8]);
    h.update(sheet_text.as_bytes());
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v
        .filter(|x| x.is_finite())
        .fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 {
        f64::NAN
    } else {
        s / n as f64
    }
}

/// Ingests one trace file (kind chosen by extension: `.log` candump, `.shr` upload, `.csv`) with its
/// run sheet into `campaign`.
pub fn ingest(trace_path: &Path, sheet_path: &Path, campaign: &Path, replace: bool) -> Result<Summary> {
    let ext = trace_path.extension().and_then(|e| e.to_str()).unwrap_or("");
    let trace = match ext {
        "log" => read_candump(trace_path)?,
        "shr" => read_upload(trace_path)?,
        "csv" => read_csv(trace_path)?,
        _ => bail!(
            "{}: unknown trace kind `.{ext}` (expected .log, .shr or .csv)",
            trace_path.display()
        ),
    };
    let sheet_text =
        std::fs::read_to_string(sheet_path).with_context(|| format!("{}: cannot read", sheet_path.display()))?;
    let sheet = RunSheet::from_str(&sheet_text, &sheet_path.display().to_string())?;
    let bytes = std::fs::read(trace_path)?;
    let d = digest(&bytes, &sheet_text);
    write_trace(trace, &sheet, d, campaign, replace)
}

/// Writes a read trace with its run sheet.
pub fn write_trace(trace: Trace, sheet: &RunSheet, digest: String, campaign: &Path, replace: bool) -> Result<Summary> {
    if let Some((c, _)) = trace.extra.iter().find(|(c, _)| RUN_TABLES.contains(&c.as_str())) {
        let file = trace.source.split_once(':').map_or(trace.source.as_str(), |(_, f)| f);
        bail!("{file}:1: column `{c}`: the name of one of the run's own tables (rename the column)");
    }
    let run = &trace.run;
    let rate = match (trace.rate_hz, run.meta.output_rate_hz) {
        (Some(r), _) => r,
        (None, Some(r)) if r > 0 => f64::from(r),
        _ => bail!(
            "{}: the trace carries no run metadata with the output rate",
            trace.source
        ),
    };
    let first = run.index.first().copied().unwrap_or(0);
    let mut extra = trace.extra.clone();
    let time: Vec<f64> = match extra.iter().position(|(n, _)| n == "__time") {
        Some(i) => extra.remove(i).1,
        None => run.index.iter().map(|&i| (i - first) as f64 / rate).collect(),
    };
    let ground_speed = ground_speed(&trace.frames, &run.samples, &time);
    let col = |f: fn(&crate::decode::Sample) -> f64| run.samples.iter().map(f).collect::<Vec<f64>>();
    let t0 = trace.t0_ns;
    let rx: Vec<f64> = run
        .samples
        .iter()
        .map(|s| {
            if s.rx_ns == 0 {
                f64::NAN
            } else {
                (s.rx_ns - t0) as f64 * 1e-9
            }
        })
        .collect();
    let start_iso = iso8601(t0);
    let ch = |name: &str, units: &str, long: &str, values: ChannelData| Channel {
        name: name.into(),
        units: units.into(),
        long_name: long.into(),
        values,
    };
    let mut channels = vec![
        ch(
            "time",
            &format!("seconds since {start_iso}"),
            "time of sample (sample index / output rate)",
            ChannelData::F64(time),
        ),
        ch(
            "sample_index",
            "1",
            "sample index since run start (unwrapped)",
            ChannelData::U64(run.index.clone()),
        ),
        ch(
            "draft_force",
            "N",
            "horizontal draft force, positive opposing travel",
            ChannelData::F64(col(|s| s.draft)),
        ),
        ch(
            "vertical_force",
            "N",
            "vertical force on the tool",
            ChannelData::F64(col(|s| s.vertical)),
        ),
        ch(
            "lateral_force",
            "N",
            "lateral force on the tool",
            ChannelData::F64(col(|s| s.lateral)),
        ),
        ch(
            "bridge_temp",
            "degC",
            "bridge temperature",
            ChannelData::F64(col(|s| s.temp)),
        ),
        ch(
            "sample_flags",
            "1",
            "overrange / invalid flags of frame B",
            ChannelData::U8(run.samples.iter().map(|s| s.flags).collect()),
        ),
        ch(
            "rx_time",
            "s",
            "host receive time relative to the first sample (NaN when uploaded)",
            ChannelData::F64(rx),
        ),
    ];
    for (name, v) in extra {
        channels.push(ch(&name, "", "extra CSV column", ChannelData::F64(v)));
    }
    let sheet_rows = sheet_to_store(sheet)?;
    let mut attrs = sheet_rows.attrs;
    let m = &run.meta;
    let s = &run.stats;
    let opt = |v: Option<i64>| v.unwrap_or(-1);
    attrs.extend([
        ("source".to_string(), Attr::Str(trace.source.clone())),
        ("start_time".into(), Attr::Str(start_iso.clone())),
        ("output_rate_hz".into(), Attr::F64(rate)),
        ("samples".into(), Attr::I64(run.samples.len() as i64)),
        ("unit_session".into(), Attr::I64(opt(m.session.map(i64::from)))),
        ("unit_run".into(), Attr::I64(opt(m.run.map(i64::from)))),
        (
            "firmware_version".into(),
            Attr::Str(m.fw_version.map(fw_string).unwrap_or_default()),
        ),
        (
            "calibration_hash".into(),
            Attr::Str(m.calib_hash.map(|h| format!("{h:08x}")).unwrap_or_default()),
        ),
        (
            "filter".into(),
            Attr::Str(if m.filter_kind == Some(1) {
                "windowed-sinc FIR".into()
            } else {
                String::new()
            }),
        ),
        (
            "filter_cutoff_hz".into(),
            Attr::F64(m.cutoff_centi_hz.map(|c| f64::from(c) / 100.0).unwrap_or(f64::NAN)),
        ),
        (
            "adc_rate_hz".into(),
            Attr::F64(m.adc_rate_hz.map(f64::from).unwrap_or(f64::NAN)),
        ),
        ("decimation".into(), Attr::I64(opt(m.decimation.map(i64::from)))),
        ("frames_total".into(), Attr::I64(s.frames_total as i64)),
        ("frames_foreign".into(), Attr::I64(s.frames_foreign as i64)),
        ("frames_lost_a".into(), Attr::I64(s.lost_a as i64)),
        ("frames_lost_b".into(), Attr::I64(s.lost_b as i64)),
        ("frames_duplicated".into(), Attr::I64(s.duplicated as i64)),
        ("frames_reordered".into(), Attr::I64(s.reordered as i64)),
        ("samples_missing".into(), Attr::I64(s.samples_missing as i64)),
        ("unit_dropped".into(), Attr::I64(s.unit_dropped as i64)),
        ("host_dropped".into(), Attr::I64(s.host_dropped as i64)),
    ]);
    for (c, meta) in m.channels.iter().enumerate() {
        if let Some((tare, shunt, flags)) = meta {
            let n = ["draft", "vertical", "lateral"][c];
            attrs.push((format!("{n}_tare_mv_per_v"), Attr::F64(f64::from(*tare) * 1e-6)));
            attrs.push((format!("{n}_shunt_deviation_pct"), Attr::F64(f64::from(*shunt) * 0.01)));
            attrs.push((format!("{n}_shunt_checked"), Attr::I64(i64::from(flags & 1))));
            attrs.push((format!("{n}_shunt_passed"), Attr::I64(i64::from((flags >> 1) & 1))));
        }
    }
    let record = RunRecord {
        run_id: sheet.run_id.clone(),
        digest,
        attrs,
        channels,
        frames: trace.frames,
        gaps: run
            .gaps
            .iter()
            .map(|g| GapRow {
                start_index: g.start_index,
                missing: g.missing,
            })
            .collect(),
        moisture: sheet_rows.moisture,
        density: sheet_rows.density,
        depth: sheet_rows.depth,
        ground_speed,
    };
    let outcome = store::write_run(campaign, &record, replace)?;
    let (mm, basis) = mean_moisture_any(sheet);
    Ok(Summary {
        run_id: sheet.run_id.clone(),
        file: campaign.display().to_string(),
        outcome: match outcome {
            Outcome::Added => "added",
            Outcome::Replaced => "replaced",
            Outcome::Unchanged => "unchanged",
        }
        .into(),
        samples: run.samples.len(),
        rate_hz: rate,
        duration_s: run.index.last().map(|&l| (l - first) as f64 / rate).unwrap_or(0.0),
        link: run.stats.clone(),
        mean_draft_n: mean(run.samples.iter().map(|s| s.draft)),
        mean_moisture_pct: mm,
        moisture_basis: basis,
    })
}

/// The run sheet as stored: attributes and tables.
pub struct SheetStore {
    /// Run attributes from the sheet.
    pub attrs: Vec<(String, Attr)>,
    /// Moisture table.
    pub moisture: Vec<store::MoistureRow>,
    /// Bulk density table.
    pub density: Vec<store::DensityRow>,
    /// Working-depth table.
    pub depth: Vec<store::DepthRow>,
}

/// The tractor's GBSD messages among `frames`, each placed on the run's time axis by interpolating
/// between the sample frames received just before and after it (host receive times), so the
/// placement holds whatever the replay speed. Messages outside the sampled span are left out;
/// distance counts from the first message kept (its 32-bit counter unwrapped).
pub fn ground_speed(frames: &[FrameRow], samples: &[crate::decode::Sample], time: &[f64]) -> Vec<store::SpeedRow> {
    let stamps: Vec<(i64, f64)> = samples
        .iter()
        .zip(time)
        .filter(|(s, _)| s.rx_ns != 0)
        .map(|(s, &t)| (s.rx_ns, t))
        .collect();
    let mut out: Vec<store::SpeedRow> = Vec::new();
    let mut last_raw = f64::NAN;
    let mut dist = 0.0;
    for f in frames {
        if f.flags & 1 == 0 || !crate::isobus::is_gbsd(f.id) {
            continue;
        }
        let Some(m) = crate::isobus::decode_gbsd(&f.data[..usize::from(f.len.min(8))]) else {
            continue;
        };
        let i = stamps.partition_point(|&(t, _)| t <= f.t_ns);
        if i == 0 || i >= stamps.len() {
            continue;
        }
        let ((ta, ya), (tb, yb)) = (stamps[i - 1], stamps[i]);
        let w = if tb > ta {
            (f.t_ns - ta) as f64 / (tb - ta) as f64
        } else {
            0.0
        };
        if m.distance_m.is_finite() {
            if last_raw.is_finite() {
                dist += (m.distance_m - last_raw).rem_euclid(4_211_081.216);
            }
            last_raw = m.distance_m;
        }
        out.push(store::SpeedRow {
            time: ya + (yb - ya) * w,
            speed_m_per_s: m.speed_m_per_s,
            distance_m: dist,
        });
    }
    out
}

/// The run sheet as group attributes and tables.
pub fn sheet_to_store(sheet: &RunSheet) -> Result<SheetStore> {
    let mut attrs = vec![
        ("run_id".to_string(), Attr::Str(sheet.run_id.clone())),
        ("site".into(), Attr::Str(sheet.site.clone())),
        ("date".into(), Attr::Str(sheet.date.clone())),
        ("operator".into(), Attr::Str(sheet.operator.clone())),
        ("tool".into(), Attr::Str(sheet.tool.clone())),
        ("depth_setpoint_m".into(), Attr::F64(sheet.depth_setpoint_m)),
        ("speed_m_per_s".into(), Attr::F64(sheet.speed_m_per_s)),
        ("notes".into(), Attr::Str(sheet.notes.clone().unwrap_or_default())),
    ];
    if let Some(c) = &sheet.calibration {
        attrs.push((
            "calibration_reference".into(),
            Attr::Str(c.reference.clone().unwrap_or_default()),
        ));
        attrs.push((
            "calibration_serial".into(),
            Attr::Str(c.serial.clone().unwrap_or_default()),
        ));
        attrs.push(("calibration_date".into(), Attr::Str(c.date.clone().unwrap_or_default())));
    }
    for (basis, name) in [
        (MoistureBasis::Wet, "moisture_mean_pct_wet"),
        (MoistureBasis::Dry, "moisture_mean_pct_dry"),
    ] {
        if sheet.moisture.iter().any(|m| m.basis == basis) {
            if let Some(m) = sheet.mean_moisture(basis) {
                attrs.push((name.into(), Attr::F64(m.value_pct)));
            }
        }
    }
    if let Some(d) = sheet.mean_bulk_density() {
        attrs.push(("bulk_density_mean_kg_per_m3".into(), Attr::F64(d)));
    }
    let moisture = sheet
        .moisture
        .iter()
        .map(|m| {
            Ok(store::MoistureRow {
                position_m: m.position_m,
                value_pct: m.value_pct,
                basis: store::vlu(&m.basis.to_string())?,
                method: store::vlu(&m.method)?,
                depth_m: m.depth_m,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let density = sheet
        .bulk_density
        .iter()
        .map(|d| {
            Ok(store::DensityRow {
                position_m: d.position_m,
                depth_m: d.depth_m,
                value_kg_per_m3: d.value_kg_per_m3,
                method: store::vlu(&d.method)?,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let depth = sheet
        .depth
        .iter()
        .map(|d| {
            Ok(store::DepthRow {
                position_m: d.position_m,
                depth_m: d.depth_m,
                method: store::vlu(&d.method)?,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(SheetStore {
        attrs,
        moisture,
        density,
        depth,
    })
}

/// Mean moisture in the basis most samples use (wet on a tie).
pub fn mean_moisture_any(sheet: &RunSheet) -> (Option<f64>, Option<String>) {
    let wet = sheet.moisture.iter().filter(|m| m.basis == MoistureBasis::Wet).count();
    let basis = if wet * 2 >= sheet.moisture.len() {
        MoistureBasis::Wet
    } else {
        MoistureBasis::Dry
    };
    match sheet.mean_moisture(basis) {
        Some(m) => (Some(m.value_pct), Some(basis.to_string())),
        None => (None, None),
    }
}

/// `major.minor.patch` from the packed firmware version.
pub fn fw_string(v: u32) -> String {
    format!("{}.{}.{}", (v >> 16) & 0xFF, (v >> 8) & 0xFF, v & 0xFF)
}

/// ISO 8601 UTC time with microseconds for an epoch time in ns.
pub fn iso8601(t_ns: i64) -> String {
    let secs = t_ns.div_euclid(1_000_000_000);
    let us = t_ns.rem_euclid(1_000_000_000) / 1000;
    let days = secs.div_euclid(86_400);
    let sod = secs.rem_euclid(86_400);
    // Civil-from-days (Howard Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}.{us:06}Z",
        sod / 3600,
        sod % 3600 / 60,
        sod % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iso_dates() {
        assert_eq!(iso8601(0), "1970-01-01T00:00:00.000000Z");
        assert_eq!(iso8601(1_735_270_496_916_858_000), "2024-12-27T03:34:56.916858Z");
        assert_eq!(iso8601(951_782_400_000_000_000), "2000-02-29T00:00:00.000000Z");
    }

    #[test]
    fn candump_errors_name_file_and_line() {
        let e = parse_candump("(1.000000) can0 123#00\n(0.500000) can0 123#00\n", "f.log")
            .err()
            .unwrap();
        assert!(e.to_string().starts_with("f.log:2: time goes backwards"), "{e}");
        let e = parse_candump("(1.000000) can0 123#0\n", "f.log").err().unwrap();
        assert!(e.to_string().starts_with("f.log:1: data must be hex"), "{e}");
        let bad_dlc = "(1.000000) can0 18FF1081#00112233\n";
        let e = parse_candump(bad_dlc, "f.log").err().unwrap();
        assert!(e.to_string().contains("f.log:1: PGN FF10: DLC 4, expected 8"), "{e}");
    }

    #[test]
    fn a_log_holding_two_runs_is_refused_at_the_second_runs_first_page() {
        use shovel_firmware::protocol::{Message, RunMeta, SampleA, UNIT_SA};
        let mut text = String::new();
        let mut line = |t_ns: i64, m: Message| {
            let f: crate::frame::CanFrame = m.encode(UNIT_SA).into();
            crate::candump::write_line(&mut text, t_ns, "can0", &f, None);
        };
        let ident = |run| {
            Message::RunMeta(RunMeta::Ident {
                session: 1,
                run,
                output_rate_hz: 200,
                filter_kind: 0,
            })
        };
        line(1_000_000_000, ident(7));
        for i in 0..10u16 {
            let a = SampleA {
                seq: i as u8,
                index: i,
                draft_raw: 0,
                vertical_raw: 0,
            };
            line(1_000_000_000 + i64::from(i) * 5_000_000, Message::SampleA(a));
        }
        line(3_000_000_000, ident(8));
        let e = parse_candump(&text, "two.log").err().unwrap().to_string();
        assert!(e.starts_with("two.log:12: the unit reports run 8"), "{e}");
    }
}
