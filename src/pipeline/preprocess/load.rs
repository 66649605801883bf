//! Loading frames and masks from PNG/JPEG files, as the demo's imageio reads them.

use std::path::{Path, PathBuf};

use image::DynamicImage;

use super::decode::{decode_image, DecodeError};
use crate::pipeline::image::Rgb8;

/// Why a frame or mask file could not be loaded; every message names the file.
#[derive(Debug, thiserror::Error)]
pub enum PreprocessError {
    #[error(transparent)]
    Decode(#[from] DecodeError),
    #[error(
        "mask {} has pixel format {color:?}; expected 8-bit grey, grey+alpha, RGB or RGBA",
        path.display()
    )]
    UnsupportedMaskFormat { path: PathBuf, color: image::ColorType },
}

/// Loads a PNG or JPEG frame of any size as RGB8 (grey is replicated, alpha dropped, 16-bit
/// samples scaled to 8 bits).
///
/// 8-bit PNGs and JPEGs decode to the bytes imageio gives (see [`decode_image`]).
pub fn load_frame(path: impl AsRef<Path>) -> Result<Rgb8, PreprocessError> {
    let img = decode_image(path.as_ref())?.into_rgb8();
    let (width, height) = (img.width() as usize, img.height() as usize);
    Ok(Rgb8 { width, height, data: img.into_raw() })
}

/// Loads an 8-bit mask with 1, 2, 3 or 4 channels. Grey is replicated to 3 channels and alpha
/// is dropped, without any colour conversion: the values stay as stored.
pub fn load_mask(path: impl AsRef<Path>) -> Result<Rgb8, PreprocessError> {
    let path = path.as_ref();
    let img = decode_image(path)?;
    let (width, height) = (img.width() as usize, img.height() as usize);
    let data = match img {
        DynamicImage::ImageRgb8(rgb) => rgb.into_raw(),
        DynamicImage::ImageRgba8(rgba) => rgba.into_raw().chunks_exact(4).flat_map(|p| [p[0], p[1], p[2]]).collect(),
        DynamicImage::ImageLuma8(grey) => grey.into_raw().into_iter().flat_map(|v| [v; 3]).collect(),
        DynamicImage::ImageLumaA8(grey_alpha) => grey_alpha.into_raw().chunks_exact(2).flat_map(|p| [p[0]; 3]).collect(),
        other => return Err(PreprocessError::UnsupportedMaskFormat { path: path.to_path_buf(), color: other.color() }),
    };
    Ok(Rgb8 { width, height, data })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::preprocess::fixture::*;

    fn temp_path(name: &str) -> PathBuf {
        std::env::temp_dir().join(format!("vidm-preprocess-{}-{name}", std::process::id()))
    }

    #[test]
    fn fixture_loaders_match_the_demos_imageio_reads() {
        for i in 0..FRAMES {
            assert_eq!(load_frame(input_path("raw", i)).unwrap(), frame("input.raw_rgb", i), "frame {i}");
            assert_eq!(load_mask(input_path("masks", i)).unwrap(), frame("input.raw_mask", i), "mask {i}");
        }
    }

    #[test]
    fn missing_file_error_names_the_file() {
        let path = temp_path("does-not-exist.png");
        let err = load_frame(&path).unwrap_err();
        assert!(matches!(err, PreprocessError::Decode(DecodeError::Read { .. })), "{err:?}");
        assert!(err.to_string().contains(&path.display().to_string()), "{err}");
        assert!(load_mask(&path).is_err());
    }

    #[test]
    fn non_image_error_names_the_file() {
        let path = temp_path("not-an-image.png");
        std::fs::write(&path, b"this is not a PNG").unwrap();
        let frame_err = load_frame(&path).unwrap_err();
        let mask_err = load_mask(&path).unwrap_err();
        std::fs::remove_file(&path).unwrap();
        for err in [frame_err, mask_err] {
            assert!(matches!(err, PreprocessError::Decode(DecodeError::UnknownFormat { .. })), "{err:?}");
            assert!(err.to_string().contains(&path.display().to_string()), "{err}");
        }
    }

    #[test]
    fn masks_with_1_2_or_4_channels_become_3_channels() {
        let grey = image::GrayImage::from_raw(2, 1, vec![0, 255]).unwrap();
        let grey_alpha = image::GrayAlphaImage::from_raw(2, 1, vec![0, 7, 255, 0]).unwrap();
        let rgba = image::RgbaImage::from_raw(2, 1, vec![1, 2, 3, 0, 4, 5, 6, 9]).unwrap();
        let cases: [(&str, DynamicImage, [u8; 6]); 3] = [
            ("grey.png", grey.into(), [0, 0, 0, 255, 255, 255]),
            ("grey-alpha.png", grey_alpha.into(), [0, 0, 0, 255, 255, 255]),
            ("rgba.png", rgba.into(), [1, 2, 3, 4, 5, 6]),
        ];
        for (name, img, want) in cases {
            let path = temp_path(name);
            img.save(&path).unwrap();
            let mask = load_mask(&path);
            std::fs::remove_file(&path).unwrap();
            let mask = mask.unwrap();
            assert_eq!((mask.width, mask.height, mask.data.as_slice()), (2, 1, want.as_slice()), "{name}");
        }
    }

    #[test]
    fn sixteen_bit_mask_is_rejected_naming_the_file() {
        let path = temp_path("mask16.png");
        image::ImageBuffer::<image::Luma<u16>, _>::from_raw(1, 1, vec![4000u16]).unwrap().save(&path).unwrap();
        let err = load_mask(&path).unwrap_err();
        std::fs::remove_file(&path).unwrap();
        assert!(matches!(err, PreprocessError::UnsupportedMaskFormat { .. }), "{err:?}");
        assert!(err.to_string().contains(&path.display().to_string()), "{err}");
    }
}
