//! Telemetry as CSV: one row per IMU sample with the other streams' latest values beside it.
//! `nfft sim --record` writes it and `nfft train` reads it (columns in docs/learn.md).
//!
//! Rows become the same telemetry samples a .tlog decodes to, so the bridge's pipeline (and
//! its residual meter) sees a CSV flight exactly as it would see the link.

use std::io::{BufRead, BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use crate::model::MAX_MOTORS;
use crate::telemetry::{
    AttitudeSample, HeartbeatSample, ImuSample, ImuSource, PositionSample, Sample, SampleData,
    ServoSample,
};

#[derive(Debug, thiserror::Error)]
pub enum CsvError {
    #[error("{file}: cannot read: {source}")]
    Io {
        file: PathBuf,
        source: std::io::Error,
    },
    #[error("{file}: cannot write: {source}")]
    Write {
        file: PathBuf,
        source: std::io::Error,
    },
    #[error("{file}:1: missing column `{column}` (expected {expected})")]
    MissingColumn {
        file: PathBuf,
        column: String,
        expected: String,
    },
    #[error("{file}:{line}: column `{column}`: expected {expected}, got `{got}`")]
    Field {
        file: PathBuf,
        line: usize,
        column: String,
        expected: &'static str,
        got: String,
    },
    #[error("{file}:{line}: expected {expected} fields as in the header, got {got}")]
    Width {
        file: PathBuf,
        line: usize,
        expected: usize,
        got: usize,
    },
    #[error("{file}: no data rows")]
    Empty { file: PathBuf },
}

/// The fixed columns, in the order the writer puts them; then `pwm1_us`..`pwmM_us`, then an
/// optional `condition`.
pub const FIXED_COLUMNS: [&str; 17] = [
    "time_us", "ax_mps2", "ay_mps2", "az_mps2", "gx_radps", "gy_radps", "gz_radps", "qw", "qx",
    "qy", "qz", "pn_m", "pe_m", "pd_m", "vn_mps", "ve_mps", "vd_mps",
];

/// One CSV row: IMU (body FRD, specific force and rate), attitude (body → NED), position and
/// velocity (NED), the servo outputs of the motors, and the condition it belongs to.
#[derive(Clone, Debug, PartialEq)]
pub struct TelemetryRow {
    pub time_us: u64,
    pub specific_force_body_mps2: Vector3<f64>,
    pub gyro_body_radps: Vector3<f64>,
    pub attitude: UnitQuaternion<f64>,
    pub position_ned_m: Vector3<f64>,
    pub velocity_ned_mps: Vector3<f64>,
    pub pwm_us: [f64; MAX_MOTORS],
    pub condition: Option<String>,
}

impl TelemetryRow {
    /// What the embedded vehicle reports, as one row.
    pub fn from_sim(t: &crate::sim::Telemetry) -> Self {
        TelemetryRow {
            time_us: t.time_us,
            specific_force_body_mps2: t.specific_force_body_mps2,
            gyro_body_radps: t.gyro_body_radps,
            attitude: t.attitude,
            position_ned_m: t.position_ned_m,
            velocity_ned_mps: t.velocity_ned_mps,
            pwm_us: t.pwm_us,
            condition: None,
        }
    }

    /// The telemetry samples this row stands for, in the order a link delivers them (the IMU
    /// last, so that it sees the others fresh). The vehicle counts as armed throughout.
    pub fn samples(&self, first: bool) -> impl Iterator<Item = Sample> {
        let t = self.time_us;
        let mut pwm = [0u16; 16];
        for (p, v) in pwm.iter_mut().zip(self.pwm_us) {
            *p = v.round().clamp(0.0, f64::from(u16::MAX)) as u16;
        }
        let heartbeat = first.then_some(SampleData::Heartbeat(HeartbeatSample {
            armed: true,
            custom_mode: 4,
        }));
        let data = [
            heartbeat,
            Some(SampleData::Attitude(AttitudeSample {
                attitude: self.attitude,
                rate_body_radps: self.gyro_body_radps,
            })),
            Some(SampleData::Position(PositionSample {
                position_ned_m: self.position_ned_m,
                velocity_ned_mps: self.velocity_ned_mps,
            })),
            Some(SampleData::Servo(ServoSample {
                port: 0,
                pwm_us: pwm,
            })),
            Some(SampleData::Imu(ImuSample {
                specific_force_body_mps2: self.specific_force_body_mps2,
                gyro_body_radps: self.gyro_body_radps,
                source: ImuSource::Highres,
            })),
        ];
        data.into_iter().flatten().map(move |data| Sample {
            time_boot_us: t,
            host_time_us: t,
            data,
        })
    }
}

pub struct CsvWriter {
    out: BufWriter<std::fs::File>,
    path: PathBuf,
    motors: usize,
}

impl CsvWriter {
    pub fn create(path: &Path, motors: usize) -> Result<Self, CsvError> {
        let err = |source| CsvError::Write {
            file: path.to_path_buf(),
            source,
        };
        let file = std::fs::File::create(path).map_err(err)?;
        let mut out = BufWriter::with_capacity(1 << 16, file);
        let mut header: Vec<String> = FIXED_COLUMNS.iter().map(|s| s.to_string()).collect();
        header.extend((1..=motors).map(|i| format!("pwm{i}_us")));
        header.push("condition".into());
        writeln!(out, "{}", header.join(",")).map_err(err)?;
        Ok(CsvWriter {
            out,
            path: path.to_path_buf(),
            motors,
        })
    }

    pub fn write(&mut self, r: &TelemetryRow) -> Result<(), CsvError> {
        let q = r.attitude.quaternion();
        let f = &r.specific_force_body_mps2;
        let g = &r.gyro_body_radps;
        let p = &r.position_ned_m;
        let v = &r.velocity_ned_mps;
        let mut line = format!(
            "{},{:.5},{:.5},{:.5},{:.6},{:.6},{:.6},{:.7},{:.7},{:.7},{:.7},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4}",
            r.time_us, f.x, f.y, f.z, g.x, g.y, g.z, q.w, q.i, q.j, q.k, p.x, p.y, p.z, v.x, v.y, v.z
        );
        for pwm in &r.pwm_us[..self.motors] {
            line.push_str(&format!(",{pwm:.0}"));
        }
        line.push(',');
        line.push_str(r.condition.as_deref().unwrap_or(""));
        writeln!(self.out, "{line}").map_err(|source| CsvError::Write {
            file: self.path.clone(),
            source,
        })
    }

    pub fn finish(mut self) -> Result<(), CsvError> {
        self.out.flush().map_err(|source| CsvError::Write {
            file: self.path.clone(),
            source,
        })
    }
}

/// Reads every row of a telemetry CSV for a vehicle with `motors` motors. Columns may come
/// in any order; unknown columns are ignored.
pub fn read(path: &Path, motors: usize) -> Result<Vec<TelemetryRow>, CsvError> {
    let file = path.to_path_buf();
    let f = std::fs::File::open(path).map_err(|source| CsvError::Io {
        file: file.clone(),
        source,
    })?;
    let mut lines = BufReader::new(f).lines();
    let header = match lines.next() {
        Some(h) => h.map_err(|source| CsvError::Io {
            file: file.clone(),
            source,
        })?,
        None => return Err(CsvError::Empty { file }),
    };
    let names: Vec<&str> = header
        .trim_end_matches('\r')
        .split(',')
        .map(str::trim)
        .collect();
    let mut wanted: Vec<String> = FIXED_COLUMNS.iter().map(|s| s.to_string()).collect();
    wanted.extend((1..=motors).map(|i| format!("pwm{i}_us")));
    let mut index = Vec::with_capacity(wanted.len());
    for w in &wanted {
        let i = names
            .iter()
            .position(|n| n == w)
            .ok_or_else(|| CsvError::MissingColumn {
                file: file.clone(),
                column: w.clone(),
                expected: format!(
                    "{} and pwm1_us..pwm{motors}_us for this {motors}-motor vehicle",
                    FIXED_COLUMNS.join(",")
                ),
            })?;
        index.push(i);
    }
    let condition_col = names.iter().position(|n| *n == "condition");
    let mut rows = Vec::new();
    let mut values = vec![0.0; wanted.len()];
    for (k, line) in lines.enumerate() {
        let line_no = k + 2;
        let line = line.map_err(|source| CsvError::Io {
            file: file.clone(),
            source,
        })?;
        let line = line.trim_end_matches('\r');
        if line.trim().is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split(',').collect();
        if fields.len() != names.len() {
            return Err(CsvError::Width {
                file,
                line: line_no,
                expected: names.len(),
                got: fields.len(),
            });
        }
        let field_err = |col: usize, expected: &'static str| CsvError::Field {
            file: file.clone(),
            line: line_no,
            column: names[col].to_string(),
            expected,
            got: fields[col].to_string(),
        };
        let time_us: u64 = fields[index[0]]
            .trim()
            .parse()
            .map_err(|_| field_err(index[0], "an integer time in µs"))?;
        for (slot, &col) in values.iter_mut().zip(&index).skip(1) {
            let v: f64 = fields[col]
                .trim()
                .parse()
                .map_err(|_| field_err(col, "a number"))?;
            if !v.is_finite() {
                return Err(field_err(col, "a finite number"));
            }
            *slot = v;
        }
        let q = Quaternion::new(values[7], values[8], values[9], values[10]);
        if !(q.norm() > 0.5 && q.norm() < 1.5) {
            return Err(field_err(index[7], "a unit quaternion (qw,qx,qy,qz)"));
        }
        let mut pwm_us = [0.0; MAX_MOTORS];
        pwm_us[..motors].copy_from_slice(&values[17..17 + motors]);
        let v3 = |i: usize| Vector3::new(values[i], values[i + 1], values[i + 2]);
        rows.push(TelemetryRow {
            time_us,
            specific_force_body_mps2: v3(1),
            gyro_body_radps: v3(4),
            attitude: UnitQuaternion::from_quaternion(q),
            position_ned_m: v3(11),
            velocity_ned_mps: v3(14),
            pwm_us,
            condition: condition_col
                .map(|c| fields[c].trim().to_string())
                .filter(|s| !s.is_empty()),
        });
    }
    if rows.is_empty() {
        return Err(CsvError::Empty { file });
    }
    Ok(rows)
}
