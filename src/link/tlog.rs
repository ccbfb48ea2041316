//! Reading MAVProxy-format telemetry logs (.tlog).
//!
//! A .tlog is a sequence of records: an 8-byte big-endian count of microseconds since the Unix
//! epoch, then one MAVLink frame exactly as it crossed the link. There is no record marker,
//! so after a damaged frame the reader resynchronises by scanning for the next plausible
//! record, and counts every byte and frame it had to throw away rather than failing the log.

use std::path::{Path, PathBuf};

use mavlink::dialects::ardupilotmega::{MavAutopilot, MavMessage};
use mavlink::{MavHeader, MavlinkReader};

const V1_MAGIC: u8 = 0xFE;
const V2_MAGIC: u8 = 0xFD;
const TIMESTAMP_LEN: usize = 8;
const V2_SIGNED_FLAG: u8 = 0x01;
const V2_SIGNATURE_LEN: usize = 13;

#[derive(Debug, thiserror::Error)]
pub enum TlogError {
    #[error("cannot read tlog {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// One record as it stands in the file: the logger's timestamp and the raw frame bytes.
#[derive(Clone, Copy, Debug)]
pub struct RawRecord<'a> {
    pub time_us: u64,
    pub frame: &'a [u8],
}

impl RawRecord<'_> {
    /// The MAVLink message id, read from the frame header without decoding the payload.
    pub fn message_id(&self) -> u32 {
        match self.frame[0] {
            V2_MAGIC => u32::from_le_bytes([self.frame[7], self.frame[8], self.frame[9], 0]),
            _ => u32::from(self.frame[5]),
        }
    }

    /// Decodes the frame; `None` when its CRC is wrong or the message is not in the dialect.
    pub fn decode(&self) -> Option<(MavHeader, MavMessage)> {
        MavlinkReader::new(self.frame)
            .read_any_message::<MavMessage>()
            .ok()
    }

    /// The record as it would be written back: timestamp then frame.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(TIMESTAMP_LEN + self.frame.len());
        out.extend_from_slice(&self.time_us.to_be_bytes());
        out.extend_from_slice(self.frame);
        out
    }
}

/// A decoded record.
#[derive(Clone, Debug)]
pub struct TlogRecord {
    /// When the logger saw the frame, in µs since the Unix epoch (the logger's clock, not the vehicle's).
    pub time_us: u64,
    pub header: MavHeader,
    pub message: MavMessage,
}

/// What the reader had to skip.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TlogStats {
    pub frames: u64,
    /// Frames whose CRC failed or whose message id the dialect does not know.
    pub undecodable: u64,
    /// Bytes skipped while looking for the next record after damage.
    pub resync_bytes: u64,
}

/// A whole .tlog held in memory (logs are a few MB; this keeps record slicing trivial).
pub struct Tlog {
    bytes: Vec<u8>,
}

impl Tlog {
    pub fn open(path: impl AsRef<Path>) -> Result<Tlog, TlogError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|source| TlogError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Ok(Tlog { bytes })
    }

    pub fn from_bytes(bytes: Vec<u8>) -> Tlog {
        Tlog { bytes }
    }

    /// Size of the file, bytes.
    pub fn len(&self) -> usize {
        self.bytes.len()
    }

    pub fn is_empty(&self) -> bool {
        self.bytes.is_empty()
    }

    /// Every record whose framing is intact, in file order. CRCs are checked by `decode`.
    pub fn raw_records(&self) -> RawRecords<'_> {
        RawRecords {
            bytes: &self.bytes,
            pos: 0,
            resync_bytes: 0,
            last_time_us: None,
        }
    }

    /// (system, component) of the log's first HEARTBEAT from a real autopilot: the vehicle.
    /// A log also holds what the logger's side sent (`nfft run --tlog`: the companion's own
    /// HEARTBEATs, never armed; MAVProxy: the ground station's), which is not the vehicle's
    /// telemetry.
    pub fn vehicle_source(&self) -> Option<(u32, u8)> {
        self.raw_records().find_map(|rec| match rec.decode()? {
            (h, MavMessage::HEARTBEAT(hb))
                if hb.autopilot != MavAutopilot::MAV_AUTOPILOT_INVALID =>
            {
                Some((h.system_id, h.component_id))
            }
            _ => None,
        })
    }

    /// Every record that decodes, in file order, with what had to be skipped.
    pub fn decode_all(&self) -> (Vec<TlogRecord>, TlogStats) {
        let mut stats = TlogStats::default();
        let mut out = Vec::new();
        let mut raw = self.raw_records();
        for rec in raw.by_ref() {
            stats.frames += 1;
            match rec.decode() {
                Some((header, message)) => out.push(TlogRecord {
                    time_us: rec.time_us,
                    header,
                    message,
                }),
                None => stats.undecodable += 1,
            }
        }
        stats.resync_bytes = raw.resync_bytes;
        (out, stats)
    }
}

fn crc_checks(frame: &[u8]) -> bool {
    MavlinkReader::new(frame)
        .read_any_message::<MavMessage>()
        .is_ok()
}

/// Iterator over the framed records of a tlog.
pub struct RawRecords<'a> {
    bytes: &'a [u8],
    pos: usize,
    resync_bytes: u64,
    last_time_us: Option<u64>,
}

