//! The binary's helpers: the subcommands, shared argument groups and the progress display.

pub mod args;
pub mod commands;
pub mod factor;
pub mod failure;
pub mod progress;

use args::Failure;
use std::path::Path;

/// Fails before any work if an output folder or file could not be written.
pub fn check_outputs(dir: Option<&Path>, files: &[Option<&Path>]) -> Result<(), Failure> {
    if let Some(dir) = dir {
        vidm::pipeline::output::check_writable_dir(dir)?;
    }
    files.iter().flatten().try_for_each(|f| vidm::pipeline::output::check_writable(f))?;
    Ok(())
}
