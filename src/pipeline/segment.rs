//! The agent layer from frames alone: torchvision's DeepLabV3 ([`crate::model::deeplab`]) on each
//! frame, after the weights' own pre-processing; the agent mask is where the argmax of the logits
//! (resized bilinearly to the frame's own size) is an agent class.

use super::clip::{list_images, stem, ClipError, FRAME, FRAME_EXTENSIONS};
use super::image::Rgb8;
use super::output::{grid, save_png, save_safetensors, DumpTensor, WriteError};
use super::preprocess::{load_frame, PreprocessError};
use super::run_files::{OverlapError, RunFiles};
use crate::gpu::{Gpu, GpuError};
use crate::limits::{segmenter_side, LimitError};
use crate::model::deeplab::gpu::DeviceDeepLab;
use crate::model::deeplab::preset::{preprocess, resized_dims};
use crate::model::deeplab::{DeepLabError, DeepLabV3};
use crate::pipeline::capacity::Capacity;
use crate::setting::{Setting, Worded, Words};
use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// `person` in the COCO-with-VOC-labels weights torchvision publishes (21 classes).
pub const VOC_PERSON: usize = 15;

#[derive(Debug, thiserror::Error)]
pub enum SegmentError {
    #[error(transparent)]
    Model(#[from] DeepLabError),
    #[error(transparent)]
    Gpu(#[from] GpuError),
    #[error("{}", self.in_words(Words::Rust))]
    AgentClassRequired { path: PathBuf, classes: usize },
    #[error("{}", self.in_words(Words::Rust))]
    AgentClassOutOfRange { path: PathBuf, class: usize, classes: usize },
    #[error(transparent)]
    Size(LimitError),
    #[error(transparent)]
    FrameTooLarge(Box<FrameTooLarge>),
    #[error("{weights}: the logits of a {width}x{height} frame are not finite (NaN or infinite): check the weights file")]
    NonFinite { weights: PathBuf, width: usize, height: usize },
    #[error("{}", self.in_words(Words::Rust))]
    AtFrame { path: PathBuf, source: Box<SegmentError> },
    #[error(transparent)]
    Folder(#[from] ClipError),
    #[error(transparent)]
    Frame(#[from] PreprocessError),
    #[error(transparent)]
    Write(#[from] WriteError),
    #[error(transparent)]
    Overlap(#[from] OverlapError),
    #[error(
        "--dump: {first} gives a {}x{} network input and {other} {}x{}; one tensor needs frames of one size",
        first_dims.1, first_dims.0, other_dims.1, other_dims.0
    )]
    DumpSizes { first: String, first_dims: (usize, usize), other: String, other_dims: (usize, usize) },
}

impl Worded for SegmentError {
    fn write_in(&self, words: Words, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SegmentError::AgentClassRequired { path, classes } => write!(
                f,
                "{}: a {classes}-class model has no agent class by default; name it with {}",
                path.display(),
                Setting::AgentClass.word(words)
            ),
            SegmentError::AgentClassOutOfRange { path, class, classes } => {
                write!(f, "{}: {} has classes 0..{}", Setting::AgentClass.given(words, class), path.display(), classes - 1)
            }
            SegmentError::Size(e) => e.write_in(words, f),
            SegmentError::FrameTooLarge(e) => e.write_in(words, f),
            SegmentError::AtFrame { path, source } => write!(f, "{}: {}", path.display(), source.in_words(words)),
            SegmentError::Folder(e) => e.write_in(words, f),
            SegmentError::Overlap(e) => e.write_in(words, f),
            other => fmt::Display::fmt(other, f),
        }
    }
}

/// A frame whose network input or logits the adapter or the memory cannot take.
#[derive(Debug, thiserror::Error)]
#[error("{}", self.in_words(Words::Rust))]
pub struct FrameTooLarge {
    pub weights: PathBuf,
    pub classes: usize,
    pub width: usize,
    pub height: usize,
    /// (height, width)
    pub input: (usize, usize),
    pub source: LimitError,
}

impl Worded for FrameTooLarge {
    fn write_in(&self, words: Words, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let FrameTooLarge { weights, classes, width, height, input, source } = self;
        write!(
            f,
            "{} ({classes} classes) on a {width}x{height} frame: a {}x{} network input: {}",
            weights.display(),
            input.1,
            input.0,
            source.in_words(words)
        )
    }
}

/// One frame's segmentation.
pub struct Segmentation {
    /// The normalised network input `[3, h, w]`.
    pub input: Vec<f32>,
    /// `[classes, h, w]`, after the model's own upsample, before softmax.
    pub logits: Vec<f32>,
    /// (h, w) of `input` and `logits`.
    pub dims: (usize, usize),
    /// At the frame's size: 255 where the class is an agent class, 0 elsewhere (3 channels).
    pub mask: Rgb8,
}

/// The segmenter's resize (the shorter side of its network input) and the setting it comes from,
/// which errors name: `--size` of `vidm segment`, `--seg-size` of `factor`, a binding's field.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SegmentSize {
    pub side: usize,
    pub setting: Setting,
}

impl From<usize> for SegmentSize {
    /// The size as `vidm factor` and the bindings take it.
    fn from(side: usize) -> SegmentSize {
        SegmentSize { side, setting: Setting::SegmenterSize }
    }
}

pub struct Segmenter {
    model: DeepLabV3,
    weights: PathBuf,
    device: DeviceDeepLab,
    capacity: Capacity,
    size: SegmentSize,
    agent: Vec<usize>,
}

impl Segmenter {
    /// `size`: the preset's resize (520 for torchvision's weights); `agent`: the agent classes,
    /// by default 1 for a 2-class model and `person` for a 21-class one.
    /// The size is checked before the weights are read.
    pub fn open(gpu: Arc<Gpu>, weights: &Path, size: impl Into<SegmentSize>, agent: &[usize]) -> Result<Segmenter, SegmentError> {
        let size = Self::checked(size.into())?;
        Segmenter::new(gpu, DeepLabV3::load(weights)?, weights, size, agent)
    }

    /// `size` within [`segmenter_side`]'s bounds, named by its setting.
    pub fn checked(size: SegmentSize) -> Result<SegmentSize, SegmentError> {
        segmenter_side(size.setting, size.side).map_err(SegmentError::Size)?;
        Ok(size)
    }

    /// [`Self::open`] for a model already built (`weights` names it in errors).
    pub fn new(
        gpu: Arc<Gpu>,
        model: DeepLabV3,
        weights: &Path,
        size: impl Into<SegmentSize>,
        agent: &[usize],
    ) -> Result<Segmenter, SegmentError> {
        let size = Self::checked(size.into())?;
        let classes = model.classes();
        let agent = match (agent, classes) {
            ([], 2) => vec![1],
            ([], 21) => vec![VOC_PERSON],
            ([], _) => return Err(SegmentError::AgentClassRequired { path: weights.to_owned(), classes }),
            (given, _) => given.to_vec(),
        };
        if let Some(&class) = agent.iter().find(|&&c| c >= classes) {
            return Err(SegmentError::AgentClassOutOfRange { path: weights.to_owned(), class, classes });
        }
        let capacity = Capacity::of(&gpu);
        Ok(Segmenter { model, weights: weights.to_owned(), device: DeviceDeepLab::new(gpu), capacity, size, agent })
    }

    pub fn model(&self) -> &DeepLabV3 {
        &self.model
    }

    pub fn agent_classes(&self) -> &[usize] {
        &self.agent
    }

    /// The frame's network input, logits and agent mask. The frame's buffers are checked before
    /// it is resized, and non-finite logits refused (an argmax over NaN is class 0 everywhere:
    /// empty masks, no error).
    pub fn segment(&mut self, frame: &Rgb8) -> Result<Segmentation, SegmentError> {
        self.check_input(frame)?;
        let (input, h, w) = preprocess(&frame.data, frame.width, frame.height, self.size.side);
        let classes = self.device.forward(&self.model, &input, h, w, (frame.height, frame.width))?;
        let logits = self.device.logits()?;
        if logits.iter().any(|v| !v.is_finite()) {
            return Err(SegmentError::NonFinite { weights: self.weights.clone(), width: frame.width, height: frame.height });
        }
        Ok(Segmentation { input, logits, dims: (h, w), mask: self.agent_mask(frame, &classes) })
    }

    /// Whether `frame`'s network input and logits (at the input's size and at the frame's) fit the
    /// adapter and the memory: checked before the resize allocates them.
    fn check_input(&self, frame: &Rgb8) -> Result<(), SegmentError> {
        let (h, w) = resized_dims(frame.height, frame.width, self.size.side);
        let (classes, input) = (self.model.classes() as u64, (h as u64).saturating_mul(w as u64));
        let mut buffers = vec![
            ("the network input buffer (3 channels)", input.saturating_mul(3)),
            ("the logits buffer (a channel per class)", input.saturating_mul(classes)),
        ];
        if (h, w) != (frame.height, frame.width) {
            buffers.push(("the logits buffer at the frame's size", (frame.width as u64 * frame.height as u64).saturating_mul(classes)));
        }
        self.capacity.segmentation(self.size.setting, self.size.side, &buffers).map_err(|source| {
            SegmentError::FrameTooLarge(Box::new(FrameTooLarge {
                weights: self.weights.clone(),
                classes: self.model.classes(),
                width: frame.width,
                height: frame.height,
                input: (h, w),
                source,
            }))
        })
    }

    /// Records (in a tuning phase: times) and compiles the network at the size of a `width` x
    /// `height` frame, on a black frame of that size, so the first such frame runs as fast as the
    /// later ones.
    pub fn warm_up(&mut self, width: usize, height: usize) -> Result<(), SegmentError> {
        for side in [width, height] {
            crate::limits::frame_dimension(Setting::WarmUpFrame, side).map_err(SegmentError::Size)?;
        }
        let frame = Rgb8 { width, height, data: vec![0; width * height * 3] };
        self.check_input(&frame)?;
        let (input, h, w) = preprocess(&frame.data, width, height, self.size.side);
        self.device.forward(&self.model, &input, h, w, (height, width))?;
        Ok(())
    }

    /// The frame's agent mask alone.
    pub fn mask(&mut self, frame: &Rgb8) -> Result<Rgb8, SegmentError> {
        Ok(self.segment(frame)?.mask)
    }

    fn agent_mask(&self, frame: &Rgb8, classes: &[u32]) -> Rgb8 {
        let data = classes.iter().flat_map(|&c| [if self.agent.contains(&(c as usize)) { 255 } else { 0 }; 3]).collect();
        Rgb8 { width: frame.width, height: frame.height, data }
    }
}

/// The masks of a folder of frames, in file order, with the frames' names (stems).
pub struct SegmentedFolder {
    /// The frames' files.
    pub files: Vec<PathBuf>,
    pub names: Vec<String>,
    pub frames: Vec<Rgb8>,
    pub segmentations: Vec<Segmentation>,
}

/// Segments every frame of `dir` (PNG/JPEG, sorted by name).
pub fn segment_folder(segmenter: &mut Segmenter, dir: &Path) -> Result<SegmentedFolder, SegmentError> {
    let files = list_images(dir, FRAME_EXTENSIONS)?;
    let mut folder =
        SegmentedFolder { names: files.iter().map(|f| stem(f)).collect(), files, frames: Vec::new(), segmentations: Vec::new() };
    for path in &folder.files {
        let frame = load_frame(path)?;
        let segmentation = segmenter.segment(&frame).map_err(|e| SegmentError::AtFrame { path: path.clone(), source: Box::new(e) })?;
        folder.segmentations.push(segmentation);
        folder.frames.push(frame);
    }
    Ok(folder)
}

/// Where [`SegmentedFolder::write`] puts frame `name`'s mask.
fn mask_file(out: &Path, name: &str) -> PathBuf {
    out.join(format!("{name}.png"))
}

fn grid_file(out: &Path) -> PathBuf {
    out.join("overlay").join("grid.png")
}

/// The files of segmenting the frame files `frames` into `out` (with `dump`, that too); see
/// [`SegmentedFolder::write`].
pub fn run_files(frames: &[PathBuf], out: &Path, dump: Option<&Path>) -> RunFiles {
    let mut files = RunFiles::new();
    files.inputs(FRAME, frames);
    frames.iter().for_each(|f| _ = files.output("mask PNG", mask_file(out, &stem(f))));
    files.output("overlay grid", grid_file(out));
    if let Some(dump) = dump {
        files.output("--dump", dump);
    }
    files
}

/// The frame with its agent pixels tinted red.
pub fn overlay(frame: &Rgb8, mask: &Rgb8) -> Rgb8 {
    let tint = [255u16, 40, 40];
    let data = frame
        .data
        .iter()
        .zip(&mask.data)
        .enumerate()
        .map(|(i, (&v, &m))| if m == 0 { v } else { ((u16::from(v) + tint[i % 3]) / 2) as u8 })
        .collect();
    Rgb8 { width: frame.width, height: frame.height, data }
}

impl SegmentedFolder {
    /// `out/<name>.png` per mask (so `out` serves as `--masks`), `out/overlay/grid.png` (frame |
    /// mask | overlay rows, when the frames share a size), and with `dump` its `input` [N,3,H,W]
    /// and `logits` [N,classes,H,W]. Checks the dump and that no output is a frame's file
    /// ([`run_files`]) first, so nothing is written when it cannot be.
    pub fn write(&self, out: &Path, classes: usize, dump: Option<&Path>) -> Result<(), SegmentError> {
        run_files(&self.files, out, dump).check()?;
        let dump_tensors = dump.map(|_| self.dump_tensors(classes)).transpose()?;
        for (name, s) in self.names.iter().zip(&self.segmentations) {
            save_png(&mask_file(out, name), &s.mask)?;
        }
        let (w, h) = (self.frames[0].width, self.frames[0].height);
        if self.frames.iter().all(|f| (f.width, f.height) == (w, h)) {
            let overlays: Vec<Rgb8> = self.frames.iter().zip(&self.segmentations).map(|(f, s)| overlay(f, &s.mask)).collect();
            let rows: Vec<Vec<&Rgb8>> =
                self.frames.iter().zip(&self.segmentations).zip(&overlays).map(|((f, s), o)| vec![f, &s.mask, o]).collect();
            save_png(&grid_file(out), &grid(&rows))?;
        }
        if let (Some(path), Some(tensors)) = (dump, dump_tensors) {
            save_safetensors(path, &tensors)?;
        }
        Ok(())
    }

    fn dump_tensors(&self, classes: usize) -> Result<Vec<(String, DumpTensor)>, SegmentError> {
        let (h, w) = self.segmentations[0].dims;
        if let Some((i, s)) = self.segmentations.iter().enumerate().find(|(_, s)| s.dims != (h, w)) {
            return Err(SegmentError::DumpSizes {
                first: self.names[0].clone(),
                first_dims: (h, w),
                other: self.names[i].clone(),
                other_dims: s.dims,
            });
        }
        let n = self.segmentations.len();
        let input = self.segmentations.iter().flat_map(|s| s.input.iter().copied()).collect();
        let logits = self.segmentations.iter().flat_map(|s| s.logits.iter().copied()).collect();
        Ok(vec![
            ("input".to_string(), DumpTensor::F32(input, vec![n, 3, h, w])),
            ("logits".to_string(), DumpTensor::F32(logits, vec![n, classes, h, w])),
        ])
    }
}
