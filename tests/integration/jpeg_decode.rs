//! Image decoding against Pillow: every JPEG kind in tests/fixtures/jpeg/ (tools/make_jpeg_fixtures.py)
//! decodes to exactly the bytes Pillow gives, and truncated or corrupt files are errors naming the file.

use std::path::{Path, PathBuf};

use image::DynamicImage;
use turbojpeg::Colorspace;
use vidm::pipeline::preprocess::decode::{decode_image, DecodeError};
use vidm::pipeline::preprocess::{load_frame, load_mask, PreprocessError};

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/jpeg")
}

/// Loads `bytes` as a frame from a file `name` of this test process's own: (the file's path, the result).
fn load_bytes(name: &str, bytes: &[u8]) -> (PathBuf, Result<vidm::pipeline::image::Rgb8, PreprocessError>) {
    let path = std::env::temp_dir().join(format!("vidm-jpeg-{}-{name}", std::process::id()));
    std::fs::write(&path, bytes).unwrap();
    let got = load_frame(&path);
    std::fs::remove_file(&path).unwrap();
    (path, got)
}

#[test]
fn every_jpeg_kind_decodes_to_pillows_bytes() {
    let mut names: Vec<_> =
        std::fs::read_dir(fixtures()).unwrap().map(|e| e.unwrap().path()).filter(|p| p.extension().is_some_and(|e| e == "png")).collect();
    names.sort();
    assert_eq!(names.len(), 12, "the fixture set lost a case: {names:?}");
    for want_path in names {
        let jpeg = want_path.with_extension("jpg");
        let want = image::open(&want_path).unwrap();
        let got = decode_image(&jpeg).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(got.color(), want.color(), "{}", jpeg.display());
        assert_eq!((got.width(), got.height()), (want.width(), want.height()), "{}: no EXIF rotation", jpeg.display());
        let differing = got.as_bytes().iter().zip(want.as_bytes()).filter(|(a, b)| a != b).count();
        assert_eq!(differing, 0, "{}: {differing} of {} values differ from Pillow's", jpeg.display(), want.as_bytes().len());
        // Frames get grey replicated to RGB; masks keep the values as stored.
        assert_eq!(load_frame(&jpeg).unwrap().data, want.to_rgb8().into_raw(), "{}", jpeg.display());
        assert_eq!(load_mask(&jpeg).unwrap().data, want.to_rgb8().into_raw(), "{}", jpeg.display());
    }
}

#[test]
fn cmyk_and_ycck_jpegs_are_refused_naming_the_file() {
    for (name, want) in [("cmyk-37x29.jpg", Colorspace::CMYK), ("ycck-37x29.jpg", Colorspace::YCCK)] {
        let path = fixtures().join(name);
        let err = load_frame(&path).unwrap_err();
        assert!(
            matches!(err, PreprocessError::Decode(DecodeError::UnsupportedJpegColorspace { colorspace, .. }) if colorspace == want),
            "{err:?}"
        );
        assert!(err.to_string().contains(&path.display().to_string()), "{err}");
    }
}

/// Asserts `bytes` (in a file `name`) is refused as a JPEG, with the file in the message.
fn assert_bad_jpeg(name: &str, bytes: &[u8]) {
    let (path, got) = load_bytes(name, bytes);
    let err = got.expect_err(name);
    assert!(matches!(err, PreprocessError::Decode(DecodeError::Jpeg { .. })), "{name}: {err:?}");
    assert!(err.to_string().contains(&path.display().to_string()), "{err}");
}

/// A 256x256 noisy JPEG as cameras write them, from the `image` crate's encoder.
fn photo_jpeg() -> Vec<u8> {
    let mut state = 1u32;
    let img = image::RgbImage::from_fn(256, 256, |x, y| {
        state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
        image::Rgb([x as u8, y as u8, (state >> 24) as u8])
    });
    let mut bytes = Vec::new();
    DynamicImage::ImageRgb8(img).write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Jpeg).unwrap();
    bytes
}

