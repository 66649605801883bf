// VQ nearest-codebook quantisation (taming VectorQuantizer2): for each latent position z (C values),
// k* = argmin_k (|z|^2 + |e_k|^2) - 2 z.e_k in f32, first index on ties; z_q = z + (e_k* - z) as the
// reference computes it (straight-through form, not bit-equal to e_k* for large z).
// argmax_channels: the same per-position selection over a segmenter's class logits (z with
// `channels` classes): the first class of highest logit, as torch.argmax.

struct Params {
    positions: u32,
    codes: u32,
    channels: u32,
    plane: u32,
    // 1.0, read at run time so the compiler cannot fold z + (e - z) into e.
    one: f32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> z: array<f32>;
@group(0) @binding(2) var<storage, read> codebook: array<f32>;
@group(0) @binding(3) var<storage, read_write> indices: array<u32>;
@group(0) @binding(4) var<storage, read_write> zq: array<f32>;

const WG: u32 = 64u;
const MAX_CHANNELS: u32 = 8u;

@compute @workgroup_size(WG)
fn quantize(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = flat_id(gid, nwg, WG);
    if (i >= p.positions) {
        return;
    }
    let b = i / p.plane;
    let s = i % p.plane;
    var v: array<f32, MAX_CHANNELS>;
    var zz = 0.0;
    for (var c = 0u; c < p.channels; c++) {
        v[c] = z[(b * p.channels + c) * p.plane + s];
        zz += v[c] * v[c];
    }
    var best = 0u;
    var best_d = 0.0;
    for (var k = 0u; k < p.codes; k++) {
        var ee = 0.0;
        var ze = 0.0;
        for (var c = 0u; c < p.channels; c++) {
            let e = codebook[k * p.channels + c];
            ee += e * e;
            ze += v[c] * e;
        }
        let d = (zz + ee) - 2.0 * ze;
        if (k == 0u || d < best_d) {
            best = k;
            best_d = d;
        }
    }
    indices[i] = best;
    for (var c = 0u; c < p.channels; c++) {
        zq[(b * p.channels + c) * p.plane + s] = v[c] + (codebook[best * p.channels + c] - v[c]) * p.one;
    }
}

@compute @workgroup_size(WG)
fn argmax_channels(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = flat_id(gid, nwg, WG);
    if (i >= p.positions) {
        return;
    }
    let base = (i / p.plane) * p.channels * p.plane + i % p.plane;
    var best = 0u;
    var best_v = z[base];
    for (var c = 1u; c < p.channels; c++) {
        let v = z[base + c * p.plane];
        if (v > best_v) {
            best = c;
            best_v = v;
        }
    }
    indices[i] = best;
}
