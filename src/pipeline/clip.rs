//! A clip as users have it: a folder of frames and a folder of masks, paired by file name.

use super::image::Rgb8;
use super::preprocess::{load_frame, load_mask, prepare_frame, prepare_still, FullFrame, PreparedFrame, PreprocessError};
use super::run_files::RunFile;
use std::path::{Path, PathBuf};

use crate::setting::{Setting, Worded, Words};
use std::fmt;

#[derive(Debug, thiserror::Error)]
pub enum ClipError {
    #[error("{}: cannot read folder: {source}", path.display())]
    ReadFolder { path: PathBuf, source: std::io::Error },
    #[error("{}: no {} files", path.display(), extensions.join("/"))]
    NoImages { path: PathBuf, extensions: Vec<&'static str> },
    #[error("{}: {masks} masks for {frames} frames in {}", masks_dir.display(), frames_dir.display())]
    Count { frames_dir: PathBuf, masks_dir: PathBuf, frames: usize, masks: usize },
    #[error("{}: does not pair with frame {} (names differ)", mask.display(), frame.display())]
    Unpaired { frame: PathBuf, mask: PathBuf },
    /// Outputs are named by the stem, so one of the two would be lost (or written twice).
    #[error("{} and {}: two images named {stem:?}; outputs are named by it, so rename or remove one", first.display(), second.display())]
    SameName { first: PathBuf, second: PathBuf, stem: String },
    #[error(transparent)]
    Image(#[from] PreprocessError),
    #[error(transparent)]
    Limit(#[from] crate::limits::LimitError),
    /// A bound a frame's own size breaks (the windows `--full-frame` needs of it).
    #[error("{}", self.in_words(Words::Rust))]
    FrameLimit { frame: PathBuf, source: Box<crate::limits::LimitError> },
    #[error("{} and {} differ in size ({}x{} vs {}x{})", frame.display(), mask.display(), fw, fh, mw, mh)]
    SizeMismatch { frame: PathBuf, mask: PathBuf, fw: usize, fh: usize, mw: usize, mh: usize },
    /// Full-frame windows pair up across a sample's frames only when the frames share a size.
    #[error("{}", self.in_words(Words::Rust))]
    FrameSizes { frame: PathBuf, width: usize, height: usize, first_width: usize, first_height: usize },
}

impl Worded for ClipError {
    fn write_in(&self, words: Words, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ClipError::Limit(e) => e.write_in(words, f),
            ClipError::FrameLimit { frame, source } => write!(f, "{}: {}", frame.display(), source.in_words(words)),
            ClipError::FrameSizes { frame, width, height, first_width, first_height } => write!(
                f,
                "{}: {width}x{height}, but the clip's first frame is {first_width}x{first_height}; whole frames ({}) must share a size",
                frame.display(),
                Setting::FullFrame.word(words)
            ),
            other => fmt::Display::fmt(other, f),
        }
    }
}

pub struct Clip {
    /// Frame file names without extension, in sorted order.
    pub names: Vec<String>,
    /// Each frame's centre crop at the inpainter's size (the demo's pre-processing); empty in a
    /// full-frame clip.
    pub frames: Vec<PreparedFrame>,
    /// Each frame whole with its windows (`--full-frame`); empty in a cropped clip.
    pub full: Vec<FullFrame>,
    /// The frame and mask files it was read from (none from memory): what its outputs must spare.
    pub sources: Vec<RunFile>,
}

/// How a clip's frames are made ready for the inpainter.
#[derive(Clone, Copy)]
enum Preparation {
    /// The demo's centre crop at the model's side.
    Crop { size: usize, dilation: usize },
    /// Whole frames, as windows at the model's scale (`--full-frame`).
    Whole { size: usize, dilation: usize },
    /// Images as they are, for the single-frame LDM model.
    Still,
}

pub const FRAME_EXTENSIONS: &[&str] = &["png", "jpg", "jpeg"];

/// The roles of a clip's files in [`RunFile`]s.
pub const FRAME: &str = "frame";
pub const MASK: &str = "mask";

/// Sorted image files of `dir` with one of `extensions`, no two with one stem (`a.png`, `a.jpg`).
pub fn list_images(dir: &Path, extensions: &[&'static str]) -> Result<Vec<PathBuf>, ClipError> {
    let entries = std::fs::read_dir(dir).map_err(|source| ClipError::ReadFolder { path: dir.to_path_buf(), source })?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.is_file() && p.extension().and_then(|x| x.to_str()).is_some_and(|x| extensions.contains(&x.to_ascii_lowercase().as_str()))
        })
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(ClipError::NoImages { path: dir.to_path_buf(), extensions: extensions.to_vec() });
    }
    let mut stems = std::collections::HashMap::with_capacity(files.len());
    for file in &files {
        if let Some(first) = stems.insert(stem(file), file) {
            return Err(ClipError::SameName { first: first.clone(), second: file.clone(), stem: stem(file) });
        }
    }
    Ok(files)
}

/// A file's name without its extension: the name its outputs take.
pub fn stem(p: &Path) -> String {
    p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default()
}

