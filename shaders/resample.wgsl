// Per-plane resampling of (planes, H, W): 2x2 average pool (U-Net down ResBlocks), nearest 2x
// upsampling (U-Net up ResBlocks, VQ decoder), and for DeepLabV3: 3x3/2 max pool with padding 1
// (ResNet's stem), global average pool to 1x1 (squeeze-excitation, ASPP pooling) and bilinear
// resize with align_corners=False (F.interpolate: ASPP pooling, the logits). hin/win are the
// input's, hout/wout the output's.

struct Params {
    planes: u32,
    hin: u32,
    win: u32,
    hout: u32,
    wout: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<X_T>;
@group(0) @binding(2) var<storage, read_write> y: array<Y_T>;

const WG: u32 = 64u;

@compute @workgroup_size(WG)
fn avg_pool2x2(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = flat_id(gid, nwg, WG);
    let wout = p.win / 2u;
    let hout = p.hin / 2u;
    if (i >= p.planes * hout * wout) {
        return;
    }
    let ox = i % wout;
    let oy = (i / wout) % hout;
    let plane = i / (wout * hout);
    let top = plane * p.hin * p.win + 2u * oy * p.win + 2u * ox;
    y[i] = Y_T((f32(x[top]) + f32(x[top + 1u]) + f32(x[top + p.win]) + f32(x[top + p.win + 1u])) * 0.25);
}

@compute @workgroup_size(WG)
fn upsample_nearest2x(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = flat_id(gid, nwg, WG);
    let wout = p.win * 2u;
    let hout = p.hin * 2u;
    if (i >= p.planes * hout * wout) {
        return;
    }
    let ox = i % wout;
    let oy = (i / wout) % hout;
    let plane = i / (wout * hout);
    y[i] = Y_T(x[plane * p.hin * p.win + (oy / 2u) * p.win + ox / 2u]);
}

@compute @workgroup_size(WG)
fn max_pool3x3s2(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = flat_id(gid, nwg, WG);
    if (i >= p.planes * p.hout * p.wout) {
        return;
    }
    let ox = i % p.wout;
    let oy = (i / p.wout) % p.hout;
    let base = (i / (p.wout * p.hout)) * p.hin * p.win;
    // Rows and columns 2o-1 .. 2o+1 inside the plane: the padding never wins.
    var best = -3.4028235e38;
    for (var iy = max(2u * oy, 1u) - 1u; iy < min(2u * oy + 2u, p.hin); iy++) {
        for (var ix = max(2u * ox, 1u) - 1u; ix < min(2u * ox + 2u, p.win); ix++) {
            best = max(best, f32(x[base + iy * p.win + ix]));
        }
    }
    y[i] = Y_T(best);
}

// One invocation per plane, summed in order.
@compute @workgroup_size(WG)
fn global_avg_pool(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let plane = flat_id(gid, nwg, WG);
    if (plane >= p.planes) {
        return;
    }
    let n = p.hin * p.win;
    var s = 0.0;
    for (var j = 0u; j < n; j++) {
        s += f32(x[plane * n + j]);
    }
    y[plane] = Y_T(s / f32(n));
}

// PyTorch's area_pixel_compute_source_index / compute_source_index_and_lambda for one axis:
// (first index, second index, weight of the second).
fn bilinear_source(o: u32, input: u32, output: u32) -> vec3<f32> {
    if (input == output) {
        return vec3<f32>(f32(o), f32(o), 0.0);
    }
    let src = max(f32(input) / f32(output) * (f32(o) + 0.5) - 0.5, 0.0);
    let i0 = min(u32(floor(src)), input - 1u);
    let i1 = min(i0 + 1u, input - 1u);
    return vec3<f32>(f32(i0), f32(i1), clamp(src - f32(i0), 0.0, 1.0));
}

@compute @workgroup_size(WG)
fn resize_bilinear(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = flat_id(gid, nwg, WG);
    if (i >= p.planes * p.hout * p.wout) {
        return;
    }
    let sx = bilinear_source(i % p.wout, p.win, p.wout);
    let sy = bilinear_source((i / p.wout) % p.hout, p.hin, p.hout);
    let base = (i / (p.wout * p.hout)) * p.hin * p.win;
    let r0 = base + u32(sy.x) * p.win;
    let r1 = base + u32(sy.y) * p.win;
    let top = f32(x[r0 + u32(sx.x)]) * (1.0 - sx.z) + f32(x[r0 + u32(sx.y)]) * sx.z;
    let bottom = f32(x[r1 + u32(sx.x)]) * (1.0 - sx.z) + f32(x[r1 + u32(sx.y)]) * sx.z;
    y[i] = Y_T(top * (1.0 - sy.z) + bottom * sy.z);
}
