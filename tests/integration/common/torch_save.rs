//! Writing PyTorch zip checkpoints as `torch.save` does, for tests that build their own (well-
//! formed or hostile): pickle opcodes, tensors and state dicts, stored zip entries (zip64 and holes
//! for multi-GB ones).

use std::io::{Cursor, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

// ---------------------------------------------------------------- pickle writer

pub mod op {
    pub const MARK: u8 = b'(';
    pub const STOP: u8 = b'.';
    pub const POP: u8 = b'0';
    pub const NONE: u8 = b'N';
    pub const NEWTRUE: u8 = 0x88;
    pub const NEWFALSE: u8 = 0x89;
    pub const PROTO: u8 = 0x80;
    pub const BININT: u8 = b'J';
    pub const BININT1: u8 = b'K';
    pub const BININT2: u8 = b'M';
    pub const BINFLOAT: u8 = b'G';
    pub const GLOBAL: u8 = b'c';
    pub const LONG1: u8 = 0x8a;
    pub const SHORT_BINUNICODE: u8 = 0x8c;
    pub const BINUNICODE: u8 = b'X';
    pub const BINUNICODE8: u8 = 0x8d;
    pub const SHORT_BINBYTES: u8 = b'C';
    pub const EMPTY_TUPLE: u8 = b')';
    pub const TUPLE: u8 = b't';
    pub const TUPLE1: u8 = 0x85;
    pub const TUPLE2: u8 = 0x86;
    pub const TUPLE3: u8 = 0x87;
    pub const EMPTY_LIST: u8 = b']';
    pub const APPEND: u8 = b'a';
    pub const APPENDS: u8 = b'e';
    pub const EMPTY_DICT: u8 = b'}';
    pub const DICT: u8 = b'd';
    pub const SETITEM: u8 = b's';
    pub const SETITEMS: u8 = b'u';
    pub const EMPTY_SET: u8 = 0x8f;
    pub const ADDITEMS: u8 = 0x90;
    pub const STACK_GLOBAL: u8 = 0x93;
    pub const REDUCE: u8 = b'R';
    pub const BUILD: u8 = b'b';
    pub const NEWOBJ: u8 = 0x81;
    pub const BINPERSID: u8 = b'Q';
    pub const BINPUT: u8 = b'q';
    pub const BINGET: u8 = b'h';
    pub const MEMOIZE: u8 = 0x94;
    pub const FRAME: u8 = 0x95;
}

/// Writes pickle opcodes the way `torch.save` (protocol 2) does.
pub struct PickleWriter {
    pub bytes: Vec<u8>,
}

impl PickleWriter {
    pub fn new() -> Self {
        PickleWriter { bytes: vec![op::PROTO, 2] }
    }

    pub fn op(&mut self, opcode: u8) -> &mut Self {
        self.bytes.push(opcode);
        self
    }

    pub fn raw(&mut self, bytes: &[u8]) -> &mut Self {
        self.bytes.extend_from_slice(bytes);
        self
    }

    pub fn str(&mut self, s: &str) -> &mut Self {
        self.op(op::BINUNICODE).raw(&(s.len() as u32).to_le_bytes()).raw(s.as_bytes())
    }

    pub fn int(&mut self, value: i64) -> &mut Self {
        match value {
            0..=0xff => self.op(op::BININT1).raw(&[value as u8]),
            0x100..=0xffff => self.op(op::BININT2).raw(&(value as u16).to_le_bytes()),
            _ if i32::try_from(value).is_ok() => self.op(op::BININT).raw(&(value as i32).to_le_bytes()),
            _ => self.op(op::LONG1).raw(&[8]).raw(&value.to_le_bytes()),
        }
    }

    pub fn short_str(&mut self, s: &str) -> &mut Self {
        self.op(op::SHORT_BINUNICODE).raw(&[s.len() as u8]).raw(s.as_bytes())
    }

    pub fn float(&mut self, value: f64) -> &mut Self {
        self.op(op::BINFLOAT).raw(&value.to_be_bytes())
    }

    pub fn global(&mut self, module: &str, name: &str) -> &mut Self {
        self.op(op::GLOBAL).raw(format!("{module}\n{name}\n").as_bytes())
    }

    pub fn ints(&mut self, values: &[usize]) -> &mut Self {
        self.op(op::MARK);
        for &value in values {
            self.int(value as i64);
        }
        self.op(op::TUPLE)
    }

    pub fn ordered_dict(&mut self) -> &mut Self {
        self.global("collections", "OrderedDict").op(op::EMPTY_TUPLE).op(op::REDUCE)
    }

    /// `callable(arg)`, recorded by the reader, never run.
    pub fn call(&mut self, module: &str, name: &str, arg: &str) -> &mut Self {
        self.global(module, name).str(arg).op(op::TUPLE1).op(op::REDUCE)
    }

    pub fn tensor(&mut self, tensor: &Tensor) -> &mut Self {
        if tensor.parameter {
            self.global("torch._utils", "_rebuild_parameter").op(op::MARK);
        }
        self.global("torch._utils", "_rebuild_tensor_v2").op(op::MARK);
        self.op(op::MARK).str("storage").global("torch", tensor.storage_type).str(&tensor.key).str("cpu");
        self.int(tensor.numel as i64).op(op::TUPLE).op(op::BINPERSID);
        self.int(tensor.offset as i64).ints(&tensor.shape).ints(&tensor.stride);
        self.op(op::NEWFALSE).ordered_dict().op(op::TUPLE).op(op::REDUCE);
        if tensor.parameter {
            self.op(op::NEWTRUE).ordered_dict().op(op::TUPLE).op(op::REDUCE);
        }
        self
    }

    /// An OrderedDict of tensors with its `_metadata` set by BUILD, as torch writes it.
    pub fn state_dict(&mut self, tensors: &[(&str, Tensor)]) -> &mut Self {
        self.ordered_dict().op(op::MARK);
        for (name, tensor) in tensors {
            self.str(name).tensor(tensor);
        }
        self.op(op::SETITEMS);
        self.op(op::EMPTY_DICT).str("_metadata").ordered_dict();
        self.op(op::MARK).str("").op(op::EMPTY_DICT).str("version").int(1).op(op::SETITEM).op(op::SETITEMS);
        self.op(op::SETITEM).op(op::BUILD)
    }

    pub fn finish(&mut self) -> Vec<u8> {
        self.op(op::STOP);
        std::mem::take(&mut self.bytes)
    }
}

#[derive(Clone)]
pub struct Tensor {
    pub storage_type: &'static str,
    pub key: String,
    pub numel: usize,
    pub offset: usize,
    pub shape: Vec<usize>,
    pub stride: Vec<usize>,
    pub parameter: bool,
}

pub fn strided(storage_type: &'static str, key: &str, numel: usize, shape: &[usize], stride: &[usize]) -> Tensor {
    Tensor { storage_type, key: key.to_string(), numel, offset: 0, shape: shape.to_vec(), stride: stride.to_vec(), parameter: false }
}

pub fn contiguous(storage_type: &'static str, key: &str, shape: &[usize]) -> Tensor {
    let mut stride = vec![1; shape.len()];
    for dim in (0..shape.len().saturating_sub(1)).rev() {
        stride[dim] = stride[dim + 1] * shape[dim + 1];
    }
    strided(storage_type, key, shape.iter().product(), shape, &stride)
}

impl Tensor {
    pub fn at(mut self, offset: usize) -> Self {
        self.offset = offset;
        self
    }

    pub fn parameter(mut self) -> Self {
        self.parameter = true;
        self
    }
}

// ---------------------------------------------------------------- zip writer

pub struct ZipEntry {
    pub name: String,
    pub data: Data,
    pub method: u16,
    /// A size to claim instead of the real one.
    pub claimed_len: Option<u64>,
}

pub enum Data {
    Bytes(Vec<u8>),
    /// Written as a hole, so multi-GB entries cost no disk or time.
    Zeros(u64),
}

pub fn stored(name: &str, data: Vec<u8>) -> ZipEntry {
    ZipEntry { name: name.to_string(), data: Data::Bytes(data), method: 0, claimed_len: None }
}

pub fn crc32(data: &[u8]) -> u32 {
    let mut crc = !0u32;
    for &byte in data {
        crc ^= u32::from(byte);
        for _ in 0..8 {
            crc = if crc & 1 != 0 { (crc >> 1) ^ 0xedb8_8320 } else { crc >> 1 };
        }
    }
    !crc
}

pub const U32_MAX: u64 = u32::MAX as u64;

/// Little-endian fields of mixed widths.
#[derive(Default)]
pub struct Fields(Vec<u8>);

impl Fields {
    pub fn u16(&mut self, v: u16) -> &mut Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }

    pub fn u32(&mut self, v: u32) -> &mut Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }

    pub fn u64(&mut self, v: u64) -> &mut Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }

    pub fn bytes(&mut self, v: &[u8]) -> &mut Self {
        self.0.extend_from_slice(v);
        self
    }
}

