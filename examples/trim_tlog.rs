//! Cuts a .tlog down to the messages and the time window a test needs.
//!
//! usage: trim_tlog IN OUT [--from-s S] [--to-s S] [--drop NAME,NAME,...]
//!
//! Times are seconds from the log's first record (the sidecars' `onset_log_s` convention).
//! Records are copied byte for byte, so the trimmed log is still a real ArduPilot log.
//! PARAM_VALUE is always kept, wherever it stands, because the parameters describe the vehicle.

use anyhow::{bail, Context};
use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::Message;
use nfft::link::tlog::Tlog;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 2 {
        bail!("usage: trim_tlog IN OUT [--from-s S] [--to-s S] [--drop NAME,NAME,...]");
    }
    let (input, output) = (&args[0], &args[1]);
    let mut from_s = f64::NEG_INFINITY;
    let mut to_s = f64::INFINITY;
    let mut drop: Vec<u32> = Vec::new();
    let mut it = args[2..].iter();
    while let Some(flag) = it.next() {
        let value = it.next().with_context(|| format!("{flag} needs a value"))?;
        match flag.as_str() {
            "--from-s" => from_s = value.parse().context("--from-s")?,
            "--to-s" => to_s = value.parse().context("--to-s")?,
            "--drop" => {
                for name in value.split(',') {
                    drop.push(
                        MavMessage::message_id_from_name(name)
                            .with_context(|| format!("unknown message {name}"))?,
                    );
                }
            }
            _ => bail!("unknown flag {flag}"),
        }
    }
    let log = Tlog::open(input)?;
    let param_value = MavMessage::message_id_from_name("PARAM_VALUE").expect("in the dialect");
    let mut records = log.raw_records();
    let first = records.next().context("empty log")?;
    let t0 = first.time_us;
    let mut out = Vec::new();
    let (mut kept, mut total) = (0usize, 0usize);
    for rec in std::iter::once(first).chain(records) {
        total += 1;
        let t = (rec.time_us - t0) as f64 * 1e-6;
        let id = rec.message_id();
        let in_window = t >= from_s && t <= to_s;
        if id == param_value || (in_window && !drop.contains(&id)) {
            out.extend_from_slice(&rec.to_bytes());
            kept += 1;
        }
    }
    std::fs::write(output, &out).with_context(|| format!("writing {output}"))?;
    eprintln!(
        "{input}: kept {kept} of {total} records, {} bytes",
        out.len()
    );
    Ok(())
}
