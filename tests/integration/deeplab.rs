//! The DeepLabV3 segmenter against torchvision (tests/fixtures/deeplab, written by
//! tools/make_deeplab_fixtures.py): the preset's pre-processing bit for bit, the loader on
//! reduced-width models with torchvision's own key layout, and the CPU reference forward's logits.

use std::path::{Path, PathBuf};
use std::sync::{Arc, OnceLock};
use vidm::gpu::{AdapterRequest, Gpu};
use vidm::model::deeplab::gpu::DeviceDeepLab;
use vidm::model::deeplab::preset::preprocess;
use vidm::model::deeplab::reference::{argmax, Cpu, Map};
use vidm::model::deeplab::{DeepLabError, DeepLabV3};
use vidm::pipeline::preprocess::load_frame;

/// A fixture file, unpacked by build.rs where it is stored gzip-compressed.
fn fixture(name: &str) -> PathBuf {
    let unpacked = Path::new(env!("VIDM_DEEPLAB_UNPACKED")).join(name);
    if unpacked.exists() {
        unpacked
    } else {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/deeplab").join(name)
    }
}

/// `(shape, values)` of tensor `name` in a safetensors file (f32).
fn tensor(path: &Path, name: &str) -> (Vec<usize>, Vec<f32>) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let file = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let view = file.tensor(name).unwrap_or_else(|e| panic!("{}: {name}: {e}", path.display()));
    let values = view.data().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
    (view.shape().to_vec(), values)
}

/// The network input for a frame at a preset size, as `[3, h, w]`.
fn network_input(frame: &Path, size: usize) -> Map {
    let rgb = load_frame(frame).unwrap();
    let (data, h, w) = preprocess(&rgb.data, rgb.width, rgb.height, size);
    Map::new(3, h, w, data)
}

#[test]
fn preprocessing_matches_torchvision_exactly() {
    let reference = fixture("preprocess.safetensors");
    for (frame, size) in [("landscape", 37), ("landscape", 61), ("landscape", 97), ("portrait", 45), ("large", 29), ("large", 120)] {
        let input = network_input(&fixture(&format!("pre-{frame}.png")), size);
        let (shape, want) = tensor(&reference, &format!("{frame}_{size}"));
        assert_eq!(shape, [3, input.height, input.width], "{frame} at {size}: size");
        let differing = input.data.iter().zip(&want).filter(|(a, b)| a.to_bits() != b.to_bits()).count();
        assert_eq!(differing, 0, "{frame} at {size}: {differing} of {} values differ from torchvision's", want.len());
    }
}

/// Logits error relative to the largest reference logit, and the argmax agreement.
fn compare_logits(got: &Map, want: &[f32]) -> (f32, f64) {
    let scale = want.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    let err = got.data.iter().zip(want).fold(0.0f32, |m, (a, b)| m.max((a - b).abs())) / scale;
    let reference = argmax(&Map::new(got.channels, got.height, got.width, want.to_vec()));
    let agree = argmax(got).iter().zip(&reference).filter(|(a, b)| a == b).count();
    (err, agree as f64 / reference.len() as f64)
}

fn gpu() -> Arc<Gpu> {
    static GPU: OnceLock<Arc<Gpu>> = OnceLock::new();
    GPU.get_or_init(|| Gpu::new(&AdapterRequest::from_arg_or_env(None)).unwrap_or_else(|e| panic!("{e}"))).clone()
}

