// Per-frame 2-D convolution, KSIZE x KSIZE, stride STRIDE, dilation DILATION, zero padding `pad` on
// the top/left (the bottom/right padding follows from the output size, which gives the VQ encoder's
// asymmetric pad).
// Layout (B, C, T, H, W): frame f of batch row b is one image. The weights are repacked at load as
// [ci][ky][kx][cout4] vec4s (the GEMM's K x N operand). Schedules of the same implicit GEMM:
//   conv2d_subgroup (under SUBGROUP): lanes over output pixels, weights broadcast across the
//     subgroup (below): on lavapipe 2-4x the rate of conv2d; picked by the tuner.
//   conv2d: register blocks, no shared memory (the default on CPU adapters, where every
//     workgroup-memory access is a gather): 8 output channels x 4 adjacent columns.
//   conv2d_tiled: 64 pixels x 64 channels per workgroup through workgroup-memory tiles of K = 16
//     (for GPUs), 4 x 4 per invocation.
//   conv2d_depthwise: groups = channels (MobileNetV3), weights packed as [ky][kx][c4] vec4s, one
//     invocation per 4 adjacent columns and 4 channels, each input loaded once per kernel row.
// Prologue: NORM_INPUT normalizes each loaded input with its channel's GroupNorm (then SiLU under
// SILU), so the normalized activation is never written; the padding stays zero, as the reference
// pads the normalized activation. With f16 activations it is rounded to f16 (NORM_F16), as the
// separate apply pass stores it. SCALE_INPUT multiplies it by scale[b, ci] (squeeze-excitation).
// Every schedule and norm mode gives the same bits: the GEMM's K runs (ci, ky, kx) in order, one
// fma per tap (padding taps add an exact 0), and the epilogue is the one `store`.
// Epilogue: + bias, + emb[co] (HAS_EMB, the ResBlock timestep projection), + residual (HAS_RESIDUAL),
// then the activation ACT (ACT_NONE, ACT_RELU, ACT_HARDSWISH, ACT_HARDSIGMOID: common.wgsl).
// emb and residual are stored like y (Y_T); bias and scale are f32.

