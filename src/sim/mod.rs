//! The embedded default vehicle: physics (`physics`), the ArduCopter-faithful flight controller
//! (`fc`), and `SimVehicle`, which closes the loop. Deterministic for a seed. docs/sim.md.

pub mod failure;
pub mod fc;
pub mod physics;
pub mod rigid_body;
pub mod rng;
pub mod trajectory;
pub mod vehicle_loop;
pub mod wind;

pub use failure::{FailureEvent, FailureKind, FailureScript};
pub use physics::{ImuConfig, Sim, SimConfig, SimSensors, SimTruth};
pub use rigid_body::BodyState;
pub use trajectory::Trajectory;
pub use vehicle_loop::{FlightPhase, SimError, SimVehicle, SimVehicleConfig, Telemetry};
pub use wind::WindConfig;