/// Loads `name.pth`, checks the pre-processed frame against torchvision's input, and the CPU
/// reference's and the GPU's logits (and argmax) against torchvision's.
fn check_model(dir: &dyn Fn(&str) -> PathBuf, name: &str, classes: usize) {
    let model = DeepLabV3::load(&dir(&format!("{name}.pth"))).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(model.classes(), classes);
    let reference = dir(&format!("{name}.safetensors"));
    let (shape, want_input) = tensor(&reference, "input");
    let size = shape[2].min(shape[3]);
    let input = network_input(&dir("frame.png"), size);
    let differing = input.data.iter().zip(&want_input).filter(|(a, b)| a.to_bits() != b.to_bits()).count();
    assert_eq!((input.data.len(), differing), (want_input.len(), 0), "{name}: network input values differing from torchvision's");
    let start = std::time::Instant::now();
    let logits = model.forward(&mut Cpu, &input).unwrap();
    let seconds = start.elapsed().as_secs_f64();
    let (shape, want) = tensor(&reference, "logits");
    assert_eq!(shape, [1, logits.channels, logits.height, logits.width], "{name}: logits shape");
    let (err, agree) = compare_logits(&logits, &want);
    println!(
        "{name} ({}): logits max-abs error {err:.2e} of max|ref|, argmax agreement {:.4} %, CPU reference {seconds:.2} s",
        model.architecture(),
        agree * 100.0
    );
    assert!(err <= 1e-3, "{name}: logits error {err:e} of max|ref|");
    assert!(agree >= 0.999, "{name}: argmax agreement {agree}");

    let gpu = gpu();
    let mut device = DeviceDeepLab::new(gpu.clone());
    let start = std::time::Instant::now();
    let gpu_classes = device.forward(&model, &input.data, input.height, input.width, (input.height, input.width)).unwrap();
    let gpu_logits = device.logits().unwrap();
    let first = start.elapsed().as_secs_f64();
    let start = std::time::Instant::now();
    let again = device.forward(&model, &input.data, input.height, input.width, (input.height, input.width)).unwrap();
    let replay = start.elapsed().as_secs_f64();
    assert_eq!(again, gpu_classes, "{name}: a replay gives the same classes");
    let gpu_logits = Map::new(logits.channels, logits.height, logits.width, gpu_logits);
    assert_eq!(gpu_classes, argmax(&gpu_logits), "{name}: the GPU argmax of the GPU logits");
    let (err, agree) = compare_logits(&gpu_logits, &want);
    println!(
        "{name} on {}: logits max-abs error {err:.2e} of max|ref|, argmax agreement {:.4} %, {first:.2} s recording + first run, {replay:.2} s a frame",
        gpu.device.describe(),
        agree * 100.0
    );
    assert!(err <= 1e-3, "{name}: GPU logits error {err:e} of max|ref|");
    assert!(agree >= 0.999, "{name}: GPU argmax agreement {agree}");
}

#[test]
fn resnet50_reduced_matches_torchvision() {
    check_model(&fixture, "resnet50-reduced", 21);
}

#[test]
fn resnet101_reduced_matches_torchvision() {
    check_model(&fixture, "resnet101-reduced", 2);
}

#[test]
fn mobilenet_reduced_matches_torchvision() {
    check_model(&fixture, "mobilenet-reduced", 5);
}

/// `tools/make_deeplab_fixtures.py --full DIR`, then `VIDM_DEEPLAB_FULL=DIR cargo test --release
/// --test integration -- deeplab:: --ignored`: the three full-size architectures.
#[test]
#[ignore]
fn full_size_architectures_match_torchvision() {
    let dir = PathBuf::from(std::env::var("VIDM_DEEPLAB_FULL").expect("VIDM_DEEPLAB_FULL names the --full folder"));
    let at = |name: &str| dir.join(name);
    for (name, architecture) in
        [("resnet50", "deeplabv3_resnet50"), ("resnet101", "deeplabv3_resnet101"), ("mobilenet_v3_large", "deeplabv3_mobilenet_v3_large")]
    {
        let model = DeepLabV3::load(&at(&format!("{name}.pth"))).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(model.architecture(), architecture);
        check_model(&at, name, 21);
    }
}

/// A tiny input's logits, to compare one file's weights with another's.
fn logits_of(path: &Path) -> Map {
    let model = DeepLabV3::load(path).unwrap_or_else(|e| panic!("{e}"));
    let input = Map::new(3, 19, 23, (0..3 * 19 * 23).map(|i| ((i * 37 % 101) as f32 / 50.0) - 1.0).collect());
    model.forward(&mut Cpu, &input).unwrap()
}

#[test]
fn wrapped_state_dicts_load_the_same_weights() {
    let plain = logits_of(&fixture("resnet101-reduced.pth"));
    assert_eq!(logits_of(&fixture("resnet101-reduced-wrapped-state-dict.pth")), plain, "{{'state_dict': ...}}");
    assert_eq!(logits_of(&fixture("resnet101-reduced-wrapped-module.pth")), plain, "{{'model': module.*}}");
}

