//! `vidm::checkpoint` against the tiny fixture (vs. its safetensors twin),
//! against checkpoints built here (Lightning extras, dtypes, strides), and
//! against malformed files. Pickles and zips are written by tests/integration/common/torch_save.rs.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use crate::common::fixture;
use half::{bf16, f16};
use vidm::checkpoint::{Checkpoint, CheckpointError, Dtype, PickleProblem};

// ---------------------------------------------------------------- fixture

fn safetensors_dtype(dtype: safetensors::Dtype) -> Dtype {
    match dtype {
        safetensors::Dtype::F32 => Dtype::F32,
        safetensors::Dtype::F16 => Dtype::F16,
        safetensors::Dtype::BF16 => Dtype::BF16,
        safetensors::Dtype::I64 => Dtype::I64,
        safetensors::Dtype::I32 => Dtype::I32,
        safetensors::Dtype::U8 => Dtype::U8,
        safetensors::Dtype::BOOL => Dtype::Bool,
        other => panic!("unexpected safetensors dtype {other:?}"),
    }
}

#[test]
fn fixture_matches_safetensors_bit_for_bit() {
    let ckpt = Checkpoint::open(&fixture("model.ckpt")).unwrap();
    let bytes = std::fs::read(fixture("model.safetensors")).unwrap();
    let reference = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    assert_eq!(reference.len(), 1035);
    for (name, view) in reference.tensors() {
        let info = ckpt.info(&name).unwrap_or_else(|| panic!("{name} missing"));
        assert_eq!(info.dtype, safetensors_dtype(view.dtype()), "{name}");
        assert_eq!(info.shape, view.shape(), "{name}");
        assert_eq!(ckpt.read_bytes(&name).unwrap(), view.data(), "{name}");
        if info.dtype == Dtype::F32 {
            let expected = view.data().chunks_exact(4).map(|b| u32::from_le_bytes(b.try_into().unwrap()));
            let actual: Vec<u32> = ckpt.read_f32(&name).unwrap().iter().map(|v| v.to_bits()).collect();
            assert_eq!(actual, expected.collect::<Vec<_>>(), "{name}");
        }
    }
}

#[test]
fn fixture_names_order_and_aliases() {
    let ckpt = Checkpoint::open(&fixture("model.ckpt")).unwrap();
    let names = ckpt.names();
    assert_eq!(names.len(), 1220);
    assert_eq!(&names[..2], ["betas", "alphas_cumprod"]);
    let num_updates = ckpt.info("model_ema.num_updates").unwrap();
    assert_eq!((num_updates.dtype, num_updates.shape.as_slice()), (Dtype::I32, &[][..]));
    assert_eq!(ckpt.read_f32("model_ema.decay").unwrap(), [0.9999f32]);

    let aliases: Vec<&str> = names.iter().copied().filter(|n| n.starts_with("cond_stage_model.first_stage_model.")).collect();
    assert_eq!(aliases.len(), 185);
    for alias in aliases {
        let twin = alias.trim_start_matches("cond_stage_model.");
        let (a, b) = (ckpt.info(alias).unwrap(), ckpt.info(twin).unwrap());
        assert_eq!(a.storage_key, b.storage_key, "{alias} shares storage with {twin}");
        assert_eq!((a.dtype, &a.shape), (b.dtype, &b.shape), "{alias}");
        assert_eq!(ckpt.read_bytes(alias).unwrap(), ckpt.read_bytes(twin).unwrap(), "{alias}");
    }
}

#[test]
fn fixture_truncated_is_a_zip_error() {
    let bytes = std::fs::read(fixture("model.ckpt")).unwrap();
    for len in [0, 100, bytes.len() / 2, bytes.len() - 1] {
        let path = write_file(&format!("fixture-truncated-{len}"), &bytes[..len]);
        let err = Checkpoint::open(&path).unwrap_err();
        assert!(matches!(err, CheckpointError::Zip { .. }), "{len}: {err}");
        assert_names_file(&err, &path);
    }
}

use crate::common::torch_save::*;

/// `values` in `dtype`, little-endian (all values are exact in that dtype).
fn encode(dtype: Dtype, values: &[f32]) -> Vec<u8> {
    match dtype {
        Dtype::F32 => f32_bytes(values),
        Dtype::F16 => le(values.iter().map(|&v| f16::from_f32(v).to_le_bytes())),
        Dtype::BF16 => le(values.iter().map(|&v| bf16::from_f32(v).to_le_bytes())),
        Dtype::I64 => le(values.iter().map(|&v| (v as i64).to_le_bytes())),
        Dtype::I32 => le(values.iter().map(|&v| (v as i32).to_le_bytes())),
        Dtype::U8 | Dtype::Bool => values.iter().map(|&v| v as u8).collect(),
    }
}

