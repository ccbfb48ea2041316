//! `nfft run`: the bridge's tokio tasks and the synchronous pipeline they drive.
//! Data flows one way: link → telemetry → estimator → allocation → uplink, through bounded
//! channels and watches.

pub mod announce;
pub mod bridge;
pub mod estimate_log;
pub mod estimate_plots;
pub mod events;
pub mod link_summary;
pub mod pipeline;
pub mod reboot_watch;
pub mod replay;
pub mod startup;
pub mod uncontrollable;
pub mod uplink_clock;
pub mod washout;

pub use pipeline::{MixerCommand, Pipeline, PipelineConfig, PipelineError};
pub use startup::{
    connect_and_check, wait_set_up, ConnectedVehicle, ReadyStep, SetUp, StartupConfig, StartupError,
};
