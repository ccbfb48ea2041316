//! Writes a .tlog in MAVProxy's format: for every frame, an 8-byte big-endian timestamp
//! (µs since the Unix epoch) followed by the raw frame bytes. pymavlink and MAVExplorer read it
//! (pymavlink's `mavlogfile` reads the same 8-byte header before each message).

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum TlogWriteError {
    #[error("cannot create tlog `{path}`: {source}")]
    Create { path: PathBuf, source: io::Error },
    #[error("writing tlog `{path}`: {source}")]
    Write { path: PathBuf, source: io::Error },
}

pub struct TlogWriter {
    out: BufWriter<File>,
    path: PathBuf,
    frames: u64,
}

impl TlogWriter {
    pub fn create(path: &Path) -> Result<Self, TlogWriteError> {
        let file = File::create(path).map_err(|source| TlogWriteError::Create {
            path: path.to_path_buf(),
            source,
        })?;
        Ok(Self {
            out: BufWriter::with_capacity(64 * 1024, file),
            path: path.to_path_buf(),
            frames: 0,
        })
    }

    pub fn write_frame(&mut self, unix_time_us: u64, frame: &[u8]) -> Result<(), TlogWriteError> {
        let result = self
            .out
            .write_all(&unix_time_us.to_be_bytes())
            .and_then(|_| self.out.write_all(frame));
        self.frames += 1;
        result.map_err(|source| TlogWriteError::Write {
            path: self.path.clone(),
            source,
        })
    }

    pub fn flush(&mut self) -> Result<(), TlogWriteError> {
        self.out.flush().map_err(|source| TlogWriteError::Write {
            path: self.path.clone(),
            source,
        })
    }

    pub fn frames(&self) -> u64 {
        self.frames
    }

    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for TlogWriter {
    fn drop(&mut self) {
        let _ = self.out.flush();
    }
}

/// Microseconds since the Unix epoch, as MAVProxy stamps tlog records.
pub fn unix_time_us() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_micros() as u64)
        .unwrap_or(0)
}
