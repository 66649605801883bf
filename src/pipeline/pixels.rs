//! Images as callers hold them: rows of 8-bit pixels in one of the layouts a camera driver or an
//! image library hands over (ROS 2's `sensor_msgs/Image` encodings; OpenCV's BGR), with a row
//! stride that may pad. Every front end converts through here, so each accepts the same layouts
//! and names a bad image the same way; the one copy into the library's packed RGB is
//! [`PixelView::to_rgb8`].

use crate::limits::MAX_FRAME_SIDE;
use crate::pipeline::image::{Rgb8, CHANNELS};
use crate::setting::{Setting, Worded, Words};
use std::fmt;

/// A pixel layout: the order and count of a pixel's bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PixelEncoding {
    Rgb8,
    /// OpenCV's order.
    Bgr8,
    /// Alpha is ignored.
    Rgba8,
    /// One grey byte a pixel: a mask (non-zero = agent, as a mask image's values).
    Mono8,
}

impl PixelEncoding {
    pub const ALL: [PixelEncoding; 4] = [PixelEncoding::Rgb8, PixelEncoding::Bgr8, PixelEncoding::Rgba8, PixelEncoding::Mono8];

    pub fn bytes_per_pixel(self) -> usize {
        match self {
            PixelEncoding::Rgb8 | PixelEncoding::Bgr8 => 3,
            PixelEncoding::Rgba8 => 4,
            PixelEncoding::Mono8 => 1,
        }
    }

    /// The name ("RGB8", "BGR8", "RGBA8", "MONO8"; ROS 2 writes them in lower case).
    pub fn name(self) -> &'static str {
        match self {
            PixelEncoding::Rgb8 => "RGB8",
            PixelEncoding::Bgr8 => "BGR8",
            PixelEncoding::Rgba8 => "RGBA8",
            PixelEncoding::Mono8 => "MONO8",
        }
    }

    /// The encoding of a [`Self::name`], case-insensitive.
    pub fn from_name(name: &str) -> Option<PixelEncoding> {
        Self::ALL.into_iter().find(|e| e.name().eq_ignore_ascii_case(name))
    }
}

