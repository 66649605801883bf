//! `vidm convert` (issue 3): the converted tiny checkpoint holds exactly what inference reads and
//! runs bit-identically with no --config; --half stays within f16 rounding; the engine gives the
//! same image from the .ckpt as from safetensors; bad files are named errors that leave no output;
//! the full-size key list fits the authors' state dict; fuzz-found inputs stay fixed.

#[path = "../../fuzz/src/lib.rs"]
mod harness;

use crate::common::*;
use safetensors::Dtype;
use std::collections::{BTreeMap, HashMap, HashSet};
use std::fs;
use std::path::{Path, PathBuf};
use std::sync::{Arc, OnceLock};
use vidm::model::weights::{open_weights, SafetensorsFile, TensorSource, WeightsError};
use vidm::model::ModelConfig;
use vidm::model::{ModelParts, SCHEDULE_BUFFERS};
use vidm::pipeline::convert::{convert, ConvertError, ConvertReport};
use vidm::pipeline::{Engine, EngineOptions, Noise};
use vidm::sampler::{NoiseInput, StepScalars};

fn temp(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("convert-{}", std::process::id()));
    fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn partial(path: &Path) -> PathBuf {
    PathBuf::from(format!("{}.partial", path.display()))
}

/// Temporary files of `path` (`PATH.partial`, `PATH.<pid>-<n>.partial`) in its folder.
fn partials(path: &Path) -> Vec<PathBuf> {
    let name = path.file_name().unwrap().to_string_lossy().into_owned();
    let Ok(entries) = fs::read_dir(path.parent().unwrap()) else { return Vec::new() };
    entries
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.file_name().unwrap().to_string_lossy().strip_prefix(&name).is_some_and(|rest| rest.ends_with(".partial")))
        .collect()
}

fn assert_no_output(path: &Path) {
    assert!(!path.exists(), "{} was left behind", path.display());
    assert!(!partial(path).exists(), "{} was left behind", partial(path).display());
    assert!(partials(path).is_empty(), "{:?} were left behind", partials(path));
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

fn convert_tiny(input: &Path, out: &Path) -> Result<ConvertReport, ConvertError> {
    convert(input, out, &tiny_config(), false, &mut |_, _| {})
}

/// A conversion's file, report and last progress call.
type Converted = (PathBuf, ConvertReport, (usize, usize));

/// The fixture checkpoint converted once per test binary.
fn converted(half: bool) -> &'static Converted {
    static CELLS: [OnceLock<Converted>; 2] = [const { OnceLock::new() }; 2];
    CELLS[half as usize].get_or_init(|| {
        let out = temp(if half { "tiny-f16.safetensors" } else { "tiny.safetensors" });
        let mut last = (0, 0);
        let report = convert(&fixture("model.ckpt"), &out, &tiny_config(), half, &mut |done, total| last = (done, total))
            .unwrap_or_else(|e| panic!("{e}"));
        (out, report, last)
    })
}

/// The plain names inference reads for the tiny config, sorted.
fn expected_keys() -> Vec<String> {
    let mut keys: Vec<String> = ModelParts::describe(&tiny_config(), None).unwrap().params.into_iter().map(|p| p.key).collect();
    keys.extend(SCHEDULE_BUFFERS.iter().map(|k| k.to_string()));
    keys.sort();
    keys.dedup();
    keys
}

/// The key the fixture checkpoint holds a converted tensor under (its EMA copy for the U-Net).
fn source_key(name: &str) -> String {
    match name.strip_prefix("model.diffusion_model.") {
        Some(rest) => format!("model_ema.diffusion_model{}", rest.replace('.', "")),
        None => name.to_string(),
    }
}

fn dtypes(path: &Path) -> HashMap<String, Dtype> {
    let bytes = fs::read(path).unwrap();
    let (_, meta) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    meta.tensors().into_iter().map(|(k, v)| (k, v.dtype)).collect()
}

