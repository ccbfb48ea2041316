//! `nfft run`'s tasks and how they are wired. Data flows one way: link → telemetry →
//! estimator → allocation → uplink, through bounded channels and watches.

pub mod startup;

pub use startup::{connect_and_check, ConnectedVehicle, StartupConfig, StartupError};
