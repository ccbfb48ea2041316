//! Turning a flight's records into the figures the tests assert and docs/sitl.md tabulates.

use nfft::channel::message::kind;

use super::bridge::Bridge;
use super::channel_log::ChannelLog;
use super::flight::FailureRecord;
use super::gcs::{Gcs, COMPANION};
use super::metrics::{excursion, Excursion};

/// How one failure went with the bridge, every time on the vehicle's clock and measured from
/// the earliest the motor can have died.
#[derive(Clone, Debug, Default)]
pub struct BridgeResponse {
    /// The bridge's "motor N failed" STATUSTEXT reached the ground station by then (upper bound).
    pub identified_ms: Option<u64>,
    /// The bridge's own stamp of the event (when η̂ crossed ζ, from `nfft run`'s stderr).
    pub event_ms: Option<u64>,
    /// Other motors the bridge blamed while this one was failed.
    pub wrongly_blamed: Vec<usize>,
    /// First ack of a failure table (a patch, or a whole table whose throttle factors are no
    /// longer all equal), from the tlog.
    pub mixer_ack_ms: Option<u64>,
    /// The bridge's "failure mixer applied" STATUSTEXT (upper bound, includes routing).
    pub mixer_text_ms: Option<u64>,
    /// After the clear: "motor N healthy again", and the script's own "nominal mixer restored".
    pub healthy_ms: Option<u64>,
    pub nominal_ms: Option<u64>,
}

fn since(t: Option<u64>, from: u64) -> Option<u64> {
    t.map(|t| t.saturating_sub(from))
}

pub fn bridge_response(
    gcs: &Gcs,
    bridge: &Bridge,
    log: &ChannelLog,
    f: &FailureRecord,
) -> BridgeResponse {
    let onset = f.onset_ms();
    let clear = f.clear_ms();
    let t = gcs.truth();
    let text_time = |comp: u8, s: &str, from: u64, to: u64| {
        t.texts_from(comp, s, from)
            .into_iter()
            .find(|x| x.after_ms <= to)
            .map(|x| x.before_ms.unwrap_or(x.after_ms))
    };
    let failed = format!("NFFT: motor {} failed", f.motor);
    let identified = text_time(COMPANION, &failed, onset, clear);
    let mut wrongly_blamed: Vec<usize> = t
        .texts_from(COMPANION, "failed", onset)
        .into_iter()
        .filter(|x| x.after_ms <= clear)
        .filter_map(|x| {
            x.text
                .strip_prefix("NFFT: motor ")?
                .split_whitespace()
                .next()?
                .parse()
                .ok()
        })
        .filter(|&m: &usize| m != usize::from(f.motor))
        .collect();
    wrongly_blamed.dedup();
    let event = bridge
        .events()
        .into_iter()
        .find(|e| {
            e.identified
                && e.motor == usize::from(f.motor)
                && e.t_ms + 100 >= onset
                && e.t_ms <= clear
        })
        .map(|e| e.t_ms);
    // A failure table goes whole, or as a patch of the rows that changed against a table the
    // vehicle already acked in this session; the nominal one is restored by a revert frame,
    // never by a mixer frame, so after the onset either kind is the failure table.
    let mixer_ack = log
        .first_applied(onset, |s| {
            s.kind == kind::MIXER && s.throttle_spread.is_none_or(|d| d > 0.05)
        })
        .filter(|a| a.t_ms <= clear)
        .map(|a| a.t_ms);
    let mixer_text = text_time(COMPANION, "NFFT: failure mixer applied", onset, clear);
    let end = clear + 5000;
    let healthy = text_time(
        COMPANION,
        &format!("NFFT: motor {} healthy again", f.motor),
        clear,
        end,
    );
    let nominal = text_time(
        super::gcs::AUTOPILOT,
        "NFFT: nominal mixer restored: companion request",
        clear,
        end,
    );
    BridgeResponse {
        identified_ms: since(identified, onset),
        event_ms: event.map(|e| e.saturating_sub(onset)),
        wrongly_blamed,
        mixer_ack_ms: since(mixer_ack, onset),
        mixer_text_ms: since(mixer_text, onset),
        healthy_ms: since(healthy, clear),
        nominal_ms: since(nominal, clear),
    }
}

/// The failure's excursions over its whole span, onset to clear.
pub fn failure_excursion(gcs: &Gcs, f: &FailureRecord) -> Excursion {
    excursion(&gcs.truth(), &f.setpoint, f.onset_ms(), f.clear_ms())
}

/// Each failure's excursion, and with a bridge its response (read from its tlog, whose frames
/// carry `motors` rows).
pub fn flight_figures(
    gcs: &Gcs,
    bridge: Option<&Bridge>,
    records: &[FailureRecord],
    motors: usize,
) -> (Vec<Excursion>, Vec<BridgeResponse>) {
    let excursions = records.iter().map(|f| failure_excursion(gcs, f)).collect();
    let responses = match bridge {
        Some(b) => {
            // The bridge's last tlog writes land before the file is read.
            std::thread::sleep(std::time::Duration::from_millis(300));
            let log = ChannelLog::read(&b.tlog, motors);
            records
                .iter()
                .map(|f| bridge_response(gcs, b, &log, f))
                .collect()
        }
        None => Vec::new(),
    };
    (excursions, responses)
}

pub fn ms(v: Option<u64>) -> String {
    v.map_or("—".into(), |v| format!("{:.3}", v as f64 / 1000.0))
}
