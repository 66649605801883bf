//! Every kernel, in every specialisation the engine builds, parses and validates with naga.

use vidm::gpu::{DType, Kernel, SHADER_FAMILIES};
use vidm::ops::attention::AttentionSchedule;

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
                        let kernel =
                            kernel.flag("NORM_INPUT", norm).flag("SILU", silu).u32("DILATION", 1).u32("ACT", 0).flag("SCALE_INPUT", false);
                        all.push(kernel.clone().flag("SUBGROUP", false));
                        if entry == "conv2d" {
                            let subgroup = Kernel { entry: "conv2d_subgroup", ..kernel };
                            all.push(subgroup.flag("SUBGROUP", true).u32("PIX", 8).u32("CH8", 3).flag("PADDED", k > 1));
                        }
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
        all.extend(AttentionSchedule::ALL.map(|s| s.kernel(d)));
    }
    all.push(Kernel::new("concat", "concat_channels"));
    // DeepLabV3's convs: dilated, strided, depthwise, every activation, the squeeze-excitation scale.
    for (entry, k, stride, dilation) in [
        ("conv2d", 3, 1, 12),
        ("conv2d", 3, 2, 1),
        ("conv2d", 7, 2, 1),
        ("conv2d_tiled", 3, 1, 36),
        ("conv2d_depthwise", 5, 1, 2),
        ("conv2d_depthwise", 3, 2, 1),
    ] {
        for act in 0..4 {
            for (res, scale) in [(false, false), (true, false), (false, true)] {
                let kernel = Kernel::new("conv", entry).u32("KSIZE", k).u32("STRIDE", stride).u32("DILATION", dilation).u32("ACT", act);
                let kernel = kernel.flag("HAS_EMB", false).flag("HAS_RESIDUAL", res).flag("NORM_INPUT", false).flag("SILU", false);
                all.push(kernel.flag("SCALE_INPUT", scale).flag("SUBGROUP", false));
            }
        }
    }
    all.push(Kernel::new("peak", "fma_peak"));
    all.push(Kernel::new("peak", "copy_peak"));
    all.push(Kernel::new("quantize", "quantize"));
    all.push(Kernel::new("quantize", "argmax_channels"));
    for entry in ["avg_pool2x2", "upsample_nearest2x", "max_pool3x3s2", "global_avg_pool", "resize_bilinear"] {
        all.push(Kernel::new("resample", entry));
    }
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