fn assert_names_file(err: &CheckpointError, path: &Path) {
    let message = err.to_string();
    assert!(message.contains(path.to_str().unwrap()), "message does not name the file: {message}");
}

// ---------------------------------------------------------------- a Lightning checkpoint

struct Expected {
    name: &'static str,
    tensor: Tensor,
    dtype: Dtype,
    values: Vec<f32>,
}

fn expected(name: &'static str, tensor: Tensor, dtype: Dtype, values: &[f32]) -> Expected {
    Expected { name, tensor, dtype, values: values.to_vec() }
}

/// State-dict storages: every dtype, shared by several views.
fn state_dict_storages() -> Vec<(&'static str, Vec<u8>)> {
    vec![
        ("0", f32_bytes(&[0.0, 1.0, 2.0, 3.0, 4.0, 5.0])),
        ("1", f32_bytes(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0])), // 3x2 row-major
        ("2", f32_bytes(&(10..20).map(|v| v as f32).collect::<Vec<_>>())),
        ("3", encode(Dtype::F16, &[1.5, -2.0, 65504.0, 2f32.powi(-14)])),
        ("4", encode(Dtype::BF16, &[1.0, -3.5, 2f32.powi(100), 0.0078125])),
        ("5", encode(Dtype::I64, &[-5.0, 7.0, 2f32.powi(40)])),
        ("6", encode(Dtype::I32, &[42.0])),
        ("7", vec![0, 7, 255]),
        ("8", vec![1, 0, 1, 1]),
        ("9", Vec::new()),
        ("10", f32_bytes(&[2.5, -1.0])),
    ]
}

fn state_dict_expectations() -> Vec<Expected> {
    let expand = strided("FloatStorage", "10", 2, &[3, 2], &[0, 1]);
    vec![
        expected("model.w", contiguous("FloatStorage", "0", &[2, 3]).parameter(), Dtype::F32, &[0.0, 1.0, 2.0, 3.0, 4.0, 5.0]),
        expected("model.w_t", strided("FloatStorage", "1", 6, &[2, 3], &[1, 2]), Dtype::F32, &[1.0, 3.0, 5.0, 2.0, 4.0, 6.0]),
        expected("model.w_t_row", strided("FloatStorage", "1", 6, &[3], &[2]).at(1), Dtype::F32, &[2.0, 4.0, 6.0]),
        expected("model.view", strided("FloatStorage", "2", 10, &[4], &[1]).at(3), Dtype::F32, &[13.0, 14.0, 15.0, 16.0]),
        expected("model.view_strided", strided("FloatStorage", "2", 10, &[2, 2], &[4, 2]).at(1), Dtype::F32, &[11.0, 13.0, 15.0, 17.0]),
        expected("model.half", contiguous("HalfStorage", "3", &[2, 2]), Dtype::F16, &[1.5, -2.0, 65504.0, 2f32.powi(-14)]),
        expected("model.bf16", contiguous("BFloat16Storage", "4", &[4]).parameter(), Dtype::BF16, &[1.0, -3.5, 2f32.powi(100), 0.0078125]),
        expected("model.steps", contiguous("LongStorage", "5", &[3]), Dtype::I64, &[-5.0, 7.0, 2f32.powi(40)]),
        expected("model_ema.num_updates", contiguous("IntStorage", "6", &[]), Dtype::I32, &[42.0]),
        expected("mask.u8", contiguous("ByteStorage", "7", &[3]), Dtype::U8, &[0.0, 7.0, 255.0]),
        expected("mask.bool", contiguous("BoolStorage", "8", &[2, 2]), Dtype::Bool, &[1.0, 0.0, 1.0, 1.0]),
        expected("model.empty", strided("FloatStorage", "9", 0, &[0, 4], &[4, 1]), Dtype::F32, &[]),
        expected("model.expanded", expand, Dtype::F32, &[2.5, -1.0, 2.5, -1.0, 2.5, -1.0]),
    ]
}