#[test]
fn truncated_jpegs_are_errors_naming_the_file() {
    let photo = photo_jpeg();
    assert!(photo.len() > 20_000, "{}", photo.len());
    load_bytes("photo.jpg", &photo).1.unwrap();
    for cut in [2_000, 5_000, photo.len() / 2, photo.len() - 2] {
        assert_bad_jpeg(&format!("photo-cut-{cut}.jpg"), &photo[..cut]);
    }
    for name in ["progressive-444-64x48.jpg", "restart-420-64x48.jpg", "grey-progressive-64x48.jpg"] {
        let bytes = std::fs::read(fixtures().join(name)).unwrap();
        for cut in [bytes.len() / 2, bytes.len() - 2] {
            assert_bad_jpeg(&format!("cut-{cut}-{name}"), &bytes[..cut]);
        }
    }
    // Only the signature and a header cut short.
    assert_bad_jpeg("soi-only.jpg", &photo[..3]);
    assert_bad_jpeg("header-cut.jpg", &photo[..100]);
}

#[test]
fn corrupt_jpegs_are_errors_naming_the_file() {
    let photo = photo_jpeg();
    // An EOI marker in the middle of the entropy-coded data: the scan ends early.
    let mut early_end = photo.clone();
    early_end[photo.len() / 2..photo.len() / 2 + 2].copy_from_slice(&[0xFF, 0xD9]);
    assert_bad_jpeg("early-eoi.jpg", &early_end);
    // A run of garbage over the middle of the scan.
    let mut garbage = photo.clone();
    garbage[photo.len() / 2..photo.len() / 2 + 64].fill(0xFF);
    assert_bad_jpeg("garbage.jpg", &garbage);
    // A broken frame header (SOF0's precision byte).
    let sof = photo.windows(2).position(|w| w == [0xFF, 0xC0]).unwrap();
    let mut bad_header = photo.clone();
    bad_header[sof + 4] = 3;
    assert_bad_jpeg("bad-precision.jpg", &bad_header);
}

#[test]
fn a_forged_huge_jpeg_header_is_refused_before_decoding() {
    let mut bytes = std::fs::read(fixtures().join("baseline-420-64x48.jpg")).unwrap();
    let sof = bytes.windows(2).position(|w| w == [0xFF, 0xC0]).unwrap();
    // SOF0: marker, length (2), precision (1), height (2), width (2).
    bytes[sof + 5..sof + 9].copy_from_slice(&[0xFD, 0xE8, 0xFD, 0xE8]);
    let (path, got) = load_bytes("huge.jpg", &bytes);
    let err = got.unwrap_err();
    assert!(matches!(err, PreprocessError::Decode(DecodeError::TooLarge { width: 65000, height: 65000, .. })), "{err:?}");
    assert!(err.to_string().contains(&path.display().to_string()), "{err}");
}

#[test]
fn truncated_and_corrupt_pngs_are_errors_naming_the_file() {
    let png = std::fs::read(fixtures().join("baseline-420-64x48.png")).unwrap();
    load_bytes("intact.png", &png).1.unwrap();
    let mut bad_crc = png.clone();
    let idat = png.windows(4).position(|w| w == b"IDAT").unwrap();
    bad_crc[idat + 10] ^= 0x55;
    let cases = [("half.png", png[..png.len() / 2].to_vec()), ("no-iend.png", png[..png.len() - 12].to_vec()), ("bad-crc.png", bad_crc)];
    for (name, bytes) in cases {
        let (path, got) = load_bytes(name, &bytes);
        let err = got.expect_err(name);
        assert!(matches!(err, PreprocessError::Decode(DecodeError::Png { .. })), "{name}: {err:?}");
        assert!(err.to_string().contains(&path.display().to_string()), "{err}");
    }
}
