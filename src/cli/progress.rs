//! The one progress display of the CLI: an indicatif bar on a terminal; elsewhere (a log file, a
//! pipe) a plain line every `every` units and at the end, so a long run never looks hung.

use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;
use std::time::Instant;

pub struct Progress {
    bar: ProgressBar,
    label: String,
    unit: &'static str,
    every: usize,
    /// Units done when the last plain line was printed; None on a terminal.
    plain: Option<usize>,
    started: Instant,
}

impl Progress {
    /// A display of `label` counting `unit`s, with a plain line every `every` of them off a terminal.
    pub fn new(label: &str, unit: &'static str, every: usize) -> Progress {
        let terminal = std::io::stderr().is_terminal();
        let bar = if terminal { ProgressBar::new(0) } else { ProgressBar::hidden() };
        bar.set_style(
            ProgressStyle::with_template(&format!("{{msg}} [{{bar:40}}] {{pos}}/{{len}} {unit}, {{elapsed}} (eta {{eta}})"))
                .expect("valid template")
                .progress_chars("=> "),
        );
        bar.set_message(label.to_string());
        Progress { bar, label: label.to_string(), unit, every: every.max(1), plain: (!terminal).then_some(0), started: Instant::now() }
    }

    /// `done` of `total` units.
    pub fn set(&mut self, done: usize, total: usize) {
        self.bar.set_length(total as u64);
        self.bar.set_position(done as u64);
        if let Some(last) = self.plain {
            if done >= last + self.every || (done == total && done != last) {
                eprintln!("{}: {done}/{total} {}, {:.1} s", self.label, self.unit, self.started.elapsed().as_secs_f64());
                self.plain = Some(done);
            }
        }
    }

    /// The bar's caption (on a terminal).
    pub fn message(&self, text: &str) {
        self.bar.set_message(text.to_string());
    }

    /// A line above the bar.
    pub fn println(&self, line: &str) {
        self.bar.suspend(|| eprintln!("{line}"));
    }

    pub fn finish(self) {
        self.bar.finish_and_clear();
    }
}

/// The line each command ends its work with: `N frames in S s (M ms per frame)`.
pub fn print_frame_rate(frames: usize, seconds: f64) {
    eprintln!("{frames} frames in {seconds:.2} s ({:.1} ms per frame)", 1e3 * seconds / frames.max(1) as f64);
}
