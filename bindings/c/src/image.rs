//! Images handed over by C: `{data, width, height, stride_bytes, encoding}`, as a ROS 2
//! `sensor_msgs/Image` carries them (`step` = `stride_bytes`, padding allowed), handed to the
//! library as views of their bytes (it checks them and copies them in once).

use vidm::pipeline::pixels::{PixelEncoding, PixelError, PixelLayout, PixelView};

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

/// What C alone can get wrong about an image (a NULL pointer, an encoding number that is none);
/// every other check is the library's ([`PixelLayout::extent`]).
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum ImageError {
    #[error("{what} {index}: data is NULL")]
    Null { what: &'static str, index: usize },
    #[error("{what} {index}: unknown encoding {encoding} (VIDM_RGB8 0, VIDM_BGR8 1, VIDM_RGBA8 2, VIDM_MONO8 3)")]
    Encoding { what: &'static str, index: usize, encoding: u32 },
    #[error(transparent)]
    Layout(#[from] PixelError),
}

impl vidm::setting::Worded for ImageError {
    fn write_in(&self, words: vidm::setting::Words, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ImageError::Layout(e) => e.write_in(words, f),
            other => std::fmt::Display::fmt(other, f),
        }
    }
}

impl VidmEncoding {
    fn from_u32(v: u32) -> Option<PixelEncoding> {
        let c = [VidmEncoding::VidmRgb8, VidmEncoding::VidmBgr8, VidmEncoding::VidmRgba8, VidmEncoding::VidmMono8];
        let library = [PixelEncoding::Rgb8, PixelEncoding::Bgr8, PixelEncoding::Rgba8, PixelEncoding::Mono8];
        c.into_iter().position(|e| e as u32 == v).map(|i| library[i])
    }
}

/// The image's layout, `what` `index` naming it: its encoding, pointer, sides and stride checked
/// before any byte is read.
pub fn layout(img: &VidmImage, what: &'static str, index: usize) -> Result<PixelLayout, ImageError> {
    let encoding = VidmEncoding::from_u32(img.encoding).ok_or(ImageError::Encoding { what, index, encoding: img.encoding })?;
    if img.data.is_null() {
        return Err(ImageError::Null { what, index });
    }
    let layout = PixelLayout { width: img.width as usize, height: img.height as usize, stride: img.stride_bytes, encoding };
    layout.extent(what, index)?;
    Ok(layout)
}

/// The library's view of the image's bytes, once [`layout`] accepted it.
///
/// # Safety
/// `img.data` holds `height` rows of `stride_bytes` (the last row needs only its pixels), valid for `'a`.
pub unsafe fn view<'a>(img: &VidmImage, layout: PixelLayout, what: &'static str, index: usize) -> Result<PixelView<'a>, ImageError> {
    let extent = layout.extent(what, index)?;
    // SAFETY: the caller's contract; `extent` is within isize::MAX (checked).
    let data = std::slice::from_raw_parts(img.data, extent);
    Ok(PixelView::new(data, layout, what, index)?)
}
