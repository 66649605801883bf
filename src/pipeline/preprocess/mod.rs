//! Pre-processing of frames and masks.

mod load;

pub use load::*;
