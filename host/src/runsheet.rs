//! The run sheet: a TOML file beside a candump log holding what the frames cannot — site, tool, depth
//! and speed set-points, soil moisture and bulk density sampled along the track, calibration, notes.
//!
//! The format is described in `docs/runsheet.md`. Loading checks everything a later step relies on
//! (moisture in range with its basis, non-negative depths and speed, positive densities, unique
//! sample points, a run id usable as an HDF5 group name, an ISO date) and reports every problem with
//! the file, line and field, e.g. `run-03.toml:14: moisture[1].value_pct: must be in [0, 100) %, got 120`.

use std::collections::HashMap;
use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use serde::{Deserialize, Serialize};
use toml::Spanned;

use crate::soil::{Moisture, MoistureBasis};

/// One problem found in a run sheet.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Issue {
    /// 1-based line in the file; `None` for a sheet built in code.
    pub line: Option<usize>,
    /// Field path, e.g. `speed_m_per_s` or `moisture[2].value_pct`; empty for pure syntax errors.
    pub field: String,
    /// What is wrong.
    pub message: String,
}

impl fmt::Display for Issue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if let Some(line) = self.line {
            write!(f, "{line}: ")?;
        }
        if !self.field.is_empty() {
            write!(f, "{}: ", self.field)?;
        }
        f.write_str(&self.message)
    }
}

/// Why a run sheet could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum RunSheetError {
    /// The file could not be read.
    #[error("{}: cannot read run sheet: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not valid TOML, lacks a field, or holds impossible values. Each issue is shown on
    /// its own line as `path:line: field: message`.
    #[error("{}", format_issues(path, issues))]
    Invalid {
        /// The file as named by the caller.
        path: String,
        /// Every problem found (at least one).
        issues: Vec<Issue>,
    },
    /// The sheet could not be written as TOML.
    #[error("cannot write run sheet as TOML: {0}")]
    Write(#[from] toml::ser::Error),
}

fn format_issues(path: &str, issues: &[Issue]) -> String {
    issues
        .iter()
        .map(|i| format!("{path}:{i}"))
        .collect::<Vec<_>>()
        .join("\n")
}

impl RunSheetError {
    /// The problems found, if the sheet was read but invalid.
    pub fn issues(&self) -> &[Issue] {
        match self {
            RunSheetError::Invalid { issues, .. } => issues,
            _ => &[],
        }
    }
}

/// A moisture sample taken along the track.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MoistureSample {
    /// Position along the track from its start mark, m.
    pub position_m: f64,
    /// Gravimetric moisture, percent, on `basis`.
    pub value_pct: f64,
    /// Basis of `value_pct`.
    pub basis: MoistureBasis,
    /// How it was measured, e.g. `oven-105C-8h` (the study's method) or `tdr` (converted to
    /// gravimetric; TDR reads volumetric water content).
    pub method: String,
    /// Depth of the sample or probe centre below the surface, m (positive down).
    pub depth_m: f64,
    /// When it was taken: ISO 8601 local time `HH:MM:SS` or date-time.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub time: Option<String>,
}

impl MoistureSample {
    /// The sample's moisture with its basis.
    pub fn moisture(&self) -> Moisture {
        Moisture {
            value_pct: self.value_pct,
            basis: self.basis,
        }
    }
}

/// A bulk density sample (core) taken along the track.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BulkDensitySample {
    /// Position along the track, m.
    pub position_m: f64,
    /// Depth of the core centre below the surface, m.
    pub depth_m: f64,
    /// Dry bulk density, kg/m³.
    pub value_kg_per_m3: f64,
    /// How it was measured, e.g. `core-100cm3`.
    pub method: String,
}

/// A working-depth reading along the track (a profile meter or ruler in the furrow after the pass,
/// or a depth wheel), the depth the tool actually worked at there.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DepthSample {
    /// Position along the track, m.
    pub position_m: f64,
    /// Working depth below the undisturbed surface, m.
    pub depth_m: f64,
    /// How it was measured, e.g. `profile-meter`.
    pub method: String,
}

/// The calibration in force for the run.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Calibration {
    /// Calibration certificate or procedure reference.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reference: Option<String>,
    /// Serial number of the instrumented shank or DAQ unit.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub serial: Option<String>,
    /// Calibration date, ISO 8601 `YYYY-MM-DD`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub date: Option<String>,
}