#[test]
fn a_pickled_module_is_refused_with_how_to_save_a_state_dict() {
    let err = DeepLabV3::load(&fixture("whole-module.pth")).err().expect("a whole module is refused");
    let text = err.to_string();
    assert!(matches!(err, DeepLabError::NotAStateDict { .. }), "{text}");
    assert!(text.contains("DeepLabV3") && text.contains("torch.save(model.state_dict()"), "{text}");
}

#[test]
fn another_models_state_dict_is_refused_by_name() {
    let err = DeepLabV3::load(&fixture("other-model.pth")).err().expect("another model is refused");
    let text = err.to_string();
    assert!(matches!(err, DeepLabError::NotDeepLab { .. }), "{text}");
    assert!(text.contains("other-model.pth") && text.contains("no classifier.4.weight") && text.contains("0.weight"), "{text}");
}

#[test]
fn a_missing_file_names_the_file() {
    let err = DeepLabV3::load(Path::new("/nonexistent/w.pth")).err().expect("no file");
    assert!(err.to_string().contains("/nonexistent/w.pth"), "{err}");
}

#[test]
fn a_misshaped_tensor_is_named_with_both_shapes() {
    let err = DeepLabV3::load(&fixture("misshaped.pth")).err().expect("a mis-shaped conv is refused");
    let text = err.to_string();
    assert!(matches!(err, DeepLabError::Tensor { ref key, .. } if key == "classifier.1.weight"), "{text}");
    assert!(text.contains("[8, 7, 3, 3]") && text.contains("from 8 channels"), "{text}");
}

#[test]
fn a_tensor_the_architecture_lacks_is_refused() {
    let err = DeepLabV3::load(&fixture("extra-tensor.pth")).err().expect("an extra ASPP branch is refused");
    let text = err.to_string();
    assert!(matches!(err, DeepLabError::Unexpected { ref keys, .. } if keys == &["classifier.0.convs.5.0.weight"]), "{text}");
}

use crate::common::{temp_dir, vidm};

#[test]
fn segment_cli_writes_masks_at_frame_size_and_dumps_torchvisions_tensors() {
    let dir = temp_dir("cli");
    let frames = dir.join("frames");
    std::fs::create_dir_all(&frames).unwrap();
    std::fs::copy(fixture("frame.png"), frames.join("f0.png")).unwrap();
    let (out, dump) = (dir.join("out"), dir.join("dump.safetensors"));
    let pth = fixture("resnet50-reduced.pth");
    let args = ["segment", "--weights", pth.to_str().unwrap(), "--frames", frames.to_str().unwrap(), "--out", out.to_str().unwrap()];
    let (ok, text) = vidm(&[&args[..], &["--size", "121", "--dump", dump.to_str().unwrap()]].concat());
    assert!(ok, "{text}");
    let reference = fixture("resnet50-reduced.safetensors");
    for name in ["input", "logits"] {
        let ((shape, got), (want_shape, want)) = (tensor(&dump, name), tensor(&reference, name));
        assert_eq!(shape, want_shape, "{name}");
        let scale = want.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        let err = got.iter().zip(&want).fold(0.0f32, |m, (a, b)| m.max((a - b).abs())) / scale;
        assert!(err <= 1e-3, "{name}: error {err:e} of max|ref|");
    }
    // The mask: class 15 (person, the 21-class default) of torchvision's logits resized to 83x61.
    let mask = load_frame(out.join("f0.png")).unwrap();
    assert_eq!((mask.width, mask.height), (83, 61));
    let (shape, logits) = tensor(&reference, "logits");
    let resized = vidm::ops::resample::resize_bilinear_ref(&logits, shape[1], shape[2], shape[3], 61, 83);
    let classes = argmax(&Map::new(shape[1], 61, 83, resized));
    let agree = classes.iter().zip(mask.data.chunks(3)).filter(|(&c, m)| (c == 15) == (m == &[255, 255, 255])).count();
    assert!(mask.data.iter().all(|&v| v == 0 || v == 255));
    assert!(classes.contains(&15) && agree as f64 >= 0.999 * classes.len() as f64, "{agree} of {} pixels agree", classes.len());
    assert!(out.join("overlay/grid.png").exists());
}

