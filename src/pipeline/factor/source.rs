//! Where a clip's frames come from, read one at a time: a frame folder with its mask folder, or a
//! video file with a masks video, a mask folder, or a segmenter making each frame's mask.

use crate::pipeline::clip::{list_images, load_pair, paired_files, FRAME_EXTENSIONS};
use crate::pipeline::factor::FactorError;
use crate::pipeline::image::Rgb8;
use crate::pipeline::preprocess::{load_frame, load_mask, prepare_frame, PreparedFrame};
use crate::pipeline::segment::Segmenter;
use crate::pipeline::video::{VideoError, VideoRange, VideoReader};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// A clip's frames (a folder, or a video file) and its masks (a folder, a masks video, or none:
/// the segmenter makes them).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ClipInput {
    pub frames: PathBuf,
    pub masks: Option<PathBuf>,
}

impl ClipInput {
    /// Whether the frames are a video file (anything but a folder).
    pub fn is_video(&self) -> bool {
        !self.frames.is_dir()
    }

    /// Masks or a segmenter, exactly one: checked before a model is loaded for the clip.
    pub fn check_masks(&self, has_segmenter: bool) -> Result<(), FactorError> {
        match (&self.masks, has_segmenter) {
            (Some(_), true) => Err(FactorError::MasksAndSegmenter),
            (None, false) => Err(FactorError::NoMasks(self.frames.display().to_string())),
            _ => Ok(()),
        }
    }
}

/// How frames are read: the video part to take, the frame rate, the inpainter's frame size.
#[derive(Clone, Debug)]
pub struct ReadOptions {
    /// The part of a video taken (frame folders are taken whole).
    pub range: VideoRange,
    /// The frame rate: of a frame folder, or in place of a video's own.
    pub fps: Option<f64>,
    /// A frame folder's rate when `fps` is None.
    pub folder_fps: f64,
    pub size: usize,
    pub dilation: usize,
}

/// What makes the masks of a video given none (a segmenter), frame by frame.
pub type MaskMaker<'a> = dyn FnMut(&Rgb8) -> Result<Rgb8, FactorError> + Send + 'a;

/// A video's masks.
enum VideoMasks {
    Video(Box<VideoReader>),
    /// The sorted mask files: the i-th pairs with the video's i-th frame of the range.
    Folder(PathBuf, Vec<PathBuf>),
    Segmenter,
}

enum Frames {
    Folder(std::vec::IntoIter<(PathBuf, PathBuf)>),
    /// A frame folder without masks: the segmenter makes them.
    FolderAlone(std::vec::IntoIter<PathBuf>),
    Video {
        reader: Box<VideoReader>,
        masks: VideoMasks,
    },
}

/// An open clip, yielding its prepared frames in order with their names.
pub struct FrameSource {
    frames: Frames,
    /// Frames per second of the frames yielded (a video's rate divided by `--every`).
    pub fps: f64,
    size: usize,
    dilation: usize,
}

fn video_error(e: VideoError) -> FactorError {
    FactorError::Video(Box::new(e))
}

impl FrameSource {
    /// Opens `input`; a clip without masks needs the segmenter, and one with masks takes none.
    pub fn open(input: &ClipInput, opts: &ReadOptions, has_segmenter: bool) -> Result<FrameSource, FactorError> {
        let (size, dilation) = (opts.size, opts.dilation);
        input.check_masks(has_segmenter)?;
        if !input.is_video() {
            let frames = match &input.masks {
                Some(masks) => Frames::Folder(paired_files(&input.frames, masks)?.into_iter()),
                None => Frames::FolderAlone(list_images(&input.frames, FRAME_EXTENSIONS)?.into_iter()),
            };
            return Ok(FrameSource { frames, fps: opts.fps.unwrap_or(opts.folder_fps), size, dilation });
        }
        let reader = Box::new(VideoReader::open(&input.frames, &opts.range, false).map_err(video_error)?);
        let masks = match &input.masks {
            Some(m) if m.is_dir() => VideoMasks::Folder(m.clone(), list_images(m, &["png"])?),
            Some(m) => VideoMasks::Video(Box::new(VideoReader::open(m, &opts.range, true).map_err(video_error)?)),
            None => VideoMasks::Segmenter,
        };
        let fps = opts.range.kept_fps(opts.fps.unwrap_or(reader.info().fps));
        Ok(FrameSource { frames: Frames::Video { reader, masks }, fps, size, dilation })
    }

