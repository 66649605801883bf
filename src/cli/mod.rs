//! The binary's helpers: the subcommands, shared argument groups and the progress display.

pub mod args;
pub mod commands;
pub mod progress;
