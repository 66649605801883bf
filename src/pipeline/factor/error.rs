//! What can go wrong factorizing: every front end maps these to its own statuses or exceptions.

use super::inpainter::InpaintError;
use crate::pipeline::clip::ClipError;
use crate::pipeline::eval::EvalError;
use crate::pipeline::image::ImageShapeError;
use crate::pipeline::output::WriteError;
use crate::setting::{Setting, Worded, Words};
use std::fmt;

#[derive(Debug, thiserror::Error)]
pub enum FactorError {
    #[error(transparent)]
    Clip(#[from] ClipError),
    #[error(transparent)]
    Inpaint(#[from] InpaintError),
    #[error(transparent)]
    Write(#[from] WriteError),
    #[error(transparent)]
    Overlap(#[from] crate::pipeline::run_files::OverlapError),
    #[error(transparent)]
    Limit(#[from] crate::limits::LimitError),
    #[error(transparent)]
    Eval(#[from] EvalError),
    #[error("the {what}: {source}")]
    Image { what: &'static str, source: ImageShapeError },
    #[error("the frame is {frame_width}x{frame_height} and its mask {mask_width}x{mask_height}: they must share a non-empty size")]
    SizeMismatch { frame_width: usize, frame_height: usize, mask_width: usize, mask_height: usize },
    #[error(
        "masks given to a factorizer with a segmenter: give the frames alone (the segmenter makes their masks), or drop the segmenter"
    )]
    MasksAndSegmenter,
    #[error("{}", self.in_words(Words::Rust))]
    NoSegmenter,
    #[error(transparent)]
    Pixels(#[from] crate::pipeline::pixels::PixelError),
    #[error("{}", self.in_words(Words::Rust))]
    NoFrames,
    /// The copies of a call's images would not fit in the machine's memory.
    #[error(transparent)]
    InputsTooLarge(crate::limits::LimitError),
    #[error("a stream push takes one frame, got {given}")]
    StreamTakesOne { given: usize },
    #[error("{names} names, {frames} frames and {masks} masks: they must pair up")]
    Pairing { names: usize, frames: usize, masks: usize },
    /// The segmenter could not make a frame's mask.
    #[error(transparent)]
    Segment(#[from] Box<crate::pipeline::segment::SegmentError>),
    /// A frame's problem, named by its frame.
    #[error("{}", self.in_words(Words::Rust))]
    Frame { name: String, source: Box<FactorError> },
    #[error("{}", self.in_words(Words::Rust))]
    StreamFrame { index: usize, source: Box<FactorError> },
    /// `place` is the frames folder, or "the clip" for frames from memory.
    #[error("{place}: {count} frame(s) ({frames}); the model needs at least {need} ({} context frames + the target)", need - 1)]
    TooFewFrames { place: String, count: usize, frames: String, need: usize },
    #[error("target frame {target}: the clip has {frames} frames")]
    Target { target: usize, frames: usize },
    #[error("frame {frame} is {width}x{height}, the inpainter takes {size}x{size}")]
    FrameSize { frame: usize, width: usize, height: usize, size: usize },
    #[error("frame order {order:?}: needs {per_sample} indices into the {frames} frames")]
    Order { order: Vec<usize>, per_sample: usize, frames: usize },
    #[error("the {0} inpainter returned too few frames")]
    TooFewResults(&'static str),
    /// Full-frame windows pair up across a sample's frames only when the frames share a size.
    #[error("{}", self.in_words(Words::Rust))]
    FrameSizes { frame: usize, width: usize, height: usize, first: usize, first_width: usize, first_height: usize },
    #[error("{}", self.in_words(Words::Rust))]
    StreamFullFrame,
    #[error("{}", self.in_words(Words::Rust))]
    WholeFramesFromFolders(String),
    #[error("{}", self.in_words(Words::Rust))]
    PipelineFullFrame(String),
    #[error("{}", self.in_words(Words::Rust))]
    WholeFrameVideoOptions,
    #[error(transparent)]
    Video(Box<crate::pipeline::video::VideoError>),
    #[error("{}", self.in_words(Words::Rust))]
    NoMasks(String),
    #[error("{masks}: the masks end before frame {frame} of {video} (one mask per decoded frame of the range)")]
    MasksShort { masks: String, video: String, frame: usize },
    #[error("{masks}: more masks than the {frames} decoded frames of {video}")]
    MasksLong { masks: String, video: String, frames: usize },
}

impl Worded for FactorError {
    fn write_in(&self, words: Words, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        use FactorError::*;
        let whole = Setting::FullFrame.word(words);
        let segmenter = Setting::Segmenter.word(words);
        match self {
            Clip(e) => e.write_in(words, f),
            Inpaint(e) => e.write_in(words, f),
            Overlap(e) => e.write_in(words, f),
            Limit(e) | InputsTooLarge(e) => e.write_in(words, f),
            Eval(e) => e.write_in(words, f),
            Pixels(e) => e.write_in(words, f),
            Segment(e) => e.write_in(words, f),
            Video(e) => e.write_in(words, f),
            NoSegmenter => write!(f, "no masks and no segmenter: give each frame's mask, or set {segmenter} to segment the frames"),
            NoFrames => write!(f, "{} is 0: give the clip's frames", Setting::Frames.word(words)),
            Frame { name, source } => write!(f, "{name}: {}", source.in_words(words)),
            StreamFrame { index, source } => write!(f, "stream frame {index}: {}", source.in_words(words)),
            FrameSizes { frame, width, height, first, first_width, first_height } => write!(
                f,
                "frame {frame} is {width}x{height}, frame {first} {first_width}x{first_height}: whole frames ({whole}) must share a size"
            ),
            StreamFullFrame => write!(f, "a stream takes the centre crop of each frame; whole frames ({whole}) are for clips"),
            WholeFramesFromFolders(place) => write!(
                f,
                "{place}: whole frames ({whole}) are read from frame folders, not videos ({}, a manifest's video line); \
                 extract the frames to a folder (ffmpeg -i VIDEO DIR/%06d.png) and give that folder",
                Setting::Video.word(words)
            ),
            PipelineFullFrame(place) => {
                write!(f, "{place}: the pipeline streams each frame's centre crop; whole frames ({whole}) are factorized clip by clip")
            }
            WholeFrameVideoOptions => write!(
                f,
                "{}, {}, {} and {} are for streamed videos; whole frames ({whole}) are read from frame folders and written as PNGs",
                Setting::OutVideo.word(words),
                Setting::Start.word(words),
                Setting::End.word(words),
                Setting::Every.word(words)
            ),
            NoMasks(place) => {
                write!(f, "{place}: no masks and no segmenter: give a mask folder or masks video, or set {segmenter} to segment the frames")
            }
            other => fmt::Display::fmt(other, f),
        }
    }
}

/// Whose fault an error is, as every front end reports it (C's statuses, Python's exceptions).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ErrorKind {
    /// A setting or argument out of range or in a combination that cannot run.
    Argument,
    /// An image's size, layout or content.
    Image,
    /// The files, the adapter, the GPU, the machine's memory, or a cancelled run.
    Engine,
}

impl FactorError {
    pub fn kind(&self) -> ErrorKind {
        use FactorError::*;
        match self {
            Frame { source, .. } | StreamFrame { source, .. } => source.kind(),
            Image { .. } | SizeMismatch { .. } | Pixels(_) | InputsTooLarge(_) | FrameSize { .. } | FrameSizes { .. } => ErrorKind::Image,
            Pairing { .. }
            | NoFrames
            | StreamTakesOne { .. }
            | TooFewFrames { .. }
            | Target { .. }
            | Order { .. }
            | MasksAndSegmenter
            | NoSegmenter
            | StreamFullFrame
            | WholeFramesFromFolders(_)
            | PipelineFullFrame(_)
            | WholeFrameVideoOptions
            | NoMasks(_) => ErrorKind::Argument,
            // A whole frame's windows are the frame's shape.
            Limit(crate::limits::LimitError::OutOfRange { setting: Setting::FullFrame, .. }) => ErrorKind::Image,
            Limit(crate::limits::LimitError::OutOfRange { .. }) => ErrorKind::Argument,
            Clip(_)
            | Inpaint(_)
            | Write(_)
            | Overlap(_)
            | Limit(_)
            | Eval(_)
            | Segment(_)
            | TooFewResults(_)
            | Video(_)
            | MasksShort { .. }
            | MasksLong { .. } => ErrorKind::Engine,
        }
    }
}
