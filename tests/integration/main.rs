//! The integration tests, one binary (the library linked once): a module per area, the helpers
//! in `common`. `cargo test --release --test integration -- vidm_cli::` runs one area.

mod common;

mod architecture;
mod checkpoint;
mod convert;
mod deeplab;
mod factor;
mod factor_cli;
mod fixture_f16;
mod fixture_ldm;
mod fixture_tiny;
mod full_frame;
mod full_size;
mod hostile;
mod jpeg_decode;
mod ldm_cli;
mod shaders;
mod video;
mod vidm_cli;