/// What is wrong with an image's description; `what` and `index` name it in its call ("frame 2").
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum PixelError {
    #[error("{what} {index}: the image is {width}x{height}; it must not be empty")]
    Empty { what: &'static str, index: usize, width: usize, height: usize },
    #[error("{what} {index}: the image is {width}x{height}; each side must be at most {MAX_FRAME_SIDE} pixels")]
    TooLarge { what: &'static str, index: usize, width: usize, height: usize },
    #[error("{}", self.in_words(Words::Rust))]
    Stride { what: &'static str, index: usize, stride: usize, width: usize, encoding: &'static str, row: usize },
    #[error("{}", self.in_words(Words::Rust))]
    Extent { what: &'static str, index: usize, height: usize, stride: usize },
    #[error("{}", self.in_words(Words::Rust))]
    Short { what: &'static str, index: usize, height: usize, stride: usize, needed: usize, len: usize },
}

impl Worded for PixelError {
    fn write_in(&self, words: Words, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let stride = |value| Setting::Stride.given(words, value);
        match self {
            PixelError::Stride { what, index, stride: s, width, encoding, row } => {
                write!(f, "{what} {index}: {} is less than a row of {width} {encoding} pixels ({row} bytes)", stride(s))
            }
            PixelError::Extent { what, index, height, stride: s } => {
                write!(f, "{what} {index}: {height} rows of {} do not fit in the address space", stride(s))
            }
            PixelError::Short { what, index, height, stride: s, needed, len } => {
                write!(f, "{what} {index}: {height} rows of {} need {needed} bytes, the data holds {len}", stride(s))
            }
            other => fmt::Display::fmt(other, f),
        }
    }
}

/// The shape of an image in memory: `height` rows, `stride` bytes apart, each starting with
/// `width` pixels of `encoding`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PixelLayout {
    pub width: usize,
    pub height: usize,
    pub stride: usize,
    pub encoding: PixelEncoding,
}

impl PixelLayout {
    /// Rows packed without padding.
    pub fn packed(width: usize, height: usize, encoding: PixelEncoding) -> PixelLayout {
        PixelLayout { width, height, stride: width.saturating_mul(encoding.bytes_per_pixel()), encoding }
    }

    /// The bytes the image spans (the last row needs only its pixels), once its sides and stride
    /// are checked: before anything is read or allocated.
    pub fn extent(&self, what: &'static str, index: usize) -> Result<usize, PixelError> {
        let PixelLayout { width, height, stride, encoding } = *self;
        if width == 0 || height == 0 {
            return Err(PixelError::Empty { what, index, width, height });
        }
        if width > MAX_FRAME_SIDE || height > MAX_FRAME_SIDE {
            return Err(PixelError::TooLarge { what, index, width, height });
        }
        // Within MAX_FRAME_SIDE a row of 4-byte pixels cannot overflow.
        let row = width * encoding.bytes_per_pixel();
        if stride < row {
            return Err(PixelError::Stride { what, index, stride, width, encoding: encoding.name(), row });
        }
        // Pointer offsets must not exceed isize::MAX.
        let extent = stride.checked_mul(height - 1).and_then(|start| start.checked_add(row));
        extent.filter(|&e| e <= isize::MAX as usize).ok_or(PixelError::Extent { what, index, height, stride })
    }

    /// The library's packed RGB copy of it, in bytes.
    pub fn rgb8_bytes(&self) -> u64 {
        self.width as u64 * self.height as u64 * CHANNELS as u64
    }
}

/// A borrowed image: its bytes and their layout, checked.
#[derive(Clone, Copy, Debug)]
pub struct PixelView<'a> {
    layout: PixelLayout,
    data: &'a [u8],
}

impl<'a> PixelView<'a> {
    /// `data` read as `layout`, `what` `index` naming it in errors; `data` must span the layout's extent.
    pub fn new(data: &'a [u8], layout: PixelLayout, what: &'static str, index: usize) -> Result<PixelView<'a>, PixelError> {
        let needed = layout.extent(what, index)?;
        if data.len() < needed {
            let PixelLayout { height, stride, .. } = layout;
            return Err(PixelError::Short { what, index, height, stride, needed, len: data.len() });
        }
        Ok(PixelView { layout, data })
    }

    pub fn layout(&self) -> PixelLayout {
        self.layout
    }

    /// The image as packed RGB (grey replicated into the three channels, as a grey mask PNG loads).
    pub fn to_rgb8(&self) -> Rgb8 {
        let PixelLayout { width, height, stride, encoding } = self.layout;
        let row = width * encoding.bytes_per_pixel();
        let mut data = Vec::with_capacity(width * height * CHANNELS);
        for y in 0..height {
            let src = &self.data[y * stride..y * stride + row];
            match encoding {
                PixelEncoding::Rgb8 => data.extend_from_slice(src),
                PixelEncoding::Bgr8 => src.chunks_exact(3).for_each(|p| data.extend_from_slice(&[p[2], p[1], p[0]])),
                PixelEncoding::Rgba8 => src.chunks_exact(4).for_each(|p| data.extend_from_slice(&p[..3])),
                PixelEncoding::Mono8 => src.iter().for_each(|&g| data.extend_from_slice(&[g; 3])),
            }
        }
        Rgb8 { width, height, data }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each layout, with padded rows, gives the same RGB pixels.
    #[test]
    fn every_encoding_reads_to_the_same_rgb() {
        let rgb = [[10u8, 20, 30], [40, 50, 60], [70, 80, 90]];
        let expect: Vec<u8> = rgb.iter().chain(&rgb).flatten().copied().collect();
        let pixel = |e: PixelEncoding, p: [u8; 3]| -> Vec<u8> {
            match e {
                PixelEncoding::Rgb8 => p.to_vec(),
                PixelEncoding::Bgr8 => vec![p[2], p[1], p[0]],
                PixelEncoding::Rgba8 => vec![p[0], p[1], p[2], 7],
                PixelEncoding::Mono8 => unreachable!(),
            }
        };
        for encoding in [PixelEncoding::Rgb8, PixelEncoding::Bgr8, PixelEncoding::Rgba8] {
            let mut row: Vec<u8> = rgb.iter().flat_map(|&p| pixel(encoding, p)).collect();
            let stride = row.len() + 2;
            let mut data = row.clone();
            data.extend_from_slice(&[0xEE, 0xEE]);
            data.append(&mut row);
            let view = PixelView::new(&data, PixelLayout { width: 3, height: 2, stride, encoding }, "frame", 0).unwrap();
            assert_eq!(view.to_rgb8(), Rgb8 { width: 3, height: 2, data: expect.clone() }, "{encoding:?}");
        }
        let grey = PixelView::new(&[0, 255, 9], PixelLayout::packed(3, 1, PixelEncoding::Mono8), "mask", 0).unwrap();
        assert_eq!(grey.to_rgb8().data, [0, 0, 0, 255, 255, 255, 9, 9, 9]);
    }

    #[test]
    fn bad_layouts_are_named() {
        let at = |layout, len| PixelView::new(&vec![0; len], layout, "mask", 3).map(|_| ()).unwrap_err().to_string();
        assert_eq!(at(PixelLayout::packed(0, 2, PixelEncoding::Rgb8), 0), "mask 3: the image is 0x2; it must not be empty");
        assert!(at(PixelLayout::packed(MAX_FRAME_SIDE + 1, 1, PixelEncoding::Mono8), 0).contains("at most 16384"));
        let padded_short = PixelLayout { width: 4, height: 2, stride: 10, encoding: PixelEncoding::Rgb8 };
        assert_eq!(at(padded_short, 12), "mask 3: stride 10 is less than a row of 4 RGB8 pixels (12 bytes)");
        let layout = PixelLayout { width: 2, height: 3, stride: 8, encoding: PixelEncoding::Rgb8 };
        assert_eq!(at(layout, 21), "mask 3: 3 rows of stride 8 need 22 bytes, the data holds 21");
        assert!(PixelView::new(&[0; 22], layout, "mask", 3).is_ok(), "the last row needs only its pixels");
        let huge = PixelLayout { width: 1, height: 3, stride: usize::MAX / 2, encoding: PixelEncoding::Mono8 };
        assert!(at(huge, 0).contains("do not fit in the address space"));
    }

    #[test]
    fn names_round_trip() {
        for e in PixelEncoding::ALL {
            assert_eq!(PixelEncoding::from_name(&e.name().to_lowercase()), Some(e));
        }
        assert_eq!(PixelEncoding::from_name("yuv"), None);
    }
}
