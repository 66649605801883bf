// GroupNorm over (B, C, S) where S = T*H*W: group g of row b is the contiguous block of
// C/groups channels x S, so statistics pool all frames (VIDM-SPEC §3.2a).
// Deterministic two-stage reduction, no float atomics:
//   group_norm_partials: one invocation per CHUNK elements of a group: the chunk's mean and sum of
//     squared deviations (two passes over the chunk);
//   group_norm_combine: one invocation per group merges its chunks in order (Chan et al.) into
//     (mean, 1/sqrt(var + eps)), with no E[x^2]-E[x]^2 cancellation on large inputs, and gives each
//     of the group's channels c its (mean, rstd, gamma[c], beta[c]): all a consumer needs to
//     normalize an element (group_normalize, common.wgsl), so a conv can do it on load;
//   group_norm_apply (APPLY): writes the normalized activation, optionally through SiLU (SILU).

struct Params {
    groups: u32,
    channels: u32,
    spatial: u32,
    total: u32,
    eps: f32,
    chunks: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<X_T>;
@group(0) @binding(2) var<storage, read_write> partials: array<vec2<f32>>;
@group(0) @binding(3) var<storage, read> gamma: array<f32>;
@group(0) @binding(4) var<storage, read> beta: array<f32>;
// Per (batch row, channel): (mean, rstd, gamma, beta).
@group(0) @binding(5) var<storage, read_write> norm: array<vec4<f32>>;
#if APPLY
@group(0) @binding(6) var<storage, read_write> y: array<Y_T>;
#endif

const CHUNK: u32 = 256u;
const WG_SMALL: u32 = 64u;

fn group_channels() -> u32 {
    return p.channels / p.groups;
}

fn group_len() -> u32 {
    return group_channels() * p.spatial;
}

// One invocation per chunk, two sequential passes: no barriers (costly on CPU adapters) and, at
// the full model's sizes, thousands of independent invocations for a GPU.
@compute @workgroup_size(WG_SMALL)
fn group_norm_partials(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let id = flat_id(gid, nwg, WG_SMALL);
    if (id >= arrayLength(&partials)) {
        return;
    }
    let start = (id % p.chunks) * CHUNK;
    let n = min(CHUNK, group_len() - start);
    let base = (id / p.chunks) * group_len() + start;
    var s = 0.0;
    for (var i = 0u; i < n; i++) {
        s += f32(x[base + i]);
    }
    let mean = s / f32(n);
    var m2 = 0.0;
    for (var i = 0u; i < n; i++) {
        let d = f32(x[base + i]) - mean;
        m2 += d * d;
    }
    partials[id] = vec2<f32>(mean, m2);
}


@compute @workgroup_size(WG_SMALL)
fn group_norm_combine(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let group = flat_id(gid, nwg, WG_SMALL);
    if (group * p.chunks >= arrayLength(&partials)) {
        return;
    }
    let len = group_len();
    var mean = 0.0;
    var m2 = 0.0;
    var count = 0.0;
    for (var c = 0u; c < p.chunks; c++) {
        let part = partials[group * p.chunks + c];
        let n = f32(min(CHUNK, len - c * CHUNK));
        let total = count + n;
        let delta = part.x - mean;
        mean += delta * (n / total);
        m2 += part.y + delta * delta * (count * n / total);
        count = total;
    }
    let rstd = 1.0 / sqrt(m2 / count + p.eps);
    // The group's channels are entries group * group_channels() + k of the (row, channel) list.
    let first = group * group_channels();
    for (var k = 0u; k < group_channels(); k++) {
        let c = first % p.channels + k;
        norm[first + k] = vec4<f32>(mean, rstd, gamma[c], beta[c]);
    }
}

#if APPLY
@compute @workgroup_size(WG_SMALL)
fn group_norm_apply(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = flat_id(gid, nwg, WG_SMALL);
    if (i >= p.total) {
        return;
    }
    y[i] = Y_T(group_normalize(f32(x[i]), norm[i / p.spatial], SILU));
}
#endif