/// PL's callbacks dict is keyed by a class (a GLOBAL); this state also holds
/// None, floats, bytes, a set, a DoubleStorage tensor and an `eval` call.
fn callbacks(p: &mut PickleWriter) {
    p.str("callbacks").op(op::EMPTY_DICT).op(op::MARK);
    p.global("pytorch_lightning.callbacks.model_checkpoint", "ModelCheckpoint").op(op::EMPTY_DICT).op(op::MARK);
    p.str("monitor").op(op::NONE);
    p.str("best_model_score").tensor(&contiguous("DoubleStorage", "103", &[]));
    p.str("current_score").float(0.25);
    p.str("best_model_path").str("/ckpt/epoch=3.ckpt");
    p.str("dirpath_bytes").op(op::SHORT_BINBYTES).raw(&[3, 1, 2, 3]);
    p.str("seen").op(op::EMPTY_SET).op(op::MARK).int(1).int(2).op(op::ADDITEMS);
    p.str("payload").call("builtins", "eval", "__import__('os').system('false')");
    p.op(op::SETITEMS).op(op::SETITEMS);
}

/// AdamW moments: storage 100 is a real 8 MiB entry, storage 101 claims
/// 3.2 GB and has no entry at all, so touching it would fail.
fn optimizer_states(p: &mut PickleWriter) {
    p.str("optimizer_states").op(op::EMPTY_LIST).op(op::EMPTY_DICT).op(op::MARK);
    p.str("state").op(op::EMPTY_DICT).int(0).op(op::EMPTY_DICT).op(op::MARK);
    p.str("step").int(1200);
    p.str("exp_avg").tensor(&contiguous("FloatStorage", "100", &[1024, 2048]));
    p.str("exp_avg_sq").tensor(&contiguous("FloatStorage", "101", &[800_000_000]));
    p.op(op::SETITEMS).op(op::SETITEM);
    p.str("param_groups").op(op::EMPTY_LIST).op(op::EMPTY_DICT).op(op::MARK);
    p.str("lr").float(1e-4).str("betas").float(0.9).float(0.999).op(op::TUPLE2);
    p.str("params").op(op::EMPTY_LIST).op(op::MARK).int(0).int(1).op(op::APPENDS);
    p.op(op::SETITEMS).op(op::APPEND);
    p.op(op::SETITEMS).op(op::APPEND);
}

fn lr_schedulers(p: &mut PickleWriter) {
    p.str("lr_schedulers").op(op::EMPTY_LIST).op(op::EMPTY_DICT).op(op::MARK);
    p.str("scheduler").global("torch.optim.lr_scheduler", "LambdaLR").op(op::EMPTY_TUPLE).op(op::NEWOBJ);
    p.op(op::EMPTY_DICT).str("last_epoch").int(1200).op(op::SETITEM).op(op::BUILD);
    p.str("interval").str("step").str("frequency").int(1);
    p.op(op::SETITEMS).op(op::APPEND);
}

fn lightning_pickle(state_dict: &[(&str, Tensor)]) -> Vec<u8> {
    let mut p = PickleWriter::new();
    p.op(op::EMPTY_DICT).op(op::BINPUT).raw(&[0]).op(op::MARK);
    p.str("epoch").int(3).str("global_step").int(1200);
    p.str("pytorch-lightning_version").str("1.4.2");
    callbacks(&mut p);
    p.str("state_dict").state_dict(state_dict);
    optimizer_states(&mut p);
    lr_schedulers(&mut p);
    p.op(op::SETITEMS).finish()
}

fn expected_state_dict() -> Vec<(&'static str, Tensor)> {
    state_dict_expectations().into_iter().map(|e| (e.name, e.tensor)).collect()
}

#[test]
fn lightning_checkpoint_loads_only_the_state_dict() {
    let mut storages = state_dict_storages();
    storages.push(("100", f32_bytes(&vec![0.5; 1024 * 2048])));
    let path = write_checkpoint("lightning", lightning_pickle(&expected_state_dict()), &storages);
    let ckpt = Checkpoint::open(&path).unwrap();
    let expectations = state_dict_expectations();
    let names: Vec<&str> = expectations.iter().map(|e| e.name).collect();
    assert_eq!(ckpt.names(), names);
    for e in &expectations {
        let info = ckpt.info(e.name).unwrap();
        assert_eq!(info.dtype, e.dtype, "{}", e.name);
        assert_eq!(info.shape, e.tensor.shape, "{}", e.name);
        assert_eq!(info.stride, e.tensor.stride, "{}", e.name);
        assert_eq!(info.storage_offset, e.tensor.offset, "{}", e.name);
        assert_eq!(info.storage_key, e.tensor.key, "{}", e.name);
        assert_eq!(ckpt.read_f32(e.name).unwrap(), e.values, "{}", e.name);
        assert_eq!(ckpt.read_bytes(e.name).unwrap(), encode(e.dtype, &e.values), "{}", e.name);
    }
    assert!(ckpt.info("exp_avg").is_none());
}

