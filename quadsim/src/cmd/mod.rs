//! The offline subcommands of `quadsim`, one file each.

pub mod contract;
pub mod log;
pub mod replay;
pub mod sim;
pub mod summary;