struct Params {
    batch: u32,
    frames: u32,
    cin: u32,
    hin: u32,
    win: u32,
    cout: u32,
    hout: u32,
    wout: u32,
    pad: u32,
    cout4: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<X_T>;
@group(0) @binding(2) var<storage, read> w: array<vec4<W_T>>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> y: array<Y_T>;
#if HAS_EMB
@group(0) @binding(5) var<storage, read> emb: array<Y_T>;
#endif
#if HAS_RESIDUAL
@group(0) @binding(6) var<storage, read> residual: array<Y_T>;
#endif
#if NORM_INPUT
// Per (batch row, input channel): (mean, rstd, gamma, beta), shaders/group_norm.wgsl.
@group(0) @binding(7) var<storage, read> norm: array<vec4<f32>>;
#endif
#if SCALE_INPUT
// Per (batch row, input channel).
@group(0) @binding(8) var<storage, read> scale: array<f32>;
#endif

const WG: u32 = 64u;
// Input columns the 4 adjacent outputs of the register schedule read per kernel row.
const SPAN: u32 = 3u * STRIDE + (KSIZE - 1u) * DILATION + 1u;
// Where the span is wider than its 4 x KSIZE taps (dilated 3x3s from dilation 5 on: ASPP's 12/24/36
// read 28/52/76 columns for 12 taps), only the taps are loaded, as tap (kx, j) at kx * 4 + j.
const DENSE: bool = SPAN <= 4u * KSIZE;
const LOADS: u32 = min(SPAN, 4u * KSIZE);

// Column offset (from ox0 * STRIDE) of load s of a kernel row.
fn load_offset(s: u32) -> u32 {
    if (DENSE) {
        return s;
    }
    return (s % 4u) * STRIDE + (s / 4u) * DILATION;
}

// The load that output column j of the 4 takes at kernel column kx.
fn load_index(j: u32, kx: u32) -> u32 {
    if (DENSE) {
        return j * STRIDE + kx * DILATION;
    }
    return kx * 4u + j;
}

// The input columns one kernel row of 4 adjacent outputs from column ox0 loads (`load_offset`), each
// clamped into the image, and whether it is inside (outside: the padding, zeroed by `keep`).
struct RowLoads {
    col: array<u32, LOADS>,
    keep: array<f32, LOADS>,
}

fn row_loads(ox0: u32) -> RowLoads {
    var r: RowLoads;
    for (var s = 0u; s < LOADS; s++) {
        let ix = i32(ox0 * STRIDE + load_offset(s)) - i32(p.pad);
        r.keep[s] = select(0.0, 1.0, ix >= 0 && ix < i32(p.win));
        r.col[s] = u32(clamp(ix, 0, i32(p.win) - 1));
    }
    return r;
}

// What `input_value` takes for input channel ci of batch row b: the GroupNorm parameters, or the
// scale as (0, 1, scale, 0).
fn input_norm(b: u32, ci: u32) -> vec4<f32> {
#if NORM_INPUT
    return norm[b * p.cin + ci];
#else
#if SCALE_INPUT
    return vec4<f32>(0.0, 1.0, scale[b * p.cin + ci], 0.0);
#else
    return vec4<f32>(0.0);
#endif
#endif
}

// Whether the normalized input is rounded to f16 as it is loaded: where the norm is applied by a
// pass of its own (group_norm_apply) instead, that pass stores it in the recording's activation type,
// which is y's (both are Recorder::alloc'd), and every schedule must give the same bits.
const NORM_F16: bool = f32(Y_T(0.1)) != 0.1;

// A loaded input as the GEMM uses it.
fn input_value(v: f32, n: vec4<f32>) -> f32 {
#if NORM_INPUT
    let normed = group_normalize(v, n, SILU);
    if (NORM_F16) {
        return round_to_f16(normed);
    }
    return normed;
#else
#if SCALE_INPUT
    return v * n.z;
#else
    return v;
#endif
#endif
}

@compute @workgroup_size(WG)
fn conv2d(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let id = flat_id(gid, nwg, WG);
    let xq_count = (p.wout + 3u) / 4u;
    let cq_count = (p.cout4 + 1u) / 2u;
    if (id >= xq_count * p.hout * cq_count * p.batch * p.frames) {
        return;
    }
    let ox0 = (id % xq_count) * 4u;
    let oy = (id / xq_count) % p.hout;
    // Two vec4s of output channels: cq and cq + 1 (clamped; its results are dropped past cout).
    let cq = ((id / (xq_count * p.hout)) % cq_count) * 2u;
    let cq_hi = min(cq + 1u, p.cout4 - 1u);
    let image = id / (xq_count * p.hout * cq_count);
    let b = image / p.frames;
    let f = image % p.frames;

    let plane_in = p.hin * p.win;
    let channel_stride = p.frames * plane_in;
    let in_base = b * p.cin * channel_stride + f * plane_in;
    // The 4 outputs of a row read SPAN adjacent inputs per kernel row: load each once.
    var cols = row_loads(ox0);
    var lo = array<vec4<f32>, 4>(vec4<f32>(0.0), vec4<f32>(0.0), vec4<f32>(0.0), vec4<f32>(0.0));
    var hi = array<vec4<f32>, 4>(vec4<f32>(0.0), vec4<f32>(0.0), vec4<f32>(0.0), vec4<f32>(0.0));
    var xv: array<f32, LOADS>;
    for (var ci = 0u; ci < p.cin; ci++) {
        let c_base = in_base + ci * channel_stride;
        let n = input_norm(b, ci);
        for (var ky = 0u; ky < KSIZE; ky++) {
            let iy = i32(oy * STRIDE + ky * DILATION) - i32(p.pad);
            if (iy < 0 || iy >= i32(p.hin)) {
                continue;
            }
            let row = c_base + u32(iy) * p.win;
            for (var s = 0u; s < LOADS; s++) {
                xv[s] = input_value(f32(x[row + cols.col[s]]), n) * cols.keep[s];
            }
            let w_row = (ci * KSIZE + ky) * KSIZE * p.cout4;
            for (var kx = 0u; kx < KSIZE; kx++) {
                let w_lo = vec4<f32>(w[w_row + kx * p.cout4 + cq]);
                let w_hi = vec4<f32>(w[w_row + kx * p.cout4 + cq_hi]);
                for (var j = 0u; j < 4u; j++) {
                    let v = vec4<f32>(xv[load_index(j, kx)]);
                    lo[j] = fma(v, w_lo, lo[j]);
                    hi[j] = fma(v, w_hi, hi[j]);
                }
            }
        }
    }

    for (var c = 0u; c < 4u; c++) {
        for (var j = 0u; j < 4u; j++) {
            if (ox0 + j < p.wout) {
                store(b, f, cq * 4u + c, oy * p.wout + ox0 + j, lo[j][c]);
                store(b, f, cq * 4u + 4u + c, oy * p.wout + ox0 + j, hi[j][c]);
            }
        }
    }
}

// y at (b, co, f, pixel) = act(acc + bias + emb + residual), for co < cout.
fn store(b: u32, f: u32, co: u32, pixel: u32, acc: f32) {
    if (co >= p.cout) {
        return;
    }
    let at = ((b * p.cout + co) * p.frames + f) * p.hout * p.wout + pixel;
    var v = acc + bias[co];
#if HAS_EMB
    v += f32(emb[co]);
#endif
#if HAS_RESIDUAL
    v += f32(residual[at]);
#endif
    y[at] = Y_T(activate(v, ACT));
}

#if SUBGROUP
// Subgroup schedule: the GEMM's rows (a batch row's output pixels over all its frames) run across
// the lanes, PIX per invocation WG apart, its columns (CH8 x 8 output channels per workgroup) are the
// same for every lane. Each weight is loaded by one lane of each 8 and broadcast to the others
// (on a CPU adapter one subgroup is one SIMD register: a lane-to-lane shuffle instead of 8 gathers),
// each input by the lane of its pixel: PIX + CH8 loads per tap for 8 x PIX x CH8 fmas. Needs
// subgroups of at least 8 lanes, all active: out-of-range pixels compute a clamped one, dropped.
// Grid: flat workgroups over (channel blocks, pixel blocks, batch rows), channel blocks fastest.
@compute @workgroup_size(WG)
fn conv2d_subgroup(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                   @builtin(local_invocation_index) lid: u32, @builtin(subgroup_invocation_id) lane: u32) {
    let group = flat_group(wid, nwg);
    let plane_out = p.hout * p.wout;
    let rows = p.frames * plane_out;
    let channel_blocks = (p.cout + CH8 * 8u - 1u) / (CH8 * 8u);
    let row_blocks = (rows + WG * PIX - 1u) / (WG * PIX);
    if (group >= channel_blocks * row_blocks * p.batch) {
        return;
    }
    let co0 = (group % channel_blocks) * CH8 * 8u;
    let row0 = ((group / channel_blocks) % row_blocks) * WG * PIX + lid;
    let b = group / (channel_blocks * row_blocks);
    let plane_in = p.hin * p.win;
    let channel_stride = p.frames * plane_in;
    let in_base = b * p.cin * channel_stride;
    // Tap (0, 0) of each pixel: its input row and column, and its offset in the batch row's channel.
    var iy0: array<i32, PIX>;
    var ix0: array<i32, PIX>;
    var at0: array<i32, PIX>;
    for (var i = 0u; i < PIX; i++) {
        let row = min(row0 + i * WG, rows - 1u);
        let pixel = row % plane_out;
        iy0[i] = i32((pixel / p.wout) * STRIDE) - i32(p.pad);
        ix0[i] = i32((pixel % p.wout) * STRIDE) - i32(p.pad);
        at0[i] = i32((row / plane_out) * plane_in) + iy0[i] * i32(p.win) + ix0[i];
    }
    // The weight this lane loads for its 8 channels of each block (the last channel past cout).
    let lane_co = co0 + lane % 8u;
    var acc: array<array<f32, 8>, PIX * CH8>;
    var xv: array<f32, PIX>;
    for (var ci = 0u; ci < p.cin; ci++) {
        let c_base = i32(in_base + ci * channel_stride);
        let n = input_norm(b, ci);
        for (var ky = 0u; ky < KSIZE; ky++) {
            for (var kx = 0u; kx < KSIZE; kx++) {
                let tap = i32(ky * DILATION * p.win + kx * DILATION);
                for (var i = 0u; i < PIX; i++) {
                    // In the padding the load's index may be anywhere (the bounds checks keep
                    // it inside x); its value is dropped.
                    let v = input_value(f32(x[u32(c_base + at0[i] + tap)]), n);
                    if (PADDED) {
                        let inside = u32(iy0[i] + i32(ky * DILATION)) < p.hin && u32(ix0[i] + i32(kx * DILATION)) < p.win;
                        xv[i] = select(0.0, v, inside);
                    } else {
                        xv[i] = v;
                    }
                }
                let w_at = ((ci * KSIZE + ky) * KSIZE + kx) * p.cout4;
                for (var c = 0u; c < CH8; c++) {
                    let co = min(lane_co + c * 8u, p.cout - 1u);
                    let wv = lanes8(f32(w[w_at + co / 4u][co % 4u]));
                    for (var e = 0u; e < 8u; e++) {
                        for (var i = 0u; i < PIX; i++) {
                            acc[i * CH8 + c][e] = fma(xv[i], wv[e], acc[i * CH8 + c][e]);
                        }
                    }
                }
            }
        }
    }
    for (var i = 0u; i < PIX; i++) {
        let row = row0 + i * WG;
        if (row < rows) {
            for (var c = 0u; c < CH8; c++) {
                for (var e = 0u; e < 8u; e++) {
                    store(b, row / plane_out, co0 + c * 8u + e, row % plane_out, acc[i * CH8 + c][e]);
                }
            }
        }
    }
}

// v of lanes 0..7, in every lane.
fn lanes8(v: f32) -> array<f32, 8> {
    return array<f32, 8>(subgroupBroadcast(v, 0u), subgroupBroadcast(v, 1u), subgroupBroadcast(v, 2u), subgroupBroadcast(v, 3u),
                         subgroupBroadcast(v, 4u), subgroupBroadcast(v, 5u), subgroupBroadcast(v, 6u), subgroupBroadcast(v, 7u));
}
#endif

const TILE_M: u32 = 64u;
const TILE_N4: u32 = 16u;
const TILE_K: u32 = 16u;
var<workgroup> a_tile: array<vec4<f32>, TILE_K * TILE_M / 4u>;
var<workgroup> b_tile: array<vec4<f32>, TILE_K * TILE_N4>;

// Input value of GEMM row `pixel` (of image b, f), column k = (ci, ky, kx); 0 in the padding.
fn im2col(b: u32, f: u32, pixel: u32, k: u32) -> f32 {
    let taps = KSIZE * KSIZE;
    if (pixel >= p.hout * p.wout || k >= p.cin * taps) {
        return 0.0;
    }
    let ci = k / taps;
    let ky = (k % taps) / KSIZE;
    let kx = k % KSIZE;
    let iy = i32((pixel / p.wout) * STRIDE + ky * DILATION) - i32(p.pad);
    let ix = i32((pixel % p.wout) * STRIDE + kx * DILATION) - i32(p.pad);
    if (iy < 0 || ix < 0 || iy >= i32(p.hin) || ix >= i32(p.win)) {
        return 0.0;
    }
    let v = f32(x[((b * p.cin + ci) * p.frames + f) * p.hin * p.win + u32(iy) * p.win + u32(ix)]);
    return input_value(v, input_norm(b, ci));
}

// Grid: (pixel tiles, channel tiles, images).
@compute @workgroup_size(256)
fn conv2d_tiled(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let image = wid.z;
    let b = image / p.frames;
    let f = image % p.frames;
    let m0 = wid.x * TILE_M;
    let n4 = wid.y * TILE_N4;
    let tx = lid % TILE_N4;
    let ty = lid / TILE_N4;
    let k_total = p.cin * KSIZE * KSIZE;
    var acc = array<vec4<f32>, 4>(vec4<f32>(0.0), vec4<f32>(0.0), vec4<f32>(0.0), vec4<f32>(0.0));
    for (var k0 = 0u; k0 < k_total; k0 += TILE_K) {
        // A: TILE_K x TILE_M, stored k-major as vec4s of 4 adjacent pixels; one vec4 per invocation.
        let ak = lid / (TILE_M / 4u);
        let am = (lid % (TILE_M / 4u)) * 4u;
        a_tile[lid] = vec4<f32>(im2col(b, f, m0 + am, k0 + ak), im2col(b, f, m0 + am + 1u, k0 + ak),
                                im2col(b, f, m0 + am + 2u, k0 + ak), im2col(b, f, m0 + am + 3u, k0 + ak));
        // B: TILE_K x TILE_N4 vec4s of the packed weights.
        let bk = k0 + lid / TILE_N4;
        let bn = n4 + lid % TILE_N4;
        b_tile[lid] = select(vec4<f32>(0.0), vec4<f32>(w[min(bk, k_total - 1u) * p.cout4 + min(bn, p.cout4 - 1u)]), bk < k_total && bn < p.cout4);
        workgroupBarrier();
        for (var kk = 0u; kk < TILE_K; kk++) {
            let a = a_tile[kk * (TILE_M / 4u) + ty];
            let wv = b_tile[kk * TILE_N4 + tx];
            for (var i = 0u; i < 4u; i++) {
                acc[i] = fma(vec4<f32>(a[i]), wv, acc[i]);
            }
        }
        workgroupBarrier();
    }
    for (var i = 0u; i < 4u; i++) {
        let pixel = m0 + ty * 4u + i;
        if (pixel < p.hout * p.wout) {
            for (var c = 0u; c < 4u; c++) {
                store(b, f, (n4 + tx) * 4u + c, pixel, acc[i][c]);
            }
        }
    }
}

// Grid: one invocation per (image, vec4 of channels, output row, 4 adjacent output columns);
// cin == cout. As in the register schedule, the 4 outputs of a kernel row read SPAN adjacent inputs
// of each channel, loaded once: KSIZE x SPAN loads per 4 outputs rather than KSIZE² per output
// (3x3: 1.5 loads per output and kernel row instead of 3; 5x5 stride 2: 2.75 instead of 5).
@compute @workgroup_size(WG)
fn conv2d_depthwise(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let id = flat_id(gid, nwg, WG);
    let xq_count = (p.wout + 3u) / 4u;
    if (id >= xq_count * p.hout * p.cout4 * p.batch * p.frames) {
        return;
    }
    let ox0 = (id % xq_count) * 4u;
    let oy = (id / xq_count) % p.hout;
    let cq = (id / (xq_count * p.hout)) % p.cout4;
    let image = id / (xq_count * p.hout * p.cout4);
    let b = image / p.frames;
    let f = image % p.frames;
    let plane_in = p.hin * p.win;
    let channel_stride = p.frames * plane_in;
    // Channels past cin read the last one; their results are dropped by `store`.
    var base: array<u32, 4>;
    var n: array<vec4<f32>, 4>;
    for (var c = 0u; c < 4u; c++) {
        let ci = min(cq * 4u + c, p.cin - 1u);
        base[c] = (b * p.cin + ci) * channel_stride + f * plane_in;
        n[c] = input_norm(b, ci);
    }
    var cols = row_loads(ox0);
    var acc = array<vec4<f32>, 4>(vec4<f32>(0.0), vec4<f32>(0.0), vec4<f32>(0.0), vec4<f32>(0.0));
    var xv: array<vec4<f32>, LOADS>;
    for (var ky = 0u; ky < KSIZE; ky++) {
        let iy = i32(oy * STRIDE + ky * DILATION) - i32(p.pad);
        if (iy < 0 || iy >= i32(p.hin)) {
            continue;
        }
        let row = u32(iy) * p.win;
        for (var s = 0u; s < LOADS; s++) {
            let at = row + cols.col[s];
            xv[s] = vec4<f32>(input_value(f32(x[base[0] + at]), n[0]), input_value(f32(x[base[1] + at]), n[1]),
                              input_value(f32(x[base[2] + at]), n[2]), input_value(f32(x[base[3] + at]), n[3])) * cols.keep[s];
        }
        for (var kx = 0u; kx < KSIZE; kx++) {
            let wv = vec4<f32>(w[(ky * KSIZE + kx) * p.cout4 + cq]);
            for (var j = 0u; j < 4u; j++) {
                acc[j] = fma(xv[load_index(j, kx)], wv, acc[j]);
            }
        }
    }
    for (var j = 0u; j < 4u; j++) {
        if (ox0 + j < p.wout) {
            for (var c = 0u; c < 4u; c++) {
                store(b, f, cq * 4u + c, oy * p.wout + ox0 + j, acc[j][c]);
            }
        }
    }
}