#[test]
fn segment_cli_refuses_a_missing_or_out_of_range_agent_class_before_writing() {
    let dir = temp_dir("cli-bad");
    let out = dir.join("out");
    let pth = fixture("mobilenet-reduced.pth");
    let frames = fixture("frame.png").parent().unwrap().to_str().unwrap().to_string();
    let base = ["segment", "--weights", pth.to_str().unwrap(), "--frames", &frames, "--out", out.to_str().unwrap(), "--size", "31"];
    let (ok, text) = vidm(&base);
    assert!(!ok && text.contains("5-class") && text.contains("--agent-class"), "{text}");
    let (ok, text) = vidm(&[&base[..], &["--agent-class", "2,9"]].concat());
    assert!(!ok && text.contains("--agent-class 9") && text.contains("0..4"), "{text}");
    assert!(!out.exists(), "nothing written");
}

fn files(dir: &Path) -> Vec<PathBuf> {
    let mut all = Vec::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            all.extend(files(&path));
        } else {
            all.push(path);
        }
    }
    all.sort();
    all
}

#[test]
fn factor_with_a_segmenter_equals_factor_with_its_masks() {
    use vidm::pipeline::demo::synth::{SynthClip, SynthOptions};
    use vidm::pipeline::output::save_png;
    let dir = temp_dir("factor");
    let synth = SynthClip::generate(&SynthOptions { size: 48, frames: 5, seed: 3 });
    for (name, raw) in synth.names.iter().zip(&synth.raw) {
        save_png(&dir.join("raw").join(format!("{name}.png")), raw).unwrap();
    }
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let (raw, masks, pth) = (s(&dir.join("raw")), s(&dir.join("masks")), s(&fixture("resnet101-reduced.pth")));
    let (ok, text) = vidm(&["segment", "--weights", &pth, "--frames", &raw, "--out", &masks, "--size", "57"]);
    assert!(ok, "{text}");
    let common = ["factor", "--frames", &raw, "--inpainter", "temporal", "--size", "32"];
    let (given, segmented) = (dir.join("given"), dir.join("segmented"));
    let (ok, text) = vidm(&[&common[..], &["--masks", &masks, "--out", &s(&given)]].concat());
    assert!(ok, "{text}");
    let (ok, text) = vidm(&[&common[..], &["--segmenter", &pth, "--seg-size", "57", "--out", &s(&segmented)]].concat());
    assert!(ok, "{text}");
    let (a, b) = (files(&given), files(&segmented));
    assert_eq!(
        a.iter().map(|p| p.strip_prefix(&given).unwrap()).collect::<Vec<_>>(),
        b.iter().map(|p| p.strip_prefix(&segmented).unwrap()).collect::<Vec<_>>()
    );
    for (x, y) in a.iter().zip(&b) {
        assert!(std::fs::read(x).unwrap() == std::fs::read(y).unwrap(), "{} differs from {}", y.display(), x.display());
    }
    for sub in ["env", "agent", "mask"] {
        assert_eq!(files(&segmented.join(sub)).len(), 5, "{sub}/ has every frame");
    }
    let (ok, text) = vidm(&[&common[..], &["--masks", &masks, "--segmenter", &pth, "--out", &s(&dir.join("both"))]].concat());
    assert!(!ok && text.contains("masks given to a factorizer with a segmenter"), "{text}");

    // `vidm batch --segmenter`: manifest lines without masks, the same files as `factor`.
    let manifest = dir.join("clips.txt");
    std::fs::write(&manifest, "raw clip\n").unwrap();
    let batch = ["batch", "--manifest", &s(&manifest), "--inpainter", "temporal", "--size", "32", "--segmenter", &pth, "--seg-size", "57"];
    let (ok, text) = vidm(&[&batch[..], &["--out", &s(&dir.join("batch"))]].concat());
    assert!(ok, "{text}");
    let from_batch = dir.join("batch").join("clip");
    let c = files(&from_batch);
    assert_eq!(
        c.iter().map(|p| p.strip_prefix(&from_batch).unwrap()).collect::<Vec<_>>(),
        b.iter().map(|p| p.strip_prefix(&segmented).unwrap()).collect::<Vec<_>>()
    );
    for (x, y) in c.iter().zip(&b) {
        assert!(std::fs::read(x).unwrap() == std::fs::read(y).unwrap(), "{} differs from {}", x.display(), y.display());
    }
    std::fs::write(&manifest, "raw masks clip\n").unwrap();
    let (ok, text) = vidm(&[&batch[..], &["--out", &s(&dir.join("batch2"))]].concat());
    assert!(!ok && text.contains("clips.txt:1: expected `FRAMES [NAME]`"), "{text}");
}

