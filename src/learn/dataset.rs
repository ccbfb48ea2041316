//! Training data: flights (.tlog or telemetry CSV) → conditions of (x, y) rows.
//!
//! Every flight goes through the bridge's own [`Pipeline`], exactly as `nfft replay` runs it:
//! the label y is the residual force its residual meter measures (estimate/residual.rs, in the
//! body frame), the inputs are what that same measurement hands φ in flight, only airborne
//! samples count (armed and above the pipeline's minimum altitude), and the pipeline's ℓ1
//! identification (paper §III-A) marks motor failures: every row within `failure_margin_s` of
//! an update where any raw η̂ is below ζ is excluded, as the paper trains on nominal flight only.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::Vector3;

use super::telemetry_csv::{self, CsvError, TelemetryRow};
use crate::estimate::basis::BasisInput;
use crate::estimate::config::EstimatorConfig;
use crate::link::tlog::{Tlog, TlogError};
use crate::model::Vehicle;
use crate::run::pipeline::{Pipeline, PipelineConfig, PipelineError};
use crate::telemetry::{Sample, StreamMonitor, TelemetryIngest, ALL_STREAMS};

#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    #[error(transparent)]
    Tlog(#[from] TlogError),
    #[error(transparent)]
    Csv(#[from] CsvError),
    #[error(transparent)]
    Pipeline(#[from] PipelineError),
    #[error("{file}: expected a .tlog or .csv file")]
    Kind { file: PathBuf },
    #[error("{file}: condition `{condition}`: no usable rows ({excluded_failure} excluded for a motor failure; is the vehicle airborne above {min_altitude_m} m?)")]
    NoRows {
        file: PathBuf,
        condition: String,
        excluded_failure: usize,
        min_altitude_m: f64,
    },
}

/// One training sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Row {
    pub time_us: u64,
    /// What φ sees in flight for this measurement.
    pub input: BasisInput,
    /// Residual force from the estimator's residual meter, body frame, N.
    pub force_body_n: Vector3<f64>,
}

impl Row {
    pub fn force_ned_n(&self) -> Vector3<f64> {
        self.input.body_to_ned.transform_vector(&self.force_body_n)
    }
}

/// The rows of one condition (a file, or a `condition` value inside a CSV).
#[derive(Clone, Debug)]
pub struct Condition {
    pub name: String,
    pub file: PathBuf,
    pub rows: Vec<Row>,
    /// Rows dropped because the identification saw a failed motor near them.
    pub excluded_failure: usize,
}

#[derive(Clone, Debug)]
pub struct LoadOptions {
    /// Rows are taken at most this often (Neural-Fly trained on 50 Hz logs).
    pub sample_hz: f64,
    /// Rows this close to an identified failure are excluded, s.
    pub failure_margin_s: f64,
    pub estimator: EstimatorConfig,
    pub pipeline: PipelineConfig,
}

impl Default for LoadOptions {
    fn default() -> Self {
        LoadOptions {
            sample_hz: 50.0,
            failure_margin_s: 1.0,
            estimator: EstimatorConfig::default(),
            pipeline: PipelineConfig::default(),
        }
    }
}

/// Turns one stream of telemetry samples into rows.
struct Collector {
    pipeline: Pipeline,
    zeta: f64,
    every_us: u64,
    last_row_us: Option<u64>,
    rows: Vec<Row>,
    failure_times_us: Vec<u64>,
}

impl Collector {
    fn new(vehicle: &Vehicle, opts: &LoadOptions) -> Result<Self, DatasetError> {
        let mut est = opts.estimator.clone();
        // Labels are measured, not predicted: the basis the pipeline adapts does not matter,
        // and a weights file must not be needed to read training data.
        est.neural_fly.weights_file.clear();
        let zeta = est.effectiveness.zeta;
        Ok(Collector {
            pipeline: Pipeline::new(vehicle, est, opts.pipeline)?,
            zeta,
            every_us: (1e6 / opts.sample_hz.clamp(1e-3, 1e6)) as u64,
            last_row_us: None,
            rows: Vec::new(),
            failure_times_us: Vec::new(),
        })
    }

    fn push(&mut self, s: &Sample) {
        let Some(est) = self.pipeline.push(s) else {
            return;
        };
        let m = est.motor_count;
        if est.eta_raw[..m].iter().any(|e| *e < self.zeta) {
            self.failure_times_us.push(est.time_us);
        }
        let Some(z) = self.pipeline.estimator().last_measurement() else {
            return;
        };
        if z.time_us != est.time_us {
            return;
        }
        if self
            .last_row_us
            .is_some_and(|t| z.time_us < t + self.every_us)
        {
            return;
        }
        self.last_row_us = Some(z.time_us);
        self.rows.push(Row {
            time_us: z.time_us,
            input: BasisInput {
                velocity_ned_mps: z.velocity_ned_mps,
                body_to_ned: z.body_to_ned,
                motor_count: m,
                thrust_fraction: z.u_lagged,
                pwm_us: z.pwm_us,
            },
            force_body_n: z.force_body_n,
        });
    }

    /// The rows, less those near an identified failure.
    fn finish(self, margin_s: f64) -> (Vec<Row>, usize) {
        let margin_us = (margin_s.max(0.0) * 1e6) as u64;
        let fails = self.failure_times_us;
        let before = self.rows.len();
        let mut k = 0;
        let rows: Vec<Row> = self
            .rows
            .into_iter()
            .filter(|r| {
                while k < fails.len() && fails[k] + margin_us < r.time_us {
                    k += 1;
                }
                !(k < fails.len() && fails[k] <= r.time_us + margin_us)
            })
            .collect();
        let excluded = before - rows.len();
        (rows, excluded)
    }
}

/// Loads a file: a .tlog is one condition named after the file; a CSV is one condition, or
/// one per distinct value of its `condition` column.
pub fn load(
    path: &Path,
    vehicle: &Vehicle,
    opts: &LoadOptions,
) -> Result<Vec<Condition>, DatasetError> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let mut out = Vec::new();
    match ext.as_str() {
        "tlog" => {
            let log = Tlog::open(path)?;
            let mut ingest = TelemetryIngest::new(StreamMonitor::new(&ALL_STREAMS, 0, 1_000_000));
            let mut c = Collector::new(vehicle, opts)?;
            // The vehicle's telemetry only: a companion's HEARTBEAT would read as a disarm.
            let vehicle_source = log.vehicle_source();
            for rec in log.raw_records() {
                let Some((header, message)) = rec.decode() else {
                    continue;
                };
                if vehicle_source.is_some_and(|v| v != (header.system_id, header.component_id)) {
                    continue;
                }
                if let Some(sample) = ingest.step(rec.time_us, &message) {
                    c.push(&sample);
                }
            }
            let (rows, excluded_failure) = c.finish(opts.failure_margin_s);
            out.push(Condition {
                name: stem,
                file: path.to_path_buf(),
                rows,
                excluded_failure,
            });
        }
        "csv" => {
            let rows = telemetry_csv::read(path, vehicle.motor_count())?;
            // Contiguous runs of one `condition` value are separate streams (the pipeline
            // restarts); runs with the same value join one condition.
            let mut by_name: BTreeMap<String, (Vec<Row>, usize)> = BTreeMap::new();
            let mut start = 0;
            while start < rows.len() {
                let name = rows[start].condition.clone();
                let end = rows[start..]
                    .iter()
                    .position(|r| r.condition != name)
                    .map_or(rows.len(), |n| start + n);
                let (r, x) = collect_run(&rows[start..end], vehicle, opts)?;
                let key = match name {
                    Some(n) => format!("{stem}#{n}"),
                    None => stem.clone(),
                };
                let slot = by_name.entry(key).or_default();
                slot.0.extend(r);
                slot.1 += x;
                start = end;
            }
            for (name, (rows, excluded_failure)) in by_name {
                out.push(Condition {
                    name,
                    file: path.to_path_buf(),
                    rows,
                    excluded_failure,
                });
            }
        }
        _ => {
            return Err(DatasetError::Kind {
                file: path.to_path_buf(),
            })
        }
    }
    for c in &out {
        if c.rows.is_empty() {
            return Err(DatasetError::NoRows {
                file: c.file.clone(),
                condition: c.name.clone(),
                excluded_failure: c.excluded_failure,
                min_altitude_m: opts.pipeline.min_altitude_m,
            });
        }
    }
    Ok(out)
}

fn collect_run(
    rows: &[TelemetryRow],
    vehicle: &Vehicle,
    opts: &LoadOptions,
) -> Result<(Vec<Row>, usize), DatasetError> {
    let mut c = Collector::new(vehicle, opts)?;
    for (k, r) in rows.iter().enumerate() {
        for s in r.samples(k == 0) {
            c.push(&s);
        }
    }
    Ok(c.finish(opts.failure_margin_s))
}

/// Loads every file; conditions keep the order of the files.
pub fn load_all(
    paths: &[PathBuf],
    vehicle: &Vehicle,
    opts: &LoadOptions,
) -> Result<Vec<Condition>, DatasetError> {
    let mut out = Vec::new();
    for p in paths {
        out.extend(load(p, vehicle, opts)?);
    }
    Ok(out)
}
