//! MAVLink links: connection strings, transports, framing, the link task (heartbeat out,
//! heartbeat watchdog, reconnect with backoff), which sources are the vehicle, the .tlog
//! writer and the PARAM client.
//!
//! The mavlink crate is used for its dialect and frame layout only; everything the rest of the
//! program sees is our own [`LinkHandle`], so the crate's coming async redesign stays here.

pub mod actor;
pub mod address;
pub mod frame;
pub mod messages;
pub mod params;
pub mod preflight;
pub mod source;
pub mod tlog;
pub mod tlog_writer;
pub mod transport;

pub use actor::{
    prepare, spawn, Inbound, LinkConfig, LinkError, LinkHandle, LinkState, LinkStatus, PendingLink,
};
pub use address::{AddressError, LinkAddress};
pub use frame::{Frame, FrameCounters, FrameDecoder, FrameEncoder, Signing};
pub use params::{read_params, ParamReadout, ParamTarget};
pub use preflight::{OutputParams, PreflightError, PreflightFailure, VehicleRequirements};
