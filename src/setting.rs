//! Which setting or input an error is about, named in the words of the front end that was given it:
//! the CLI says `--steps 0`, the C ABI `options.steps = 0`, Python `steps=0`.
//!
//! Errors carry a [`Setting`] (an enum, never a flag string) and render it when their message is
//! made. A front end makes its messages inside [`FrontEnd::words`]; outside it, on any thread, the
//! CLI's words are used. The wording is scoped to the thread and the call, like a locale, so one
//! error type serves every front end and no message is rewritten after the fact.

use std::cell::Cell;
use std::fmt;

/// A front end: whose words a message uses.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum FrontEnd {
    #[default]
    Cli,
    C,
    Python,
}

thread_local! {
    static SPEAKING: Cell<FrontEnd> = const { Cell::new(FrontEnd::Cli) };
}

impl FrontEnd {
    /// Runs `f` (which makes messages: `to_string`, `format!`) with this front end's words.
    pub fn words<T>(self, f: impl FnOnce() -> T) -> T {
        let before = SPEAKING.with(|s| s.replace(self));
        // Restored on unwind too: a panic inside must not leave the thread speaking C.
        struct Restore(FrontEnd);
        impl Drop for Restore {
            fn drop(&mut self) {
                SPEAKING.with(|s| s.set(self.0));
            }
        }
        let _restore = Restore(before);
        f()
    }

    /// The front end whose words messages made now use.
    pub fn speaking() -> FrontEnd {
        SPEAKING.with(Cell::get)
    }
}

/// A setting, or an input a call was given, that a message names.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Setting {
    Inpainter,
    Weights,
    Config,
    Segmenter,
    Precision,
    /// How kernel schedules are picked (`gpu::SchedulePolicy`).
    Schedules,
    /// The seconds a tuning phase may spend timing (`vidm tune`; `tune:SECONDS` elsewhere).
    TuneBudget,
    /// A frame size the segmenter is warmed up (and tuned) on (`vidm tune --frame-size`).
    WarmUpFrame,
    Steps,
    Eta,
    Batch,
    Fps,
    /// The temporal and LDM baselines' frame side.
    Size,
    Dilation,
    DotRadius,
    FullFrame,
    /// The segmenter's pre-processing side, as `vidm factor` and the bindings take it.
    SegmenterSize,
    /// The same as `vidm segment` takes it (its `--size`).
    SegmentCommandSize,
    AgentClass,
    /// The frames of a call or a clip folder.
    Frames,
    /// The bytes between an image's rows.
    Stride,
    /// The synthetic demo clip's length.
    DemoFrames,
    /// A model config's resolution (no front end sets it: the config file does).
    ConfigResolution,
    /// A video's first second (`--start`), last (`--end`) and frame step (`--every`).
    Start,
    End,
    Every,
}

impl Setting {
    /// The setting's name in `front`'s words.
    pub fn word(self, front: FrontEnd) -> &'static str {
        use Setting::*;
        let (cli, c, python) = match self {
            Inpainter => ("--inpainter", "options.inpainter", "inpainter"),
            Weights => ("--weights", "options.weights", "weights"),
            Config => ("--config", "options.config", "config"),
            Segmenter => ("--segmenter", "options.segmenter", "segmenter"),
            Precision => ("--precision", "options.precision", "precision"),
            Schedules => ("--schedules", "options.schedules", "schedules"),
            TuneBudget => ("--tune-budget", "options.schedules", "schedules"),
            WarmUpFrame => ("--frame-size", "the warm-up frame", "the warm-up frame"),
            Steps => ("--steps", "options.steps", "steps"),
            Eta => ("--eta", "options.eta", "eta"),
            Batch => ("--batch", "options.batch", "batch"),
            Fps => ("--fps", "fps", "fps"),
            Size => ("--size", "options.size", "size"),
            Dilation => ("--dilation", "options.dilation", "dilation"),
            DotRadius => ("--dot-radius", "options.dot_radius", "dot_radius"),
            FullFrame => ("--full-frame", "options.full_frame", "full_frame"),
            SegmenterSize => ("--seg-size", "options.seg_size", "seg_size"),
            SegmentCommandSize => ("--size", "options.seg_size", "seg_size"),
            AgentClass => ("--agent-class", "options.agent_classes", "agent_class"),
            Frames => ("--frames", "count", "frames"),
            Stride => ("row stride", "stride_bytes", "row stride"),
            DemoFrames => ("--frames", "count", "frames"),
            ConfigResolution => ("--config resolution", "the config's resolution", "the config's resolution"),
            Start => ("--start", "start", "start"),
            End => ("--end", "end", "end"),
            Every => ("--every", "every", "every"),
        };
        match front {
            FrontEnd::Cli => cli,
            FrontEnd::C => c,
            FrontEnd::Python => python,
        }
    }

    /// The setting given `value`, as the speaking front end writes it: `--steps 0`,
    /// `options.steps = 0`, `steps=0`.
    pub fn given(self, value: impl fmt::Display) -> String {
        let front = FrontEnd::speaking();
        let word = self.word(front);
        match front {
            FrontEnd::Cli => format!("{word} {value}"),
            FrontEnd::C if word.starts_with("options.") => format!("{word} = {value}"),
            FrontEnd::Python if !word.contains(' ') => format!("{word}={value}"),
            _ => format!("{word} {value}"),
        }
    }
}

/// The name alone, in the speaking front end's words.
impl fmt::Display for Setting {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.word(FrontEnd::speaking()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_front_end_names_a_setting_its_own_way() {
        assert_eq!(Setting::Steps.given(0), "--steps 0");
        assert_eq!(FrontEnd::C.words(|| Setting::Steps.given(0)), "options.steps = 0");
        assert_eq!(FrontEnd::Python.words(|| Setting::Steps.given(0)), "steps=0");
        assert_eq!(FrontEnd::Python.words(|| Setting::SegmenterSize.to_string()), "seg_size");
        assert_eq!(Setting::Steps.to_string(), "--steps", "the CLI's words again after the scope");
    }

    #[test]
    fn the_words_are_restored_after_a_panic() {
        let caught = std::panic::catch_unwind(|| FrontEnd::C.words(|| panic!("inside")));
        assert!(caught.is_err());
        assert_eq!(FrontEnd::speaking(), FrontEnd::Cli);
    }
}