#[test]
fn demo_takes_its_masks_from_a_segmenter() {
    let out = temp_dir("demo");
    let pth = fixture("resnet101-reduced.pth");
    let args = ["demo", "--segmenter", pth.to_str().unwrap(), "--seg-size", "57", "--frames", "5", "--out", out.to_str().unwrap()];
    let (ok, text) = vidm(&args);
    assert!(ok, "{text}");
    let masks = files(&out.join("masks"));
    assert_eq!(masks.len(), 5);
    // The segmenter's masks (0/255 from the reduced random model), not the synthetic ground truth.
    let mask = load_frame(&masks[0]).unwrap();
    assert!(mask.data.iter().all(|&v| v == 0 || v == 255) && mask.data.contains(&255) && mask.data.contains(&0));
    assert_eq!(files(&out.join("env")).len(), 5);
}

/// The library's frames-only route: a factorizer with a segmenter gives what the same factorizer
/// without one gives for the segmenter's masks (clip and stream), counts the segmenter's time, and
/// refuses masks, as one without a segmenter refuses frames alone.
#[test]
fn a_factorizer_with_a_segmenter_takes_frames_alone() {
    use vidm::pipeline::demo::synth::{SynthClip, SynthOptions};
    use vidm::pipeline::factor::stream::Stream;
    use vidm::pipeline::factor::temporal::TemporalInpainter;
    use vidm::pipeline::factor::{FactorError, Factorizer};
    use vidm::pipeline::segment::Segmenter;
    let synth = SynthClip::generate(&SynthOptions { size: 40, frames: 5, seed: 4 });
    let segmenter = || Segmenter::open(gpu(), &fixture("resnet101-reduced.pth"), 45usize, &[]).unwrap();
    let mut alone = segmenter();
    let masks: Vec<_> = synth.raw.iter().map(|f| alone.mask(f).unwrap()).collect();
    assert_eq!(alone.segment(&synth.raw[1]).unwrap().mask, masks[1], "mask() is segment()'s mask");
    let factorizer = || Factorizer::new(Box::new(TemporalInpainter::new(&AdapterRequest::from_arg_or_env(None), 24).unwrap()));

    let mut given = factorizer();
    let clip = given.clip_from_images(synth.names.clone(), &synth.raw, &masks).unwrap();
    let want = given.factorize_clip(&clip, 30.0, &mut |_, _| {}).unwrap();
    assert!(matches!(given.clip_from_frames(synth.names.clone(), &synth.raw), Err(FactorError::NoSegmenter)));

    let mut segmented = factorizer().with_segmenter(segmenter());
    assert!(segmented.segmenter().is_some());
    let e = segmented.clip_from_images(synth.names.clone(), &synth.raw, &masks).err().expect("masks and a segmenter");
    assert!(matches!(e, FactorError::MasksAndSegmenter), "{e}");
    let clip = segmented.clip_from_frames(synth.names.clone(), &synth.raw).unwrap();
    let got = segmented.factorize_clip(&clip, 30.0, &mut |_, _| {}).unwrap();
    for (a, b) in want.iter().zip(&got) {
        assert!(a.env == b.env && a.mask == b.mask && a.point == b.point && a.agent.alpha == b.agent.alpha, "frame {}", a.target());
    }
    assert!(got.iter().any(|f| f.point.is_some()), "the segmenter finds agent pixels");
    let report = segmented.take_report().expect("the segmenter's share");
    assert_eq!(report.segmented_frames, 5);
    assert!(report.times.segment > std::time::Duration::ZERO && report.to_string().contains("segment: 5 frames"));
    assert!(segmented.take_report().is_none(), "the report covers the work since the last one");

    let mut reference = Stream::new(&mut given, 30.0).unwrap();
    let want: Vec<_> = synth.raw.iter().zip(&masks).map(|(f, m)| reference.push(f, m).unwrap()).collect();
    let mut stream = Stream::new(&mut segmented, 30.0).unwrap();
    assert!(matches!(stream.push(&synth.raw[0], &masks[0]), Err(FactorError::StreamFrame { index: 0, .. })));
    for (f, w) in synth.raw.iter().zip(&want) {
        let g = stream.push_frame(f).unwrap();
        assert!(g.env == w.env && g.order == w.order && g.point == w.point, "stream frame {}", w.target());
    }
    assert_eq!(stream.factorizer().take_report().map(|r| r.segmented_frames), Some(5), "one mask per pushed frame");
}

