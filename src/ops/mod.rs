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
pub mod peak;
pub mod quantize;
pub mod resample;
pub mod sampler;
pub mod temporal;

#[cfg(test)]
pub(crate) mod testing;

use crate::gpu::FamilyLayout;

/// `(B, C, T, H, W)` of a 5-D activation.
pub(crate) fn dims5(shape: &[usize]) -> [usize; 5] {
    assert_eq!(shape.len(), 5, "expected a (B, C, T, H, W) tensor, got {shape:?}");
    [shape[0], shape[1], shape[2], shape[3], shape[4]]
}

/// A size as a kernel parameter.
pub(crate) fn u32_of(v: usize) -> u32 {
    u32::try_from(v).expect("size fits u32")
}

/// Every family's host-side contract (mirrored structs, named bindings), for the reflection test.
pub const LAYOUTS: &[FamilyLayout] = &[
    attention::LAYOUT,
    concat::LAYOUT,
    conv::LAYOUT,
    group_norm::LAYOUT,
    linear::LAYOUT,
    peak::LAYOUT,
    quantize::LAYOUT,
    resample::LAYOUT,
    sampler::LAYOUT,
    temporal::LAYOUT,
];