/// A validated run sheet.
///
/// Field order matters for [`RunSheet::to_toml`]: plain values first, then tables.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunSheet {
    /// Run identifier; becomes the HDF5 group name, so no `/` and not `.` or `..`.
    pub run_id: String,
    /// Where the run was made.
    pub site: String,
    /// Date of the run, ISO 8601 `YYYY-MM-DD`.
    pub date: String,
    /// Who ran it.
    pub operator: String,
    /// The soil-engaging tool, e.g. `4HD-2A digging shovel`.
    pub tool: String,
    /// Working-depth set-point, m below the surface.
    pub depth_setpoint_m: f64,
    /// Travel-speed set-point, m/s.
    pub speed_m_per_s: f64,
    /// Free-text notes.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub notes: Option<String>,
    /// Calibration block.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub calibration: Option<Calibration>,
    /// Moisture samples (may be empty while oven results are pending).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub moisture: Vec<MoistureSample>,
    /// Bulk density samples.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub bulk_density: Vec<BulkDensitySample>,
    /// Working-depth readings along the track (empty: the set-point holds everywhere).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub depth: Vec<DepthSample>,
}

// The file as read, with spans so that checks after parsing can still name a line.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSheet {
    run_id: Spanned<String>,
    site: Spanned<String>,
    date: Spanned<toml::Value>,
    operator: Spanned<String>,
    tool: Spanned<String>,
    depth_setpoint_m: Spanned<f64>,
    speed_m_per_s: Spanned<f64>,
    notes: Option<String>,
    calibration: Option<RawCalibration>,
    #[serde(default)]
    moisture: Vec<RawMoisture>,
    #[serde(default)]
    bulk_density: Vec<RawDensity>,
    #[serde(default)]
    depth: Vec<RawDepth>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDepth {
    position_m: Spanned<f64>,
    depth_m: Spanned<f64>,
    method: Spanned<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMoisture {
    position_m: Spanned<f64>,
    value_pct: Spanned<f64>,
    basis: Spanned<String>,
    method: Spanned<String>,
    depth_m: Spanned<f64>,
    time: Option<Spanned<toml::Value>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDensity {
    position_m: Spanned<f64>,
    depth_m: Spanned<f64>,
    value_kg_per_m3: Spanned<f64>,
    method: Spanned<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCalibration {
    reference: Option<String>,
    serial: Option<String>,
    date: Option<Spanned<toml::Value>>,
}

/// Byte offset → 1-based line.
fn line_of(text: &str, offset: usize) -> usize {
    let end = offset.min(text.len());
    text.as_bytes()[..end].iter().filter(|&&b| b == b'\n').count() + 1
}

/// Field path → line, filled while converting the raw sheet.
struct Lines<'a> {
    text: &'a str,
    map: HashMap<String, usize>,
}

impl Lines<'_> {
    fn take<T>(&mut self, field: String, v: Spanned<T>) -> T {
        self.map.insert(field, line_of(self.text, v.span().start));
        v.into_inner()
    }
}

/// Takes a date/time value as text, recording an issue (and returning "") if it is neither.
fn text_of(l: &mut Lines, issues: &mut Vec<Issue>, field: String, v: Spanned<toml::Value>) -> String {
    let line = line_of(l.text, v.span().start);
    match datetime_text(l.take(field.clone(), v)) {
        Ok(s) => s,
        Err(message) => {
            issues.push(Issue {
                line: Some(line),
                field,
                message,
            });
            String::new()
        }
    }
}

/// A TOML value that should be a date or time, as text (TOML date literals and strings both work).
fn datetime_text(v: toml::Value) -> Result<String, String> {
    match v {
        toml::Value::String(s) => Ok(s),
        toml::Value::Datetime(d) => Ok(d.to_string()),
        other => Err(format!(
            "must be an ISO 8601 date (YYYY-MM-DD) or time (HH:MM:SS), got {other}"
        )),
    }
}

/// Checks an ISO 8601 calendar date `YYYY-MM-DD` (real month lengths, leap years).
fn check_date(s: &str) -> Result<(), String> {
    let dt =
        toml::value::Datetime::from_str(s).map_err(|e| format!("\"{s}\" is not an ISO 8601 date (YYYY-MM-DD): {e}"))?;
    match (dt.date, dt.time) {
        (Some(_), None) => Ok(()),
        (Some(_), Some(_)) => Err(format!("\"{s}\" has a time of day; give the date alone (YYYY-MM-DD)")),
        _ => Err(format!("\"{s}\" is not an ISO 8601 date (YYYY-MM-DD)")),
    }
}

/// Checks an ISO 8601 local time `HH:MM:SS[.f]` or date-time (RFC 3339, as TOML writes them).
fn check_time(s: &str) -> Result<(), String> {
    let dt = toml::value::Datetime::from_str(s)
        .map_err(|e| format!("\"{s}\" is not an ISO 8601 time (HH:MM:SS) or date-time: {e}"))?;
    if dt.time.is_none() {
        return Err(format!("\"{s}\" is a date without a time of day"));
    }
    Ok(())
}

/// Why `id` cannot name an HDF5 group under `/runs`, if it cannot.
fn check_run_id(id: &str) -> Result<(), String> {
    if id.is_empty() {
        return Err("must not be empty".into());
    }
    if id.contains('/') {
        return Err(format!("\"{id}\" contains '/', which HDF5 reads as a group separator"));
    }
    if id.chars().all(|c| c == '.') {
        return Err(format!("\"{id}\" is not a usable HDF5 group name"));
    }
    if id.chars().any(char::is_control) {
        return Err("contains a control character".into());
    }
    if id.trim() != id {
        return Err(format!("\"{id}\" has leading or trailing whitespace"));
    }
    Ok(())
}

fn non_negative(v: f64, unit: &str) -> Result<(), String> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(format!("must be a finite value ≥ 0 {unit}, got {v}"))
    }
}

