//! A video's frames, one at a time: `ffmpeg` decodes the first video stream to raw RGB (or grey,
//! for masks) on its stdout, and `ffmpeg-sidecar` hands each frame over a rendezvous channel, so
//! about one frame is in flight however long the video. Any error FFmpeg logs while decoding
//! (a truncated file's "partial file", a corrupt packet) fails the read: no frame is made up.

use super::{ffmpeg_file, log_text, summarise, VideoError};
use crate::pipeline::image::{Rgb8, CHANNELS};
use ffmpeg_sidecar::child::FfmpegChild;
use ffmpeg_sidecar::command::FfmpegCommand;
use ffmpeg_sidecar::event::{FfmpegEvent, LogLevel, OutputVideoFrame, Stream};
use ffmpeg_sidecar::iter::FfmpegIterator;
use std::path::{Path, PathBuf};

/// Which frames of a video: those from `start` to `end` seconds (the end of the video when None),
/// then every `every`-th of them, starting with the first.
#[derive(Clone, Debug, PartialEq)]
pub struct VideoRange {
    pub start: f64,
    pub end: Option<f64>,
    pub every: usize,
}

impl Default for VideoRange {
    fn default() -> Self {
        VideoRange { start: 0.0, end: None, every: 1 }
    }
}

impl VideoRange {
    /// `start` >= 0, `end` after it, `every` >= 1; the error names the flag.
    pub fn check(&self) -> Result<(), VideoError> {
        if !(self.start.is_finite() && self.start >= 0.0) {
            return Err(VideoError::Start { start: self.start });
        }
        if let Some(end) = self.end.filter(|&e| !(e.is_finite() && e > self.start)) {
            return Err(VideoError::End { start: self.start, end });
        }
        if self.every == 0 {
            return Err(VideoError::Every);
        }
        Ok(())
    }

    /// The frame rate of the kept frames of a video at `fps`.
    pub fn kept_fps(&self, fps: f64) -> f64 {
        fps / self.every as f64
    }

    fn describe(&self) -> String {
        match self.end {
            Some(end) => format!("{} s to {end} s", self.start),
            None => format!("{} s to the end", self.start),
        }
    }
}

/// What the container says of its first video stream.
#[derive(Clone, Debug, PartialEq)]
pub struct VideoInfo {
    /// The decoded frames' size (after any rotation the container asks for).
    pub width: usize,
    pub height: usize,
    /// Frames per second (the stream's average rate).
    pub fps: f64,
    /// The codec, e.g. `h264`.
    pub codec: String,
}

/// An open video, read frame by frame with [`VideoReader::next_frame`].
pub struct VideoReader {
    path: PathBuf,
    child: FfmpegChild,
    events: FfmpegIterator,
    info: VideoInfo,
    grey: bool,
    every: usize,
    /// Frames decoded so far, kept or not.
    decoded: usize,
    /// The first frame, read while opening (for its size).
    first: Option<Rgb8>,
    finished: bool,
}

/// A stream's kind and codec for messages: `audio (aac)`.
fn stream_kind(s: &Stream) -> String {
    let kind = if s.is_video() {
        "video"
    } else if s.is_audio() {
        "audio"
    } else if s.is_subtitle() {
        "subtitle"
    } else {
        "data"
    };
    format!("{kind} ({})", s.format)
}

impl VideoReader {
    /// Starts decoding `range` of `path`'s first video stream: RGB frames, or grey ones replicated to
    /// three channels (`grey`, for a masks video: as a grey PNG mask loads). Reads the first frame,
    /// so a file with no decodable video fails here.
    pub fn open(path: &Path, range: &VideoRange, grey: bool) -> Result<VideoReader, VideoError> {
        range.check()?;
        // A missing or unreadable file is named here, before FFmpeg runs.
        std::fs::File::open(path).map_err(|source| VideoError::Open { path: path.to_path_buf(), source })?;
        let input = ffmpeg_file(path)?;
        let mut command = FfmpegCommand::new();
        command.hide_banner().arg("-nostdin");
        // Both as input options: the frames with start <= time < end, timed as the file times them.
        if range.start > 0.0 {
            command.args(["-ss", &range.start.to_string()]);
        }
        if let Some(end) = range.end {
            command.args(["-to", &end.to_string()]);
        }
        // Only the file protocol: a container naming other resources (a playlist's URLs) opens none.
        command.args(["-protocol_whitelist", "file"]).input(input);
        command.args(["-map", "0:v:0", "-f", "rawvideo", "-pix_fmt", if grey { "gray" } else { "rgb24" }, "-"]);
        let mut child = command.spawn().map_err(|source| VideoError::NoFfmpeg { path: path.to_path_buf(), source })?;
        let events = child.iter().map_err(|e| VideoError::Unreadable { path: path.to_path_buf(), message: e.to_string() })?;
        let info = VideoInfo { width: 0, height: 0, fps: 0.0, codec: String::new() };
        let mut reader = VideoReader {
            path: path.to_path_buf(),
            child,
            events,
            info,
            grey,
            every: range.every,
            decoded: 0,
            first: None,
            finished: false,
        };
        reader.read_first(range)?;
        Ok(reader)
    }