// --- issue 20, sizes bounded before work ---

use crate::common::torch_save;

/// One tensor of a state dict to save, over its own storage of f32s.
struct Saved {
    name: String,
    tensor: torch_save::Tensor,
    storage: Vec<f32>,
}

fn saved(name: &str, shape: &[usize], values: Vec<f32>) -> Saved {
    Saved { name: name.to_string(), tensor: torch_save::contiguous("FloatStorage", name, shape), storage: values }
}

/// Every tensor of the fixture `name` as f32, contiguous, for a hostile copy.
fn fixture_tensors(name: &str) -> Vec<Saved> {
    let ckpt = vidm::checkpoint::Checkpoint::open(&fixture(name)).unwrap();
    ckpt.names().iter().map(|&n| saved(n, &ckpt.info(n).unwrap().shape, ckpt.read_f32(n).unwrap())).collect()
}

/// `tensors` saved as `torch.save(state_dict)` writes them; the path.
fn save_state_dict(file: &str, tensors: &[Saved]) -> PathBuf {
    let state: Vec<(&str, torch_save::Tensor)> = tensors.iter().map(|t| (t.name.as_str(), t.tensor.clone())).collect();
    let pickle = torch_save::PickleWriter::new().state_dict(&state).finish();
    let storages: Vec<(&str, Vec<u8>)> = tensors.iter().map(|t| (t.tensor.key.as_str(), torch_save::f32_bytes(&t.storage))).collect();
    torch_save::write_checkpoint(file, pickle, &storages)
}

/// The fixture `name` with its tensor `key` changed by `change`.
fn with_tensor(name: &str, file: &str, key: &str, change: impl FnOnce(&mut Saved)) -> PathBuf {
    let mut tensors = fixture_tensors(name);
    change(tensors.iter_mut().find(|t| t.name == key).expect("the fixture has the tensor"));
    save_state_dict(file, &tensors)
}

/// mobilenet-reduced (5 classes) with `classes` classes: the classifier's weight and bias resized.
fn with_classes(file: &str, classes: usize) -> PathBuf {
    let mut tensors = fixture_tensors("mobilenet-reduced.pth");
    for t in &mut tensors {
        if let Some(rest) = t.name.strip_prefix("classifier.4.") {
            let mut shape = t.tensor.shape.clone();
            let per_class = t.storage.len() / shape[0];
            shape[0] = classes;
            let values = t.storage.iter().copied().cycle().take(classes * per_class).collect();
            *t = saved(&format!("classifier.4.{rest}"), &shape, values);
        }
    }
    save_state_dict(file, &tensors)
}

/// The most memory a refused run may take (the adapter and the model are far less than this).
const REFUSED_PEAK_BYTES: u64 = 512 << 20;

