//! The Rust side of each kernel family: a function that records the op (checking shapes, taking the
//! cached pipeline, binding, sizing the grid) and a plain CPU reference of the same op that its tests
//! compare against on random, odd-sized inputs.
//!
//! Activations are (B, C, T, H, W) row-major f32 (T = frames; 1 for the VQ), as in the reference.

pub mod attention;
pub mod concat;
pub mod conv;
pub mod group_norm;
pub mod linear;
pub mod quantize;
pub mod resample;
pub mod sampler;
pub mod temporal;

#[cfg(test)]
pub(crate) mod testing;

/// `(B, C, T, H, W)` of a 5-D activation.
pub(crate) fn dims5(shape: &[usize]) -> [usize; 5] {
    assert_eq!(shape.len(), 5, "expected a (B, C, T, H, W) tensor, got {shape:?}");
    [shape[0], shape[1], shape[2], shape[3], shape[4]]
}

pub(crate) fn u32s(values: &[usize]) -> Vec<u32> {
    values.iter().map(|&v| u32::try_from(v).expect("size fits u32")).collect()
}