    /// Reads events up to the first frame, learning the streams; without one, says why.
    fn read_first(&mut self, range: &VideoRange) -> Result<(), VideoError> {
        let path = self.path.clone();
        let (mut streams, mut errors) = (Vec::new(), Vec::new());
        loop {
            match self.events.next() {
                Some(FfmpegEvent::ParsedInputStream(s)) if s.parent_index == 0 => streams.push(s),
                Some(FfmpegEvent::Log(LogLevel::Error | LogLevel::Fatal, line)) | Some(FfmpegEvent::Error(line)) => {
                    errors.push(log_text(&line))
                }
                Some(FfmpegEvent::OutputFrame(frame)) => {
                    if !errors.is_empty() {
                        return Err(VideoError::Corrupt { path, frames: 0, message: summarise(&errors) });
                    }
                    let video = streams.iter().find(|s| s.is_video()).and_then(|s| s.video_data().map(|v| (s.format.clone(), v.fps)));
                    let (codec, fps) = video.unwrap_or_default();
                    if !(fps.is_finite() && fps > 0.0) {
                        return Err(VideoError::NoFrameRate { path });
                    }
                    self.info = VideoInfo { width: frame.width as usize, height: frame.height as usize, fps: f64::from(fps), codec };
                    self.first = Some(self.to_rgb(frame)?);
                    return Ok(());
                }
                Some(_) => {}
                None => break,
            }
        }
        self.finished = true;
        let status = self.child.wait().map_err(|e| VideoError::Unreadable { path: path.clone(), message: e.to_string() })?;
        if !streams.is_empty() && !streams.iter().any(|s| s.is_video()) {
            let streams = streams.iter().map(stream_kind).collect::<Vec<_>>().join(", ");
            return Err(VideoError::NoVideoStream { path, streams });
        }
        if !errors.is_empty() || !status.success() {
            let message = if errors.is_empty() { format!("ffmpeg exited with {status}") } else { summarise(&errors) };
            return Err(VideoError::Unreadable { path, message });
        }
        Err(VideoError::NoFrames { path, range: range.describe() })
    }

    /// Waits for `ffmpeg` to exit after the last frame; a failure is [`VideoError::Corrupt`].
    fn wait_for_exit(&mut self) -> Result<(), VideoError> {
        self.finished = true;
        let (path, frames) = (self.path.clone(), self.decoded);
        let status = self.child.wait().map_err(|e| VideoError::Corrupt { path: path.clone(), frames, message: e.to_string() })?;
        if status.success() {
            return Ok(());
        }
        Err(VideoError::Corrupt { path, frames, message: format!("ffmpeg exited with {status}") })
    }

    fn to_rgb(&self, frame: OutputVideoFrame) -> Result<Rgb8, VideoError> {
        let (width, height) = (frame.width as usize, frame.height as usize);
        let index = self.decoded;
        let opened = self.info.width > 0;
        if opened && (width, height) != (self.info.width, self.info.height) {
            let (first_width, first_height) = (self.info.width, self.info.height);
            return Err(VideoError::FrameSize { path: self.path.clone(), index, width, height, first_width, first_height });
        }
        let data = if self.grey { frame.data.into_iter().flat_map(|v| [v; CHANNELS]).collect() } else { frame.data };
        if data.len() != width * height * CHANNELS {
            let message = format!("frame {index}: {} bytes for {width}x{height}", data.len());
            return Err(VideoError::Corrupt { path: self.path.clone(), frames: index, message });
        }
        Ok(Rgb8 { width, height, data })
    }

    pub fn info(&self) -> &VideoInfo {
        &self.info
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Frames decoded so far, kept by `every` or not.
    pub fn decoded(&self) -> usize {
        self.decoded
    }

    /// The next kept frame with its index among the range's decoded frames (before `every`), or
    /// None after the last; an error FFmpeg reports on the way fails the read.
    pub fn next_frame(&mut self) -> Result<Option<(usize, Rgb8)>, VideoError> {
        loop {
            let frame = match self.first.take() {
                Some(first) => Some(first),
                None => self.next_decoded()?,
            };
            let Some(frame) = frame else { return Ok(None) };
            let index = self.decoded;
            self.decoded += 1;
            if index.is_multiple_of(self.every) {
                return Ok(Some((index, frame)));
            }
        }
    }

    fn next_decoded(&mut self) -> Result<Option<Rgb8>, VideoError> {
        if self.finished {
            return Ok(None);
        }
        loop {
            match self.events.next() {
                Some(FfmpegEvent::OutputFrame(frame)) => return self.to_rgb(frame).map(Some),
                Some(FfmpegEvent::Log(LogLevel::Error | LogLevel::Fatal, line)) | Some(FfmpegEvent::Error(line)) => {
                    // Killed, not waited for: it may be blocked writing the next frame.
                    let _ = self.child.kill();
                    let _ = self.child.wait();
                    self.finished = true;
                    return Err(VideoError::Corrupt { path: self.path.clone(), frames: self.decoded, message: log_text(&line) });
                }
                Some(_) => {}
                None => {
                    self.wait_for_exit()?;
                    return Ok(None);
                }
            }
        }
    }
}

impl Drop for VideoReader {
    /// Stops a decoder that is not finished (a read given up part way).
    fn drop(&mut self) {
        if !self.finished {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}