// ---------------------------------------------------------------- engine outputs

#[derive(Clone, Copy)]
enum Weights {
    Ckpt,
    Safetensors,
    Converted,
    Half,
}

/// What one engine computes: a VQ encode, one U-Net evaluation, a 2-step seeded inpainting.
struct Outputs {
    encoded: Vec<f32>,
    eps: Vec<f32>,
    latent: Vec<f32>,
    result: Vec<u8>,
}

/// Each engine is built once and dropped after its run (GPU memory stays small).
fn outputs(weights: Weights) -> &'static Outputs {
    static CELLS: [OnceLock<Outputs>; 4] = [const { OnceLock::new() }; 4];
    CELLS[weights as usize].get_or_init(|| {
        let opts = EngineOptions::default();
        let engine = match weights {
            Weights::Ckpt => Engine::from_file(&fixture("model.ckpt"), Some(tiny_config()), &opts),
            Weights::Safetensors => Engine::from_file(&fixture("model.safetensors"), Some(tiny_config()), &opts),
            Weights::Converted => Engine::from_file(&converted(false).0, None, &opts),
            Weights::Half => Engine::from_file(&converted(true).0, None, &opts),
        };
        run(&mut engine.unwrap_or_else(|e| panic!("{e}")))
    })
}

fn run(e: &mut Engine) -> Outputs {
    let frames = frames(e.cfg.image_size());
    let encoded = e.encode(&frames[3].hand_image()).unwrap();
    let eps = one_unet_evaluation(e);
    let out = inpaint(e, &frames, &[3], 2, Noise::Seed(7)).unwrap_or_else(|e| panic!("{e}")).remove(0);
    Outputs { encoded, eps, latent: out.latent, result: out.result.data }
}

/// eps of the fixture's recorded U-Net input (as tests/integration/fixture_tiny.rs drives it).
fn one_unet_evaluation(e: &mut Engine) -> Vec<f32> {
    let gpu = e.gpu.clone();
    let sampler = e.sampler(1, 1).unwrap();
    let x = r("unet1.x_noisy");
    sampler.prepare(&r("unet1.cond"), NoiseInput::Given { noise: vec![0.0; x.len()], x_t: x }).unwrap();
    sampler.step(&StepScalars { t: r("unet1.t")[0], sqrt_one_minus_a: 0.0, sqrt_a: 1.0, sqrt_a_prev: 1.0, dir: 0.0, sigma: 0.0, index: 0 });
    sampler.tap("out.4").unwrap().read_f32(&gpu).unwrap()
}

// ---------------------------------------------------------------- (a) the converted file

#[test]
fn converted_file_holds_exactly_what_inference_reads() {
    let (path, report, progress) = converted(false);
    let file = SafetensorsFile::open(path).unwrap();
    let mut names = file.names();
    names.sort();
    assert_eq!(names, expected_keys());
    assert_eq!(names.len(), 615, "418 U-Net + 185 VQ tensors + 12 schedule buffers");
    assert_eq!((report.source_tensors, report.tensors, report.uses_ema, report.bytes_saved), (1220, 615, true, 0));
    assert_eq!(*progress, (615, 615));
    assert_eq!(report.file_bytes, fs::metadata(path).unwrap().len());
    assert!(dtypes(path).values().all(|&d| d == Dtype::F32));
    let embedded = file.embedded_config().expect("the config is in the metadata");
    assert_eq!(ModelConfig::from_yaml(&embedded, "embedded").unwrap(), tiny_config());
    let ckpt = open_weights(&fixture("model.ckpt")).unwrap();
    for name in &names {
        assert!(
            bits(&file.read_f32(name).unwrap()) == bits(&ckpt.read_f32(&source_key(name)).unwrap()),
            "{name}: not the checkpoint's tensor"
        );
    }
}

