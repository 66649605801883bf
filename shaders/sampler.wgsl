// The per-step kernels around the U-Net. `step` holds the scalars of the current DDIM step, written
// by the host before each submit (ops::sampler::StepHeader; the timestep embedding follows it).
// assemble_input: xc (B, 3 + 4, T, h, w) = [z_t repeated in every frame slot, cond[:, f]] (VIDM-SPEC §4).
// ddim_step: x <- sqrt(a_prev) * x0 + sqrt(1 - a_prev - sigma^2) * eps + sigma * noise[step]  (§5.5).

struct Params {
    batch: u32,
    frames: u32,
    latent: u32,
    cond: u32,
    plane: u32,
}

struct Step {
    t: f32,
    sqrt_one_minus_a: f32,
    sqrt_a: f32,
    sqrt_a_prev: f32,
    dir: f32,
    sigma: f32,
    index: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> step: Step;
@group(0) @binding(2) var<storage, read> a: array<A_T>;
@group(0) @binding(3) var<storage, read> b: array<B_T>;
@group(0) @binding(4) var<storage, read_write> y: array<Y_T>;

const WG: u32 = 64u;

// a = x (B, latent, plane), b = cond (B, T, cond, plane), y = xc.
@compute @workgroup_size(WG)
fn assemble_input(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = flat_id(gid, nwg, WG);
    let channels = p.latent + p.cond;
    if (i >= p.batch * channels * p.frames * p.plane) {
        return;
    }
    let s = i % p.plane;
    let f = (i / p.plane) % p.frames;
    let c = (i / (p.plane * p.frames)) % channels;
    let row = i / (p.plane * p.frames * channels);
    if (c < p.latent) {
        y[i] = Y_T(a[(row * p.latent + c) * p.plane + s]);
    } else {
        y[i] = Y_T(b[((row * p.frames + f) * p.cond + c - p.latent) * p.plane + s]);
    }
}

// a = eps (B, latent, plane), b = noise (steps, B, latent, plane), y = x, updated in place.
@compute @workgroup_size(WG)
fn ddim_step(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = flat_id(gid, nwg, WG);
    let n = p.batch * p.latent * p.plane;
    if (i >= n) {
        return;
    }
    let eps = f32(a[i]);
    let x0 = (f32(y[i]) - step.sqrt_one_minus_a * eps) / step.sqrt_a;
    let z = f32(b[step.index * n + i]);
    y[i] = Y_T(step.sqrt_a_prev * x0 + step.dir * eps + step.sigma * z);
}
