//! The link options every subcommand that talks to a flight controller shares
//! (`#[command(flatten)]` them), turned into a `LinkConfig` and a `TelemetryConfig`.

use std::path::PathBuf;
use std::time::Duration;

use clap::Args;

use crate::link::{AddressError, LinkAddress, LinkConfig, Signing};
use crate::telemetry::{interval_us, streams::StreamError, TelemetryConfig};

#[derive(Debug, thiserror::Error)]
pub enum LinkArgsError {
    #[error("--connect: {0}")]
    Address(#[from] AddressError),
    #[error("--rate-hz: {0}")]
    Rate(#[from] StreamError),
    #[error("--signing-key: expected 64 hex digits (32 bytes), got {got} characters")]
    SigningKey { got: usize },
    #[error("--heartbeat-timeout-s {0}: expected a time of more than 0 s")]
    HeartbeatTimeout(f64),
    #[error("--signing-passphrase and --signing-key both given: choose one")]
    TwoKeys,
}

#[derive(Args, Debug, Clone)]
pub struct LinkArgs {
    /// Where the flight controller is: serial:/dev/ttyACM0:921600, udpin:0.0.0.0:14550,
    /// udpout:HOST:PORT or tcp:HOST:PORT.
    #[arg(long, default_value = "udpin:0.0.0.0:14550")]
    pub connect: String,
    /// Our MAVLink system id (a companion shares the vehicle's).
    #[arg(long, allow_hyphen_values = true, default_value_t = 1, value_parser = crate::cli::validate::mavlink_id)]
    pub sysid: u8,
    /// Our MAVLink component id (191: MAV_COMP_ID_ONBOARD_COMPUTER).
    #[arg(long, allow_hyphen_values = true, default_value_t = 191, value_parser = crate::cli::validate::mavlink_id)]
    pub compid: u8,
    /// The vehicle's system id; other systems are ignored (and counted).
    #[arg(long, allow_hyphen_values = true, default_value_t = 1, value_parser = crate::cli::validate::mavlink_id)]
    pub target_system: u8,
    /// Telemetry rate to request for each stream, Hz (ArduPilot's ceiling is 333).
    #[arg(long, allow_hyphen_values = true, default_value_t = 200.0, value_parser = crate::cli::validate::f64_above(0.0, crate::telemetry::streams::MAX_RATE_HZ + 0.01))]
    pub rate_hz: f64,
    /// Write the link's traffic to this .tlog (MAVProxy's format).
    #[arg(long)]
    pub tlog: Option<PathBuf>,
    /// MAVLink 2 signing with the key MAVProxy's `signing setup PASSPHRASE` derives.
    #[arg(long)]
    pub signing_passphrase: Option<String>,
    /// MAVLink 2 signing with this key (64 hex digits).
    #[arg(long)]
    pub signing_key: Option<String>,
    /// With signing on, also accept unsigned frames.
    #[arg(long)]
    pub allow_unsigned: bool,
    /// Seconds without a vehicle HEARTBEAT before the link counts as lost.
    #[arg(long, allow_hyphen_values = true, default_value_t = 3.0, value_parser = crate::cli::validate::f64_above(0.0, 3600.0))]
    pub heartbeat_timeout_s: f64,
}

impl LinkArgs {
    pub fn link_config(&self) -> Result<LinkConfig, LinkArgsError> {
        let address: LinkAddress = self.connect.parse()?;
        let mut config = LinkConfig::new(address);
        config.system_id = self.sysid;
        config.component_id = self.compid;
        config.target_system = self.target_system;
        config.tlog = self.tlog.clone();
        // Refused when not positive, not silently replaced by the default: a LinkArgs built
        // in code rather than parsed gets the same rule as the command line.
        if !(self.heartbeat_timeout_s.is_finite() && self.heartbeat_timeout_s > 0.0) {
            return Err(LinkArgsError::HeartbeatTimeout(self.heartbeat_timeout_s));
        }
        config.watchdog_timeout = Duration::from_secs_f64(self.heartbeat_timeout_s);
        let key = match (&self.signing_passphrase, &self.signing_key) {
            (Some(_), Some(_)) => return Err(LinkArgsError::TwoKeys),
            (Some(p), None) => Some(Signing::key_from_passphrase(p)),
            (None, Some(hex)) => Some(parse_key(hex)?),
            (None, None) => None,
        };
        config.signing = key.map(|k| Signing::new(k, 0, true, self.allow_unsigned));
        Ok(config)
    }

    pub fn telemetry_config(&self) -> Result<TelemetryConfig, LinkArgsError> {
        interval_us(self.rate_hz)?;
        Ok(TelemetryConfig {
            target_system: self.target_system,
            rate_hz: self.rate_hz,
            ..TelemetryConfig::default()
        })
    }
}

fn parse_key(hex: &str) -> Result<[u8; 32], LinkArgsError> {
    let hex = hex.trim();
    let bad = || LinkArgsError::SigningKey { got: hex.len() };
    if hex.len() != 64 || !hex.is_ascii() {
        return Err(bad());
    }
    let mut key = [0u8; 32];
    for (i, byte) in key.iter_mut().enumerate() {
        *byte = u8::from_str_radix(&hex[2 * i..2 * i + 2], 16).map_err(|_| bad())?;
    }
    Ok(key)
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        link: LinkArgs,
    }

    fn parse(args: &[&str]) -> LinkArgs {
        Cli::parse_from(std::iter::once("nfft").chain(args.iter().copied())).link
    }

    #[test]
    fn defaults_and_flags_reach_the_configs() {
        let a = parse(&[]);
        let c = a.link_config().unwrap();
        assert_eq!(c.address.to_string(), "udpin:0.0.0.0:14550");
        assert_eq!((c.system_id, c.component_id, c.target_system), (1, 191, 1));
        assert!(c.signing.is_none());
        let a = parse(&[
            "--connect",
            "serial:/dev/ttyACM0:921600",
            "--rate-hz",
            "100",
            "--signing-passphrase",
            "secret",
        ]);
        let c = a.link_config().unwrap();
        assert_eq!(c.address.to_string(), "serial:/dev/ttyACM0:921600");
        assert!(c.signing.is_some());
        assert_eq!(a.telemetry_config().unwrap().rate_hz, 100.0);
    }

    #[test]
    fn bad_values_are_refused_with_the_flag_named() {
        let e = parse(&["--connect", "serial:/dev/ttyACM0"])
            .link_config()
            .unwrap_err();
        assert!(e.to_string().starts_with("--connect: "), "{e}");
        let e = Cli::try_parse_from(["nfft", "--rate-hz", "400"])
            .err()
            .unwrap();
        assert!(e.to_string().contains("--rate-hz"), "{e}");
        let a = LinkArgs {
            heartbeat_timeout_s: 0.0,
            ..parse(&[])
        };
        let e = a.link_config().unwrap_err();
        assert!(e.to_string().starts_with("--heartbeat-timeout-s 0"), "{e}");
        let e = parse(&["--signing-key", "abcd"]).link_config().unwrap_err();
        assert!(e.to_string().contains("64 hex digits"), "{e}");
        let key = "00".repeat(31) + "zz";
        assert!(parse(&["--signing-key", &key]).link_config().is_err());
        let key = "0f".repeat(32);
        assert!(parse(&["--signing-key", &key]).link_config().is_ok());
    }
}
