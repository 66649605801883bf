//! The bundled fixture's reference tensors and inputs, for the pre-processing tests.

use crate::pipeline::image::{Rgb8, CHANNELS};
use crate::pipeline::preprocess::{load_frame, load_mask, prepare_frame, PreparedFrame, DEFAULT_DILATION};
use safetensors::{Dtype, SafeTensors};
use std::sync::OnceLock;

pub const FRAMES: usize = 4;
pub const SIZE: usize = 64;

pub fn reference_bytes() -> &'static [u8] {
    static BYTES: OnceLock<Vec<u8>> = OnceLock::new();
    BYTES
        .get_or_init(|| std::fs::read(crate::pipeline::bundled::bundled_file("reference.safetensors")).expect("read reference.safetensors"))
}

pub fn tensor(name: &str, dtype: Dtype) -> (Vec<usize>, Vec<u8>) {
    let st = SafeTensors::deserialize(reference_bytes()).expect("parse reference.safetensors");
    let t = st.tensor(name).unwrap_or_else(|e| panic!("{name}: {e}"));
    assert_eq!(t.dtype(), dtype, "{name}");
    (t.shape().to_vec(), t.data().to_vec())
}

pub fn u8_tensor(name: &str) -> (Vec<usize>, Vec<u8>) {
    tensor(name, Dtype::U8)
}

pub fn f32_tensor(name: &str) -> (Vec<usize>, Vec<f32>) {
    let (shape, bytes) = tensor(name, Dtype::F32);
    (shape, bytes.chunks_exact(4).map(|b| f32::from_le_bytes(b.try_into().unwrap())).collect())
}

/// Frame `i` of a `[N, H, W, 3]` u8 tensor.
pub fn frame(name: &str, i: usize) -> Rgb8 {
    let (shape, data) = u8_tensor(name);
    let (height, width) = (shape[1], shape[2]);
    let len = height * width * CHANNELS;
    Rgb8 { width, height, data: data[i * len..(i + 1) * len].to_vec() }
}

pub fn input_path(dir: &str, i: usize) -> std::path::PathBuf {
    crate::pipeline::bundled::bundled_file(&format!("inputs/{dir}/frame_{i:04}.png"))
}

pub fn prepared(i: usize) -> PreparedFrame {
    let rgb = load_frame(input_path("raw", i)).unwrap();
    let mask = load_mask(input_path("masks", i)).unwrap();
    prepare_frame(&rgb, &mask, SIZE, DEFAULT_DILATION)
}

pub fn assert_bits_eq(got: &[f32], want: &[f32], what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert_eq!(g.to_bits(), w.to_bits(), "{what}[{i}]: {g} != {w}");
    }
}

pub fn pattern(width: usize, height: usize, seed: u32) -> Rgb8 {
    let mut state = seed.wrapping_mul(2_654_435_761).wrapping_add(1);
    let data = (0..width * height * CHANNELS)
        .map(|_| {
            state ^= state << 13;
            state ^= state >> 17;
            state ^= state << 5;
            (state >> 24) as u8
        })
        .collect();
    Rgb8 { width, height, data }
}
