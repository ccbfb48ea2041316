//! The subcommands: each parses its arguments and calls into the library.

pub mod assets;
pub mod demo;
pub mod evaluate;
pub mod inject;
pub mod link_args;
pub mod record;
pub mod replay;
pub mod run;
pub mod sim;
pub mod train;
