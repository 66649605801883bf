// Per-plane 2x resampling of (planes, H, W): 2x2 average pool (U-Net down ResBlocks) and nearest 2x
// upsampling (U-Net up ResBlocks, VQ decoder). H and W are the input's.

struct Params {
    planes: u32,
    hin: u32,
    win: u32,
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
