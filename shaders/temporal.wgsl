// The weight-free temporal baseline inpainter: per row, the target's hole is filled with the pixels
// its context frames show (the nearest in time first); what no frame shows is filled smoothly from
// its border, a harmonic (Laplace) fill solved coarse to fine on a pyramid.
// frames (rows, T, 3, plane) and masks (rows, T, plane) hold each row's frames, context oldest
// first, target last; masks are 1 on the agent. value (rows, 3, h*w) and known (rows, h*w) are one
// pyramid level, coarse_value / coarse_known the next coarser one (hc x wc).

struct Params {
    rows: u32,
    frames: u32,
    h: u32,
    w: u32,
    hc: u32,
    wc: u32,
    parity: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> frames: array<f32>;
@group(0) @binding(2) var<storage, read> masks: array<f32>;
@group(0) @binding(3) var<storage, read_write> value: array<f32>;
@group(0) @binding(4) var<storage, read_write> known: array<f32>;
@group(0) @binding(5) var<storage, read_write> coarse_value: array<f32>;
@group(0) @binding(6) var<storage, read_write> coarse_known: array<f32>;

const WG: u32 = 64u;
// What a level holds where no frame shows anything at all (a fully masked row).
const UNSEEN: f32 = 127.5;

@compute @workgroup_size(WG)
fn copy_visible(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = flat_id(gid, nwg, WG);
    let plane = p.h * p.w;
    if (i >= p.rows * plane) {
        return;
    }
    let s = i % plane;
    let row = i / plane;
    // The target (slot T-1), then the context from the nearest slot back.
    var slot = i32(p.frames) - 1;
    for (; slot >= 0; slot--) {
        if (masks[(row * p.frames + u32(slot)) * plane + s] < 0.5) {
            break;
        }
    }
    for (var c = 0u; c < 3u; c++) {
        var v = 0.0;
        if (slot >= 0) {
            v = frames[((row * p.frames + u32(slot)) * 3u + c) * plane + s];
        }
        value[(row * 3u + c) * plane + s] = v;
    }
    known[i] = select(0.0, 1.0, slot >= 0);
}

// Coarse pixel = mean of its known 2x2 children (clipped at odd edges); known if any child is.
@compute @workgroup_size(WG)
fn pull(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = flat_id(gid, nwg, WG);
    let cplane = p.hc * p.wc;
    if (i >= p.rows * cplane) {
        return;
    }
    let x = i % p.wc;
    let y = (i / p.wc) % p.hc;
    let row = i / cplane;
    let plane = p.h * p.w;
    var weight = 0.0;
    var sum = vec3<f32>(0.0);
    for (var dy = 0u; dy < 2u; dy++) {
        for (var dx = 0u; dx < 2u; dx++) {
            let fy = 2u * y + dy;
            let fx = 2u * x + dx;
            if (fy < p.h && fx < p.w) {
                let s = fy * p.w + fx;
                let k = known[row * plane + s];
                weight += k;
                sum += k * vec3<f32>(value[(row * 3u) * plane + s], value[(row * 3u + 1u) * plane + s], value[(row * 3u + 2u) * plane + s]);
            }
        }
    }
    let cs = i % cplane;
    for (var c = 0u; c < 3u; c++) {
        coarse_value[(row * 3u + c) * cplane + cs] = select(UNSEEN, sum[c] / weight, weight > 0.0);
    }
    coarse_known[i] = select(0.0, 1.0, weight > 0.0);
}

// Unknown fine pixels start from the bilinear interpolation of the coarser level's solution.
@compute @workgroup_size(WG)
fn push(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = flat_id(gid, nwg, WG);
    let plane = p.h * p.w;
    if (i >= p.rows * plane || known[i] > 0.5) {
        return;
    }
    let x = i % p.w;
    let y = (i / p.w) % p.h;
    let row = i / plane;
    // Coarse pixel j covers fine pixels 2j and 2j + 1: its centre is at fine 2j + 0.5.
    let sx = clamp((f32(x) - 0.5) * 0.5, 0.0, f32(p.wc - 1u));
    let sy = clamp((f32(y) - 0.5) * 0.5, 0.0, f32(p.hc - 1u));
    let x0 = u32(sx);
    let y0 = u32(sy);
    let x1 = min(x0 + 1u, p.wc - 1u);
    let y1 = min(y0 + 1u, p.hc - 1u);
    let fx = sx - f32(x0);
    let fy = sy - f32(y0);
    let cplane = p.hc * p.wc;
    for (var c = 0u; c < 3u; c++) {
        let base = (row * 3u + c) * cplane;
        let top = coarse_value[base + y0 * p.wc + x0] * (1.0 - fx) + coarse_value[base + y0 * p.wc + x1] * fx;
        let bottom = coarse_value[base + y1 * p.wc + x0] * (1.0 - fx) + coarse_value[base + y1 * p.wc + x1] * fx;
        value[(row * 3u + c) * plane + y * p.w + x] = top * (1.0 - fy) + bottom * fy;
    }
}

// One half (x + y = parity mod 2) of a red-black Gauss-Seidel sweep: each unknown pixel becomes the
// mean of its in-image 4-neighbours, which all have the other parity, so updating in place is safe.
@compute @workgroup_size(WG)
fn relax(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = flat_id(gid, nwg, WG);
    let plane = p.h * p.w;
    if (i >= p.rows * plane) {
        return;
    }
    let x = i % p.w;
    let y = (i / p.w) % p.h;
    if (((x + y) & 1u) != p.parity || known[i] > 0.5) {
        return;
    }
    let row = i / plane;
    for (var c = 0u; c < 3u; c++) {
        let base = (row * 3u + c) * plane;
        let s = base + y * p.w + x;
        var sum = 0.0;
        var n = 0.0;
        if (y > 0u) {
            sum += value[s - p.w];
            n += 1.0;
        }
        if (y + 1u < p.h) {
            sum += value[s + p.w];
            n += 1.0;
        }
        if (x > 0u) {
            sum += value[s - 1u];
            n += 1.0;
        }
        if (x + 1u < p.w) {
            sum += value[s + 1u];
            n += 1.0;
        }
        if (n > 0.0) {
            value[s] = sum / n;
        }
    }
}
