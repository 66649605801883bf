// y[r, o] = bias[o] + sum_i W[o, i] * act(x[x_offset + r * in + i]), act = SiLU when SILU_INPUT.
// Small matrix-vector products: the timestep MLP and the ResBlocks' embedding projections.

struct Params {
    rows: u32,
    in_features: u32,
    out_features: u32,
    x_offset: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<X_T>;
@group(0) @binding(2) var<storage, read> w: array<W_T>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> y: array<Y_T>;

const WG: u32 = 64u;

@compute @workgroup_size(WG)
fn linear(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let id = flat_id(gid, nwg, WG);
    if (id >= p.rows * p.out_features) {
        return;
    }
    let o = id % p.out_features;
    let r = id / p.out_features;
    let x_base = p.x_offset + r * p.in_features;
    var acc = 0.0;
    for (var i = 0u; i < p.in_features; i++) {
        var v = f32(x[x_base + i]);
#if SILU_INPUT
        v = silu(v);
#endif
        acc += f32(w[o * p.in_features + i]) * v;
    }
    y[id] = Y_T(acc + bias[o]);
}
