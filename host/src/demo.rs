//! `shovel demo`: the whole story on bundled data, in one command.
//!
//! 1. The DAQ chain: a simulated DAQ unit streams the bundled force trace over a virtual bus; the
//!    logger records it; the run is uploaded from the unit's journal; both are ingested with the run
//!    sheet into one HDF5 campaign and compared sample for sample.
//! 2. The study's case: a field campaign at the field's moisture (9.56 %, 1.56 % above the 8 % set
//!    the simulation uses) goes through unit → virtual CAN → log → HDF5; the plain simulation
//!    predicts it; the comparison and the diagnosis say what is wrong, the extension (the continuous
//!    moisture model) and its held-out gain, ending with the reports' paths.

use crate::bus::{vbus, BusSpec};
use crate::ingest;
use crate::logger::{self, LogOptions};
use crate::simulate::{self, SimOptions};
use crate::store;
use anyhow::{bail, Context, Result};
use serde::Serialize;
use std::path::Path;
use std::time::Duration;

/// The bundled synthetic field trace.
pub const FIELD_TRACE: &str = include_str!("../../data/field-run.csv");
/// Its run sheet.
pub const FIELD_SHEET: &str = include_str!("../../data/field-run.toml");

/// What the demo found.
#[derive(Clone, Debug, Serialize)]
pub struct DemoSummary {
    /// The campaign file.
    pub campaign: String,
    /// The live candump log.
    pub log: String,
    /// The uploaded run file.
    pub upload: String,
    /// Live run as ingested.
    pub live: ingest::Summary,
    /// Uploaded run as ingested.
    pub uploaded: ingest::Summary,
    /// Samples where the live and uploaded runs hold the same values.
    pub samples_equal: usize,
    /// Samples compared.
    pub samples_compared: usize,
    /// The study's case.
    pub study: StudyCase,
}

/// The study's case as the demo ran it.
#[derive(Clone, Debug, Serialize)]
pub struct StudyCase {
    /// The simulation it compares with: the surrogate's source and fit.
    pub simulation: String,
    /// Its campaign file.
    pub campaign: String,
    /// The moisture the field really had, mean over the runs, % wet basis.
    pub field_moisture_pct_wet: f64,
    /// The simulation's set, % wet basis.
    pub sim_moisture_pct_wet: f64,
    /// One line per run of the comparison.
    pub comparison: Vec<String>,
    /// The comparison report.
    pub compare_report: String,
    /// The diagnosis.
    pub verdict: crate::diagnose::Verdict,
    /// Its gain.
    pub gain: crate::diagnose::Gain,
    /// The diagnosis report.
    pub diagnosis_report: String,
}

impl DemoSummary {
    /// Prints the human summary.
    pub fn print(&self) {
        let l = &self.live;
        println!("shovel demo: simulated unit → virtual CAN → log → upload → HDF5");
        println!("  live log      {}", self.log);
        println!("  uploaded run  {}", self.upload);
        println!("  campaign      {}", self.campaign);
        println!(
            "  samples       {} at {} Hz ({:.1} s)",
            l.samples, l.rate_hz, l.duration_s
        );
        println!(
            "  losses        live link: {} frame A, {} frame B, {} duplicated, {} reordered; unit dropped {}",
            l.link.lost_a, l.link.lost_b, l.link.duplicated, l.link.reordered, l.link.unit_dropped
        );
        println!(
            "  mean draft    {:.1} N (live)   {:.1} N (uploaded)",
            l.mean_draft_n, self.uploaded.mean_draft_n
        );
        match (&l.mean_moisture_pct, &l.moisture_basis) {
            (Some(m), Some(b)) => println!("  moisture      {m:.2} % ({b} basis, mean of the run sheet samples)"),
            _ => println!("  moisture      (none in the run sheet)"),
        }
        println!(
            "  live = upload {} of {} samples identical",
            self.samples_equal, self.samples_compared
        );
        let st = &self.study;
        println!(
            "\nthe study's case: field at {:.2} % moisture, simulation with the {} % set",
            st.field_moisture_pct_wet, st.sim_moisture_pct_wet
        );
        println!("  simulation    {}", st.simulation);
        println!("  campaign      {}", st.campaign);
        for c in &st.comparison {
            println!("  compare       {c}");
        }
        println!("  diagnosis     {}", st.verdict.summary);
        println!("  extension     {}", st.verdict.extension);
        println!("  gain          {}", st.gain.describe());
        println!("  reports       {}", st.compare_report);
        println!("                {}", st.diagnosis_report);
    }
}

