//! The link's counters as the words `nfft run` ends with: what came in, what was refused and
//! why, and what went out. Every rejection the link and the telemetry count is named, so a
//! link that someone else also talks on shows in the summary.

use crate::channel::message::{kind, AckStatus};
use crate::channel::uplink::UplinkStats;
use crate::link::LinkStatus;
use crate::telemetry::IngestCounters;

/// What telemetry did not pass on, beyond its own counters.
#[derive(Debug, Clone, Copy, Default)]
pub struct Unused {
    /// Frames the telemetry missed because it fell behind the link (not checked, not used;
    /// the estimator ran on fewer samples).
    pub lagged: u64,
    /// Samples far behind the vehicle's clock (replayed, or corrupted with a good CRC).
    pub stale: u64,
}

/// One line, e.g. "link: 5210 frames ok, 0 garbage bytes, 3 bad CRC, ...".
pub fn describe(link: &LinkStatus, telemetry: &IngestCounters, unused: Unused) -> String {
    let c = &link.counters;
    let mut parts = vec![
        format!("{} frames ok", c.frames_ok),
        format!("{} garbage bytes", c.garbage_bytes),
        format!("{} bad CRC", c.crc_errors),
        format!("{} from other systems", c.foreign_system),
        format!("{} datagrams from other sources", link.foreign_source),
        format!(
            "{} telemetry messages out of range or NaN dropped",
            telemetry.rejected_values
        ),
        format!("{} unsigned refused", c.unsigned_rejected),
        format!("{} bad signatures", c.bad_signatures),
        format!("{} frames sent", link.frames_sent),
        format!("{} unsent", link.frames_unsent),
    ];
    // Rare ones only when they happened, to keep the line short.
    let rare = [
        (c.unknown_messages, "unknown message ids"),
        (c.parse_errors, "undecodable payloads"),
        (c.mavlink1_frames, "MAVLink 1 frames"),
        (c.unsupported_flags, "with unknown flags"),
        (c.signed_rejected, "signed while signing is off"),
        (unused.lagged, "frames telemetry fell behind on"),
        (unused.stale, "samples behind the vehicle's clock dropped"),
        (link.refused_connections, "second connections refused"),
        (u64::from(link.peer_switches), "peer changes"),
    ];
    parts.extend(
        rare.iter()
            .filter(|(n, _)| *n > 0)
            .map(|(n, what)| format!("{n} {what}")),
    );
    let peer = link
        .peer
        .map(|p| format!(" (vehicle at {p})"))
        .unwrap_or_default();
    format!("link{peer}: {}", parts.join(", "))
}

fn frame_name(t: u8) -> String {
    match t {
        kind::MIXER => "mixer".into(),
        kind::FEEDFORWARD => "feed-forward".into(),
        kind::INJECT => "inject".into(),
        kind::HEARTBEAT => "heartbeat".into(),
        kind::REVERT => "revert".into(),
        other => format!("type 0x{other:02x}"),
    }
}

/// The channel's side of the summary, e.g. "uplink: 1752 frames sent, 1740 applied, ...".
pub fn describe_uplink(u: &UplinkStats) -> String {
    let mut parts = vec![
        format!("{} frames sent", u.frames_sent),
        format!("{} applied", u.acks_applied),
        format!("{} rejected", u.acks_rejected),
        format!("{} ack time-outs", u.ack_timeouts),
    ];
    if u.unmatched_acks > 0 {
        parts.push(format!("{} acks for no frame in flight", u.unmatched_acks));
    }
    if u.commands_failed > 0 {
        parts.push(format!("{} commands failed", u.commands_failed));
    }
    let outcome = |(t, st): (u8, AckStatus)| format!("{} {}", frame_name(t), st.as_str());
    if let Some(r) = u.last_reject {
        parts.push(format!("last rejection: {}", outcome(r)));
    }
    if let Some(r) = u.last_command_result {
        parts.push(format!("last command: {}", outcome(r)));
    }
    format!("uplink: {}", parts.join(", "))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_uplink_reads_as_words() {
        let u = UplinkStats {
            frames_sent: 12,
            acks_applied: 9,
            acks_rejected: 1,
            ack_timeouts: 2,
            last_reject: Some((kind::MIXER, AckStatus::OutOfBounds)),
            ..UplinkStats::default()
        };
        let s = describe_uplink(&u);
        assert_eq!(
            s,
            "uplink: 12 frames sent, 9 applied, 1 rejected, 2 ack time-outs, last rejection: mixer value out of bounds"
        );
    }

    #[test]
    fn names_every_counter_in_words() {
        let mut link = LinkStatus::default();
        link.counters.frames_ok = 10;
        link.counters.crc_errors = 2;
        link.counters.parse_errors = 4;
        link.foreign_source = 7;
        link.frames_sent = 3;
        link.peer = Some("127.0.0.1:5760".parse().unwrap());
        let t = IngestCounters {
            rejected_values: 5,
            ..Default::default()
        };
        let s = describe(&link, &t, Unused::default());
        assert!(
            s.starts_with("link (vehicle at 127.0.0.1:5760): 10 frames ok"),
            "{s}"
        );
        for part in [
            "2 bad CRC",
            "7 datagrams from other sources",
            "5 telemetry messages out of range or NaN dropped",
            "3 frames sent",
            "4 undecodable payloads",
        ] {
            assert!(s.contains(part), "{part} missing: {s}");
        }
        assert!(!s.contains("MAVLink 1") && !s.contains('{'), "{s}");
        let more = describe(
            &link,
            &t,
            Unused {
                lagged: 9,
                stale: 4,
            },
        );
        assert!(more.contains("9 frames telemetry fell behind on"), "{more}");
        assert!(
            more.contains("4 samples behind the vehicle's clock dropped"),
            "{more}"
        );
    }
}