#[test]
fn unknown_tensor_name_is_an_error() {
    let path = write_checkpoint("unknown-name", lightning_pickle(&expected_state_dict()), &state_dict_storages());
    let ckpt = Checkpoint::open(&path).unwrap();
    let err = ckpt.read_f32("model.nope").unwrap_err();
    assert!(matches!(&err, CheckpointError::UnknownTensor { name, .. } if name == "model.nope"), "{err}");
    assert_names_file(&err, &path);
}

/// Protocol 4 opcodes (FRAME, SHORT_BINUNICODE, STACK_GLOBAL, MEMOIZE,
/// BINGET, DICT, LONG1, BINUNICODE8), a top-level tensor dict with no
/// 'state_dict' key, and an arbitrary top folder name.
#[test]
fn protocol_4_top_level_tensor_dict() {
    let mut p = PickleWriter { bytes: vec![op::PROTO, 4] };
    p.op(op::FRAME).raw(&0u64.to_le_bytes()).op(op::MARK);
    p.short_str("a").short_str("torch._utils").short_str("_rebuild_tensor_v2");
    p.op(op::STACK_GLOBAL).op(op::MEMOIZE); // memo 0
    p.op(op::MARK).op(op::MARK).short_str("storage").op(op::MEMOIZE); // memo 1
    p.short_str("torch").short_str("FloatStorage").op(op::STACK_GLOBAL).op(op::MEMOIZE); // memo 2
    p.op(op::BINUNICODE8).raw(&4u64.to_le_bytes()).raw(b"blob").short_str("cuda:0");
    p.op(op::LONG1).raw(&[1, 4]).op(op::TUPLE).op(op::BINPERSID).op(op::MEMOIZE); // memo 3
    p.op(op::LONG1).raw(&[0]).int(3).op(op::TUPLE1).int(1).op(op::TUPLE1);
    p.op(op::NEWFALSE).op(op::NONE).op(op::TUPLE).op(op::REDUCE);
    p.short_str("b").op(op::BINGET).raw(&[0]);
    p.op(op::MARK).op(op::BINGET).raw(&[3]).op(op::LONG1).raw(&[1, 1]);
    p.int(2).int(1).op(op::TUPLE2).int(1).int(2).op(op::TUPLE2).op(op::NEWTRUE).op(op::NONE);
    p.op(op::NONE).op(op::NONE).op(op::NONE).op(op::TUPLE3).op(op::POP); // a discarded tuple
    p.op(op::TUPLE).op(op::REDUCE).op(op::DICT);
    let entries = torch_entries("my.exported-model_v2", p.finish(), &[("blob", f32_bytes(&[1.0, 2.0, 3.0, 4.0]))]);
    let ckpt = Checkpoint::open(&write_file("protocol-4", &zip_bytes(&entries))).unwrap();
    assert_eq!(ckpt.names(), ["a", "b"]);
    assert_eq!(ckpt.read_f32("a").unwrap(), [1.0, 2.0, 3.0]);
    assert_eq!(ckpt.info("b").unwrap().shape, [2, 1]);
    assert_eq!(ckpt.read_f32("b").unwrap(), [2.0, 3.0]);
}

#[test]
fn repeated_key_replaces_value_in_place() {
    let first = contiguous("FloatStorage", "0", &[2]);
    let second = contiguous("FloatStorage", "0", &[3]);
    let state_dict = [("x", first), ("y", contiguous("FloatStorage", "0", &[1])), ("x", second)];
    let path = write_checkpoint("repeated-key", lightning_pickle(&state_dict), &state_dict_storages());
    let ckpt = Checkpoint::open(&path).unwrap();
    assert_eq!(ckpt.names(), ["x", "y"]);
    assert_eq!(ckpt.read_f32("x").unwrap(), [0.0, 1.0, 2.0]);
}

/// Resident memory of this process; other tests run alongside, so only
/// gigabyte-sized changes mean anything.
#[cfg(target_os = "linux")]
fn resident_bytes() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    let line = status.lines().find(|l| l.starts_with("VmRSS:")).unwrap();
    line.split_whitespace().nth(1).unwrap().parse::<u64>().unwrap() * 1024
}