/// Samples closer than this along the track and in depth count as the same point, m.
const SAME_POINT_M: f64 = 1e-6;

/// Densities below this are taken for g/cm³ entered by mistake, kg/m³ (no soil is this light).
const MIN_PLAUSIBLE_DENSITY: f64 = 100.0;

impl RunSheet {
    /// Reads and validates the run sheet at `path`.
    pub fn load(path: impl AsRef<Path>) -> Result<RunSheet, RunSheetError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| RunSheetError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_str(&text, &path.display().to_string())
    }

    /// Parses and validates run-sheet text; `path_for_errors` names it in error messages.
    pub fn from_str(text: &str, path_for_errors: &str) -> Result<RunSheet, RunSheetError> {
        let invalid = |issues| RunSheetError::Invalid {
            path: path_for_errors.to_string(),
            issues,
        };
        let raw: RawSheet = toml::from_str(text).map_err(|e| invalid(vec![toml_issue(text, &e)]))?;
        let (sheet, lines, mut issues) = Self::from_raw(text, raw);
        let reported: Vec<String> = issues.iter().map(|i| i.field.clone()).collect();
        for (field, message) in sheet.check() {
            if reported.contains(&field) {
                continue;
            }
            let line = lines.get(&field).copied().or_else(|| {
                // A whole-entry issue (e.g. a duplicate) sits on the line of its position.
                lines.get(&format!("{field}.position_m")).copied()
            });
            issues.push(Issue { line, field, message });
        }
        if issues.is_empty() {
            Ok(sheet)
        } else {
            issues.sort_by_key(|i| i.line);
            Err(invalid(issues))
        }
    }

    fn from_raw(text: &str, raw: RawSheet) -> (RunSheet, HashMap<String, usize>, Vec<Issue>) {
        let mut l = Lines {
            text,
            map: HashMap::new(),
        };
        let mut issues = Vec::new();
        let date = text_of(&mut l, &mut issues, "date".into(), raw.date);
        let calibration = raw.calibration.map(|c| Calibration {
            reference: c.reference,
            serial: c.serial,
            date: c
                .date
                .map(|d| text_of(&mut l, &mut issues, "calibration.date".into(), d)),
        });
        let mut moisture = Vec::with_capacity(raw.moisture.len());
        for (i, m) in raw.moisture.into_iter().enumerate() {
            let p = format!("moisture[{i}]");
            let basis_line = line_of(text, m.basis.span().start);
            let basis_text = l.take(format!("{p}.basis"), m.basis);
            let basis = match basis_text.parse::<MoistureBasis>() {
                Ok(b) => b,
                Err(message) => {
                    issues.push(Issue {
                        line: Some(basis_line),
                        field: format!("{p}.basis"),
                        message,
                    });
                    MoistureBasis::Wet
                }
            };
            moisture.push(MoistureSample {
                position_m: l.take(format!("{p}.position_m"), m.position_m),
                value_pct: l.take(format!("{p}.value_pct"), m.value_pct),
                basis,
                method: l.take(format!("{p}.method"), m.method),
                depth_m: l.take(format!("{p}.depth_m"), m.depth_m),
                time: m.time.map(|t| text_of(&mut l, &mut issues, format!("{p}.time"), t)),
            });
        }
        let bulk_density = raw
            .bulk_density
            .into_iter()
            .enumerate()
            .map(|(i, b)| {
                let p = format!("bulk_density[{i}]");
                BulkDensitySample {
                    position_m: l.take(format!("{p}.position_m"), b.position_m),
                    depth_m: l.take(format!("{p}.depth_m"), b.depth_m),
                    value_kg_per_m3: l.take(format!("{p}.value_kg_per_m3"), b.value_kg_per_m3),
                    method: l.take(format!("{p}.method"), b.method),
                }
            })
            .collect();
        let depth = raw
            .depth
            .into_iter()
            .enumerate()
            .map(|(i, d)| {
                let p = format!("depth[{i}]");
                DepthSample {
                    position_m: l.take(format!("{p}.position_m"), d.position_m),
                    depth_m: l.take(format!("{p}.depth_m"), d.depth_m),
                    method: l.take(format!("{p}.method"), d.method),
                }
            })
            .collect();
        let sheet = RunSheet {
            run_id: l.take("run_id".into(), raw.run_id),
            site: l.take("site".into(), raw.site),
            date,
            operator: l.take("operator".into(), raw.operator),
            tool: l.take("tool".into(), raw.tool),
            depth_setpoint_m: l.take("depth_setpoint_m".into(), raw.depth_setpoint_m),
            speed_m_per_s: l.take("speed_m_per_s".into(), raw.speed_m_per_s),
            notes: raw.notes,
            calibration,
            moisture,
            bulk_density,
            depth,
        };
        // Values that failed to convert above are already reported; do not report them twice.
        let failed: Vec<String> = issues.iter().map(|i| i.field.clone()).collect();
        for f in failed {
            l.map.remove(&f);
        }
        (sheet, l.map, issues)
    }

    /// Checks the sheet's values; returns (field path, message) for every problem. Sheets from
    /// [`RunSheet::from_str`] have passed this already; call it on sheets built in code before writing.
    pub fn check(&self) -> Vec<(String, String)> {
        let mut out = Vec::new();
        let mut push = |field: String, r: Result<(), String>| {
            if let Err(m) = r {
                out.push((field, m));
            }
        };
        push("run_id".into(), check_run_id(&self.run_id));
        // An empty date here means it already failed to convert (or was built empty in code).
        push("date".into(), check_date(&self.date));
        push("depth_setpoint_m".into(), non_negative(self.depth_setpoint_m, "m"));
        push("speed_m_per_s".into(), non_negative(self.speed_m_per_s, "m/s"));
        if let Some(d) = self.calibration.as_ref().and_then(|c| c.date.as_deref()) {
            push("calibration.date".into(), check_date(d));
        }
        for (i, m) in self.moisture.iter().enumerate() {
            let p = format!("moisture[{i}]");
            push(format!("{p}.position_m"), finite(m.position_m, "m"));
            let v = m.value_pct;
            // Both bases are limited to 100 %: a dry-basis value above it means more water than
            // solids, which no mineral soil holds; it is far likelier a typing error.
            push(
                format!("{p}.value_pct"),
                if (0.0..100.0).contains(&v) {
                    Ok(())
                } else {
                    Err(format!("must be in [0, 100) % ({} basis), got {v}", m.basis))
                },
            );
            push(format!("{p}.depth_m"), non_negative(m.depth_m, "m"));
            push(format!("{p}.method"), non_empty(&m.method));
            if let Some(t) = &m.time {
                push(format!("{p}.time"), check_time(t));
            }
            for (j, o) in self.moisture[..i].iter().enumerate() {
                if same_point(m.position_m, m.depth_m, o.position_m, o.depth_m) && m.method == o.method {
                    push(
                        p.clone(),
                        Err(format!(
                            "duplicate of moisture[{j}]: same position {} m, depth {} m and method \"{}\" \
                             (enter the mean of replicates, or their own positions)",
                            m.position_m, m.depth_m, m.method
                        )),
                    );
                    break;
                }
            }
        }
        for (i, b) in self.bulk_density.iter().enumerate() {
            let p = format!("bulk_density[{i}]");
            push(format!("{p}.position_m"), finite(b.position_m, "m"));
            push(format!("{p}.depth_m"), non_negative(b.depth_m, "m"));
            push(format!("{p}.method"), non_empty(&b.method));
            let v = b.value_kg_per_m3;
            push(
                format!("{p}.value_kg_per_m3"),
                if !(v.is_finite() && v > 0.0) {
                    Err(format!("must be a positive density in kg/m³, got {v}"))
                } else if v < MIN_PLAUSIBLE_DENSITY {
                    Err(format!(
                        "{v} kg/m³ looks like g/cm³; give kg/m³ (1.45 g/cm³ = 1450 kg/m³)"
                    ))
                } else {
                    Ok(())
                },
            );
            for (j, o) in self.bulk_density[..i].iter().enumerate() {
                if same_point(b.position_m, b.depth_m, o.position_m, o.depth_m) && b.method == o.method {
                    push(
                        p.clone(),
                        Err(format!(
                            "duplicate of bulk_density[{j}]: same position {} m, depth {} m and method \"{}\"",
                            b.position_m, b.depth_m, b.method
                        )),
                    );
                    break;
                }
            }
        }
        for (i, d) in self.depth.iter().enumerate() {
            let p = format!("depth[{i}]");
            push(format!("{p}.position_m"), finite(d.position_m, "m"));
            push(format!("{p}.depth_m"), non_negative(d.depth_m, "m"));
            push(format!("{p}.method"), non_empty(&d.method));
        }
        out
    }

    /// The sheet as TOML text that [`RunSheet::from_str`] reads back to an equal sheet.
    pub fn to_toml(&self) -> Result<String, RunSheetError> {
        Ok(toml::to_string(self)?)
    }

    /// A commented run-sheet template for `run_id` on `date` (`YYYY-MM-DD`), for the logger to write
    /// beside a new log. It parses as is; the operator fills in the blanks and the sample tables.
    pub fn template(run_id: &str, date: &str) -> String {
        let q = |s: &str| toml::Value::String(s.to_string()).to_string();
        format!(
            r#"# Run sheet for {id} (format: docs/runsheet.md). SI units unless the name says otherwise.
run_id = {id}
site = ""
date = {date}
operator = ""
tool = ""
depth_setpoint_m = 0.0     # working depth below the surface
speed_m_per_s = 0.0        # travel speed set-point
notes = ""

# [calibration]
# reference = ""
# serial = ""
# date = "YYYY-MM-DD"

# One table per moisture sample along the track; basis "wet" (water / wet mass, the study's Eq. 2)
# or "dry" (water / dry mass).
# [[moisture]]
# position_m = 0.0
# value_pct = 0.0
# basis = "wet"
# method = "oven-105C-8h"
# depth_m = 0.175
# time = "10:30:00"

# One table per bulk-density core (dry bulk density).
# [[bulk_density]]
# position_m = 0.0
# depth_m = 0.175
# value_kg_per_m3 = 1450.0
# method = "core-100cm3"

# One table per working-depth reading along the track (furrow depth after the pass).
# [[depth]]
# position_m = 0.0
# depth_m = 0.175
# method = "profile-meter"
"#,
            id = q(run_id),
            date = q(date),
        )
    }

    /// Mean of the moisture samples on `basis` (each converted first), or `None` without samples.
    ///
    /// The arithmetic mean of wet-basis values is not the wet-basis value of the dry-basis mean; ask
    /// for the basis the analysis uses.
    pub fn mean_moisture(&self, basis: MoistureBasis) -> Option<Moisture> {
        if self.moisture.is_empty() {
            return None;
        }
        let sum: f64 = self
            .moisture
            .iter()
            .map(|s| s.moisture().to_basis(basis).value_pct)
            .sum();
        Some(Moisture {
            value_pct: sum / self.moisture.len() as f64,
            basis,
        })
    }

    /// Mean dry bulk density, kg/m³, or `None` without samples.
    pub fn mean_bulk_density(&self) -> Option<f64> {
        if self.bulk_density.is_empty() {
            return None;
        }
        Some(self.bulk_density.iter().map(|b| b.value_kg_per_m3).sum::<f64>() / self.bulk_density.len() as f64)
    }
}

