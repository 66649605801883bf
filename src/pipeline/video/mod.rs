//! Video files in and out through FFmpeg: `decode` streams a video's frames one at a time, `encode`
//! writes frames as an H.264 MP4. Both drive Debian's `ffmpeg` binary over pipes (through the
//! `ffmpeg-sidecar` crate), so the library builds without FFmpeg's headers and only video work
//! needs `ffmpeg` on the PATH.

pub mod decode;
pub mod encode;

pub use decode::{VideoInfo, VideoRange, VideoReader};
pub use encode::VideoWriter;

use crate::setting::{number, Setting, Worded, Words};
use std::ffi::OsString;
use std::fmt;
use std::path::{Path, PathBuf};

/// File extensions taken as video when a path's kind must be told from its name.
pub const VIDEO_EXTENSIONS: &[&str] = &["mp4", "m4v", "mov", "mkv", "webm", "avi", "mpg", "mpeg", "ts", "mts"];

/// Why a video could not be read or written; every message names the file.
#[derive(Debug, thiserror::Error)]
pub enum VideoError {
    #[error("{}: cannot run ffmpeg ({source}); video needs FFmpeg's `ffmpeg` program on the PATH (Debian: apt-get install ffmpeg)", path.display())]
    NoFfmpeg { path: PathBuf, source: std::io::Error },
    #[error("{}: cannot read: {source}", path.display())]
    Open { path: PathBuf, source: std::io::Error },
    #[error("{}: not a readable video (corrupt, truncated or not a video file): {message}", path.display())]
    Unreadable { path: PathBuf, message: String },
    #[error("{}: no video stream to decode (its streams: {streams})", path.display())]
    NoVideoStream { path: PathBuf, streams: String },
    #[error("{}", self.in_words(Words::Rust))]
    NoFrameRate { path: PathBuf },
    #[error("{}: decoding failed after {frames} frame(s) (truncated or corrupt): {message}", path.display())]
    Corrupt { path: PathBuf, frames: usize, message: String },
    #[error("{}: no frames in {range}", path.display())]
    NoFrames { path: PathBuf, range: String },
    #[error("{}: frame {index} is {width}x{height}, the video's first frame {first_width}x{first_height}", path.display())]
    FrameSize { path: PathBuf, index: usize, width: usize, height: usize, first_width: usize, first_height: usize },
    #[error("{}: writing the video failed: {message}", path.display())]
    Encode { path: PathBuf, message: String },
    #[error("{}", self.in_words(Words::Rust))]
    Start { start: f64 },
    #[error("{}", self.in_words(Words::Rust))]
    End { start: f64, end: f64 },
    #[error("{}", self.in_words(Words::Rust))]
    Every,
    #[error(transparent)]
    Write(#[from] crate::pipeline::output::WriteError),
}

impl Worded for VideoError {
    fn write_in(&self, words: Words, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            VideoError::NoFrameRate { path } => {
                write!(f, "{}: the video stream states no frame rate; give {}", path.display(), Setting::Fps.word(words))
            }
            VideoError::Start { start } => write!(f, "{}: expected seconds, 0 or more", Setting::Start.given(words, number(*start))),
            VideoError::End { start, end } => write!(
                f,
                "{}: expected seconds after {}",
                Setting::End.given(words, number(*end)),
                Setting::Start.given(words, number(*start))
            ),
            VideoError::Every => write!(f, "{}: expected 1 or more (1 keeps every frame)", Setting::Every.given(words, 0)),
            other => fmt::Display::fmt(other, f),
        }
    }
}

/// `path` as an argument of FFmpeg, for every file it reads or writes: absolute and behind the
/// `file:` protocol, so nothing in a file's name is taken as an option (`-y.mp4`, `-v20/env.mp4`),
/// a protocol (`concat:a.mp4`, `http://host/x.mp4` beside a folder `http:`) or a device, and a colon
/// in a name (`a:b.mp4`) is the name's.
fn ffmpeg_file(path: &Path) -> Result<OsString, VideoError> {
    let absolute = std::path::absolute(path).map_err(|source| VideoError::Open { path: path.to_path_buf(), source })?;
    let mut arg = OsString::from("file:");
    arg.push(absolute);
    Ok(arg)
}

/// The text of an FFmpeg log line without its `[demuxer @ 0x..]` and `[error]` prefixes.
fn log_text(line: &str) -> String {
    let mut rest = line.trim();
    while rest.starts_with('[') {
        match rest.find("] ") {
            Some(end) => rest = rest[end + 2..].trim_start(),
            None => break,
        }
    }
    rest.to_string()
}

/// FFmpeg's error lines as one message: the first few, then how many more.
fn summarise(errors: &[String]) -> String {
    const SHOWN: usize = 3;
    let mut message = errors.iter().take(SHOWN).map(String::as_str).collect::<Vec<_>>().join("; ");
    if errors.len() > SHOWN {
        message += &format!("; and {} more", errors.len() - SHOWN);
    }
    message
}

#[cfg(test)]
mod tests {
    #[test]
    fn log_prefixes_are_dropped() {
        assert_eq!(super::log_text("[mov,mp4,m4a @ 0x55d] [error] moov atom not found\n"), "moov atom not found");
        assert_eq!(super::log_text("[fatal] Stream map '0:v:0' matches no streams."), "Stream map '0:v:0' matches no streams.");
    }
}
