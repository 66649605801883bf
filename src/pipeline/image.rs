//! The image types every stage shares: [`Rgb8`] (frames, and the spec's 3-channel masks) and
//! [`Mask`] (one bit per pixel), with the one white-on-black conversion.

/// Channels per pixel of every [`Rgb8`].
pub const CHANNELS: usize = 3;

/// An 8-bit image with 3 interleaved channels, stored row-major as `[height][width][3]` (HWC).
///
/// Frames hold RGB. Masks hold three channels that every step processes independently, as
/// the demo does with its 3-channel masks.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Rgb8 {
    pub width: usize,
    pub height: usize,
    pub data: Vec<u8>,
}

/// An [`Rgb8`] whose data does not hold its width x height x 3 bytes.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
#[error("a {width}x{height} image holds {len} bytes, not {width}x{height}x3")]
pub struct ImageShapeError {
    pub width: usize,
    pub height: usize,
    pub len: usize,
}

impl Rgb8 {
    /// Whether the data holds exactly width x height x 3 bytes (for images from outside the crate).
    pub fn check(&self) -> Result<(), ImageShapeError> {
        if self.width.checked_mul(self.height).and_then(|n| n.checked_mul(CHANNELS)) == Some(self.data.len()) {
            Ok(())
        } else {
            Err(ImageShapeError { width: self.width, height: self.height, len: self.data.len() })
        }
    }

    pub(crate) fn zeroed(width: usize, height: usize) -> Self {
        Rgb8 { width, height, data: vec![0; width * height * CHANNELS] }
    }

    pub(crate) fn row(&self, y: usize) -> &[u8] {
        let len = self.width * CHANNELS;
        &self.data[y * len..(y + 1) * len]
    }

    pub(crate) fn assert_consistent(&self) {
        assert_eq!(
            self.data.len(),
            self.width * self.height * CHANNELS,
            "Rgb8 data length does not match {}x{}x{}",
            self.width,
            self.height,
            CHANNELS
        );
    }
}

/// A binary per-pixel mask, row-major; true = agent.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Mask {
    pub width: usize,
    pub height: usize,
    pub data: Vec<bool>,
}

/// A pixel position: column `x`, row `y`, from the top-left corner.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Point {
    pub x: usize,
    pub y: usize,
}

impl Mask {
    /// The pixels where any channel of `img` is non-zero (a prepared 0/1 mask, or a binarised one).
    pub fn from_image(img: &Rgb8) -> Mask {
        Mask { width: img.width, height: img.height, data: img.data.chunks_exact(3).map(|p| p.iter().any(|&v| v != 0)).collect() }
    }

    pub fn count(&self) -> usize {
        self.data.iter().filter(|&&m| m).count()
    }

    pub fn is_full(&self) -> bool {
        self.data.iter().all(|&m| m)
    }

    /// The top-most mask pixel: the first row holding one, at the median of that row's mask columns
    /// (the lower median of an even count), so a flat fingertip gives its middle, not its left edge.
    pub fn top_point(&self) -> Option<Point> {
        let y = self.data.chunks_exact(self.width.max(1)).position(|row| row.contains(&true))?;
        let row = &self.data[y * self.width..(y + 1) * self.width];
        let columns: Vec<usize> = (0..self.width).filter(|&x| row[x]).collect();
        Some(Point { x: columns[(columns.len() - 1) / 2], y })
    }

    /// One byte a pixel, 255 inside the mask and 0 outside: the plane every front end hands out.
    pub fn to_plane(&self) -> Vec<u8> {
        self.data.iter().map(|&m| if m { 255 } else { 0 }).collect()
    }

    /// White on black, as the demo's `mask * 255` column ([`mask_image`] of the 0/1 pixels).
    pub fn to_image(&self) -> Rgb8 {
        let ones = self.data.iter().flat_map(|&m| [u8::from(m); CHANNELS]).collect();
        mask_image(&Rgb8 { width: self.width, height: self.height, data: ones })
    }
}

/// The mask as a white-on-black image (the demo's `mask * 255` column).
pub fn mask_image(mask: &Rgb8) -> Rgb8 {
    Rgb8 { width: mask.width, height: mask.height, data: mask.data.iter().map(|&v| if v != 0 { 255 } else { 0 }).collect() }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mask(width: usize, rows: &[&str]) -> Mask {
        Mask { width, height: rows.len(), data: rows.iter().flat_map(|r| r.chars().map(|c| c == '#')).collect() }
    }

    #[test]
    fn top_point_is_the_median_of_the_first_masked_row() {
        assert_eq!(mask(5, &[".....", ".###.", "#####"]).top_point(), Some(Point { x: 2, y: 1 }));
        assert_eq!(mask(4, &["....", "#..#"]).top_point(), Some(Point { x: 0, y: 1 }), "lower median of an even count");
        assert_eq!(mask(3, &["...", "..."]).top_point(), None);
    }
}