/// A 4.5 GiB optimizer storage (a hole in a sparse file) before the state
/// dict's storage: zip64 offsets, and only the state dict's bytes are touched.
#[cfg(target_os = "linux")]
#[test]
fn multi_gigabyte_checkpoint_needs_little_memory() {
    let big: u64 = 9 << 29;
    let values: Vec<f32> = (0..4 << 20).map(|v| v as f32).collect();
    let mut p = PickleWriter::new();
    p.op(op::EMPTY_DICT).op(op::MARK).str("optimizer_states").op(op::EMPTY_LIST);
    p.tensor(&contiguous("FloatStorage", "0", &[(big / 4) as usize])).op(op::APPEND);
    p.str("state_dict").state_dict(&[("w", contiguous("FloatStorage", "1", &[values.len()]))]);
    let mut entries = torch_entries("archive", p.op(op::SETITEMS).finish(), &[("1", f32_bytes(&values))]);
    let hole = ZipEntry { name: "archive/data/0".into(), data: Data::Zeros(big), method: 0, claimed_len: None };
    entries.insert(2, hole);
    let path = Path::new(env!("CARGO_TARGET_TMPDIR")).join("checkpoint-test-sparse.ckpt");
    write_zip(&mut std::fs::File::create(&path).unwrap(), &entries).unwrap();
    assert!(std::fs::metadata(&path).unwrap().len() > big);

    let before = resident_bytes();
    let ckpt = Checkpoint::open(&path).unwrap();
    assert_eq!(ckpt.read_f32("w").unwrap(), values);
    let grown = resident_bytes().saturating_sub(before);
    drop(ckpt);
    std::fs::remove_file(&path).unwrap();
    assert!(grown < 1 << 30, "resident memory grew by {grown} bytes");
}

// ---------------------------------------------------------------- malformed files

fn open_err(name: &str, bytes: &[u8]) -> (CheckpointError, PathBuf) {
    let path = write_file(name, bytes);
    let err = Checkpoint::open(&path).unwrap_err();
    assert_names_file(&err, &path);
    (err, path)
}

fn state_dict_err(name: &str, state_dict: &[(&str, Tensor)]) -> CheckpointError {
    let bytes = zip_bytes(&torch_entries("archive", lightning_pickle(state_dict), &state_dict_storages()));
    open_err(name, &bytes).0
}

fn pickle_err(name: &str, pickle: &[u8]) -> CheckpointError {
    open_err(name, &zip_bytes(&torch_entries("archive", pickle.to_vec(), &[]))).0
}

#[test]
fn garbage_empty_and_missing_files() {
    let garbage: Vec<u8> = (0..4096u32).map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8).collect();
    assert!(matches!(open_err("garbage", &garbage).0, CheckpointError::Zip { .. }));
    assert!(matches!(open_err("empty", &[]).0, CheckpointError::Zip { .. }));
    let missing = Path::new(env!("CARGO_TARGET_TMPDIR")).join("no-such-file.ckpt");
    let err = Checkpoint::open(&missing).unwrap_err();
    assert!(matches!(err, CheckpointError::Io { .. }), "{err}");
    assert_names_file(&err, &missing);
}

#[test]
fn truncated_zip_at_every_length() {
    let bytes = zip_bytes(&torch_entries("archive", lightning_pickle(&expected_state_dict()), &state_dict_storages()));
    let path = write_file("truncated", &bytes);
    for len in 0..bytes.len() {
        std::fs::write(&path, &bytes[..len]).unwrap();
        let err = Checkpoint::open(&path).unwrap_err();
        assert!(matches!(err, CheckpointError::Zip { .. }), "{len}: {err}");
    }
}

#[test]
fn missing_data_pkl() {
    let bytes = zip_bytes(&[stored("archive/version", b"3\n".to_vec()), stored("archive/data/0", vec![0; 4])]);
    assert!(matches!(open_err("no-data-pkl", &bytes).0, CheckpointError::MissingDataPkl { .. }));
}

#[test]
fn missing_storage_entry() {
    let err = state_dict_err("missing-storage", &[("w", contiguous("FloatStorage", "77", &[2]))]);
    assert!(matches!(&err, CheckpointError::MissingEntry { entry, .. } if entry == "archive/data/77"), "{err}");
}