impl ZipEntry {
    pub fn len(&self) -> u64 {
        let real = match &self.data {
            Data::Bytes(bytes) => bytes.len() as u64,
            Data::Zeros(len) => *len,
        };
        self.claimed_len.unwrap_or(real)
    }

    /// The fields shared by the local and the central header, from "version
    /// needed" to "extra field length"; zip64 moves sizes into the extra field.
    pub fn common_fields(&self, out: &mut Fields, zip64: bool, extra_len: u16) {
        let crc = match &self.data {
            Data::Bytes(bytes) => crc32(bytes),
            Data::Zeros(_) => 0, // the reader never checks it
        };
        let len = if zip64 { u32::MAX } else { self.len() as u32 };
        out.u16(if zip64 { 45 } else { 20 }).u16(0).u16(self.method).u16(0).u16(0x21);
        out.u32(crc).u32(len).u32(len).u16(self.name.len() as u16).u16(extra_len);
    }

    pub fn local_header(&self, zip64: bool) -> Vec<u8> {
        let mut out = Fields::default();
        out.u32(0x0403_4b50);
        self.common_fields(&mut out, zip64, if zip64 { 20 } else { 0 });
        out.bytes(self.name.as_bytes());
        if zip64 {
            out.u16(1).u16(16).u64(self.len()).u64(self.len());
        }
        out.0
    }

