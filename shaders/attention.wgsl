// Multi-head self-attention over all L = T*H*W tokens of a row (all frames jointly, VIDM-SPEC §3.6),
// flash style: keys and values stream through workgroup memory in tiles of TILE_K with an online
// softmax, so the L x L score matrix never exists. One invocation per query token.
// qkv (B, 3C, L) in the legacy head-major split: head n's q, k, v are rows n*3d + [0, d, 2d] + j.
// q and k are each scaled by d^-1/4 as the reference does. out (B, C, L), channel n*d + j.

struct Params {
    batch: u32,
    heads: u32,
    tokens: u32,
    scale: f32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> qkv: array<f32>;
@group(0) @binding(2) var<storage, read_write> out: array<f32>;

const WG: u32 = 64u;
const TILE_K: u32 = 16u;

var<workgroup> k_tile: array<f32, TILE_K * HEAD_DIM>;
var<workgroup> v_tile: array<f32, TILE_K * HEAD_DIM>;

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

    var q: array<f32, HEAD_DIM>;
    var acc: array<f32, HEAD_DIM>;
    for (var j = 0u; j < HEAD_DIM; j++) {
        q[j] = qkv[q_base + j * L + tq] * p.scale;
        acc[j] = 0.0;
    }
    var m = -3.0e38;
    var l = 0.0;
    var s: array<f32, TILE_K>;

    for (var s0 = 0u; s0 < L; s0 += TILE_K) {
        let n = min(TILE_K, L - s0);
        workgroupBarrier();
        for (var e = lid; e < TILE_K * HEAD_DIM; e += WG) {
            let key = e / HEAD_DIM;
            let j = e % HEAD_DIM;
            let src = j * L + min(s0 + key, L - 1u);
            k_tile[e] = qkv[k_base + src] * p.scale;
            v_tile[e] = qkv[v_base + src];
        }
        workgroupBarrier();

        var tile_max = m;
        for (var k = 0u; k < n; k++) {
            var dot = 0.0;
            for (var j = 0u; j < HEAD_DIM; j++) {
                dot += q[j] * k_tile[k * HEAD_DIM + j];
            }
            s[k] = dot;
            tile_max = max(tile_max, dot);
        }
        let correction = exp(m - tile_max);
        l *= correction;
        for (var j = 0u; j < HEAD_DIM; j++) {
            acc[j] *= correction;
        }
        for (var k = 0u; k < n; k++) {
            let w = exp(s[k] - tile_max);
            l += w;
            for (var j = 0u; j < HEAD_DIM; j++) {
                acc[j] += w * v_tile[k * HEAD_DIM + j];
            }
        }
        m = tile_max;
    }

    if (live) {
        let o_base = (row * channels + head * HEAD_DIM) * L + t;
        for (var j = 0u; j < HEAD_DIM; j++) {
            out[o_base + j * L] = acc[j] / l;
        }
    }
}