#[test]
fn storage_shorter_than_tensor() {
    // Offset 3 + 4 elements in a 6-element storage.
    let err = state_dict_err("short-extent", &[("w", strided("FloatStorage", "0", 6, &[4], &[1]).at(3))]);
    assert!(matches!(&err, CheckpointError::StorageTooShort { name, needed: 7, available: 6, .. } if name == "w"), "{err}");
    // A stride reaching past the end.
    let err = state_dict_err("short-stride", &[("w", strided("FloatStorage", "0", 6, &[2, 3], &[3, 2]))]);
    assert!(matches!(err, CheckpointError::StorageTooShort { needed: 8, available: 6, .. }), "{err}");
    // The persistent id claims 100 elements; the entry holds 6.
    let err = state_dict_err("short-entry", &[("w", strided("FloatStorage", "0", 100, &[10, 10], &[10, 1]))]);
    assert!(matches!(err, CheckpointError::StorageTooShort { needed: 100, available: 6, .. }), "{err}");
}

#[test]
fn huge_claimed_sizes() {
    let err = state_dict_err("huge-numel", &[("w", strided("FloatStorage", "0", 6, &[1 << 40, 1 << 40], &[0, 0]))]);
    assert!(matches!(err, CheckpointError::TensorTooLarge { .. }), "{err}");
    let err = state_dict_err("huge-stride", &[("w", strided("FloatStorage", "0", 6, &[4], &[usize::MAX / 2]))]);
    assert!(matches!(err, CheckpointError::TensorTooLarge { .. }), "{err}");
    // 2^50 broadcast elements are addressable but cannot be allocated.
    let path = write_checkpoint(
        "huge-broadcast",
        lightning_pickle(&[("w", strided("FloatStorage", "0", 6, &[1 << 50], &[0]))]),
        &state_dict_storages(),
    );
    let ckpt = Checkpoint::open(&path).unwrap();
    let err = ckpt.read_f32("w").unwrap_err();
    assert!(matches!(err, CheckpointError::TensorTooLarge { .. }), "{err}");
}

#[test]
fn compressed_entries_are_rejected() {
    let mut entries = torch_entries("archive", lightning_pickle(&expected_state_dict()), &state_dict_storages());
    entries[0].method = 8;
    let err = open_err("compressed-pkl", &zip_bytes(&entries)).0;
    assert!(matches!(&err, CheckpointError::CompressedEntry { entry, .. } if entry == "archive/data.pkl"), "{err}");

    let mut entries = torch_entries("archive", lightning_pickle(&expected_state_dict()), &state_dict_storages());
    let storage = entries.iter_mut().find(|e| e.name == "archive/data/3").unwrap();
    storage.method = 8;
    let err = open_err("compressed-storage", &zip_bytes(&entries)).0;
    assert!(matches!(&err, CheckpointError::CompressedEntry { entry, .. } if entry == "archive/data/3"), "{err}");
}

#[test]
fn entry_claiming_more_bytes_than_the_file() {
    let mut entries = torch_entries("archive", lightning_pickle(&expected_state_dict()), &state_dict_storages());
    let storage = entries.iter_mut().find(|e| e.name == "archive/data/0").unwrap();
    storage.claimed_len = Some(1 << 30);
    let (err, _) = open_err("entry-out-of-bounds", &zip_bytes(&entries));
    assert!(matches!(&err, CheckpointError::EntryOutOfBounds { entry, .. } if entry == "archive/data/0"), "{err}");
}

#[test]
fn big_endian_checkpoint_is_rejected() {
    let mut entries = torch_entries("archive", lightning_pickle(&expected_state_dict()), &state_dict_storages());
    entries[1].data = Data::Bytes(b"big".to_vec());
    let err = open_err("big-endian", &zip_bytes(&entries)).0;
    assert!(matches!(&err, CheckpointError::ByteOrder { order, .. } if order == "big"), "{err}");
}

fn marker(name: &str) -> PathBuf {
    let path = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_file(&path);
    path
}

#[test]
fn os_system_pickle_does_not_run() {
    let marker = marker("os-system-ran");
    let command = format!("touch {}", marker.display());
    let err = pickle_err("os-system", &PickleWriter::new().call("os", "system", &command).finish());
    assert!(matches!(&err, CheckpointError::NoStateDict { problem, .. } if problem.to_string().contains("os.system")), "{err}");
    assert!(!marker.exists(), "os.system ran");
}