/// Runs `vidm` under GNU time, which must fail with an error (exit 1, not an abort or success)
/// without ever holding more than [`REFUSED_PEAK_BYTES`]: its output.
fn vidm_refuses(args: &[&str]) -> String {
    let peak_file = std::env::temp_dir().join(format!("vidm-deeplab-{}-peak-{}", std::process::id(), args.join(" ").len()));
    let out = std::process::Command::new("/usr/bin/time")
        .args(["-f", "%M", "-o", peak_file.to_str().unwrap(), env!("CARGO_BIN_EXE_vidm")])
        .args(args)
        .output()
        .expect("GNU time (/usr/bin/time) measures the peak memory");
    let text = String::from_utf8_lossy(&out.stderr).into_owned() + &String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(1), "an error, not an abort or success: {text}");
    // GNU time's last line; a line before it notes the exit status.
    let peak_kib: u64 = std::fs::read_to_string(&peak_file).unwrap().lines().last().unwrap().trim().parse().unwrap();
    assert!(peak_kib * 1024 < REFUSED_PEAK_BYTES, "refused after holding {peak_kib} KiB: {text}");
    text
}

/// A folder holding one `width`x`height` frame `f.png`.
fn frames_of(name: &str, width: usize, height: usize) -> PathBuf {
    let dir = temp_dir(name).join("frames");
    let frame = vidm::pipeline::image::Rgb8 { width, height, data: (0..width * height * 3).map(|i| (i % 251) as u8).collect() };
    vidm::pipeline::output::save_png(&dir.join("f.png"), &frame).unwrap();
    dir
}

/// Class 3: the segmenter's size is bounded like --size by the library, named as the front end
/// calls it (`segment --size`, `factor --seg-size`), before any weights are read.
#[test]
fn the_segmenter_size_is_bounded_and_named_by_its_flag() {
    let dir = temp_dir("seg-size");
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let (pth, frames, out) = (s(&fixture("mobilenet-reduced.pth")), s(&frames_of("seg-size-frames", 48, 40)), s(&dir.join("out")));
    let segment = ["segment", "--weights", &pth, "--frames", &frames, "--out", &out, "--agent-class", "1", "--size"];
    for size in ["100000", "0"] {
        let text = vidm_refuses(&[&segment[..], &[size]].concat());
        assert!(text.contains(&format!("--size {size}: must be in 1..=16384")) && !text.contains("--seg-size"), "{text}");
    }
    let factor = ["factor", "--frames", &frames, "--segmenter", &pth, "--agent-class", "1", "--inpainter", "temporal", "--size", "32"];
    let text = vidm_refuses(&[&factor[..], &["--seg-size", "100000", "--out", &out]].concat());
    assert!(text.contains("--seg-size 100000: must be in 1..=16384"), "{text}");
    assert!(!dir.join("out").exists(), "nothing written");
    let e = vidm::pipeline::segment::Segmenter::open(gpu(), Path::new("/nonexistent.pth"), 100000usize, &[1]).err().expect("refused");
    assert!(matches!(e, vidm::pipeline::segment::SegmentError::Size(_)), "refused before the weights are read: {e}");
}

/// Class 4: a frame whose network input (or logits) cannot be allocated is refused before the
/// resize, naming the frame, its size, the flag and the limit.
#[test]
fn a_frame_too_large_for_the_network_is_refused_before_the_resize() {
    let dir = temp_dir("frame-too-large");
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let (pth, frames) = (s(&fixture("mobilenet-reduced.pth")), frames_of("frame-too-large-frames", 100, 2));
    // Shorter side 2 resized to 16384: a 16384x819200 network input, 161 GB.
    let segment = ["segment", "--weights", &pth, "--frames", &s(&frames), "--out", &s(&dir.join("out")), "--agent-class", "1"];
    let text = vidm_refuses(&[&segment[..], &["--size", "16384"]].concat());
    let frame = s(&frames.join("f.png"));
    assert!(
        text.contains(&frame) && text.contains("a 100x2 frame") && text.contains("--size 16384") && text.contains("network input"),
        "{text}"
    );
    assert!(text.contains("more than the adapter's largest storage binding"), "{text}");
    let factor = ["factor", "--frames", &s(&frames), "--segmenter", &pth, "--agent-class", "1", "--inpainter", "temporal", "--size", "32"];
    let text = vidm_refuses(&[&factor[..], &["--seg-size", "16384", "--out", &s(&dir.join("factor"))]].concat());
    // `factor` names a folder's frames by their stems.
    assert!(text.contains("f: ") && text.contains("a 100x2 frame") && text.contains("--seg-size 16384"), "{text}");
}

