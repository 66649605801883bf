//! Decoding an image file to 8-bit pixels, with named errors.
//!
//! JPEG goes through libjpeg-turbo (TurboJPEG) with its defaults, accurate integer IDCT and smooth
//! ("fancy") chroma upsampling: the settings Pillow, imageio and OpenCV decode with, so a JPEG
//! frame gets the reference pipeline's exact bytes. PNG goes through the `image` crate, which is
//! lossless and so exact already. A truncated or corrupt file is an error, never a padded image.

use std::path::{Path, PathBuf};

use image::{DynamicImage, GrayImage, ImageFormat, RgbImage};
use turbojpeg::{Colorspace, Decompressor, PixelFormat};

const PNG_SIGNATURE: &[u8] = b"\x89PNG\r\n\x1a\n";
/// SOI followed by the first marker's 0xFF.
const JPEG_SIGNATURE: &[u8] = &[0xFF, 0xD8, 0xFF];
/// The most decoded bytes a JPEG may claim: the `image` crate's default allocation limit, which
/// guards the PNG path, so a small file with a forged header cannot claim gigabytes.
pub const MAX_DECODED_BYTES: usize = 512 << 20;
/// More scans than any encoder writes (libjpeg-turbo's tools suggest this bound): a progressive
/// file crafted with many thousands of scans would otherwise take minutes of CPU.
const MAX_PROGRESSIVE_SCANS: u32 = 500;

/// Why an image file could not be decoded; every message names the file.
#[derive(Debug, thiserror::Error)]
pub enum DecodeError {
    #[error("cannot read image file {}: {cause}", path.display())]
    Read { path: PathBuf, cause: std::io::Error },
    #[error("{} is neither a PNG nor a JPEG file (its first bytes match neither signature)", path.display())]
    UnknownFormat { path: PathBuf },
    #[error("{} is not a decodable PNG image (truncated or corrupt): {cause}", path.display())]
    Png { path: PathBuf, cause: image::ImageError },
    /// libjpeg-turbo's warnings ("Premature end of JPEG file", "Corrupt JPEG data: ...") count as
    /// errors: the library would otherwise hand back an image padded with grey.
    #[error("{} is not a decodable JPEG image (truncated or corrupt): {cause}", path.display())]
    Jpeg { path: PathBuf, cause: turbojpeg::Error },
    #[error(
        "JPEG {} is in the {colorspace:?} colour space; only YCbCr, RGB and greyscale JPEGs are read \
         (the reference pipeline's imageio would hand its 4 ink channels over as they are): convert it to RGB first",
        path.display()
    )]
    UnsupportedJpegColorspace { path: PathBuf, colorspace: Colorspace },
    #[error("JPEG {} claims {width}x{height} pixels, more than the {} MiB an image may decode to", path.display(), MAX_DECODED_BYTES >> 20)]
    TooLarge { path: PathBuf, width: usize, height: usize },
}

/// Decodes a PNG or JPEG file, told apart by its signature, not its name.
///
/// A JPEG comes back as 8-bit grey or RGB (no EXIF rotation, as imageio and Pillow's `open`);
/// a PNG in its stored pixel format.
pub fn decode_image(path: &Path) -> Result<DynamicImage, DecodeError> {
    let bytes = std::fs::read(path).map_err(|cause| DecodeError::Read { path: path.to_path_buf(), cause })?;
    if bytes.starts_with(JPEG_SIGNATURE) {
        decode_jpeg(path, &bytes)
    } else if bytes.starts_with(PNG_SIGNATURE) {
        image::load_from_memory_with_format(&bytes, ImageFormat::Png).map_err(|cause| DecodeError::Png { path: path.to_path_buf(), cause })
    } else {
        Err(DecodeError::UnknownFormat { path: path.to_path_buf() })
    }
}

fn decode_jpeg(path: &Path, bytes: &[u8]) -> Result<DynamicImage, DecodeError> {
    let jpeg_error = |cause| DecodeError::Jpeg { path: path.to_path_buf(), cause };
    let mut decompressor = Decompressor::new().map_err(jpeg_error)?;
    let header = decompressor.read_header(bytes).map_err(jpeg_error)?;
    let (format, channels) = match header.colorspace {
        Colorspace::Gray => (PixelFormat::GRAY, 1),
        Colorspace::YCbCr | Colorspace::RGB => (PixelFormat::RGB, 3),
        colorspace => return Err(DecodeError::UnsupportedJpegColorspace { path: path.to_path_buf(), colorspace }),
    };
    let (width, height) = (header.width, header.height);
    if width.saturating_mul(height).saturating_mul(channels) > MAX_DECODED_BYTES {
        return Err(DecodeError::TooLarge { path: path.to_path_buf(), width, height });
    }
    decompressor.set_scan_limit(MAX_PROGRESSIVE_SCANS).map_err(jpeg_error)?;
    let mut pixels = vec![0; width * height * channels];
    let output = turbojpeg::Image { pixels: pixels.as_mut_slice(), width, pitch: width * channels, height, format };
    decompressor.decompress(bytes, output).map_err(jpeg_error)?;
    let (w, h) = (width as u32, height as u32);
    let img = match channels {
        1 => GrayImage::from_raw(w, h, pixels).map(DynamicImage::ImageLuma8),
        _ => RgbImage::from_raw(w, h, pixels).map(DynamicImage::ImageRgb8),
    };
    Ok(img.expect("the buffer was sized for this image"))
}