#[test]
fn builtins_eval_in_state_dict_does_not_run() {
    let marker = marker("eval-ran");
    let code = format!("__import__('os').system('touch {}')", marker.display());
    let mut p = PickleWriter::new();
    p.op(op::EMPTY_DICT).str("state_dict").op(op::EMPTY_DICT).str("w").call("builtins", "eval", &code);
    let err = pickle_err("eval", &p.op(op::SETITEM).op(op::SETITEM).finish());
    assert!(matches!(&err, CheckpointError::NotATensor { name, found, .. } if name == "w" && found.contains("builtins.eval")), "{err}");
    assert!(!marker.exists(), "eval ran");
}

#[test]
fn dangerous_globals_outside_state_dict_are_inert() {
    let marker = marker("outside-ran");
    let mut p = PickleWriter::new();
    let command = format!("touch {}", marker.display());
    p.op(op::EMPTY_DICT).op(op::MARK).str("hook").call("os", "system", &command);
    p.str("state_dict").state_dict(&[("w", contiguous("FloatStorage", "0", &[2]))]).op(op::SETITEMS);
    let path = write_checkpoint("outside", p.finish(), &state_dict_storages());
    assert_eq!(Checkpoint::open(&path).unwrap().read_f32("w").unwrap(), [0.0, 1.0]);
    assert!(!marker.exists(), "os.system ran");
}

#[test]
fn state_dict_with_wrong_values() {
    let mut bad_storage = contiguous("FloatStorage", "0", &[2]);
    bad_storage.storage_type = "DoubleStorage";
    let err = state_dict_err("double", &[("w", bad_storage)]);
    assert!(
        matches!(&err, CheckpointError::UnsupportedStorage { storage_type, .. } if storage_type.contains("torch.DoubleStorage")),
        "{err}"
    );

    let mut p = PickleWriter::new();
    let tensor = contiguous("FloatStorage", "0", &[2]);
    p.op(op::EMPTY_DICT).str("state_dict").op(op::EMPTY_DICT).int(7).tensor(&tensor);
    let err = pickle_err("int-key", &p.op(op::SETITEM).op(op::SETITEM).finish());
    assert!(matches!(err, CheckpointError::NonStringKey { .. }), "{err}");

    let mut p = PickleWriter::new();
    p.op(op::EMPTY_DICT).str("state_dict").op(op::EMPTY_DICT).str("w").global("torch._utils", "_rebuild_tensor_v2");
    p.int(1).op(op::TUPLE1).op(op::REDUCE);
    let err = pickle_err("short-rebuild", &p.op(op::SETITEM).op(op::SETITEM).finish());
    assert!(matches!(err, CheckpointError::MalformedTensor { .. }), "{err}");

    let mut p = PickleWriter::new();
    p.op(op::EMPTY_DICT).str("epoch").int(3).op(op::SETITEM);
    let err = pickle_err("no-state-dict", &p.finish());
    assert!(matches!(err, CheckpointError::NoStateDict { .. }), "{err}");
}

#[test]
fn malformed_pickles() {
    let cases: Vec<(&str, Vec<u8>, PickleProblem)> = vec![
        ("underflow", vec![op::PROTO, 2, op::POP, op::STOP], PickleProblem::StackUnderflow),
        ("underflow-below-mark", vec![op::PROTO, 2, op::NONE, op::MARK, op::SETITEM, op::STOP], PickleProblem::StackUnderflow),
        ("no-mark", vec![op::PROTO, 2, op::NONE, op::TUPLE, op::STOP], PickleProblem::MissingMark),
        ("bad-memo", vec![op::PROTO, 2, op::BINGET, 5, op::STOP], PickleProblem::BadMemo(5)),
        ("no-stop", vec![op::PROTO, 2, op::EMPTY_DICT], PickleProblem::Truncated),
        ("cut-argument", vec![op::PROTO, 2, op::BINUNICODE, 10, 0, 0, 0, b'a'], PickleProblem::Truncated),
        ("huge-string", [&[op::PROTO, 2, op::BINUNICODE8][..], &u64::MAX.to_le_bytes(), b"x."].concat(), PickleProblem::Truncated),
        ("huge-string-32", vec![op::PROTO, 2, op::BINUNICODE, 0xff, 0xff, 0xff, 0xff, op::STOP], PickleProblem::Truncated),
        ("unknown-opcode", vec![op::PROTO, 2, 0xff, op::STOP], PickleProblem::UnknownOpcode(0xff)),
        ("text-opcode", b"\x80\x02I1\n.".to_vec(), PickleProblem::UnknownOpcode(b'I')),
        ("protocol-6", vec![op::PROTO, 6, op::NONE, op::STOP], PickleProblem::UnsupportedProtocol(6)),
        ("odd-dict", vec![op::PROTO, 2, op::MARK, op::NONE, op::DICT, op::STOP], PickleProblem::OddDictItems),
        ("bad-utf8", vec![op::PROTO, 2, op::SHORT_BINUNICODE, 2, 0xc3, 0x28, op::STOP], PickleProblem::InvalidUtf8),
        (
            "stack-global-ints",
            vec![op::PROTO, 2, op::BININT1, 1, op::BININT1, 2, op::STACK_GLOBAL, op::STOP],
            PickleProblem::StackGlobalNotStrings,
        ),
        ("global-no-newline", b"\x80\x02cos\nsystem".to_vec(), PickleProblem::Truncated),
    ];
    for (name, pickle, problem) in cases {
        let err = pickle_err(name, &pickle);
        match &err {
            CheckpointError::Pickle { problem: found, .. } => {
                assert_eq!(found, &problem, "{name}: {err}")
            }
            _ => panic!("{name}: expected {problem:?}, got {err}"),
        }
    }
    let err = pickle_err("offset", &[op::PROTO, 2, op::NONE, op::NONE, 0xfe]);
    assert!(matches!(err, CheckpointError::Pickle { offset: 4, .. }), "{err}");
}