/// Class 6: a 200000-class model's logits are bounded before any allocation, naming the file,
/// the class count and the flag; a 0-class model is refused at load, naming the file.
#[test]
fn class_counts_are_named_and_bounded() {
    let dir = temp_dir("classes");
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let (frames, out) = (fixture("frame.png").parent().unwrap().to_path_buf(), dir.join("out"));
    let many = with_classes("deeplab-200000-classes", 200_000);
    let args = ["segment", "--weights", &s(&many), "--frames", &s(&frames), "--out", &s(&out), "--agent-class", "0"];
    let text = vidm_refuses(&[&args[..], &["--size", "97"]].concat());
    assert!(text.contains(&s(&many)) && text.contains("200000 classes") && text.contains("--size 97") && text.contains("logits"), "{text}");
    let none = with_classes("deeplab-0-classes", 0);
    let args = ["segment", "--weights", &s(&none), "--frames", &s(&frames), "--out", &s(&out), "--agent-class", "0"];
    let text = vidm_refuses(&args);
    assert!(text.contains(&s(&none)) && text.contains("classifier.4.weight") && text.contains("0 output channels"), "{text}");
    assert!(!out.exists(), "nothing written");
}

/// Class 5: NaN classifier weights are an error naming the frame and the weights, not empty masks.
#[test]
fn non_finite_logits_are_refused() {
    let dir = temp_dir("nan");
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let nan = with_tensor("mobilenet-reduced.pth", "deeplab-nan", "classifier.4.weight", |t| t.storage.fill(f32::NAN));
    let frames = frames_of("nan-frames", 48, 40);
    let args = ["segment", "--weights", &s(&nan), "--frames", &s(&frames), "--out", &s(&dir.join("out")), "--agent-class", "1"];
    let text = vidm_refuses(&[&args[..], &["--size", "31"]].concat());
    assert!(text.contains(&s(&frames.join("f.png"))) && text.contains(&s(&nan)) && text.contains("not finite"), "{text}");
    assert!(!dir.join("out").exists(), "nothing written");
}

/// Class 4: a tensor's declared shape is checked against the architecture before it is read
/// (a 330 KB file declaring an 8001x8001 stem filled 768 MB first), and a weight declaring more
/// elements than its storage holds (a stride-0 broadcast) is refused, not materialised.
#[test]
fn checkpoint_shapes_are_checked_before_any_tensor_is_read() {
    let stem = "backbone.conv1.weight";
    // `shape` over one float.
    let broadcast = |shape: Option<[usize; 4]>| {
        move |t: &mut Saved| {
            let shape = shape.unwrap_or_else(|| t.tensor.shape.clone().try_into().unwrap());
            *t = Saved { name: stem.into(), tensor: torch_save::strided("FloatStorage", stem, 1, &shape, &[0; 4]), storage: vec![0.5] };
        }
    };
    let path = with_tensor("resnet50-reduced.pth", "deeplab-huge-stem", stem, broadcast(Some([1, 3, 8001, 8001])));
    let err = DeepLabV3::load(&path).err().expect("refused");
    let text = err.to_string();
    assert!(matches!(err, DeepLabError::Tensor { ref key, .. } if key == "backbone.conv1.weight"), "{text}");
    assert!(text.contains(path.to_str().unwrap()) && text.contains("[1, 3, 8001, 8001]") && text.contains("[C, 3, 7, 7]"), "{text}");
    // Its 768 MB are never filled.
    let (frames, out) = (fixture("frame.png").parent().unwrap().to_path_buf(), temp_dir("huge-stem").join("out"));
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let text = vidm_refuses(&["segment", "--weights", &s(&path), "--frames", &s(&frames), "--out", &s(&out), "--size", "31"]);
    assert!(text.contains("[C, 3, 7, 7]"), "{text}");
    // The architecture's own shape over one float: refused as a broadcast, before it is filled.
    let path = with_tensor("resnet50-reduced.pth", "deeplab-broadcast-stem", stem, broadcast(None));
    let text = DeepLabV3::load(&path).err().expect("a broadcast weight is refused").to_string();
    assert!(text.contains(path.to_str().unwrap()) && text.contains("backbone.conv1.weight") && text.contains("broadcast"), "{text}");
}
