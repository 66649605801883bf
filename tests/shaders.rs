//! Every kernel, in every specialisation the engine builds, parses and validates with naga.

use vidm::gpu::{DType, Kernel, SHADER_FAMILIES};

/// The storage-type aliases of each family's bindings that may hold f16.
fn storage_aliases(family: &str) -> &'static [&'static str] {
    match family {
        "conv" | "linear" => &["X_T", "W_T", "Y_T"],
        "group_norm" | "resample" => &["X_T", "Y_T"],
        "attention" => &["QKV_T", "OUT_T"],
        "concat" | "sampler" => &["A_T", "B_T", "Y_T"],
        _ => &[],
    }
}

/// Every kernel the engine builds, with its storage types all f32 and all f16.
fn kernels() -> Vec<Kernel> {
    untyped()
        .into_iter()
        .flat_map(|k| {
            let aliases = storage_aliases(k.family);
            let typed = move |dtype| aliases.iter().fold(k.clone(), |k, a| k.ty(a, dtype));
            if aliases.is_empty() {
                vec![typed(DType::F32)]
            } else {
                vec![typed(DType::F32), typed(DType::F16)]
            }
        })
        .collect()
}

fn untyped() -> Vec<Kernel> {
    let mut all = Vec::new();
    for (k, stride) in [(1, 1), (3, 1), (3, 2)] {
        for emb in [false, true] {
            for res in [false, true] {
                for (norm, silu) in [(false, false), (true, false), (true, true)] {
                    for entry in ["conv2d", "conv2d_tiled"] {
                        let kernel =
                            Kernel::new("conv", entry).u32("KSIZE", k).u32("STRIDE", stride).flag("HAS_EMB", emb).flag("HAS_RESIDUAL", res);
                        all.push(kernel.flag("NORM_INPUT", norm).flag("SILU", silu));
                    }
                }
            }
        }
    }
    for entry in ["group_norm_partials", "group_norm_combine"] {
        all.push(Kernel::new("group_norm", entry).flag("APPLY", false));
    }
    for silu in [false, true] {
        all.push(Kernel::new("group_norm", "group_norm_apply").flag("APPLY", true).flag("SILU", silu));
        all.push(Kernel::new("linear", "linear").flag("SILU_INPUT", silu));
    }
    for d in [4, 8, 12, 16, 64, 96, 128] {
        all.push(Kernel::new("attention", "attention").u32("HEAD_DIM", d));
    }
    all.push(Kernel::new("concat", "concat_channels"));
    all.push(Kernel::new("quantize", "quantize"));
    all.push(Kernel::new("resample", "avg_pool2x2"));
    all.push(Kernel::new("resample", "upsample_nearest2x"));
    all.push(Kernel::new("sampler", "assemble_input"));
    all.push(Kernel::new("sampler", "ddim_step"));
    for entry in ["copy_visible", "pull", "push", "relax"] {
        all.push(Kernel::new("temporal", entry));
    }
    all
}

#[test]
fn every_kernel_validates() {
    let all = kernels();
    for k in &all {
        k.validate().unwrap_or_else(|e| panic!("{e}"));
    }
    for (family, _) in SHADER_FAMILIES {
        assert!(all.iter().any(|k| k.family == *family), "family {family} has no validated kernel");
    }
}

#[test]
fn preprocessor_errors_are_named() {
    let missing_flag = Kernel::new("conv", "conv2d").u32("KSIZE", 3);
    let e = missing_flag.source().unwrap_err().to_string();
    assert!(e.contains("conv::conv2d") && e.contains("HAS_EMB"), "{e}");
    let e = Kernel::new("nope", "main").source().unwrap_err().to_string();
    assert!(e.contains("no shader family 'nope'"), "{e}");
}

/// WebGPU's guaranteed limits (8 storage buffers per stage, 16 KiB workgroup memory, 256
/// invocations): every kernel the engine builds fits any adapter, lavapipe and SwiftShader included.
#[test]
fn every_kernel_fits_webgpus_minimum_limits() {
    let floor = wgpu::Limits::default();
    for k in kernels() {
        let needs = k.needs().unwrap_or_else(|e| panic!("{e}"));
        needs.check(&format!("{}::{} {:?}", k.family, k.entry, k.defines), &floor).unwrap_or_else(|e| panic!("{e}"));
    }
}
