//! The DDIM sampler: schedule, step scalars, the seedable noise source and the loop.

pub mod ddim;
pub mod schedule;

pub use ddim::{DdimSampler, NoiseInput, SamplerError};
pub use schedule::{linear_alphas_cumprod, DdimSchedule, DdimScheduleError, StepScalars};
