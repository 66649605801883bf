//! The tiny fixture bundled with the source tree (tests/fixtures/vidm-tiny: the authors' code run with
//! random weights): `vidm inpaint`'s no-argument example and the tests' references. Its large files
//! are stored gzip-compressed and unpacked by build.rs into the build directory for the tests; the
//! example's own files (config, model, 4 frames and masks) are also embedded in the binary and
//! unpacked on first use into a cache folder, so an installed binary runs it without the checkout.

use super::output::{write_atomically, WriteError};
use crate::setting::{Setting, Worded, Words};
use std::fmt;
use std::io::Read;
use std::path::{Path, PathBuf};

mod embedded {
    include!(concat!(env!("OUT_DIR"), "/bundled_example.rs"));
}

/// The bundled file `name` (relative to the fixture folder), unpacked where it was compressed.
pub fn bundled_file(name: &str) -> PathBuf {
    let unpacked = Path::new(env!("VIDM_BUNDLED_UNPACKED")).join(name);
    if unpacked.exists() {
        unpacked
    } else {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/vidm-tiny").join(name)
    }
}

#[derive(Debug, thiserror::Error)]
pub enum BundledError {
    #[error("{}", self.in_words(Words::Rust))]
    NotBuiltIn,
    #[error("--{given} was given without --{missing}: give both (the bundled example runs only when neither is given)")]
    HalfAClip { given: &'static str, missing: &'static str },
    #[error("unpacking the bundled example's {name}: {message}")]
    Unpack { name: String, message: String },
    #[error(transparent)]
    Write(#[from] WriteError),
}

impl Worded for BundledError {
    fn write_in(&self, words: Words, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            BundledError::NotBuiltIn => write!(
                f,
                "this vidm was built without tests/fixtures/vidm-tiny, so it has no bundled example: give {} and the frames and masks",
                Setting::Weights.word(words)
            ),
            other => fmt::Display::fmt(other, f),
        }
    }
}

/// The bundled example's files, unpacked.
#[derive(Clone, Debug)]
pub struct Example {
    pub weights: PathBuf,
    pub config: PathBuf,
    pub frames: PathBuf,
    pub masks: PathBuf,
}

/// The folder the example is unpacked into: `$XDG_CACHE_HOME/vidm` or `~/.cache/vidm`, else the
/// temporary folder, with one subfolder per embedded content (named by its CRC-32).
fn cache_dir() -> PathBuf {
    let base = std::env::var_os("XDG_CACHE_HOME")
        .filter(|v| !v.is_empty())
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").filter(|v| !v.is_empty()).map(|h| PathBuf::from(h).join(".cache")))
        .unwrap_or_else(std::env::temp_dir);
    let mut crc = crc32fast::Hasher::new();
    for (name, bytes) in embedded::FILES {
        crc.update(name.as_bytes());
        crc.update(bytes);
    }
    base.join("vidm").join(format!("example-{:08x}", crc.finalize()))
}

impl Example {
    /// Unpacks the embedded example (once; each file written atomically, so concurrent first runs
    /// agree) and returns its paths.
    pub fn unpack() -> Result<Example, BundledError> {
        if embedded::FILES.is_empty() {
            return Err(BundledError::NotBuiltIn);
        }
        let dir = cache_dir();
        let done = dir.join("complete");
        if !done.exists() {
            for (name, bytes) in embedded::FILES {
                let unpack_error = |e: std::io::Error| BundledError::Unpack { name: name.to_string(), message: e.to_string() };
                let (target, contents) = match name.strip_suffix(".gz") {
                    Some(plain) => {
                        let mut out = Vec::new();
                        flate2::read::GzDecoder::new(*bytes).read_to_end(&mut out).map_err(unpack_error)?;
                        (plain, out)
                    }
                    None => (*name, bytes.to_vec()),
                };
                write_atomically(&dir.join(target), |tmp| Ok(std::fs::write(tmp, &contents)?))?;
            }
            write_atomically(&done, |tmp| Ok(std::fs::write(tmp, b"")?))?;
        }
        Ok(Example {
            weights: dir.join("model.safetensors"),
            config: dir.join("config.yaml"),
            frames: dir.join("inputs/raw"),
            masks: dir.join("inputs/masks"),
        })
    }
}

/// The clip `vidm inpaint` runs: the given frames and masks folders, or with neither the bundled
/// example's (`Some(example)`); one without the other is an error.
pub fn clip_or_example(frames: Option<PathBuf>, masks: Option<PathBuf>) -> Result<(PathBuf, PathBuf, Option<Example>), BundledError> {
    match (frames, masks) {
        (Some(f), Some(m)) => Ok((f, m, None)),
        (Some(_), None) => Err(BundledError::HalfAClip { given: "frames", missing: "masks" }),
        (None, Some(_)) => Err(BundledError::HalfAClip { given: "masks", missing: "frames" }),
        (None, None) => {
            let example = Example::unpack()?;
            Ok((example.frames.clone(), example.masks.clone(), Some(example)))
        }
    }
}

/// What `vidm inpaint` reads, after the bundled example has stood in for what was not given.
#[derive(Clone, Debug)]
pub struct InpaintInputs {
    pub weights: PathBuf,
    pub config: Option<PathBuf>,
    pub frames: PathBuf,
    pub masks: PathBuf,
    /// The weights are the bundled example's random ones.
    pub example_weights: bool,
}

/// `vidm inpaint`'s inputs: without `--weights` the example's model (and its config unless
/// `--config` is given); without both `--frames` and `--masks` the example's clip.
pub fn inpaint_inputs(
    weights: Option<PathBuf>,
    config: Option<PathBuf>,
    frames: Option<PathBuf>,
    masks: Option<PathBuf>,
) -> Result<InpaintInputs, BundledError> {
    let (frames, masks, example) = clip_or_example(frames, masks)?;
    match weights {
        Some(weights) => Ok(InpaintInputs { weights, config, frames, masks, example_weights: false }),
        None => {
            let example = match example {
                Some(e) => e,
                None => Example::unpack()?,
            };
            Ok(InpaintInputs { weights: example.weights, config: config.or(Some(example.config)), frames, masks, example_weights: true })
        }
    }
}
