//! The estimate log of `nfft run --estimates-csv`: η̂ (raw and shaped), φâ, the allocation in
//! effect and the timings of each update, as a CSV a user can plot (columns: docs/bridge.md).
//!
//! The estimator hands each row to a [`EstimateLogHandle`], which never waits: rows go through
//! a bounded channel to the logger task, and a row that finds the channel full is dropped and
//! counted (the count is a column, so a gap in the file shows as a gap). The logger task owns
//! the file and the decimation.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use tokio::sync::mpsc;

use crate::allocate::Decision;
use crate::estimate::nfft::Estimate;
use crate::model::{FactorTable, MotorFactors, MAX_MOTORS};

use super::pipeline::{MixerCommand, Pipeline};

/// What the allocation did at this estimate.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum AllocationEvent {
    /// No new allocation at this estimate (unchanged η̂, rate limit, or not flying).
    #[default]
    None,
    /// The vehicle's own nominal table (every motor healthy again).
    Nominal,
    Applied,
    DroppedAxis(crate::allocate::Axis),
    /// The new allocation was refused; the previous good one stays.
    KeptLastGood,
    /// The new allocation was refused and there is no earlier one.
    NoAllocation,
}

impl AllocationEvent {
    pub fn of(cmd: &MixerCommand) -> Self {
        if cmd.nominal {
            return AllocationEvent::Nominal;
        }
        match cmd.decision {
            Decision::Applied => AllocationEvent::Applied,
            Decision::DroppedAxis(a) => AllocationEvent::DroppedAxis(a),
            Decision::KeptLastGood(_) => AllocationEvent::KeptLastGood,
            Decision::NoAllocation(_) => AllocationEvent::NoAllocation,
        }
    }

    /// The CSV spelling: empty, `nominal`, `applied`, `dropped_<axis>`, `kept_last_good`,
    /// `no_allocation`.
    pub fn as_str(&self) -> &'static str {
        match self {
            AllocationEvent::None => "",
            AllocationEvent::Nominal => "nominal",
            AllocationEvent::Applied => "applied",
            AllocationEvent::DroppedAxis(a) => match a {
                crate::allocate::Axis::Thrust => "dropped_thrust",
                crate::allocate::Axis::Roll => "dropped_roll",
                crate::allocate::Axis::Pitch => "dropped_pitch",
                crate::allocate::Axis::Yaw => "dropped_yaw",
            },
            AllocationEvent::KeptLastGood => "kept_last_good",
            AllocationEvent::NoAllocation => "no_allocation",
        }
    }
}

/// One estimate as logged. `Copy` and fixed-size, so handing it over allocates nothing.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EstimateLogRow {
    /// Vehicle time of the estimate, µs.
    pub time_us: u64,
    pub motor_count: usize,
    /// Armed and airborne: the estimates the bridge acts on.
    pub flying: bool,
    pub eta_raw: [f64; MAX_MOTORS],
    pub eta: [f64; MAX_MOTORS],
    /// φâ, the residual-force estimate, NED, N.
    pub residual_force_ned_n: [f64; 3],
    /// The mixer in effect (the latest the allocation produced), `None` before the first.
    pub table: Option<FactorTable>,
    pub allocation: AllocationEvent,
    /// Wall time of this estimator update.
    pub estimator_us: f64,
    /// Wall time of the allocation at this estimate; NaN when it did not run a solve.
    pub allocation_us: f64,
    /// Rows dropped so far because the logger was behind.
    pub dropped: u64,
    /// The identification was ambiguous (`Estimate::ambiguous`) and its separation.
    pub ambiguous: bool,
    pub separation: f64,
    /// Allocation solves so far that ran out of the flight's budget (the last good table
    /// stayed); like `dropped`, a count, so a row the decimation skipped loses nothing.
    pub allocation_timeouts: u64,
}

impl EstimateLogRow {
    pub fn new(e: &Estimate, flying: bool, estimator_us: f64) -> Self {
        let f = e.residual_force_ned_n;
        EstimateLogRow {
            time_us: e.time_us,
            motor_count: e.motor_count.min(MAX_MOTORS),
            flying,
            eta_raw: e.eta_raw,
            eta: e.eta,
            residual_force_ned_n: [f.x, f.y, f.z],
            ambiguous: e.ambiguous,
            separation: e.separation,
            table: None,
            allocation: AllocationEvent::None,
            estimator_us,
            allocation_us: f64::NAN,
            dropped: 0,
            allocation_timeouts: 0,
        }
    }