    /// The next frame and its name (`frame_<index>` of a video, the index counting the range's
    /// decoded frames), or None after the last. `segment` makes the masks of a video given none.
    pub fn next(&mut self, segment: Option<&mut MaskMaker<'_>>) -> Result<Option<(String, PreparedFrame)>, FactorError> {
        let (size, dilation) = (self.size, self.dilation);
        match &mut self.frames {
            Frames::Folder(pairs) => match pairs.next() {
                Some((f, m)) => Ok(Some(load_pair(&f, &m, size, dilation)?)),
                None => Ok(None),
            },
            Frames::FolderAlone(files) => {
                let Some(f) = files.next() else { return Ok(None) };
                let frame = load_frame(&f).map_err(crate::pipeline::ClipError::from)?;
                let segment = segment.ok_or_else(|| FactorError::NoMasks(f.display().to_string()))?;
                let named = |e| FactorError::Frame { name: f.display().to_string(), source: Box::new(e) };
                let mask = segment(&frame).map_err(named)?;
                let name = f.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
                Ok(Some((name, prepare_frame(&frame, &mask, size, dilation))))
            }
            Frames::Video { reader, masks } => {
                let next_mask = |masks: &mut VideoMasks, index: usize| -> Result<Option<Rgb8>, FactorError> {
                    Ok(match masks {
                        VideoMasks::Video(m) => m.next_frame().map_err(video_error)?.map(|(_, mask)| mask),
                        VideoMasks::Folder(_, files) => {
                            files.get(index).map(load_mask).transpose().map_err(crate::pipeline::ClipError::from)?
                        }
                        VideoMasks::Segmenter => None,
                    })
                };
                let Some((index, frame)) = reader.next_frame().map_err(video_error)? else {
                    return match masks {
                        VideoMasks::Video(m) => match m.next_frame().map_err(video_error)? {
                            Some(_) => Err(masks_long(reader, m.path())),
                            None => Ok(None),
                        },
                        VideoMasks::Folder(dir, files) if files.len() > reader.decoded() => Err(masks_long(reader, dir)),
                        _ => Ok(None),
                    };
                };
                let mask = match (next_mask(masks, index)?, &*masks) {
                    (Some(mask), _) => mask,
                    (None, VideoMasks::Segmenter) => match segment {
                        Some(segment) => segment(&frame).map_err(|e| FactorError::Frame {
                            name: format!("{} frame {index}", reader.path().display()),
                            source: Box::new(e),
                        })?,
                        None => return Err(FactorError::NoMasks(reader.path().display().to_string())),
                    },
                    (None, VideoMasks::Video(m)) => return Err(masks_short(reader, m.path(), index)),
                    (None, VideoMasks::Folder(dir, _)) => return Err(masks_short(reader, dir, index)),
                };
                if (frame.width, frame.height) != (mask.width, mask.height) {
                    let masks = match masks {
                        VideoMasks::Video(m) => m.path().display().to_string(),
                        VideoMasks::Folder(_, files) => files[index].display().to_string(),
                        VideoMasks::Segmenter => "the segmenter".into(),
                    };
                    let source = FactorError::SizeMismatch {
                        frame_width: frame.width,
                        frame_height: frame.height,
                        mask_width: mask.width,
                        mask_height: mask.height,
                    };
                    let name = format!("{} frame {index} (mask from {masks})", reader.path().display());
                    return Err(FactorError::Frame { name, source: Box::new(source) });
                }
                Ok(Some((video_frame_name(index), prepare_frame(&frame, &mask, size, dilation))))
            }
        }
    }
}

/// The name of a video's frame `index` (counting the range's decoded frames), as outputs name it.
pub fn video_frame_name(index: usize) -> String {
    format!("frame_{index:06}")
}

fn masks_short(reader: &VideoReader, masks: &Path, frame: usize) -> FactorError {
    FactorError::MasksShort { masks: masks.display().to_string(), video: reader.path().display().to_string(), frame }
}

fn masks_long(reader: &VideoReader, masks: &Path) -> FactorError {
    FactorError::MasksLong { masks: masks.display().to_string(), video: reader.path().display().to_string(), frames: reader.decoded() }
}

/// A segmenter's mask of a frame, for [`FrameSource::next`]; `work` counts its frames and time.
pub(crate) fn segmenter_masks<'a>(
    segmenter: &'a mut Segmenter,
    work: &'a mut (usize, Duration),
) -> impl FnMut(&Rgb8) -> Result<Rgb8, FactorError> + Send + 'a {
    move |frame| {
        let started = Instant::now();
        let mask = segmenter.mask(frame).map_err(Box::new)?;
        work.0 += 1;
        work.1 += started.elapsed();
        Ok(mask)
    }
}