/// Kernels are compiled without wgpu's forced loop bound (src/gpu/kernel.rs), which asks that none
/// loops forever: every loop is a `for` that counts its own variable up to a bound (or down to 0)
/// that the body does not move, by a step it does not change; no `loop` or `while`.
#[test]
fn every_loop_is_bounded() {
    let header = regex::Regex::new(r"^for \((?:var (\w+) = [^;]+)?; (\w+) (<|>=) ([^;]+); (\w+)(\+\+|--| \+= [A-Z_0-9]+u?)\)$").unwrap();
    for (family, source) in SHADER_FAMILIES {
        let lines: Vec<&str> = source.lines().map(str::trim).collect();
        for (n, line) in lines.iter().enumerate() {
            let at = format!("shaders/{family}.wgsl:{}: {line}", n + 1);
            assert!(!line.starts_with("loop") && !line.starts_with("while"), "{at}: not a counted loop");
            let Some(head) = line.strip_suffix(" {").filter(|l| l.starts_with("for ")) else { continue };
            let c = header.captures(head).unwrap_or_else(|| panic!("{at}: not a counted loop"));
            let (var, op, bound, step) = (&c[2], &c[3], &c[4], &c[6]);
            assert!(c.get(1).is_none_or(|v| v.as_str() == var) && &c[5] == var, "{at}: counts another variable");
            assert_eq!(op == "<", step != "--", "{at}: counts away from its bound");
            assert!(!regex::Regex::new(&format!(r"\b{var}\b")).unwrap().is_match(bound), "{at}: its bound moves");
            // The body: up to the line that closes the header's brace.
            let mut depth = 0i32;
            let assigns = regex::Regex::new(&format!(r"\b{var}\s*(=[^=]|\+=|-=|\+\+|--)")).unwrap();
            for body in &lines[n + 1..] {
                depth += body.matches('{').count() as i32 - body.matches('}').count() as i32;
                if depth < 0 {
                    break;
                }
                assert!(!assigns.is_match(body), "{at}: its body moves the counter ({body})");
            }
        }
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

/// The scalar type name of a struct member, as the Rust mirrors spell it.
fn scalar_name(module: &naga::Module, ty: naga::Handle<naga::Type>) -> String {
    match &module.types[ty].inner {
        naga::TypeInner::Scalar(naga::Scalar { kind: naga::ScalarKind::Uint, width: 4 }) => "u32".into(),
        naga::TypeInner::Scalar(naga::Scalar { kind: naga::ScalarKind::Float, width: 4 }) => "f32".into(),
        other => format!("{other:?}"),
    }
}

/// Reflects every kernel variant with naga: each Rust struct mirroring a WGSL struct has its size
/// and every field's name, offset and type, in order; every binding the shader declares has the
/// Rust name and index of its family's `binding` module, and every Rust binding is used somewhere.
#[test]
fn rust_params_and_bindings_match_the_wgsl() {
    let mut seen_bindings = std::collections::HashSet::new();
    for k in &kernels() {
        let what = format!("{}::{} {:?}", k.family, k.entry, k.defines);
        let layout = vidm::ops::LAYOUTS.iter().find(|l| l.family == k.family).unwrap_or_else(|| panic!("{what}: no Rust layout"));
        let src = k.source().unwrap();
        let module = naga::front::wgsl::parse_str(&src).unwrap_or_else(|e| panic!("{what}: {}", e.emit_to_string(&src)));
        for s in layout.structs {
            let (members, span) = module
                .types
                .iter()
                .find_map(|(_, t)| match &t.inner {
                    naga::TypeInner::Struct { members, span } if t.name.as_deref() == Some(s.wgsl) => Some((members, *span)),
                    _ => None,
                })
                .unwrap_or_else(|| panic!("{what}: no WGSL struct {}", s.wgsl));
            let wgsl: Vec<(String, usize, String)> =
                members.iter().map(|m| (m.name.clone().unwrap_or_default(), m.offset as usize, scalar_name(&module, m.ty))).collect();
            let rust: Vec<(String, usize, String)> = s.fields.iter().map(|f| (f.name.to_string(), f.offset, f.wgsl.to_string())).collect();
            assert_eq!(rust, wgsl, "{what}: struct {} fields (name, offset, type): Rust vs WGSL", s.wgsl);
            assert_eq!(s.size, span as usize, "{what}: struct {} size", s.wgsl);
        }
        for (_, var) in module.global_variables.iter() {
            let Some(b) = &var.binding else { continue };
            let name = var.name.clone().unwrap_or_default();
            assert_eq!(b.group, 0, "{what}: {name}");
            if b.binding == 0 {
                assert_eq!(var.space, naga::AddressSpace::Uniform, "{what}: binding 0 is the Params uniform");
                assert_eq!(module.types[var.ty].name.as_deref(), Some("Params"), "{what}: binding 0 is the Params uniform");
                continue;
            }
            assert!(
                layout.bindings.iter().any(|&(n, i)| n == name && i == b.binding),
                "{what}: WGSL binding {} `{name}` is not in the Rust bindings {:?}",
                b.binding,
                layout.bindings
            );
            seen_bindings.insert((k.family, b.binding));
        }
    }
    for layout in vidm::ops::LAYOUTS {
        for (name, index) in layout.bindings {
            assert!(seen_bindings.contains(&(layout.family, *index)), "{}: Rust binding {name} = {index} is in no kernel", layout.family);
        }
    }
    for (family, _) in SHADER_FAMILIES {
        assert!(vidm::ops::LAYOUTS.iter().any(|l| l.family == *family), "family {family} has no Rust layout");
    }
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
