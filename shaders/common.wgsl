// Shared by every kernel family (prepended after the defines).
// Storage arrays that may hold f16 are declared with a type alias per binding (X_T, W_T, ...), set
// from the bound tensor's dtype; kernels convert on load and store and compute in f32.

// Flat invocation index of a 1-D grid folded into x and y (see gpu::grid_1d).
fn flat_id(gid: vec3<u32>, nwg: vec3<u32>, wg: u32) -> u32 {
    return gid.x + gid.y * nwg.x * wg;
}

// Workgroup index of a grid folded into x and y.
fn flat_group(wid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return wid.x + wid.y * nwg.x;
}

fn silu(x: f32) -> f32 {
    return x / (1.0 + exp(-x));
}

// v rounded to the nearest f16, ties to even (as storing it in an f16 array rounds it), as an f32:
// what a kernel reads back after an f16 store of v. Integer arithmetic on the f32 bits, because a
// compiler may fold the float round trip f32(f16(v)) into v (lavapipe does). f16's subnormals
// (multiples of 2^-24) are kept, magnitudes from 65520 on overflow to infinity, NaN and infinity
// pass through.
fn round_to_f16(v: f32) -> f32 {
    let bits = bitcast<u32>(v);
    let sign = bits & 0x80000000u;
    let mag = bits & 0x7fffffffu;
    if (mag >= 0x7f800000u) {
        return v;
    }
    // 65520 is halfway between f16's largest finite value 65504 (odd mantissa) and 2^16.
    if (mag >= 0x477ff000u) {
        return bitcast<f32>(sign | 0x7f800000u);
    }
    // From 2^-14 (f16's smallest normal): keep 10 of the 23 mantissa bits, carrying into the exponent.
    if (mag >= 0x38800000u) {
        return bitcast<f32>(sign | ((mag + 0xfffu + ((mag >> 13u) & 1u)) & 0xffffe000u));
    }
    // Below: a multiple q of 2^-24. Under 2^-25 (exponent field below 102) q rounds to 0.
    let e = mag >> 23u;
    if (e < 102u) {
        return bitcast<f32>(sign);
    }
    // |v| = mant * 2^(e - 150), so q = mant / 2^(126 - e), the shift 14 ..= 24.
    let mant = (mag & 0x7fffffu) | 0x800000u;
    let shift = 126u - e;
    var q = mant >> shift;
    let rem = mant & ((1u << shift) - 1u);
    let half = 1u << (shift - 1u);
    if (rem > half || (rem == half && (q & 1u) == 1u)) {
        q += 1u;
    }
    // q <= 1024: f32(q) and its product with 2^-24 are exact.
    return bitcast<f32>(sign | bitcast<u32>(f32(q) * 5.9604644775390625e-8));
}

// GroupNorm of x from its channel's (mean, rstd, gamma, beta) (group_norm_combine) in the
// reference's order of operations, then SiLU when `with_silu` (a const at every call site). The
// one expression of both norm modes of a conv (group_norm_apply, and conv.wgsl's NORM_INPUT), so
// that they give the same bits.
fn group_normalize(x: f32, n: vec4<f32>, with_silu: bool) -> f32 {
    let y = (x - n.x) * n.y * n.z + n.w;
    if (with_silu) {
        return silu(y);
    }
    return y;
}

// Activations applied by conv epilogues (the ACT define), torchvision's definitions.
const ACT_NONE: u32 = 0u;
const ACT_RELU: u32 = 1u;
// x * relu6(x + 3) / 6
const ACT_HARDSWISH: u32 = 2u;
// relu6(x + 3) / 6
const ACT_HARDSIGMOID: u32 = 3u;

fn activate(x: f32, act: u32) -> f32 {
    switch act {
        case ACT_RELU: {
            return max(x, 0.0);
        }
        case ACT_HARDSWISH: {
            return x * clamp(x + 3.0, 0.0, 6.0) / 6.0;
        }
        case ACT_HARDSIGMOID: {
            return clamp(x + 3.0, 0.0, 6.0) / 6.0;
        }
        default: {
            return x;
        }
    }
}