/// Runs the demo in `out` (created if needed); `speed` is the trace's replay speed.
pub async fn run(out: &Path, speed: f64, progress: bool) -> Result<DemoSummary> {
    std::fs::create_dir_all(out).with_context(|| format!("{}: cannot create", out.display()))?;
    let trace = out.join("field-run.csv");
    let sheet = out.join("field-run-template.toml");
    crate::fsutil::write_atomic(&trace, FIELD_TRACE.as_bytes())?;
    crate::fsutil::write_atomic(&sheet, FIELD_SHEET.as_bytes())?;
    let log = out.join("field-run.log");
    let upload_file = out.join("field-run.shr");
    let campaign = out.join("campaign.h5");
    let flash = out.join("unit-flash.bin");
    // A fresh unit and campaign each time, so the demo always tells the same story.
    for p in [&campaign, &flash, &upload_file] {
        let _ = std::fs::remove_file(p);
    }

    let (addr, _stats) = vbus::spawn_hub("127.0.0.1:0").await?;
    let bus = BusSpec::Vbus {
        addr: addr.to_string(),
        channel: "can0".into(),
    };
    if progress {
        eprintln!(
            "vbus hub on {addr}; the simulated unit streams {} at {speed}× real time",
            trace.display()
        );
    }
    let log_opts = LogOptions {
        bus: bus.clone(),
        out: log.clone(),
        iface: "can0".into(),
        sheet_template: Some(sheet.clone()),
        run_id: Some("demo-live".into()),
        duration: Some(Duration::from_secs(600)),
        max_frames: None,
        until_run_end: true,
        live: progress,
        force: true,
    };
    let logger = tokio::spawn(async move { logger::run(&log_opts).await });
    // Let the logger join the bus before the unit starts.
    tokio::time::sleep(Duration::from_millis(200)).await;
    let sim_opts = SimOptions {
        bus: bus.clone(),
        trace: trace.clone(),
        speed,
        autostart: true,
        linger: Duration::from_secs(120),
        flash: Some(flash.clone()),
        drop_every: 0,
        shank_truth: None,
    };
    let unit = tokio::spawn(async move { simulate::run(&sim_opts).await });
    let (logged, unit) = logger::beside_unit(logger, unit).await?;

    let runs = crate::upload::list(&bus, Duration::from_millis(500)).await?;
    let last = runs
        .iter()
        .map(|r| r.run)
        .max()
        .context("the unit lists no stored run")?;
    if progress {
        eprintln!("uploading run {last} from the unit's journal");
    }
    let up = crate::upload::fetch(&bus, last, &upload_file, Duration::from_millis(500), None).await?;
    if let Some(unit) = unit {
        unit.abort();
    }

    let live_sheet = logged.sheet.clone().context("logger wrote no run sheet")?;
    let live = ingest::ingest(&log, Path::new(&live_sheet), &campaign, false)?;
    let up_sheet = out.join("field-run-upload.toml");
    let text = std::fs::read_to_string(&live_sheet)?.replace("run_id = \"demo-live\"", "run_id = \"demo-upload\"");
    crate::fsutil::write_atomic(&up_sheet, text.as_bytes())?;
    let uploaded = ingest::ingest(Path::new(&up.file), &up_sheet, &campaign, false)?;

    let a = store::read_run(&campaign, "demo-live")?;
    let b = store::read_run(&campaign, "demo-upload")?;
    let mut equal = 0;
    let mut compared = 0;
    // Live samples are matched to uploaded ones by sample index (the live run may miss some).
    let mut j = 0;
    for (i, idx) in a.sample_index.iter().enumerate() {
        while j < b.sample_index.len() && b.sample_index[j] < *idx {
            j += 1;
        }
        if j < b.sample_index.len() && b.sample_index[j] == *idx {
            compared += 1;
            let same = |x: f64, y: f64| x == y || (x.is_nan() && y.is_nan());
            if same(a.draft_force[i], b.draft_force[j])
                && same(a.vertical_force[i], b.vertical_force[j])
                && same(a.lateral_force[i], b.lateral_force[j])
                && same(a.bridge_temp[i], b.bridge_temp[j])
            {
                equal += 1;
            }
        }
    }
    if compared == 0 {
        bail!("the live and uploaded runs share no sample");
    }
    let study = study_case(&out.join("study"), progress).await?;
    Ok(DemoSummary {
        campaign: campaign.display().to_string(),
        log: log.display().to_string(),
        upload: up.file,
        live,
        uploaded,
        samples_equal: equal,
        samples_compared: compared,
        study,
    })
}

/// The field's moisture in the study, % wet basis (paper-facts.md).
const FIELD_MOISTURE: f64 = 9.56;

/// The study's case on the DEM surrogate: four runs at the field's moisture, compared with the
/// plain simulation at the surrogate's calibrated set, then diagnosed.
async fn study_case(dir: &Path, progress: bool) -> Result<StudyCase> {
    let s = crate::fieldcli::dem_surrogate()?;
    let m_set = s.calibrated_moisture_pct_wet;
    if progress {
        eprintln!("the study's case: four field runs at {FIELD_MOISTURE} % moisture through unit → vbus → log → HDF5");
    }
    let opts = crate::campaign::Options {
        seed: 2397,
        effect: Some(crate::effects::Effect::Moisture),
        magnitude: Some(FIELD_MOISTURE - m_set),
        runs: 4,
        ..Default::default()
    };
    let g = crate::campaign::generate(&s, &opts, dir).await?;
    let campaign = Path::new(&g.campaign);
    let runs = g
        .runs
        .iter()
        .map(|r| crate::conditions::read(campaign, r))
        .collect::<Result<Vec<_>>>()?;
    let cmp = crate::diagreport::compare_runs(&runs, &s, m_set, &dir.join("compare"))?;
    let d = crate::diagnose::diagnose(campaign, &s, &crate::diagnose::Options::default())?;
    let report = crate::diagreport::write_diagnosis(&d, &dir.join("diagnosis"))?;
    Ok(StudyCase {
        simulation: format!(
            "{} ({} runs, R² {:.3}; `--surrogate data/surrogate/soilbin.toml` gives it to the commands)",
            s.provenance.source, s.fit.runs, s.fit.r2
        ),
        campaign: g.campaign.clone(),
        field_moisture_pct_wet: m_set + g.hidden.magnitude,
        sim_moisture_pct_wet: m_set,
        comparison: cmp.comparisons.iter().map(crate::diagreport::headline).collect(),
        compare_report: cmp.report.display().to_string(),
        verdict: d.verdict,
        gain: d.gain,
        diagnosis_report: report.display().to_string(),
    })
}
