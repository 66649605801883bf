//! The real full-size config (VIDM-SPEC §8) built with seeded random weights: every weight buffer,
//! activation binding and dispatch of the VQ encoder, decoder and the 200-step U-Net program must fit
//! the adapter's limits. Recording checks each binding and workgroup count (`Dispatch::new`) and each
//! kernel's storage buffers, workgroup memory and size (`Gpu::pipeline`), so building is the test;
//! `.ci/run` builds it on lavapipe and on SwiftShader. Running an evaluation takes minutes on lavapipe: see `vidm bench`.

use vidm::model::ModelConfig;
use vidm::model::ModelParts;
use vidm::pipeline::{Engine, EngineOptions};

#[test]
fn full_size_model_fits_the_adapter() {
    let cfg = ModelConfig::default_full();
    let parts = ModelParts::describe(&cfg, None).unwrap();
    let largest = parts.params.iter().max_by_key(|p| p.shape.iter().product::<usize>()).unwrap();
    assert!(largest.key.ends_with(".0.in_layers.2.weight") && largest.key.contains("output_blocks."), "{}", largest.key);
    assert_eq!(largest.shape.iter().product::<usize>() * 4, 75_497_472, "75.5 MB");
    let mut engine = Engine::random(cfg, 1, &EngineOptions::default()).unwrap_or_else(|e| panic!("{e}"));
    let unet_params: usize =
        parts.params.iter().filter(|p| p.key.starts_with("model.diffusion_model")).map(|p| p.shape.iter().product::<usize>()).sum();
    assert_eq!(unet_params, 387_508_227, "U-Net parameter count (VIDM-SPEC §8.1)");
    let sampler = engine.sampler(1, 200).unwrap_or_else(|e| panic!("{e}"));
    println!("full-size U-Net step: {} dispatches", sampler.dispatches());
    assert!(sampler.dispatches() > 300);
    // The demo's batch of 4 targets needs 201 MB bindings at 64x64 (output_blocks.9's input): on
    // an adapter with 128 MiB bindings (lavapipe) the engine samples it as 2 batches of 2, with 1 GiB
    // (SwiftShader) as one.
    let l = &engine.gpu.device.limits;
    let limit = l.max_storage_buffer_binding_size.min(l.max_buffer_size);
    let adapter = engine.gpu.device.describe();
    let fits = engine.batch_that_fits(4, 200).unwrap();
    println!("{adapter}: batch {fits} of 4 with {limit} B bindings");
    assert!(if limit < 201_326_592 { fits < 4 } else { fits == 4 }, "batch {fits} with {limit} B bindings on {adapter}");
}