fn finite(v: f64, unit: &str) -> Result<(), String> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(format!("must be a finite value in {unit}, got {v}"))
    }
}

fn non_empty(s: &str) -> Result<(), String> {
    if s.trim().is_empty() {
        Err("must name the method, e.g. \"oven-105C-8h\"".into())
    } else {
        Ok(())
    }
}

fn same_point(p1: f64, d1: f64, p2: f64, d2: f64) -> bool {
    (p1 - p2).abs() < SAME_POINT_M && (d1 - d2).abs() < SAME_POINT_M
}

/// Turns a TOML/serde error into an issue with a line and, where it can be told, a field path.
fn toml_issue(text: &str, e: &toml::de::Error) -> Issue {
    let offset = e.span().map_or(0, |s| s.start);
    let line = line_of(text, offset);
    let message = e.message().trim().to_string();
    let named = ["missing field `", "unknown field `"].iter().find_map(|p| {
        message
            .split_once(p)
            .and_then(|(_, rest)| rest.split_once('`'))
            .map(|(k, _)| k.to_string())
    });
    let (table, key_on_line) = context_at(text, line);
    let key = named.or(key_on_line);
    let field = match (table, key) {
        (Some(t), Some(k)) => format!("{t}.{k}"),
        (Some(t), None) => t,
        (None, Some(k)) => k,
        (None, None) => String::new(),
    };
    Issue {
        line: Some(line),
        field,
        message,
    }
}

