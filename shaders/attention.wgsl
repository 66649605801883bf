// Multi-head self-attention over all L = T*H*W tokens of a row (all frames jointly, VIDM-SPEC §3.6),
// flash style: keys and values stream through workgroup memory in tiles of TILE_K with an online
// softmax, so the L x L score matrix never exists. One invocation per query token, its query and
// accumulator held as HEAD_DIM / 4 vec4s (2.4x the scalar form's rate on lavapipe).
// qkv (B, 3C, L) in the legacy head-major split: head n's q, k, v are rows n*3d + [0, d, 2d] + j.
// q and k are each scaled by d^-1/4 as the reference does. out (B, C, L), channel n*d + j.

struct Params {
    batch: u32,
    heads: u32,
    tokens: u32,
    scale: f32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> qkv: array<QKV_T>;
@group(0) @binding(2) var<storage, read_write> out: array<OUT_T>;

const WG: u32 = 64u;
const TILE_K: u32 = 16u;
const D4: u32 = HEAD_DIM / 4u;

var<workgroup> k_tile: array<vec4<f32>, TILE_K * D4>;
var<workgroup> v_tile: array<vec4<f32>, TILE_K * D4>;

// Components 4 j4 .. 4 j4 + 3 of token t, whose component j is at base + j * L.
fn load4(base: u32, j4: u32, t: u32) -> vec4<f32> {
    let L = p.tokens;
    let at = base + 4u * j4 * L + t;
    return vec4<f32>(f32(qkv[at]), f32(qkv[at + L]), f32(qkv[at + 2u * L]), f32(qkv[at + 3u * L]));
}

@compute @workgroup_size(WG)
fn attention(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let t = wid.x * WG + lid;
    let head = wid.y;
    let row = wid.z;
    let L = p.tokens;
    let channels = p.heads * HEAD_DIM;
    let q_base = (row * 3u * channels + head * 3u * HEAD_DIM) * L;
    let k_base = q_base + HEAD_DIM * L;
    let v_base = k_base + HEAD_DIM * L;
    let live = t < L;
    let tq = min(t, L - 1u);

    var q: array<vec4<f32>, D4>;
    var acc: array<vec4<f32>, D4>;
    for (var j = 0u; j < D4; j++) {
        q[j] = load4(q_base, j, tq) * p.scale;
        acc[j] = vec4<f32>(0.0);
    }
    var m = -3.0e38;
    var l = 0.0;
    var s: array<f32, TILE_K>;

    for (var s0 = 0u; s0 < L; s0 += TILE_K) {
        let n = min(TILE_K, L - s0);
        workgroupBarrier();
        for (var e = lid; e < TILE_K * D4; e += WG) {
            let key = min(s0 + e / D4, L - 1u);
            k_tile[e] = load4(k_base, e % D4, key) * p.scale;
            v_tile[e] = load4(v_base, e % D4, key);
        }
        workgroupBarrier();

        var tile_max = m;
        for (var k = 0u; k < n; k++) {
            var d = vec4<f32>(0.0);
            for (var j = 0u; j < D4; j++) {
                d = fma(q[j], k_tile[k * D4 + j], d);
            }
            s[k] = (d.x + d.y) + (d.z + d.w);
            tile_max = max(tile_max, s[k]);
        }
        let correction = exp(m - tile_max);
        l *= correction;
        for (var j = 0u; j < D4; j++) {
            acc[j] *= correction;
        }
        for (var k = 0u; k < n; k++) {
            let w = exp(s[k] - tile_max);
            l += w;
            for (var j = 0u; j < D4; j++) {
                acc[j] = fma(vec4<f32>(w), v_tile[k * D4 + j], acc[j]);
            }
        }
        m = tile_max;
    }

    if (live) {
        let o_base = (row * channels + head * HEAD_DIM) * L + t;
        for (var j = 0u; j < D4; j++) {
            let v = acc[j] / l;
            out[o_base + (4u * j) * L] = OUT_T(v.x);
            out[o_base + (4u * j + 1u) * L] = OUT_T(v.y);
            out[o_base + (4u * j + 2u) * L] = OUT_T(v.z);
            out[o_base + (4u * j + 3u) * L] = OUT_T(v.w);
        }
    }
}
