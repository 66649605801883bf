//! A command's failure: the library's errors worded once, here, in the CLI's words (`--steps 0`).

use std::fmt;
use vidm::setting::{Worded, Words};

#[derive(Debug)]
pub struct Failure(String);

impl fmt::Display for Failure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

/// The library's errors, each rendered in the CLI's words (an error type missing here does not
/// compile, so none reaches the user in the Rust API's words).
macro_rules! worded {
    ($($error:ty),* $(,)?) => {$(
        impl From<$error> for Failure {
            fn from(e: $error) -> Failure {
                Failure(e.render(Words::Cli))
            }
        }
    )*};
}

worded!(
    vidm::bench::BenchError,
    vidm::limits::LimitError,
    vidm::pipeline::bundled::BundledError,
    vidm::pipeline::clip::ClipError,
    vidm::pipeline::convert::ConvertError,
    vidm::pipeline::engine::EngineError,
    vidm::pipeline::eval::EvalError,
    vidm::pipeline::factor::FactorError,
    vidm::pipeline::factor::settings::SettingsError,
    vidm::pipeline::inpaint::InpaintJobError,
    vidm::pipeline::run_files::OverlapError,
    vidm::pipeline::segment::SegmentError,
    vidm::pipeline::video::VideoError,
);

/// Errors that name no setting: their own message.
macro_rules! plain {
    ($($error:ty),* $(,)?) => {$(
        impl From<$error> for Failure {
            fn from(e: $error) -> Failure {
                Failure(e.to_string())
            }
        }
    )*};
}

plain!(
    String,
    &str,
    std::io::Error,
    vidm::gpu::GpuError,
    vidm::model::config::ConfigError,
    vidm::model::weights::WeightsError,
    vidm::pipeline::factor::batch::ManifestError,
    vidm::pipeline::output::WriteError,
);