/// The table path (`moisture[1]`, `calibration`) in force at `line` and the key assigned on it, by
/// a line scan of the text. Good enough for error messages; not a TOML parser.
fn context_at(text: &str, line: usize) -> (Option<String>, Option<String>) {
    let mut table: Option<String> = None;
    let mut counts: HashMap<String, usize> = HashMap::new();
    let mut in_multiline = false;
    let mut key = None;
    for (n, l) in text.lines().enumerate().take(line) {
        let t = l.trim();
        let quotes = t.matches("\"\"\"").count() + t.matches("'''").count();
        let starts_in_string = in_multiline;
        if quotes % 2 == 1 {
            in_multiline = !in_multiline;
        }
        if starts_in_string {
            continue;
        }
        if let Some(name) = t
            .strip_prefix("[[")
            .and_then(|r| r.split_once("]]"))
            .map(|(n, _)| n.trim())
        {
            let c = counts.entry(name.to_string()).or_insert(0);
            table = Some(format!("{name}[{c}]"));
            *c += 1;
        } else if let Some(name) = t
            .strip_prefix('[')
            .and_then(|r| r.split_once(']'))
            .map(|(n, _)| n.trim())
        {
            table = Some(name.to_string());
        } else if n + 1 == line {
            key = t
                .split_once('=')
                .map(|(k, _)| k.trim().trim_matches('"').to_string())
                .filter(|k| !k.is_empty() && !k.starts_with('#'));
        }
    }
    (table, key)
}