#[test]
fn converted_file_runs_without_config_bit_for_bit() {
    let want = outputs(Weights::Safetensors);
    for (what, got) in [("from the .ckpt", outputs(Weights::Ckpt)), ("converted", outputs(Weights::Converted))] {
        assert!(bits(&got.encoded) == bits(&want.encoded), "{what}: VQ encode differs");
        assert!(bits(&got.eps) == bits(&want.eps), "{what}: U-Net eps differs");
    }
}

/// A converted file has no EMA copy: converting it again takes the plain U-Net and changes nothing.
#[test]
fn reconverting_changes_nothing() {
    let (first, report, _) = converted(false);
    let again = temp("tiny-again.safetensors");
    let report2 = convert_tiny(first, &again).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!((report2.tensors, report2.uses_ema, report2.tensor_bytes), (615, false, report.tensor_bytes));
    let (a, b) = (SafetensorsFile::open(first).unwrap(), SafetensorsFile::open(&again).unwrap());
    assert_eq!(a.names(), b.names());
    for name in a.names() {
        assert!(bits(&a.read_f32(&name).unwrap()) == bits(&b.read_f32(&name).unwrap()), "{name} changed");
    }
}

#[test]
fn cli_reports_counts_and_savings() {
    let vidm = |args: &[&str]| crate::common::vidm_command().args(args).output().unwrap();
    let out = temp("cli-f16.safetensors");
    let (ckpt, config) = (fixture("model.ckpt"), fixture("config.yaml"));
    let run = vidm(&["convert", ckpt.to_str().unwrap(), out.to_str().unwrap(), "--config", config.to_str().unwrap(), "--half"]);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{stderr}");
    assert_eq!(String::from_utf8_lossy(&run.stdout).trim(), out.display().to_string());
    for part in ["1220 tensors; wrote 615 (EMA U-Net", "f16 tensors", "--half saved 18.8 MB (50%"] {
        assert!(stderr.contains(part), "{part:?} not in: {stderr}");
    }
    // The embedded config makes --config unnecessary from then on.
    let again = temp("cli-again.safetensors");
    let run = vidm(&["convert", out.to_str().unwrap(), again.to_str().unwrap()]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let run = vidm(&["convert", config.to_str().unwrap(), temp("cli-bad.safetensors").to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success() && stderr.starts_with("error: ") && stderr.contains("not a valid safetensors file"), "{stderr}");
    assert_no_output(&temp("cli-bad.safetensors"));
}

// ---------------------------------------------------------------- (b) --half

/// Relative to the largest reference value. Rounding every weight to f16 (2^-11 relative) moved
/// the tiny model's VQ encode by 9.0e-4 and its U-Net eps by 9.9e-4; a wrong tensor is off by O(1).
const HALF_TOLERANCE: f32 = 5e-3;

#[test]
fn half_file_stores_f16_within_f16_tolerance() {
    let (path, report, _) = converted(true);
    let full = &converted(false).1;
    assert_eq!(report.tensor_bytes + report.bytes_saved, full.tensor_bytes);
    let schedule_bytes = 12 * 1000 * 4;
    assert_eq!(report.bytes_saved, (full.tensor_bytes - schedule_bytes) / 2);
    assert_eq!(report.overflowed, 0);
    for (name, dtype) in dtypes(path) {
        let want = if SCHEDULE_BUFFERS.contains(&name.as_str()) { Dtype::F32 } else { Dtype::F16 };
        assert_eq!(dtype, want, "{name}");
    }
    let (file, f32_file) = (SafetensorsFile::open(path).unwrap(), SafetensorsFile::open(&converted(false).0).unwrap());
    for name in file.names() {
        let mut want = f32_file.read_f32(&name).unwrap();
        if !SCHEDULE_BUFFERS.contains(&name.as_str()) {
            want.iter_mut().for_each(|v| *v = half::f16::from_f32(*v).to_f32());
        }
        assert!(bits(&file.read_f32(&name).unwrap()) == bits(&want), "{name}: not the f16 rounding of the f32 file");
    }
    let (got, want) = (outputs(Weights::Half), outputs(Weights::Safetensors));
    assert_rel(&got.encoded, &want.encoded, HALF_TOLERANCE, "f16 VQ encode");
    assert_rel(&got.eps, &want.eps, HALF_TOLERANCE, "f16 U-Net eps");
}

// ---------------------------------------------------------------- (c) the same image

#[test]
fn ckpt_and_safetensors_give_the_same_image() {
    let want = outputs(Weights::Safetensors);
    for (what, got) in [("from the .ckpt", outputs(Weights::Ckpt)), ("converted", outputs(Weights::Converted))] {
        assert!(bits(&got.latent) == bits(&want.latent), "{what}: final latent differs");
        assert!(got.result == want.result, "{what}: final image differs");
    }
}

// ---------------------------------------------------------------- (d) bad files

fn write_safetensors(path: &Path, tensors: &[(&str, Dtype, Vec<usize>, Vec<u8>)]) {
    let views = tensors
        .iter()
        .map(|(name, dtype, shape, data)| (name.to_string(), safetensors::tensor::TensorView::new(*dtype, shape.clone(), data).unwrap()));
    safetensors::serialize_to_file(views, None, path).unwrap();
}

fn zeros(shape: &[usize]) -> Vec<u8> {
    vec![0; 4 * shape.iter().product::<usize>()]
}

#[test]
fn another_models_checkpoint_lists_every_problem() {
    let input = temp("other-model.safetensors");
    let tensors = [
        ("encoder.conv_in.weight", vec![8, 3, 3, 3]),
        ("model.diffusion_model.time_embed.0.weight", vec![1, 1]),
        ("alphas_cumprod", vec![10]),
    ];
    write_safetensors(&input, &tensors.map(|(n, s)| (n, Dtype::F32, s.clone(), zeros(&s))));
    let out = temp("other-model-out.safetensors");
    let err = convert_tiny(&input, &out).unwrap_err();
    let ConvertError::Weights(WeightsError::Mismatch(m)) = &err else { panic!("not a mismatch: {err}") };
    assert_eq!(m.unexpected, ["encoder.conv_in.weight"]);
    let misshaped: Vec<&str> = m.misshaped.iter().map(|(k, _, _)| k.as_str()).collect();
    assert_eq!(misshaped, ["model.diffusion_model.time_embed.0.weight", "alphas_cumprod"]);
    assert_eq!(m.missing.len(), expected_keys().len() - SCHEDULE_BUFFERS.len() - 1);
    let text = err.to_string();
    for part in [
        input.display().to_string(),
        "602 missing, 2 mis-shaped, 1 unexpected".into(),
        "unexpected encoder.conv_in.weight".into(),
        "expected [1000], file has [10]".into(),
    ] {
        assert!(text.contains(&part), "{part:?} not in: {text}");
    }
    assert_no_output(&out);
    let engine_err = Engine::from_file(&input, Some(tiny_config()), &EngineOptions::default()).err().expect("the engine refuses it too");
    assert!(engine_err.to_string().contains("unexpected encoder.conv_in.weight"), "{engine_err}");
}

fn header(json: &str) -> Vec<u8> {
    let mut bytes = (json.len() as u64).to_le_bytes().to_vec();
    bytes.extend(json.as_bytes());
    bytes
}

#[test]
fn bad_safetensors_headers_are_named_errors() {
    let json = r#"{"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]}}"#;
    let cases = [
        ("empty", Vec::new()),
        ("garbage", b"not a weights file, only some words".to_vec()),
        ("truncated-length", vec![16, 0, 0]),
        ("header-longer-than-file", [&1000u64.to_le_bytes()[..], b"{}"].concat()),
        ("truncated-header", header(&json[..20])),
        ("not-utf8", [&4u64.to_le_bytes()[..], &[0xff, 0xfe, 0xfd, 0xfc]].concat()),
        ("data-missing", header(json)),
        ("wrong-data-length", [header(json), vec![0; 5]].concat()),
    ];
    for (name, bytes) in cases {
        let input = temp(&format!("bad-{name}.safetensors"));
        fs::write(&input, &bytes).unwrap();
        let Err(WeightsError::File { path, message }) = open_weights(&input) else { panic!("{name}: not a file error") };
        assert_eq!(path, input.display().to_string(), "{name}");
        println!("{name}: {message}");
        let out = temp(&format!("bad-{name}-out.safetensors"));
        let err = convert_tiny(&input, &out).unwrap_err();
        assert!(matches!(&err, ConvertError::Weights(WeightsError::File { .. })), "{name}: {err}");
        assert_no_output(&out);
    }
}

#[test]
fn checkpoint_without_data_pkl_is_a_named_error() {
    let input = temp("no-data-pkl.ckpt");
    let mut zip = zip::ZipWriter::new(fs::File::create(&input).unwrap());
    let stored = zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Stored);
    for (name, data) in [("archive/data/0", &[0u8; 16][..]), ("archive/version", b"3\n")] {
        zip.start_file(name, stored).unwrap();
        std::io::Write::write_all(&mut zip, data).unwrap();
    }
    zip.finish().unwrap();
    let out = temp("no-data-pkl-out.safetensors");
    let err = convert_tiny(&input, &out).unwrap_err();
    assert!(
        matches!(&err, ConvertError::Weights(WeightsError::Checkpoint(e)) if e.to_string().contains("no entry ending in data.pkl")),
        "{err}"
    );
    assert_no_output(&out);
}

#[test]
fn unwritable_output_leaves_nothing() {
    let blocker = temp("a-file-not-a-folder");
    fs::write(&blocker, "x").unwrap();
    let out = blocker.join("out.safetensors");
    let err = convert_tiny(&fixture("model.ckpt"), &out).unwrap_err();
    assert!(matches!(err, ConvertError::Write(_)), "{err}");
    assert_no_output(&out);
}

/// A tensor that turns out unreadable halfway through writing: the partial file is removed and an
/// earlier output stays as it was.
#[test]
fn failure_while_writing_keeps_the_previous_output() {
    let f32_file = SafetensorsFile::open(&converted(false).0).unwrap();
    let unreadable = "first_stage_model.quant_conv.bias";
    let tensors: Vec<(String, Dtype, Vec<usize>, Vec<u8>)> = f32_file
        .names()
        .into_iter()
        .map(|name| {
            let values = f32_file.read_f32(&name).unwrap();
            let shape = f32_file.shape(&name).unwrap();
            match name == unreadable {
                true => (name, Dtype::F64, shape, values.iter().flat_map(|&v| f64::from(v).to_le_bytes()).collect()),
                false => (name, Dtype::F32, shape, values.iter().flat_map(|v| v.to_le_bytes()).collect()),
            }
        })
        .collect();
    let input = temp("f64-tensor.safetensors");
    write_safetensors(&input, &tensors.iter().map(|(n, d, s, b)| (n.as_str(), *d, s.clone(), b.clone())).collect::<Vec<_>>());
    let out = temp("previous-output.safetensors");
    fs::write(&out, "previous").unwrap();
    let err = convert_tiny(&input, &out).unwrap_err();
    assert!(
        matches!(&err, ConvertError::Weights(WeightsError::File { message, .. }) if message.contains(unreadable) && message.contains("F64")),
        "{err}"
    );
    assert_eq!(fs::read(&out).unwrap(), b"previous");
    assert!(!partial(&out).exists());
    assert!(partials(&out).is_empty(), "{:?} were left behind", partials(&out));
}

// ---------------------------------------------------------------- (e) the full-size key list

/// The authors' state dict as listed in tests/fixtures/full-state-dict.txt: names and shapes, no data.
struct Listing {
    order: Vec<String>,
    shapes: HashMap<String, Vec<usize>>,
}

impl Listing {
    fn read() -> Listing {
        let text = fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/full-state-dict.txt")).unwrap();
        let rows: Vec<(String, Vec<usize>)> = text.lines().filter(|l| !l.starts_with('#')).map(parse_row).collect();
        Listing { order: rows.iter().map(|(k, _)| k.clone()).collect(), shapes: rows.into_iter().collect() }
    }
}

/// `key<TAB>(d0, d1, ...)<TAB>dtype`
fn parse_row(line: &str) -> (String, Vec<usize>) {
    let fields: Vec<&str> = line.split('\t').collect();
    assert_eq!(fields.len(), 3, "{line}");
    let dims = fields[1].trim_start_matches('(').trim_end_matches(')');
    (fields[0].to_string(), dims.split(',').map(str::trim).filter(|d| !d.is_empty()).map(|d| d.parse().unwrap()).collect())
}

impl TensorSource for Listing {
    fn origin(&self) -> String {
        "full-state-dict.txt".into()
    }

    fn names(&self) -> Vec<String> {
        self.order.clone()
    }

    fn shape(&self, name: &str) -> Option<Vec<usize>> {
        self.shapes.get(name).cloned()
    }

    fn read_f32(&self, name: &str) -> Result<Vec<f32>, WeightsError> {
        Err(WeightsError::File { path: self.origin(), message: format!("{name}: a listing holds no data") })
    }
}

#[test]
fn full_size_key_list_fits_the_authors_state_dict() {
    let listing = Arc::new(Listing::read());
    assert_eq!(listing.order.len(), 1220);
    let listed = |prefix: &str| -> BTreeMap<String, Vec<usize>> {
        listing.order.iter().filter(|k| k.starts_with(prefix)).map(|k| (k.clone(), listing.shapes[k].clone())).collect()
    };
    let cfg = ModelConfig::default_full();
    let plain: BTreeMap<String, Vec<usize>> =
        ModelParts::describe(&cfg, None).unwrap().params.into_iter().map(|p| (p.key, p.shape)).collect();
    let mut want = listed("model.diffusion_model.");
    want.extend(listed("first_stage_model."));
    assert_eq!(plain, want, "plain names and shapes");
    let parts = ModelParts::describe(&cfg, Some(listing.clone())).unwrap_or_else(|e| panic!("{e}"));
    assert!(parts.uses_ema);
    let used: BTreeMap<String, Vec<usize>> = parts.params.iter().map(|p| (p.key.clone(), p.shape.clone())).collect();
    let mut ema = listed("model_ema.");
    ema.retain(|k, _| k != "model_ema.decay" && k != "model_ema.num_updates");
    assert_eq!(ema.len(), 418);
    ema.extend(listed("first_stage_model."));
    assert_eq!(used, ema, "the EMA U-Net and the VQ model");
    let ignored: HashSet<&String> = listing.order.iter().filter(|k| !used.contains_key(*k)).collect();
    assert_eq!(ignored.len(), 12 + 418 + 2 + 185, "schedule buffers, raw U-Net, EMA bookkeeping, the VQ alias");
}

// ---------------------------------------------------------------- fuzz regressions

/// Inputs that once crashed a fuzz target (tests/fixtures/fuzz/<target>/, see fuzz/README.md)
/// must now be handled.
#[test]
fn fuzz_found_inputs_stay_fixed() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/fuzz");
    let targets = [("checkpoint", harness::checkpoint as fn(&[u8])), ("safetensors_config", harness::safetensors_config)];
    let mut replayed = 0;
    for (target, run) in targets {
        let Ok(entries) = fs::read_dir(dir.join(target)) else { continue };
        for entry in entries {
            let path = entry.unwrap().path();
            println!("{target}: {}", path.display());
            run(&fs::read(&path).unwrap());
            replayed += 1;
        }
    }
    assert!(replayed >= 2, "the fixtures are missing");
}