impl RawRecords<'_> {
    pub fn resync_bytes(&self) -> u64 {
        self.resync_bytes
    }

    /// Length of a frame starting at `at`, if a whole one is there.
    fn frame_len(&self, at: usize) -> Option<usize> {
        let b = self.bytes.get(at..)?;
        let len = match *b.first()? {
            V2_MAGIC => {
                let payload = usize::from(*b.get(1)?);
                let signed = b.get(2)? & V2_SIGNED_FLAG != 0;
                10 + payload + 2 + if signed { V2_SIGNATURE_LEN } else { 0 }
            }
            V1_MAGIC => 6 + usize::from(*b.get(1)?) + 2,
            _ => return None,
        };
        (b.len() >= len).then_some(len)
    }

    /// A timestamp is plausible when it is not wildly away from the previous record's: a
    /// damaged stretch rarely produces 8 bytes that parse as a time within a day of the last.
    fn plausible_time(&self, t: u64) -> bool {
        const DAY_US: u64 = 86_400_000_000;
        match self.last_time_us {
            Some(last) => t.abs_diff(last) < DAY_US,
            None => true,
        }
    }
}

impl<'a> Iterator for RawRecords<'a> {
    type Item = RawRecord<'a>;

    fn next(&mut self) -> Option<RawRecord<'a>> {
        while self.pos + TIMESTAMP_LEN < self.bytes.len() {
            let ts: [u8; TIMESTAMP_LEN] = self.bytes[self.pos..self.pos + TIMESTAMP_LEN]
                .try_into()
                .ok()?;
            let time_us = u64::from_be_bytes(ts);
            let at = self.pos + TIMESTAMP_LEN;
            // A jump of the logger's clock (a day, a reboot of the host) is still a record when
            // its frame's CRC checks: the time test only keeps damage from being misframed.
            let framed = self.frame_len(at).filter(|&len| {
                self.plausible_time(time_us) || crc_checks(&self.bytes[at..at + len])
            });
            if let Some(len) = framed {
                self.pos = at + len;
                self.last_time_us = Some(time_us);
                return Some(RawRecord {
                    time_us,
                    frame: &self.bytes[at..at + len],
                });
            }
            self.pos += 1;
            self.resync_bytes += 1;
        }
        self.resync_bytes += (self.bytes.len() - self.pos.min(self.bytes.len())) as u64;
        self.pos = self.bytes.len();
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::{
        MavAutopilot, MavModeFlag, MavState, MavType, HEARTBEAT_DATA,
    };
    use mavlink::MavlinkVersion;

    fn heartbeat_record(time_us: u64, seq: u8) -> Vec<u8> {
        let msg = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 4,
            mavtype: MavType::MAV_TYPE_OCTOROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        });
        let header = MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: seq,
        };
        let mut out = time_us.to_be_bytes().to_vec();
        mavlink::write_versioned_msg(&mut out, MavlinkVersion::V2, header, &msg).unwrap();
        out
    }

    #[test]
    fn reads_records_and_survives_damage() {
        let mut bytes = heartbeat_record(1_000, 0);
        bytes.extend_from_slice(&[0x00, 0x13, 0x37]); // garbage between records
        let mut bad = heartbeat_record(2_000, 1);
        let n = bad.len();
        bad[n - 1] ^= 0xFF; // wrong CRC
        bytes.extend_from_slice(&bad);
        bytes.extend_from_slice(&heartbeat_record(3_000, 2));
        bytes.extend_from_slice(&[0xFD, 0x09]); // truncated tail

        let log = Tlog::from_bytes(bytes);
        let (records, stats) = log.decode_all();
        let times: Vec<u64> = records.iter().map(|r| r.time_us).collect();
        assert_eq!(times, vec![1_000, 3_000]);
        assert_eq!(stats.frames, 3);
        assert_eq!(stats.undecodable, 1);
        assert!(stats.resync_bytes >= 3, "{stats:?}");
        assert!(matches!(records[0].message, MavMessage::HEARTBEAT(_)));
        assert_eq!(log.raw_records().next().unwrap().message_id(), 0);
    }

    #[test]
    fn a_jump_of_the_loggers_clock_does_not_end_the_log() {
        const TWO_DAYS_US: u64 = 2 * 86_400_000_000;
        let mut bytes = heartbeat_record(1_000, 0);
        bytes.extend_from_slice(&heartbeat_record(TWO_DAYS_US, 1));
        bytes.extend_from_slice(&heartbeat_record(TWO_DAYS_US + 1_000, 2));
        let (records, stats) = Tlog::from_bytes(bytes).decode_all();
        let times: Vec<u64> = records.iter().map(|r| r.time_us).collect();
        assert_eq!(times, vec![1_000, TWO_DAYS_US, TWO_DAYS_US + 1_000]);
        assert_eq!(stats.resync_bytes, 0);
    }

    #[test]
    fn raw_record_round_trips_its_bytes() {
        let bytes = heartbeat_record(42, 7);
        let log = Tlog::from_bytes(bytes.clone());
        assert_eq!(log.raw_records().next().unwrap().to_bytes(), bytes);
    }
}
