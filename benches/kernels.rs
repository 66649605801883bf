//! `cargo bench`: the short (CI-sized) `vidm bench`; `vidm bench` runs the full one.

use clap::Parser;

fn main() {
    // cargo passes `--bench` (and any filter); the short run takes no arguments.
    let opts = vidm::bench::BenchOptions::parse_from(["kernels", "--short"]);
    if let Err(e) = vidm::bench::main(&opts) {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
