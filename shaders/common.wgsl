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

// GroupNorm of x from its channel's (mean, rstd, gamma, beta) (group_norm_combine) in the
// reference's order of operations, then SiLU when `with_silu` (a const at every call site).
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