    pub fn central_header(&self, zip64: bool, offset: u64) -> Vec<u8> {
        let mut out = Fields::default();
        out.u32(0x0201_4b50).u16(45);
        self.common_fields(&mut out, zip64, if zip64 { 28 } else { 0 });
        out.u16(0).u16(0).u16(0).u32(0); // comment length, disk, attributes
        out.u32(if zip64 { u32::MAX } else { offset as u32 }).bytes(self.name.as_bytes());
        if zip64 {
            out.u16(1).u16(24).u64(self.len()).u64(self.len()).u64(offset);
        }
        out.0
    }
}

/// Local headers and data, then the central directory; zip64 where sizes
/// or offsets need it, as torch.save does for big files.
pub fn write_zip(out: &mut (impl Write + Seek), entries: &[ZipEntry]) -> std::io::Result<()> {
    let mut central = Vec::new();
    for entry in entries {
        let offset = out.stream_position()?;
        let zip64 = entry.len() >= U32_MAX || offset >= U32_MAX;
        out.write_all(&entry.local_header(zip64))?;
        match &entry.data {
            Data::Bytes(bytes) => out.write_all(bytes)?,
            Data::Zeros(len) => {
                out.seek(SeekFrom::Current(*len as i64))?;
            }
        }
        central.extend(entry.central_header(zip64, offset));
    }
    let central_offset = out.stream_position()?;
    out.write_all(&central)?;
    let count = entries.len() as u64;
    let mut end = Fields::default();
    if central_offset >= U32_MAX {
        let record_offset = central_offset + central.len() as u64;
        end.u32(0x0606_4b50).u64(44).u16(45).u16(45).u32(0).u32(0);
        end.u64(count).u64(count).u64(central.len() as u64).u64(central_offset);
        end.u32(0x0706_4b50).u32(0).u64(record_offset).u32(1);
    }
    end.u32(0x0605_4b50).u16(0).u16(0).u16(count as u16).u16(count as u16);
    end.u32(central.len() as u32).u32(central_offset.min(U32_MAX) as u32).u16(0);
    out.write_all(&end.0)
}

pub fn zip_bytes(entries: &[ZipEntry]) -> Vec<u8> {
    let mut out = Cursor::new(Vec::new());
    write_zip(&mut out, entries).unwrap();
    out.into_inner()
}

pub fn write_file(name: &str, bytes: &[u8]) -> PathBuf {
    let path = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("checkpoint-test-{name}.ckpt"));
    std::fs::write(&path, bytes).unwrap();
    path
}

/// The entries torch.save writes under `top/`.
pub fn torch_entries(top: &str, pickle: Vec<u8>, storages: &[(&str, Vec<u8>)]) -> Vec<ZipEntry> {
    let mut entries = vec![stored(&format!("{top}/data.pkl"), pickle), stored(&format!("{top}/byteorder"), b"little".to_vec())];
    for (key, bytes) in storages {
        entries.push(stored(&format!("{top}/data/{key}"), bytes.clone()));
    }
    entries.push(stored(&format!("{top}/version"), b"3\n".to_vec()));
    entries
}

pub fn write_checkpoint(name: &str, pickle: Vec<u8>, storages: &[(&str, Vec<u8>)]) -> PathBuf {
    write_file(name, &zip_bytes(&torch_entries("archive", pickle, storages)))
}

pub fn le<const N: usize>(values: impl IntoIterator<Item = [u8; N]>) -> Vec<u8> {
    values.into_iter().flatten().collect()
}

pub fn f32_bytes(values: &[f32]) -> Vec<u8> {
    le(values.iter().map(|v| v.to_le_bytes()))
}
