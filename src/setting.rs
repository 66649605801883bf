//! Which setting or input an error is about, named in the words of whoever gave it: the Rust API
//! says `FactorizerSettings::steps = 0`, the CLI `--steps 0`, the C ABI `options.steps = 0`,
//! Python `steps=0`.
//!
//! Errors carry a [`Setting`] and its value as data, never a flag string. Their `Display` is the
//! Rust API's words; each front end renders them once, at its boundary, with
//! [`Worded::render`] and its own [`Words`].

use std::fmt;

/// Whose words a message uses.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Words {
    /// The library's own API: field and argument names (`Display`).
    #[default]
    Rust,
    Cli,
    C,
    Python,
}

/// An error whose message may name settings: written in any front end's words.
///
/// `write_in` writes the message; the default, for messages that name no setting, is `Display`.
/// A type that names a setting, or holds an error that does, writes those variants itself.
pub trait Worded: fmt::Display {
    fn write_in(&self, _words: Words, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Display::fmt(self, f)
    }

    /// The message in `words`.
    fn render(&self, words: Words) -> String {
        InWords(self, words).to_string()
    }

    /// The message in `words`, to format.
    fn in_words(&self, words: Words) -> InWords<'_, Self>
    where
        Self: Sized,
    {
        InWords(self, words)
    }
}

/// A [`Worded`] message in some words, as a `Display`.
pub struct InWords<'a, T: ?Sized>(pub &'a T, pub Words);

impl<T: Worded + ?Sized> fmt::Display for InWords<'_, T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.0.write_in(self.1, f)
    }
}

impl<T: Worded + ?Sized> Worded for Box<T> {
    fn write_in(&self, words: Words, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        (**self).write_in(words, f)
    }
}

impl<T: Worded + ?Sized> Worded for std::sync::Arc<T> {
    fn write_in(&self, words: Words, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        (**self).write_in(words, f)
    }
}

/// A number as people write it: `1e300`, not 301 digits; `0.5`, `30`, `1e-9`.
pub fn number(value: f64) -> String {
    let magnitude = value.abs();
    if value.is_finite() && magnitude != 0.0 && !(1e-4..1e15).contains(&magnitude) {
        format!("{value:e}")
    } else {
        value.to_string()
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
    /// The frame rate a call or a stream is given (its `fps` argument).
    Fps,
    /// The factorizer's frame rate for clips that carry none (`FactorizerSettings::fps`).
    ClipFps,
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
    /// A video given as a clip (`--video`, a manifest's video line).
    Video,
    /// The output videos of a streamed clip (`--out-video`).
    OutVideo,
}

impl Setting {
    /// The setting's name in `words`.
    pub fn word(self, words: Words) -> &'static str {
        use Setting::*;
        let (rust, cli, c, python) = match self {
            Inpainter => ("FactorizerSettings::inpainter", "--inpainter", "options.inpainter", "inpainter"),
            Weights => ("FactorizerSettings::weights", "--weights", "options.weights", "weights"),
            Config => ("FactorizerSettings::config", "--config", "options.config", "config"),
            Segmenter => ("FactorizerSettings::segmenter", "--segmenter", "options.segmenter", "segmenter"),
            Precision => ("FactorizerSettings::precision", "--precision", "options.precision", "precision"),
            Schedules => ("AdapterRequest::schedules", "--schedules", "options.schedules", "schedules"),
            TuneBudget => ("SchedulePolicy::Tune", "--tune-budget", "options.schedules", "schedules"),
            WarmUpFrame => ("the warm-up frame", "--frame-size", "the warm-up frame", "the warm-up frame"),
            Steps => ("FactorizerSettings::steps", "--steps", "options.steps", "steps"),
            Eta => ("FactorizerSettings::eta", "--eta", "options.eta", "eta"),
            Batch => ("FactorizerSettings::batch", "--batch", "options.batch", "batch"),
            Fps => ("fps", "--fps", "fps", "fps"),
            ClipFps => ("FactorizerSettings::fps", "--fps", "options.fps", "fps"),
            Size => ("FactorizerSettings::size", "--size", "options.size", "size"),
            Dilation => ("FactorizerSettings::dilation", "--dilation", "options.dilation", "dilation"),
            DotRadius => ("DotStyle::radius", "--dot-radius", "options.dot_radius", "dot_radius"),
            FullFrame => ("FactorizerSettings::full_frame", "--full-frame", "options.full_frame", "full_frame"),
            SegmenterSize => ("SegmenterSettings::size", "--seg-size", "options.seg_size", "seg_size"),
            SegmentCommandSize => ("SegmenterSettings::size", "--size", "options.seg_size", "seg_size"),
            AgentClass => ("SegmenterSettings::agent_classes", "--agent-class", "options.agent_classes", "agent_class"),
            Frames => ("the frames", "--frames", "count", "frames"),
            Stride => ("stride", "row stride", "stride_bytes", "row stride"),
            DemoFrames => ("frames", "--frames", "count", "frames"),
            ConfigResolution => ("the config's resolution", "--config resolution", "the config's resolution", "the config's resolution"),
            Start => ("VideoRange::start", "--start", "start", "start"),
            End => ("VideoRange::end", "--end", "end", "end"),
            Every => ("VideoRange::every", "--every", "every", "every"),
            Video => ("a video clip", "--video", "a video clip", "a video clip"),
            OutVideo => ("PipelineOptions::out_video", "--out-video", "out_video", "out_video"),
        };
        match words {
            Words::Rust => rust,
            Words::Cli => cli,
            Words::C => c,
            Words::Python => python,
        }
    }

    /// The setting given `value`, in `words`: `FactorizerSettings::steps = 0`, `--steps 0`,
    /// `options.steps = 0`, `steps=0`.
    pub fn given(self, words: Words, value: impl fmt::Display) -> String {
        let word = self.word(words);
        match words {
            Words::Rust if word.contains("::") => format!("{word} = {value}"),
            Words::C if word.starts_with("options.") => format!("{word} = {value}"),
            Words::Python if !word.contains(' ') => format!("{word}={value}"),
            _ => format!("{word} {value}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_front_end_names_a_setting_its_own_way() {
        assert_eq!(Setting::Steps.given(Words::Rust, 0), "FactorizerSettings::steps = 0");
        assert_eq!(Setting::Steps.given(Words::Cli, 0), "--steps 0");
        assert_eq!(Setting::Steps.given(Words::C, 0), "options.steps = 0");
        assert_eq!(Setting::Steps.given(Words::Python, 0), "steps=0");
        assert_eq!(Setting::SegmenterSize.word(Words::Python), "seg_size");
        assert_eq!(Setting::Fps.given(Words::Rust, 0), "fps 0");
    }

    #[test]
    fn numbers_read_as_people_write_them() {
        assert_eq!(number(1e300), "1e300");
        assert_eq!(number(f64::MAX), "1.7976931348623157e308");
        assert_eq!(number(-1e10), "-10000000000");
        assert_eq!(number(1e15), "1e15");
        assert_eq!(number(30.0), "30");
        assert_eq!(number(0.5), "0.5");
        assert_eq!(number(1e-9), "1e-9");
        assert_eq!(number(0.0), "0");
        assert_eq!(number(f64::NAN), "NaN");
        assert_eq!(number(f64::NEG_INFINITY), "-inf");
    }
}
