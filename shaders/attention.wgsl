// Multi-head self-attention over all L = T*H*W tokens of a row (all frames jointly, VIDM-SPEC §3.6),
// flash style: keys and values stream through workgroup memory in tiles of TILE_K with an online
// softmax, so the L x L score matrix never exists. Each invocation holds QT queries (the QT define:
// 1 is the per-query schedule; 4 and 8 register-tile queries so that each K/V vec4 read from
// workgroup memory serves QT queries), each query and accumulator as HEAD_DIM / 4 vec4s.
// Queries of a workgroup: wid.x * WG * QT + qi * WG + lid for qi < QT (adjacent lanes, adjacent tokens).
// qkv (B, 3C, L) in the legacy head-major split: head n's q, k, v are rows n*3d + [0, d, 2d] + j.
// q and k are each scaled by d^-1/4 as the reference does. out (B, C, L), channel n*d + j.
// Defines: HEAD_DIM (a multiple of 4), QT, TILE_K, QKV_T, OUT_T; BLOCKED (the blocked loop orders:
// scores in KEY_BLOCK x QT register blocks, values with the accumulators of one head vec4 held
// across a tile's keys) else the per-query kernel's key-by-key order.
// Every schedule gives the same bits: only the loop nesting differs, never the arithmetic of a
// query. Each score is dot4_add over j = 0 .. D4 from 0; the softmax state is rescaled once per
// tile, all TILE_K scores (masked ones included) in key order; each accumulator component is
// acc * correction, then one fma per key in key order; the output is acc * (1 / l).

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
const D4: u32 = HEAD_DIM / 4u;
// Below every real score (the first tile has a live key, so a running max is always real); masked
// keys past L score this and weigh exp(-huge) = 0.
const NEG: f32 = -3.0e38;

var<workgroup> k_tile: array<vec4<f32>, TILE_K * D4>;
var<workgroup> v_tile: array<vec4<f32>, TILE_K * D4>;

// Components 4 j4 .. 4 j4 + 3 of token t, whose component j is at base + j * L.
fn load4(base: u32, j4: u32, t: u32) -> vec4<f32> {
    let L = p.tokens;
    let at = base + 4u * j4 * L + t;
    return vec4<f32>(f32(qkv[at]), f32(qkv[at + L]), f32(qkv[at + 2u * L]), f32(qkv[at + 3u * L]));
}

// Components 4 j4 .. 4 j4 + 3 of output token t, component j at base + j * L.
fn store4(base: u32, j4: u32, t: u32, v: vec4<f32>) {
    let L = p.tokens;
    let at = base + 4u * j4 * L + t;
    out[at] = OUT_T(v.x);
    out[at + L] = OUT_T(v.y);
    out[at + 2u * L] = OUT_T(v.z);
    out[at + 3u * L] = OUT_T(v.w);
}

// c + a . b as a chain of scalar FMAs, x to w: every schedule computes a score as this chain over
// the head's vec4s in order, from 0.
fn dot4_add(a: vec4<f32>, b: vec4<f32>, c: f32) -> f32 {
    return fma(a.w, b.w, fma(a.z, b.z, fma(a.y, b.y, fma(a.x, b.x, c))));
}

// Keys s0 .. s0 + TILE_K of the head into k_tile (scaled) and v_tile; keys past L repeat key L - 1
// (their scores are masked).
fn load_tile(k_base: u32, v_base: u32, s0: u32, lid: u32) {
    let L = p.tokens;
    for (var e = lid; e < TILE_K * D4; e += WG) {
        let key = min(s0 + e / D4, L - 1u);
        k_tile[e] = load4(k_base, e % D4, key) * p.scale;
        v_tile[e] = load4(v_base, e % D4, key);
    }
}

