//! `cargo bench`: the short (CI-sized) `vidm bench`; `vidm bench` runs the full one.

fn main() {
    // cargo passes `--bench` (and any filter); the short run takes no arguments.
    let opts = vidm::bench::BenchOptions { short: true, ..Default::default() };
    if let Err(e) = vidm::bench::main(&opts) {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