#[test]
fn every_prefix_of_a_pickle_is_an_error() {
    let pickle = lightning_pickle(&expected_state_dict());
    let storages = state_dict_storages();
    for len in 0..pickle.len() {
        let path = write_checkpoint("prefix", pickle[..len].to_vec(), &storages);
        let err = Checkpoint::open(&path).unwrap_err();
        assert!(matches!(err, CheckpointError::Pickle { .. }), "{len}: {err}");
    }
}

/// Random byte changes in the pickle and in the zip structure: any result is
/// fine as long as nothing panics or hangs, and whatever opens can be read.
#[test]
fn mutated_files_never_panic() {
    let pickle = lightning_pickle(&expected_state_dict());
    let storages = state_dict_storages();
    let zip = zip_bytes(&torch_entries("archive", pickle.clone(), &storages));
    let mut rng = 0x2545_f491_4f6c_dd1du64;
    let mut next = move |bound: usize| {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        (rng % bound as u64) as usize
    };
    let mut outcomes = HashMap::new();
    for round in 0..1500 {
        let in_pickle = round % 2 == 0;
        let mut bytes = if in_pickle { pickle.clone() } else { zip.clone() };
        for _ in 0..1 + next(3) {
            let at = next(bytes.len());
            bytes[at] = next(256) as u8;
        }
        let path = if in_pickle { write_checkpoint("mutated", bytes, &storages) } else { write_file("mutated", &bytes) };
        let outcome = match Checkpoint::open(&path) {
            Ok(ckpt) => {
                read_all_small(&ckpt);
                "ok"
            }
            Err(_) => "err",
        };
        *outcomes.entry(outcome).or_insert(0) += 1;
    }
    assert!(outcomes.contains_key("ok") && outcomes.contains_key("err"), "{outcomes:?}");
}

/// Reads every tensor that a mutation has not blown up to a huge broadcast.
fn read_all_small(ckpt: &Checkpoint) {
    for name in ckpt.names() {
        if ckpt.info(name).unwrap().numel() < 1 << 20 {
            let _ = ckpt.read_f32(name);
            let _ = ckpt.read_bytes(name);
        }
    }
}

// --- issue 20, sizes bounded before work ---

/// A model's weight that declares more elements than its storage holds (a stride-0 broadcast,
/// through which a small file fills a tensor of any size) is refused by the VIDM/LDM weights
/// reader before it is materialised; a plain checkpoint read still expands it.
#[test]
fn broadcast_weights_are_refused_before_they_are_read() {
    let path = write_checkpoint(
        "broadcast-weight",
        lightning_pickle(&[("w", strided("FloatStorage", "10", 2, &[3000, 2], &[0, 1]))]),
        &state_dict_storages(),
    );
    assert_eq!(Checkpoint::open(&path).unwrap().read_f32("w").unwrap().len(), 6000);
    let weights = vidm::model::weights::open_weights(&path).unwrap();
    let text = weights.read_f32("w").expect_err("a broadcast weight is refused").to_string();
    assert!(text.contains(path.to_str().unwrap()) && text.contains("tensor w") && text.contains("broadcast"), "{text}");
}
