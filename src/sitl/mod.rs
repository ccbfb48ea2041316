//! `nfft sim`'s MAVLink endpoint: the embedded vehicle, answering as ArduPilot SITL does.

pub mod autopilot;
pub mod embedded;
pub mod endpoint;
pub mod runner;

pub use autopilot::{Autopilot, CopterMode, GuidedTarget, VehicleSnapshot};
pub use endpoint::{Handled, SitlEndpoint};
