//! The DDIM sampler: schedule, step scalars and the seedable noise source.

pub mod noise;
pub mod schedule;

pub use schedule::{linear_alphas_cumprod, DdimSchedule, StepScalars};