@compute @workgroup_size(WG)
fn attention(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let head = wid.y;
    let row = wid.z;
    let L = p.tokens;
    let channels = p.heads * HEAD_DIM;
    let q_base = (row * 3u * channels + head * 3u * HEAD_DIM) * L;
    let k_base = q_base + HEAD_DIM * L;
    let v_base = k_base + HEAD_DIM * L;
    let t0 = wid.x * WG * QT + lid;

    // Per query: its vec4s, accumulator, running max m and sum l, and this tile's scores s
    // (then weights).
    var q: array<array<vec4<f32>, D4>, QT>;
    var acc: array<array<vec4<f32>, D4>, QT>;
    var m: array<f32, QT>;
    var l: array<f32, QT>;
    var s: array<array<f32, TILE_K>, QT>;
    for (var qi = 0u; qi < QT; qi++) {
        let tq = min(t0 + qi * WG, L - 1u);
        for (var j = 0u; j < D4; j++) {
            q[qi][j] = load4(q_base, j, tq) * p.scale;
            acc[qi][j] = vec4<f32>(0.0);
        }
        m[qi] = NEG;
        l[qi] = 0.0;
    }

    for (var s0 = 0u; s0 < L; s0 += TILE_K) {
        let n = min(TILE_K, L - s0);
        workgroupBarrier();
        load_tile(k_base, v_base, s0, lid);
        workgroupBarrier();

#if BLOCKED
        // Scores in blocks of KEY_BLOCK keys x QT queries, scalar accumulators: per head vec4, QT
        // query vec4s and KEY_BLOCK key vec4s feed QT * KEY_BLOCK dot products.
        for (var k0 = 0u; k0 < TILE_K; k0 += KEY_BLOCK) {
            var d: array<array<f32, KEY_BLOCK>, QT>;
            for (var qi = 0u; qi < QT; qi++) {
                for (var kk = 0u; kk < KEY_BLOCK; kk++) {
                    d[qi][kk] = 0.0;
                }
            }
            for (var j = 0u; j < D4; j++) {
                for (var kk = 0u; kk < KEY_BLOCK; kk++) {
                    let kv = k_tile[(k0 + kk) * D4 + j];
                    for (var qi = 0u; qi < QT; qi++) {
                        d[qi][kk] = dot4_add(q[qi][j], kv, d[qi][kk]);
                    }
                }
            }
            for (var kk = 0u; kk < KEY_BLOCK; kk++) {
                let live = k0 + kk < n;
                for (var qi = 0u; qi < QT; qi++) {
                    s[qi][k0 + kk] = select(NEG, d[qi][kk], live);
                }
            }
        }
#else
        // Scores key by key: each key vec4 read once for all QT queries.
        for (var k = 0u; k < TILE_K; k++) {
            var d: array<f32, QT>;
            for (var qi = 0u; qi < QT; qi++) {
                d[qi] = 0.0;
            }
            for (var j = 0u; j < D4; j++) {
                let kv = k_tile[k * D4 + j];
                for (var qi = 0u; qi < QT; qi++) {
                    d[qi] = dot4_add(q[qi][j], kv, d[qi]);
                }
            }
            let live = k < n;
            for (var qi = 0u; qi < QT; qi++) {
                s[qi][k] = select(NEG, d[qi], live);
            }
        }
#endif

        // Online softmax: the new running max, the correction of the old state, scores turned
        // into weights.
        var correction: array<f32, QT>;
        for (var qi = 0u; qi < QT; qi++) {
            var tile_max = m[qi];
            for (var k = 0u; k < TILE_K; k++) {
                tile_max = max(tile_max, s[qi][k]);
            }
            correction[qi] = exp(m[qi] - tile_max);
            var sum = l[qi] * correction[qi];
            for (var k = 0u; k < TILE_K; k++) {
                let w = exp(s[qi][k] - tile_max);
                s[qi][k] = w;
                sum += w;
            }
            l[qi] = sum;
            m[qi] = tile_max;
        }

#if BLOCKED
        // Weighted values head vec4 by head vec4: the QT accumulators of one vec4 stay in
        // registers across the tile's keys, each value vec4 read once for all QT queries.
        for (var j = 0u; j < D4; j++) {
            var a: array<vec4<f32>, QT>;
            for (var qi = 0u; qi < QT; qi++) {
                a[qi] = acc[qi][j] * correction[qi];
            }
            for (var k = 0u; k < TILE_K; k++) {
                let vv = v_tile[k * D4 + j];
                for (var qi = 0u; qi < QT; qi++) {
                    a[qi] = fma(vec4<f32>(s[qi][k]), vv, a[qi]);
                }
            }
            for (var qi = 0u; qi < QT; qi++) {
                acc[qi][j] = a[qi];
            }
        }
#else
        // Weighted values key by key.
        for (var qi = 0u; qi < QT; qi++) {
            for (var j = 0u; j < D4; j++) {
                acc[qi][j] *= correction[qi];
            }
        }
        for (var k = 0u; k < TILE_K; k++) {
            for (var j = 0u; j < D4; j++) {
                let vv = v_tile[k * D4 + j];
                for (var qi = 0u; qi < QT; qi++) {
                    acc[qi][j] = fma(vec4<f32>(s[qi][k]), vv, acc[qi][j]);
                }
            }
        }
#endif
    }

    let o_base = (row * channels + head * HEAD_DIM) * L;
    for (var qi = 0u; qi < QT; qi++) {
        let t = t0 + qi * WG;
        if (t < L) {
            let inv = 1.0 / l[qi];
            for (var j = 0u; j < D4; j++) {
                store4(o_base, j, t, acc[qi][j] * inv);
            }
        }
    }
}
