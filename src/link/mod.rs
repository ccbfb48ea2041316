//! MAVLink links to the flight controller, and the logs of what crossed them.

pub mod tlog;
