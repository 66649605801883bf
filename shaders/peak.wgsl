// The adapter's own ceilings, the yardsticks of `vidm bench` that are none of the engine's kernels:
// `fma_peak` is arithmetic alone (CHAINS independent vec4 FMA chains in registers, no loads, one
// store per invocation so the compiler keeps them), `copy_peak` is streaming alone (a vec4 copy).

struct Params {
    // Invocations of fma_peak; vec4 elements of copy_peak.
    count: u32,
    // FMA rounds per chain.
    rounds: u32,
    // Every round is a = a * mul + add. With a power-of-two `mul` the product is exact, so a fused
    // and an unfused FMA round alike and the CPU reference is exact.
    mul: f32,
    add: f32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> y: array<vec4<f32>>;

const WG: u32 = 64u;

// Chain k of invocation i starts at (i % 256) + 4k + (0, 1, 2, 3) / 4; its result is the sum of
// the chains, (a0 + a1) + (a2 + a3) + ((a4 + a5) + (a6 + a7)).
@compute @workgroup_size(WG)
fn fma_peak(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = flat_id(gid, nwg, WG);
    if (i >= p.count) {
        return;
    }
    let start = vec4<f32>(f32(i % 256u)) + vec4<f32>(0.0, 0.25, 0.5, 0.75);
    let m = vec4<f32>(p.mul);
    let c = vec4<f32>(p.add);
    var a0 = start;
    var a1 = start + 4.0;
    var a2 = start + 8.0;
    var a3 = start + 12.0;
    var a4 = start + 16.0;
    var a5 = start + 20.0;
    var a6 = start + 24.0;
    var a7 = start + 28.0;
    for (var r = 0u; r < p.rounds; r++) {
        a0 = fma(a0, m, c);
        a1 = fma(a1, m, c);
        a2 = fma(a2, m, c);
        a3 = fma(a3, m, c);
        a4 = fma(a4, m, c);
        a5 = fma(a5, m, c);
        a6 = fma(a6, m, c);
        a7 = fma(a7, m, c);
    }
    y[i] = ((a0 + a1) + (a2 + a3)) + ((a4 + a5) + (a6 + a7));
}

@compute @workgroup_size(WG)
fn copy_peak(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = flat_id(gid, nwg, WG);
    if (i < p.count) {
        y[i] = x[i];
    }
}
