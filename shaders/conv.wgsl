// Per-frame 2-D convolution, KSIZE x KSIZE, stride STRIDE, zero padding `pad` on the top/left (the
// bottom/right padding follows from the output size, which gives the VQ encoder's asymmetric pad).
// Layout (B, C, T, H, W): frame f of batch row b is one image. Each invocation computes 4 output
// channels x 4 adjacent output columns from register accumulators; the weights are repacked at load
// as [ci][ky][kx][cout4] vec4s so one load feeds 16 FMAs.
// Epilogue: + bias, + emb[co] (HAS_EMB, the ResBlock timestep projection), + residual (HAS_RESIDUAL).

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
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> w: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> y: array<f32>;
#if HAS_EMB
@group(0) @binding(5) var<storage, read> emb: array<f32>;
#endif
#if HAS_RESIDUAL
@group(0) @binding(6) var<storage, read> residual: array<f32>;
#endif

const WG: u32 = 64u;
const SPAN: u32 = 3u * STRIDE + KSIZE;

@compute @workgroup_size(WG)
fn conv2d(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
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
    let in_base = b * p.cin * channel_stride + f * plane_in;
    // The 4 outputs of a row read SPAN adjacent inputs per kernel row: load each once. Columns
    // outside the image read a clamped address and are zeroed by `keep`.
    var col: array<u32, SPAN>;
    var keep: array<f32, SPAN>;
    for (var s = 0u; s < SPAN; s++) {
        let ix = i32(ox0 * STRIDE + s) - i32(p.pad);
        keep[s] = select(0.0, 1.0, ix >= 0 && ix < i32(p.win));
        col[s] = u32(clamp(ix, 0, i32(p.win) - 1));
    }
    var acc = array<vec4<f32>, 4>(vec4<f32>(0.0), vec4<f32>(0.0), vec4<f32>(0.0), vec4<f32>(0.0));
    var xv: array<f32, SPAN>;
    for (var ci = 0u; ci < p.cin; ci++) {
        let c_base = in_base + ci * channel_stride;
        for (var ky = 0u; ky < KSIZE; ky++) {
            let iy = i32(oy * STRIDE + ky) - i32(p.pad);
            if (iy < 0 || iy >= i32(p.hin)) {
                continue;
            }
            let row = c_base + u32(iy) * p.win;
            for (var s = 0u; s < SPAN; s++) {
                xv[s] = x[row + col[s]] * keep[s];
            }
            let w_row = (ci * KSIZE + ky) * KSIZE * p.cout4 + cq;
            for (var kx = 0u; kx < KSIZE; kx++) {
                let wv = w[w_row + kx * p.cout4];
                for (var j = 0u; j < 4u; j++) {
                    acc[j] = fma(vec4<f32>(xv[j * STRIDE + kx]), wv, acc[j]);
                }
            }
        }
    }

    let plane_out = p.hout * p.wout;
    for (var c = 0u; c < 4u; c++) {
        let co = cq * 4u + c;
        if (co >= p.cout) {
            break;
        }
        var shift = bias[co];
#if HAS_EMB
        shift += emb[co];
#endif
        let out_base = ((b * p.cout + co) * p.frames + f) * plane_out + oy * p.wout;
        for (var j = 0u; j < 4u; j++) {
            let ox = ox0 + j;
            if (ox >= p.wout) {
                break;
            }
            var v = acc[j][c] + shift;
#if HAS_RESIDUAL
            v += residual[out_base + ox];
#endif
            y[out_base + ox] = v;
        }
    }
}
