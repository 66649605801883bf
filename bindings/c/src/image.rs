//! Images handed over by C: `{data, width, height, stride_bytes, encoding}`, as a ROS 2
//! `sensor_msgs/Image` carries them (`step` = `stride_bytes`, padding allowed), copied once into
//! the library's packed RGB.

use vidm::limits::MAX_FRAME_SIDE;
use vidm::pipeline::image::Rgb8;

/// Pixel layouts of [`VidmImage::encoding`] (the names of ROS 2's `sensor_msgs/image_encodings`).
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum VidmEncoding {
    VidmRgb8 = 0,
    VidmBgr8 = 1,
    /// Alpha is ignored.
    VidmRgba8 = 2,
    /// One grey byte a pixel (a mask: non-zero = agent).
    VidmMono8 = 3,
}

/// A borrowed 8-bit image: `height` rows, `stride_bytes` apart, each starting with `width` pixels
/// of `encoding` (a `vidm_encoding` value; a `uint32_t` so an unknown value is an error, not UB).
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct VidmImage {
    pub data: *const u8,
    pub width: u32,
    pub height: u32,
    pub stride_bytes: usize,
    pub encoding: u32,
}

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum ImageError {
    #[error("{what} {index}: data is NULL")]
    Null { what: &'static str, index: usize },
    #[error("{what} {index}: the image is {width}x{height}; it must not be empty")]
    Empty { what: &'static str, index: usize, width: u32, height: u32 },
    #[error("{what} {index}: unknown encoding {encoding} (VIDM_RGB8 0, VIDM_BGR8 1, VIDM_RGBA8 2, VIDM_MONO8 3)")]
    Encoding { what: &'static str, index: usize, encoding: u32 },
    #[error("{what} {index}: stride_bytes {stride} is less than a row of {width} {encoding} pixels ({row} bytes)")]
    Stride { what: &'static str, index: usize, stride: usize, width: u32, encoding: &'static str, row: usize },
    #[error("{what} {index}: the image is {width}x{height}; each side must be at most {MAX_FRAME_SIDE} pixels")]
    TooLarge { what: &'static str, index: usize, width: u32, height: u32 },
    #[error("{what} {index}: {height} rows of stride_bytes {stride} do not fit in the address space")]
    Extent { what: &'static str, index: usize, height: u32, stride: usize },
}

impl ImageError {
    /// The error with the image named as `what` number `index`.
    pub fn of(self, what: &'static str, index: usize) -> ImageError {
        match self {
            ImageError::Null { .. } => ImageError::Null { what, index },
            ImageError::Empty { width, height, .. } => ImageError::Empty { what, index, width, height },
            ImageError::Encoding { encoding, .. } => ImageError::Encoding { what, index, encoding },
            ImageError::Stride { stride, width, encoding, row, .. } => ImageError::Stride { what, index, stride, width, encoding, row },
            ImageError::TooLarge { width, height, .. } => ImageError::TooLarge { what, index, width, height },
            ImageError::Extent { height, stride, .. } => ImageError::Extent { what, index, height, stride },
        }
    }
}

impl VidmEncoding {
    fn from_u32(v: u32) -> Option<VidmEncoding> {
        [VidmEncoding::VidmRgb8, VidmEncoding::VidmBgr8, VidmEncoding::VidmRgba8, VidmEncoding::VidmMono8]
            .into_iter()
            .find(|e| *e as u32 == v)
    }

    fn bytes_per_pixel(self) -> usize {
        match self {
            VidmEncoding::VidmRgb8 | VidmEncoding::VidmBgr8 => 3,
            VidmEncoding::VidmRgba8 => 4,
            VidmEncoding::VidmMono8 => 1,
        }
    }

    fn name(self) -> &'static str {
        match self {
            VidmEncoding::VidmRgb8 => "RGB8",
            VidmEncoding::VidmBgr8 => "BGR8",
            VidmEncoding::VidmRgba8 => "RGBA8",
            VidmEncoding::VidmMono8 => "MONO8",
        }
    }
}

/// The image's packed RGB size in bytes, once its size, encoding and stride are checked (before
/// anything is read or allocated): sides within [`MAX_FRAME_SIDE`], rows within the address space.
pub fn rgb8_bytes(img: &VidmImage) -> Result<u64, ImageError> {
    layout(img).map(|l| l.width as u64 * l.height as u64 * 3)
}

/// What [`to_rgb8`] reads: checked sizes in bytes.
struct Layout {
    encoding: VidmEncoding,
    width: usize,
    height: usize,
    /// Bytes of one row's pixels.
    row: usize,
}

fn layout(img: &VidmImage) -> Result<Layout, ImageError> {
    let (what, index) = ("image", 0);
    let encoding = VidmEncoding::from_u32(img.encoding).ok_or(ImageError::Encoding { what, index, encoding: img.encoding })?;
    if img.data.is_null() {
        return Err(ImageError::Null { what, index });
    }
    let (width, height) = (img.width as usize, img.height as usize);
    if width == 0 || height == 0 {
        return Err(ImageError::Empty { what, index, width: img.width, height: img.height });
    }
    if width > MAX_FRAME_SIDE || height > MAX_FRAME_SIDE {
        return Err(ImageError::TooLarge { what, index, width: img.width, height: img.height });
    }
    // Within MAX_FRAME_SIDE a row of 4-byte pixels cannot overflow.
    let row = width * encoding.bytes_per_pixel();
    if img.stride_bytes < row {
        return Err(ImageError::Stride { what, index, stride: img.stride_bytes, width: img.width, encoding: encoding.name(), row });
    }
    // The last row starts stride_bytes * (height - 1) in: pointer offsets must not exceed isize::MAX.
    let extent = img.stride_bytes.checked_mul(height - 1).and_then(|start| start.checked_add(row));
    if extent.is_none_or(|e| e > isize::MAX as usize) {
        return Err(ImageError::Extent { what, index, height: img.height, stride: img.stride_bytes });
    }
    Ok(Layout { encoding, width, height, row })
}

/// The image as packed RGB (grey replicated into the three channels, as a grey mask PNG loads).
///
/// # Safety
/// `img.data` is NULL or holds `height` rows of `stride_bytes` (the last row needs only its pixels).
pub unsafe fn to_rgb8(img: &VidmImage) -> Result<Rgb8, ImageError> {
    let Layout { encoding, width, height, row } = layout(img)?;
    let mut data = Vec::with_capacity(width * height * 3);
    for y in 0..height {
        // SAFETY: the caller's contract: row y starts stride_bytes * y in (checked not to overflow)
        // and holds `row` bytes.
        let src = std::slice::from_raw_parts(img.data.add(y * img.stride_bytes), row);
        match encoding {
            VidmEncoding::VidmRgb8 => data.extend_from_slice(src),
            VidmEncoding::VidmBgr8 => src.chunks_exact(3).for_each(|p| data.extend_from_slice(&[p[2], p[1], p[0]])),
            VidmEncoding::VidmRgba8 => src.chunks_exact(4).for_each(|p| data.extend_from_slice(&p[..3])),
            VidmEncoding::VidmMono8 => src.iter().for_each(|&g| data.extend_from_slice(&[g; 3])),
        }
    }
    Ok(Rgb8 { width, height, data })
}
