// Channel concatenation of (B, C1, S) and (B, C2, S) into (B, C1 + C2, S): the U-Net's
// `cat([h, skip])`, current h first.

struct Params {
    batch: u32,
    c1: u32,
    c2: u32,
    spatial: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> a: array<A_T>;
@group(0) @binding(2) var<storage, read> b: array<B_T>;
@group(0) @binding(3) var<storage, read_write> y: array<Y_T>;

const WG: u32 = 64u;

@compute @workgroup_size(WG)
fn concat_channels(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = flat_id(gid, nwg, WG);
    let c = p.c1 + p.c2;
    if (i >= p.batch * c * p.spatial) {
        return;
    }
    let s = i % p.spatial;
    let ch = (i / p.spatial) % c;
    let row = i / (p.spatial * c);
    if (ch < p.c1) {
        y[i] = Y_T(a[(row * p.c1 + ch) * p.spatial + s]);
    } else {
        y[i] = Y_T(b[(row * p.c2 + ch - p.c1) * p.spatial + s]);
    }
}
