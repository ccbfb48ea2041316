//! `nfft run`: the bridge's tokio tasks and the synchronous pipeline they drive.

pub mod bridge;
pub mod pipeline;
pub mod replay;

pub use pipeline::{MixerCommand, Pipeline, PipelineConfig, PipelineError};