#[cfg(test)]
mod tests {
    use super::*;

    const VALID: &str = r#"run_id = "tumxuk-2025-09-12-r03"
site = "Tumxuk, CAAS peanut test field, plot 2"
date = 2025-09-12
operator = "A. Field"
tool = "4HD-2A digging shovel"
depth_setpoint_m = 0.175
speed_m_per_s = 0.2
notes = """
Dry surface crust.
[not a table] a bracket line inside notes.
"""

[calibration]
reference = "CAL-2025-031"
serial = "SHANK-7"
date = "2025-09-01"

[[moisture]]
position_m = 0.0
value_pct = 9.56
basis = "wet"
method = "oven-105C-8h"
depth_m = 0.175
time = 10:32:00

[[moisture]]
position_m = 5.0
value_pct = 10.0
basis = "dry"
method = "oven-105C-8h"
depth_m = 0.175

[[moisture]]
position_m = 5.0
value_pct = 14.0
basis = "wet"
method = "tdr"
depth_m = 0.175
time = "2025-09-12T10:40:00+06:00"

[[bulk_density]]
position_m = 0.0
depth_m = 0.175
value_kg_per_m3 = 1450
method = "core-100cm3"

[[bulk_density]]
position_m = 5.0
depth_m = 0.175
value_kg_per_m3 = 1490.0
method = "core-100cm3"
"#;

    fn err(text: &str) -> Vec<Issue> {
        match RunSheet::from_str(text, "r.toml") {
            Err(RunSheetError::Invalid { issues, .. }) => issues,
            other => panic!("expected an invalid sheet, got {other:?}"),
        }
    }

    /// The line (1-based) of the first line of `text` containing `needle`.
    fn line_with(text: &str, needle: &str) -> usize {
        text.lines().position(|l| l.contains(needle)).expect("needle in text") + 1
    }

    #[test]
    fn valid_sheet_loads() {
        let s = RunSheet::from_str(VALID, "r.toml").unwrap();
        assert_eq!(s.run_id, "tumxuk-2025-09-12-r03");
        assert_eq!(s.date, "2025-09-12");
        assert_eq!(s.depth_setpoint_m, 0.175);
        assert_eq!(s.moisture.len(), 3);
        assert_eq!(s.moisture[1].basis, MoistureBasis::Dry);
        assert_eq!(s.moisture[0].time.as_deref(), Some("10:32:00"));
        assert_eq!(
            s.calibration.as_ref().and_then(|c| c.serial.as_deref()),
            Some("SHANK-7")
        );
        assert_eq!(s.bulk_density[0].value_kg_per_m3, 1450.0);
        assert!(s.notes.as_deref().unwrap_or("").contains("crust"));
    }

    #[test]
    fn means_convert_to_the_requested_basis() {
        let s = RunSheet::from_str(VALID, "r.toml").unwrap();
        // Wet basis: 9.56, 10 % dry = 10/110 wet, 14 → mean of the three.
        let wet = s.mean_moisture(MoistureBasis::Wet).unwrap();
        let expect = (9.56 + 1000.0 / 110.0 + 14.0) / 3.0;
        assert!((wet.value_pct - expect).abs() < 1e-12);
        // Dry basis: 9.56/0.9044·100 %, 10, 14/0.86.
        let dry = s.mean_moisture(MoistureBasis::Dry).unwrap();
        let expect = (956.0 / 90.44 + 10.0 + 1400.0 / 86.0) / 3.0;
        assert!((dry.value_pct - expect).abs() < 1e-12);
        assert_eq!(s.mean_bulk_density(), Some(1470.0));
        let mut empty = s.clone();
        empty.moisture.clear();
        empty.bulk_density.clear();
        assert_eq!(empty.mean_moisture(MoistureBasis::Wet), None);
        assert_eq!(empty.mean_bulk_density(), None);
    }