/// The frame and mask files of a folder pair, paired by file stem (same count, same names).
pub fn paired_files(frames_dir: &Path, masks_dir: &Path) -> Result<Vec<(PathBuf, PathBuf)>, ClipError> {
    let frames = list_images(frames_dir, FRAME_EXTENSIONS)?;
    let masks = list_images(masks_dir, &["png"])?;
    if frames.len() != masks.len() {
        return Err(ClipError::Count {
            frames_dir: frames_dir.to_path_buf(),
            masks_dir: masks_dir.to_path_buf(),
            frames: frames.len(),
            masks: masks.len(),
        });
    }
    if let Some((f, m)) = frames.iter().zip(&masks).find(|(f, m)| stem(f) != stem(m)) {
        return Err(ClipError::Unpaired { frame: f.clone(), mask: m.clone() });
    }
    Ok(frames.into_iter().zip(masks).collect())
}

/// Loads a frame and its mask, which must share a size.
fn load_checked(frame: &Path, mask: &Path) -> Result<(Rgb8, Rgb8), ClipError> {
    let rgb = load_frame(frame)?;
    let mask_rgb = load_mask(mask)?;
    if (rgb.width, rgb.height) != (mask_rgb.width, mask_rgb.height) {
        return Err(ClipError::SizeMismatch {
            frame: frame.to_path_buf(),
            mask: mask.to_path_buf(),
            fw: rgb.width,
            fh: rgb.height,
            mw: mask_rgb.width,
            mh: mask_rgb.height,
        });
    }
    Ok((rgb, mask_rgb))
}

/// Loads a frame and its mask (the same size) and pre-processes them; returns the frame's name.
pub fn load_pair(frame: &Path, mask: &Path, size: usize, dilation: usize) -> Result<(String, PreparedFrame), ClipError> {
    let (rgb, mask_rgb) = load_checked(frame, mask)?;
    Ok((stem(frame), prepare_frame(&rgb, &mask_rgb, size, dilation)))
}

impl Clip {
    /// Frames in the clip.
    pub fn len(&self) -> usize {
        self.names.len()
    }

    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }

    /// Whether the frames are whole ([`Self::full`]) rather than cropped.
    pub fn is_full_frame(&self) -> bool {
        !self.full.is_empty()
    }

    /// Loads and pre-processes every frame with its mask (same file stem, same size): the centre crop.
    pub fn load(frames_dir: &Path, masks_dir: &Path, size: usize, dilation: usize) -> Result<Clip, ClipError> {
        Clip::load_as(frames_dir, masks_dir, size, dilation, false)
    }

    /// [`Self::load`], or with `full_frame` every frame whole ([`FullFrame`]; they must share a size).
    pub fn load_as(frames_dir: &Path, masks_dir: &Path, size: usize, dilation: usize, full_frame: bool) -> Result<Clip, ClipError> {
        let preparation = if full_frame { Preparation::Whole { size, dilation } } else { Preparation::Crop { size, dilation } };
        Clip::load_with(frames_dir, masks_dir, preparation)
    }

    /// Loads every image with its mask as they are, for the single-frame LDM model
    /// (`scripts/inpaint.py`: no crop, resize or dilation; the mask's grey split at 0.5).
    pub fn load_stills(frames_dir: &Path, masks_dir: &Path) -> Result<Clip, ClipError> {
        Clip::load_with(frames_dir, masks_dir, Preparation::Still)
    }

    fn load_with(frames_dir: &Path, masks_dir: &Path, preparation: Preparation) -> Result<Clip, ClipError> {
        let pairs = paired_files(frames_dir, masks_dir)?;
        if let Preparation::Crop { size, .. } = preparation {
            crate::limits::clip(pairs.len(), size)?;
        }
        let sources = pairs.iter().flat_map(|(f, m)| [RunFile::new(FRAME, f), RunFile::new(MASK, m)]).collect();
        let mut clip = Clip { names: Vec::new(), frames: Vec::new(), full: Vec::new(), sources };
        for (f, m) in &pairs {
            let (rgb, mask) = load_checked(f, m)?;
            clip.names.push(stem(f));
            match preparation {
                Preparation::Crop { size, dilation } => clip.frames.push(prepare_frame(&rgb, &mask, size, dilation)),
                Preparation::Still => {
                    crate::limits::clip(pairs.len(), rgb.width.max(rgb.height))?;
                    clip.frames.push(prepare_still(&rgb, &mask));
                }
                Preparation::Whole { size, dilation } => {
                    match clip.full.first().map(|first| (first.raw.width, first.raw.height)) {
                        None => crate::limits::clip(pairs.len(), rgb.width.max(rgb.height))?,
                        Some((first_width, first_height)) if (first_width, first_height) != (rgb.width, rgb.height) => {
                            return Err(ClipError::FrameSizes {
                                frame: f.clone(),
                                width: rgb.width,
                                height: rgb.height,
                                first_width,
                                first_height,
                            })
                        }
                        Some(_) => {}
                    }
                    let full = FullFrame::prepare(&rgb, &mask, size, dilation)
                        .map_err(|source| ClipError::FrameLimit { frame: f.clone(), source: Box::new(source) })?;
                    clip.full.push(full);
                }
            }
        }
        Ok(clip)
    }
}