    /// This row with `pipeline`'s count of allocation solves that ran out of time.
    pub fn with_timeouts(mut self, pipeline: &Pipeline) -> Self {
        self.allocation_timeouts = pipeline.allocation_timeouts();
        self
    }
}

/// Builds the rows of one flight: remembers the mixer in effect between allocations.
#[derive(Clone, Copy, Debug, Default)]
pub struct RowRecorder {
    table: Option<FactorTable>,
}

impl RowRecorder {
    /// A flight that starts on `nominal`, the vehicle's own mixer.
    pub fn starting_with(nominal: FactorTable) -> Self {
        RowRecorder {
            table: Some(nominal),
        }
    }

    /// The row for estimate `e`; `allocation` is the command the allocation returned at this
    /// estimate, if any, with the wall time it took.
    pub fn row(
        &mut self,
        e: &Estimate,
        flying: bool,
        estimator_us: f64,
        allocation: Option<(&MixerCommand, f64)>,
    ) -> EstimateLogRow {
        let mut row = EstimateLogRow::new(e, flying, estimator_us);
        if let Some((cmd, us)) = allocation {
            // Every command goes to the uplink; a refused allocation carries the last good
            // table, so the table of any command is the one in effect from now on.
            self.table = Some(cmd.table);
            row.allocation = AllocationEvent::of(cmd);
            row.allocation_us = us;
        }
        row.table = self.table;
        row
    }
}

/// Reads one factor of a motor's mixer row.
pub type FactorPick = fn(&MotorFactors) -> f32;

/// The mixer's factors in the order the log and the plots show them.
pub const FACTOR_COLUMNS: [(&str, FactorPick); 4] = [
    ("roll", |f| f.roll),
    ("pitch", |f| f.pitch),
    ("yaw", |f| f.yaw),
    ("throttle", |f| f.throttle),
];

/// The header line for `m` motors (motor numbers are ArduPilot's, 1-based).
pub fn csv_header(m: usize) -> String {
    let mut cols = vec!["time_us".to_string(), "flying".to_string()];
    for prefix in ["eta_raw", "eta"] {
        cols.extend((1..=m).map(|i| format!("{prefix}_{i}")));
    }
    cols.extend(["force_n_n", "force_e_n", "force_d_n", "allocation"].map(String::from));
    for (prefix, _) in FACTOR_COLUMNS {
        cols.extend((1..=m).map(|i| format!("{prefix}_{i}")));
    }
    cols.extend(
        [
            "estimator_us",
            "allocation_us",
            "dropped",
            "ambiguous",
            "separation",
            "allocation_timeouts",
        ]
        .map(String::from),
    );
    cols.join(",")
}

/// Writes one CSV line for `row` with `m` motor columns (the header's count).
pub fn write_csv_row(out: &mut impl Write, row: &EstimateLogRow, m: usize) -> std::io::Result<()> {
    write!(out, "{},{}", row.time_us, u8::from(row.flying))?;
    for v in row.eta_raw[..m].iter().chain(&row.eta[..m]) {
        write!(out, ",{v:.4}")?;
    }
    for v in row.residual_force_ned_n {
        write!(out, ",{v:.3}")?;
    }
    write!(out, ",{}", row.allocation.as_str())?;
    for (_, pick) in FACTOR_COLUMNS {
        for i in 0..m {
            match row.table.as_ref().and_then(|t| t.rows().get(i).map(pick)) {
                Some(v) => write!(out, ",{v:.4}")?,
                None => write!(out, ",")?,
            }
        }
    }
    write!(out, ",{:.1}", row.estimator_us)?;
    if row.allocation_us.is_finite() {
        write!(out, ",{:.1}", row.allocation_us)?;
    } else {
        write!(out, ",")?;
    }
    write!(out, ",{},{}", row.dropped, u8::from(row.ambiguous))?;
    // +∞ (no motor suspected) is written empty, like the other absent values.
    if row.separation.is_finite() {
        write!(out, ",{:.3}", row.separation)?;
    } else {
        write!(out, ",")?;
    }
    writeln!(out, ",{}", row.allocation_timeouts)
}

/// Keeps at most one row per `1 / rate_hz` of vehicle time, but always a row where the
/// allocation did something (so every mixer change is in the log). `rate_hz` 0: every row.
#[derive(Clone, Copy, Debug)]
pub struct Decimator {
    period_us: u64,
    next_us: Option<u64>,
}

impl Decimator {
    pub fn new(rate_hz: f64) -> Self {
        let period_us = if rate_hz.is_finite() && rate_hz > 0.0 {
            (1e6 / rate_hz) as u64
        } else {
            0
        };
        Decimator {
            period_us,
            next_us: None,
        }
    }