    #[test]
    fn to_toml_round_trips() {
        let s = RunSheet::from_str(VALID, "r.toml").unwrap();
        let text = s.to_toml().unwrap();
        let back = RunSheet::from_str(&text, "written.toml").unwrap();
        assert_eq!(back, s);
    }

    #[test]
    fn template_parses() {
        let t = RunSheet::template("run \"7\"", "2026-05-12");
        let s = RunSheet::from_str(&t, "template.toml").unwrap();
        assert_eq!(s.run_id, "run \"7\"");
        assert_eq!(s.date, "2026-05-12");
        assert!(s.moisture.is_empty());
    }

    #[test]
    fn load_names_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("run-03.toml");
        std::fs::write(&p, VALID.replace("speed_m_per_s = 0.2", "speed_m_per_s = -0.2")).unwrap();
        let e = RunSheet::load(&p).unwrap_err().to_string();
        let line = line_with(VALID, "speed_m_per_s");
        assert!(
            e.starts_with(&format!("{}:{line}: speed_m_per_s: ", p.display())),
            "{e}"
        );
        let e = RunSheet::load(dir.path().join("missing.toml")).unwrap_err();
        assert!(matches!(e, RunSheetError::Io { .. }));
        assert!(e.to_string().contains("missing.toml"));
    }

    #[test]
    fn missing_field_names_field_and_line() {
        let text = VALID.replace("operator = \"A. Field\"\n", "");
        let i = err(&text);
        assert_eq!(i.len(), 1);
        assert_eq!(i[0].field, "operator");
        assert!(i[0].message.contains("missing field"), "{}", i[0]);
        assert!(i[0].line.is_some());
        // Missing inside an array-of-tables entry: the entry's table is named.
        let text = VALID.replacen("value_pct = 10.0\n", "", 1);
        let i = err(&text);
        assert_eq!(i[0].field, "moisture[1].value_pct", "{}", i[0]);
        let l = i[0].line.unwrap();
        let second = text
            .match_indices("[[moisture]]")
            .nth(1)
            .map(|(o, _)| line_of(&text, o))
            .unwrap();
        assert!((second..second + 6).contains(&l), "line {l}, entry at {second}");
    }

    #[test]
    fn type_error_and_unknown_field_name_field_and_line() {
        let text = VALID.replace("depth_setpoint_m = 0.175", "depth_setpoint_m = \"deep\"");
        let i = err(&text);
        assert_eq!(i[0].field, "depth_setpoint_m");
        assert_eq!(i[0].line, Some(line_with(&text, "depth_setpoint_m")));
        let text = VALID.replace("method = \"tdr\"", "methd = \"tdr\"");
        let i = err(&text);
        assert!(i[0].field.starts_with("moisture[2]."), "{}", i[0]);
        assert!(i[0].message.contains("methd"));
    }

    #[test]
    fn moisture_out_of_range_names_field_and_line() {
        let text = VALID.replace("value_pct = 10.0", "value_pct = 120.0");
        let i = err(&text);
        assert_eq!(i.len(), 1);
        assert_eq!(i[0].field, "moisture[1].value_pct");
        assert_eq!(i[0].line, Some(line_with(&text, "value_pct = 120.0")));
        assert!(i[0].message.contains("[0, 100)"));
        let text = VALID.replace("value_pct = 9.56", "value_pct = -1");
        assert_eq!(err(&text)[0].field, "moisture[0].value_pct");
    }

    #[test]
    fn negative_quantities_are_rejected() {
        let cases = [
            (
                "depth_setpoint_m = 0.175",
                "depth_setpoint_m = -0.1",
                "depth_setpoint_m",
            ),
            ("speed_m_per_s = 0.2", "speed_m_per_s = -0.2", "speed_m_per_s"),
            (
                "value_kg_per_m3 = 1450\n",
                "value_kg_per_m3 = -1450\n",
                "bulk_density[0].value_kg_per_m3",
            ),
        ];
        for (from, to, field) in cases {
            let text = VALID.replace(from, to);
            let i = err(&text);
            assert_eq!(i[0].field, field);
            assert_eq!(i[0].line, Some(line_with(&text, to.trim())), "{}", i[0]);
        }
        // Probe depth of the first moisture sample.
        let text = VALID.replacen("depth_m = 0.175\ntime = 10", "depth_m = -0.05\ntime = 10", 1);
        let i = err(&text);
        assert_eq!(i[0].field, "moisture[0].depth_m");
        assert_eq!(i[0].line, Some(line_with(&text, "depth_m = -0.05")));
        // g/cm³ by mistake.
        let text = VALID.replace("value_kg_per_m3 = 1490.0", "value_kg_per_m3 = 1.49");
        let i = err(&text);
        assert_eq!(i[0].field, "bulk_density[1].value_kg_per_m3");
        assert!(i[0].message.contains("g/cm³"));
    }

    #[test]
    fn duplicate_positions_are_rejected() {
        // The TDR sample at 5 m becomes a second oven sample at the same point.
        let text = VALID.replace("method = \"tdr\"", "method = \"oven-105C-8h\"");
        let i = err(&text);
        assert_eq!(i.len(), 1);
        assert_eq!(i[0].field, "moisture[2]");
        assert!(i[0].message.contains("duplicate of moisture[1]"), "{}", i[0]);
        let third_pos = text
            .match_indices("position_m = 5.0")
            .nth(1)
            .map(|(o, _)| line_of(&text, o));
        assert_eq!(i[0].line, third_pos);
        let text = VALID.replace(
            "position_m = 5.0\ndepth_m = 0.175\nvalue_kg",
            "position_m = 0.0\ndepth_m = 0.175\nvalue_kg",
        );
        let i = err(&text);
        assert_eq!(i[0].field, "bulk_density[1]");
    }

    #[test]
    fn run_id_must_be_an_hdf5_group_name() {
        for (id, why) in [
            ("", "empty"),
            ("a/b", "'/'"),
            (".", "HDF5"),
            ("..", "HDF5"),
            (" r1", "whitespace"),
        ] {
            let text = VALID.replace("\"tumxuk-2025-09-12-r03\"", &format!("\"{id}\""));
            let i = err(&text);
            assert_eq!(i[0].field, "run_id");
            assert_eq!(i[0].line, Some(1));
            assert!(i[0].message.contains(why), "{id:?}: {}", i[0]);
        }
        assert!(RunSheet::from_str(&VALID.replace("-r03\"", ".r03\""), "r.toml").is_ok());
    }

    #[test]
    fn dates_and_times_are_iso() {
        for bad in [
            "\"2025-02-29\"",
            "\"12/09/2025\"",
            "\"2025-9-12\"",
            "2025-09-12T10:00:00",
            "20250912",
        ] {
            let text = VALID.replace("date = 2025-09-12", &format!("date = {bad}"));
            let i = err(&text);
            assert_eq!(i[0].field, "date", "{bad}");
            assert_eq!(i[0].line, Some(line_with(&text, "date = ")), "{bad}");
        }
        assert!(RunSheet::from_str(&VALID.replace("date = 2025-09-12", "date = \"2024-02-29\""), "r").is_ok());
        let text = VALID.replace("time = 10:32:00", "time = \"25:00:00\"");
        assert_eq!(err(&text)[0].field, "moisture[0].time");
        let text = VALID.replace("date = \"2025-09-01\"", "date = \"2025-13-01\"");
        assert_eq!(err(&text)[0].field, "calibration.date");
    }

    #[test]
    fn bad_basis_and_every_issue_reported() {
        let text = VALID
            .replace("basis = \"dry\"", "basis = \"volumetric\"")
            .replace("speed_m_per_s = 0.2", "speed_m_per_s = -1.0");
        let i = err(&text);
        let fields: Vec<&str> = i.iter().map(|i| i.field.as_str()).collect();
        assert_eq!(fields, ["speed_m_per_s", "moisture[1].basis"]);
        assert_eq!(i[1].line, Some(line_with(&text, "volumetric")));
        let e = RunSheet::from_str(&text, "r.toml").unwrap_err().to_string();
        assert_eq!(e.lines().count(), 2);
        assert!(e.lines().all(|l| l.starts_with("r.toml:")), "{e}");
    }

    #[test]
    fn syntax_error_has_a_line() {
        let text = VALID.replace("tool = \"4HD-2A digging shovel\"", "tool = \"unterminated");
        let i = err(&text);
        assert_eq!(i[0].line, Some(line_with(&text, "unterminated")));
    }

    #[test]
    fn check_on_a_sheet_built_in_code() {
        let mut s = RunSheet::from_str(VALID, "r.toml").unwrap();
        assert!(s.check().is_empty());
        s.run_id = "a/b".into();
        s.moisture[0].value_pct = f64::NAN;
        let fields: Vec<String> = s.check().into_iter().map(|(f, _)| f).collect();
        assert_eq!(fields, ["run_id", "moisture[0].value_pct"]);
    }
}
