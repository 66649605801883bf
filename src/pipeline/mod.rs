//! Everything between files and the model, one job per module, imports running one way:
//! `image` (the shared types) <- `preprocess` (load, resize, mask, frame) <- `clip` <- `engine`
//! (request, device chain, report) <- `inpaint` (the `vidm inpaint` job) and `factor` (the
//! factorization front end: inpainters, context, drawing, export, streams, datasets) <- `demo`.
//! `output`, `run_files` (no output on an input), `eval`, `convert` and `bundled` stand beside them.

pub mod bundled;
pub mod cancel;
pub mod capacity;
pub mod clip;
pub mod convert;
pub mod demo;
pub mod engine;
pub mod eval;
pub mod factor;
pub mod image;
pub mod inpaint;
pub mod output;
pub mod pixels;
pub mod plan;
pub mod preprocess;
pub mod run_files;
pub mod segment;
pub mod video;

pub use clip::{Clip, ClipError};
pub use engine::{frame_order, Engine, EngineError, EngineOptions, InpaintRequest, Inpainted, Noise, Precision, RunReport};