    pub fn keep(&mut self, row: &EstimateLogRow) -> bool {
        // A clock that jumps back (a vehicle reboot) restarts the schedule.
        let due = match self.next_us {
            None => true,
            Some(next) => row.time_us >= next || row.time_us + self.period_us < next,
        };
        if due {
            self.next_us = Some(row.time_us + self.period_us);
        }
        due || row.allocation != AllocationEvent::None
    }
}

#[derive(Debug, thiserror::Error)]
pub enum EstimateLogError {
    #[error("{path}: cannot create the estimate log: {source}", path = .path.display())]
    Create {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: cannot write the estimate log: {source}", path = .path.display())]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("the estimate logger task ended abnormally: {0}")]
    Task(String),
}

#[derive(Clone, Debug)]
pub struct EstimateLogConfig {
    /// Where the CSV goes; `None` keeps the rows in memory only.
    pub csv_path: Option<PathBuf>,
    /// Motor columns in the file.
    pub motor_count: usize,
    /// Rows per second of vehicle time (0: every estimate).
    pub rate_hz: f64,
    /// Rows the channel holds while the logger is behind.
    pub capacity: usize,
    /// Keep the written rows in memory as well (the demo plots them).
    pub keep_rows: bool,
}

impl EstimateLogConfig {
    pub fn csv(path: impl Into<PathBuf>, motor_count: usize) -> Self {
        EstimateLogConfig {
            csv_path: Some(path.into()),
            motor_count,
            rate_hz: DEFAULT_RATE_HZ,
            capacity: DEFAULT_CAPACITY,
            keep_rows: false,
        }
    }
}

/// The default log rate: 50 rows per second of flight.
pub const DEFAULT_RATE_HZ: f64 = 50.0;
/// About 2.5 s of estimates at 400 Hz: a slow disk gets that long before rows are dropped.
pub const DEFAULT_CAPACITY: usize = 1024;

/// The estimator's end: `log` never blocks.
#[derive(Clone, Debug)]
pub struct EstimateLogHandle {
    tx: mpsc::Sender<EstimateLogRow>,
    dropped: Arc<AtomicU64>,
}

impl EstimateLogHandle {
    /// Hands `row` to the logger, or drops and counts it when the channel is full or closed.
    pub fn log(&self, mut row: EstimateLogRow) {
        row.dropped = self.dropped.load(Ordering::Relaxed);
        if self.tx.try_send(row).is_err() {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Rows waiting for the logger.
    pub fn pending(&self) -> usize {
        self.tx.max_capacity() - self.tx.capacity()
    }
}

/// What the logger did, returned when every handle is gone.
#[derive(Clone, Debug, Default)]
pub struct EstimateLogSummary {
    pub received: u64,
    pub written: u64,
    pub dropped: u64,
    /// The written rows, when `keep_rows` was set.
    pub rows: Vec<EstimateLogRow>,
}

/// The logger before it runs: the file is already created, so a bad path fails at start-up.
pub struct EstimateLogger {
    cfg: EstimateLogConfig,
    file: Option<std::io::BufWriter<std::fs::File>>,
    rx: mpsc::Receiver<EstimateLogRow>,
    dropped: Arc<AtomicU64>,
}

impl EstimateLogger {
    pub fn new(
        cfg: EstimateLogConfig,
    ) -> Result<(EstimateLogHandle, EstimateLogger), EstimateLogError> {
        let file = match &cfg.csv_path {
            Some(p) => {
                let create = |source| EstimateLogError::Create {
                    path: p.clone(),
                    source,
                };
                let mut f = std::io::BufWriter::new(std::fs::File::create(p).map_err(create)?);
                writeln!(f, "{}", csv_header(cfg.motor_count.min(MAX_MOTORS))).map_err(create)?;
                Some(f)
            }
            None => None,
        };
        let (tx, rx) = mpsc::channel(cfg.capacity.max(1));
        let dropped = Arc::new(AtomicU64::new(0));
        let handle = EstimateLogHandle {
            tx,
            dropped: dropped.clone(),
        };
        Ok((
            handle,
            EstimateLogger {
                cfg,
                file,
                rx,
                dropped,
            },
        ))
    }

    /// Runs until every handle is dropped, then flushes. Blocking: call it from
    /// [`EstimateLogger::spawn`] or a thread of its own.
    pub fn run_blocking(mut self) -> Result<EstimateLogSummary, EstimateLogError> {
        let m = self.cfg.motor_count.min(MAX_MOTORS);
        let mut decimator = Decimator::new(self.cfg.rate_hz);
        let mut summary = EstimateLogSummary::default();
        let path = self.cfg.csv_path.clone().unwrap_or_default();
        let write_err = |source| EstimateLogError::Write {
            path: path.clone(),
            source,
        };
        while let Some(row) = self.rx.blocking_recv() {
            summary.received += 1;
            if !decimator.keep(&row) {
                continue;
            }
            if let Some(f) = self.file.as_mut() {
                write_csv_row(f, &row, m).map_err(write_err)?;
            }
            summary.written += 1;
            if self.cfg.keep_rows {
                summary.rows.push(row);
            }
        }
        if let Some(f) = self.file.as_mut() {
            f.flush().map_err(write_err)?;
        }
        summary.dropped = self.dropped.load(Ordering::Relaxed);
        Ok(summary)
    }

    /// The logger task: file writes are blocking, so it runs on tokio's blocking pool and the
    /// runtime's workers never wait on the disk.
    pub fn spawn(self) -> tokio::task::JoinHandle<Result<EstimateLogSummary, EstimateLogError>> {
        tokio::task::spawn_blocking(move || self.run_blocking())
    }
}

/// Waits for a spawned logger and flattens a panicked task into the error type.
pub async fn finish(
    task: tokio::task::JoinHandle<Result<EstimateLogSummary, EstimateLogError>>,
) -> Result<EstimateLogSummary, EstimateLogError> {
    task.await
        .map_err(|e| EstimateLogError::Task(e.to_string()))?
}

/// Reads an estimate log's header back: the motor count it was written for, so plots and
/// tests need not guess. `None` when the header is not this module's.
pub fn motor_count_of_header(header: &str) -> Option<usize> {
    let m = header
        .split(',')
        .filter(|c| c.starts_with("eta_raw_"))
        .count();
    (m > 0 && header == csv_header(m)).then_some(m)
}

/// Path-naming helper for callers that print where the log went.
pub fn describe(path: &Path, summary: &EstimateLogSummary) -> String {
    format!(
        "{}: {} rows ({} estimates, {} dropped)",
        path.display(),
        summary.written,
        summary.received,
        summary.dropped
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(t_ms: u64) -> EstimateLogRow {
        EstimateLogRow {
            time_us: t_ms * 1000,
            motor_count: 8,
            flying: true,
            eta_raw: [1.0; MAX_MOTORS],
            eta: [1.0; MAX_MOTORS],
            residual_force_ned_n: [0.0; 3],
            table: None,
            allocation: AllocationEvent::None,
            estimator_us: 3.0,
            allocation_us: f64::NAN,
            dropped: 0,
            ambiguous: false,
            separation: f64::INFINITY,
            allocation_timeouts: 0,
        }
    }

    #[test]
    fn decimation_keeps_the_rate_and_every_allocation() {
        let mut d = Decimator::new(50.0);
        let kept: Vec<u64> = (0..100)
            .map(|k| {
                let mut r = row(k * 5);
                if k == 13 {
                    r.allocation = AllocationEvent::Applied;
                }
                r
            })
            .filter(|r| d.keep(r))
            .map(|r| r.time_us / 1000)
            .collect();
        // 200 Hz in, 50 Hz out, plus the allocation at 65 ms.
        assert_eq!(&kept[..5], &[0, 20, 40, 60, 65]);
        assert_eq!(kept.len(), 26);
        let mut all = Decimator::new(0.0);
        assert!((0..10).all(|k| all.keep(&row(k))));
    }

    #[test]
    fn a_clock_that_jumps_back_restarts_the_schedule() {
        let mut d = Decimator::new(10.0);
        assert!(d.keep(&row(50_000)));
        assert!(!d.keep(&row(50_010)));
        assert!(d.keep(&row(10)));
        assert!(!d.keep(&row(20)));
    }

    #[test]
    fn header_and_rows_have_the_same_columns() {
        let h = csv_header(8);
        assert_eq!(motor_count_of_header(&h), Some(8));
        let mut r = row(1);
        r.table = FactorTable::new(&[crate::model::MotorFactors::default(); 8]);
        r.allocation = AllocationEvent::DroppedAxis(crate::allocate::Axis::Yaw);
        let mut buf = Vec::new();
        write_csv_row(&mut buf, &r, 8).unwrap();
        let line = String::from_utf8(buf).unwrap();
        assert_eq!(line.trim_end().split(',').count(), h.split(',').count());
        assert!(line.contains(",dropped_yaw,"));
    }
}
