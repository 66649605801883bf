//! The frames-only entry points of a [`Factorizer`] that owns a [`Segmenter`]: each frame's agent
//! mask (255 = agent) is the segmenter's, and from there it takes exactly the path a given mask
//! takes (binarisation, dilation, the dot's point). The segmenter's time goes in the report's
//! `segment` stage.

use super::{FactorError, Factorizer};
use crate::pipeline::clip::{list_images, FRAME, FRAME_EXTENSIONS};
use crate::pipeline::image::Rgb8;
use crate::pipeline::preprocess::load_frame;
use crate::pipeline::run_files::RunFile;
use crate::pipeline::segment::Segmenter;
use crate::pipeline::{Clip, ClipError};
use std::path::Path;
use std::time::Instant;

impl Factorizer {
    /// This factorizer with `segmenter` making the masks: the mask-taking entry points
    /// ([`Self::load_clip`], [`Self::clip_from_images`], [`Self::prepare`] with a mask) then refuse
    /// masks, and the frames-only ones ([`Self::load_frames`], [`Self::clip_from_frames`],
    /// [`Self::prepare`] without) take their place.
    pub fn with_segmenter(mut self, segmenter: Segmenter) -> Factorizer {
        self.segmenter = Some(segmenter);
        self
    }

    pub fn segmenter(&self) -> Option<&Segmenter> {
        self.segmenter.as_ref()
    }

    /// The segmenter's agent mask of `frame` (3 channels, the frame's size, 255 = agent).
    pub fn segment(&mut self, frame: &Rgb8) -> Result<Rgb8, FactorError> {
        frame.check().map_err(|source| FactorError::Image { what: "frame", source })?;
        let segmenter = self.segmenter.as_mut().ok_or(FactorError::NoSegmenter)?;
        let started = Instant::now();
        let mask = segmenter.mask(frame).map_err(|e| FactorError::Segment(Box::new(e)))?;
        self.segmented.0 += 1;
        self.segmented.1 += started.elapsed();
        Ok(mask)
    }

    /// A clip from frames in memory (any sizes), masked by the segmenter; as [`Self::clip_from_images`].
    pub fn clip_from_frames(&mut self, names: Vec<String>, frames: &[Rgb8]) -> Result<Clip, FactorError> {
        if names.len() != frames.len() {
            return Err(FactorError::Pairing { names: names.len(), frames: frames.len(), masks: frames.len() });
        }
        let masks = self.masks_of(&names, frames)?;
        self.clip_of_pairs(names, frames, &masks)
    }

    /// The segmenter's masks of `frames`, a failure named by its frame.
    pub(crate) fn masks_of(&mut self, names: &[String], frames: &[Rgb8]) -> Result<Vec<Rgb8>, FactorError> {
        if self.segmenter.is_none() {
            return Err(FactorError::NoSegmenter);
        }
        frames
            .iter()
            .zip(names)
            .map(|(f, n)| self.segment(f).map_err(|e| FactorError::Frame { name: n.clone(), source: Box::new(e) }))
            .collect()
    }

    /// A folder of frames alone (PNG/JPEG, sorted by name), masked by the segmenter; as
    /// [`Self::load_clip`].
    pub fn load_frames(&mut self, frames: &Path) -> Result<Clip, FactorError> {
        if self.segmenter.is_none() {
            return Err(FactorError::NoSegmenter);
        }
        let files = list_images(frames, FRAME_EXTENSIONS)?;
        crate::limits::clip(files.len(), self.inpainter.image_size())?;
        let images = files.iter().map(load_frame).collect::<Result<Vec<_>, _>>().map_err(ClipError::from)?;
        let names: Vec<String> =
            files.iter().map(|p| p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default()).collect();
        let masks = self.masks_of(&names, &images)?;
        let mut clip = self.prepare_clip(names, &images, &masks)?;
        self.check_length(&clip, Some(frames))?;
        clip.sources = files.into_iter().map(|f| RunFile::new(FRAME, f)).collect();
        Ok(clip)
    }
}
