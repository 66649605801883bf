//! Writing results: PNGs and safetensors, each to a temporary name first and renamed, so a crash
//! never leaves a half-written file; and the check that an output can be written, made before any
//! work so a bad `--out` fails at once instead of after hours of sampling.

use super::image::Rgb8;
use std::collections::HashSet;
use std::fs;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;

#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    #[error("cannot write {path}: {source}")]
    Io { path: String, source: WriteFailure },
    #[error("cannot write {path}: it is not a folder")]
    NotAFolder { path: String },
    #[error("cannot write {path}: it is {kind}, not a regular file, and is left as it is")]
    NotARegularFile { path: String, kind: &'static str },
    #[error("cannot write {path}: it is a symlink to a missing file ({message})")]
    DanglingSymlink { path: String, message: String },
}

/// What failed while a file's contents were written.
#[derive(Debug, thiserror::Error)]
pub enum WriteFailure {
    #[error(transparent)]
    Io(#[from] std::io::Error),
    #[error(transparent)]
    Png(#[from] png::EncodingError),
    #[error(transparent)]
    Image(#[from] image::ImageError),
    #[error(transparent)]
    Safetensors(#[from] safetensors::SafeTensorError),
    /// The writer stopped on an error of its own, which its caller reports instead.
    #[error("the contents could not be made")]
    Abandoned,
}

fn write_error(path: &Path, e: impl Into<WriteFailure>) -> WriteError {
    WriteError::Io { path: path.display().to_string(), source: e.into() }
}

/// What a non-regular file is, for errors.
fn kind_of(meta: &fs::Metadata) -> &'static str {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        let t = meta.file_type();
        if t.is_fifo() {
            return "a FIFO";
        }
        if t.is_char_device() || t.is_block_device() {
            return "a device node";
        }
        if t.is_socket() {
            return "a socket";
        }
    }
    if meta.is_dir() {
        "a directory"
    } else {
        "not a regular file"
    }
}

/// The file that writing `path` replaces: `path` itself when it is absent or a regular file; for a
/// symlink, its final target (which must be a regular file), so the link stays a link. Anything
/// else (directory, FIFO, device node, socket, a symlink to nothing) is refused.
fn destination(path: &Path) -> Result<PathBuf, WriteError> {
    let refuse = |meta: &fs::Metadata| WriteError::NotARegularFile { path: path.display().to_string(), kind: kind_of(meta) };
    match fs::symlink_metadata(path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(path.to_path_buf()),
        Err(e) => Err(write_error(path, e)),
        Ok(meta) if meta.file_type().is_symlink() => {
            let dangling = |e: std::io::Error| WriteError::DanglingSymlink { path: path.display().to_string(), message: e.to_string() };
            let target = fs::canonicalize(path).map_err(dangling)?;
            match fs::metadata(&target) {
                Ok(meta) if meta.is_file() => Ok(target),
                Ok(meta) => Err(refuse(&meta)),
                Err(e) => Err(dangling(e)),
            }
        }
        Ok(meta) if meta.is_file() => Ok(path.to_path_buf()),
        Ok(meta) => Err(refuse(&meta)),
    }
}

/// `dest` + `.<pid>-<n>.partial`: unique per process and per write, so concurrent writers of one
/// path never share (or rename away) each other's temporary file.
fn temporary_name(dest: &Path) -> PathBuf {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let mut tmp = dest.as_os_str().to_owned();
    tmp.push(format!(".{}-{}.partial", std::process::id(), COUNTER.fetch_add(1, Ordering::Relaxed)));
    PathBuf::from(tmp)
}

/// Removes temporary files left by killed runs: `dest.partial` (the old fixed name), and, once per
/// folder and process, every `*.<pid>-<n>.partial` of the folder whose process no longer exists
/// (one listing per folder, however many files a run writes there). Liveness is read from /proc;
/// where there is none only the old fixed name is removed, so a live writer's file is never touched.
fn remove_stale_temporaries(dest: &Path) {
    static LISTED: Mutex<Option<HashSet<PathBuf>>> = Mutex::new(None);
    let mut legacy = dest.as_os_str().to_owned();
    legacy.push(".partial");
    let _ = fs::remove_file(PathBuf::from(legacy));
    let dir = match dest.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let first_visit = || LISTED.lock().unwrap_or_else(|p| p.into_inner()).get_or_insert_default().insert(dir.to_path_buf());
    if !Path::new("/proc/self").exists() || !first_visit() {
        return;
    }
    let Ok(entries) = fs::read_dir(dir) else { return };
    for entry in entries.flatten() {
        let name = entry.file_name();
        let writer =
            name.to_str().and_then(|n| n.strip_suffix(".partial")).and_then(|n| n.rsplit_once('.')).and_then(|(_, w)| w.split_once('-'));
        let Some((pid, n)) = writer else { continue };
        let dead =
            pid.parse::<u32>().is_ok_and(|p| p != std::process::id()) && n.parse::<u64>().is_ok() && !Path::new("/proc").join(pid).exists();
        if dead {
            let _ = fs::remove_file(entry.path());
        }
    }
}

/// Runs `write` on a temporary file beside the destination (see [`temporary_name`]), then renames
/// it into place, so PATH holds either its old contents or the complete new file.
///
/// PATH must be absent or a regular file: a directory, FIFO, device node or socket there is an
/// error ([`WriteError::NotARegularFile`]) and stays untouched. A symlink is followed: its final
/// target is replaced (the temporary is written beside the target, so the rename stays on one
/// filesystem) and the link itself is kept; a symlink to nothing is an error.
pub fn write_atomically(path: &Path, write: impl FnOnce(&Path) -> Result<(), WriteFailure>) -> Result<(), WriteError> {
    let pending = PendingFile::begin(path)?;
    write(pending.temporary()).map_err(|e| write_error(path, e))?;
    pending.commit()
}

/// A file written over a while (a video, frame by frame) with [`write_atomically`]'s guarantees:
/// the writer fills [`Self::temporary`], [`Self::commit`] renames it into place, and a pending file
/// dropped uncommitted (an error, a panic) removes its temporary.
pub struct PendingFile {
    path: PathBuf,
    dest: PathBuf,
    tmp: PathBuf,
    committed: bool,
}

impl PendingFile {
    /// Checks PATH as [`write_atomically`] does, creates its folder and picks the temporary name.
    pub fn begin(path: &Path) -> Result<PendingFile, WriteError> {
        let dest = destination(path)?;
        if let Some(dir) = dest.parent().filter(|d| !d.as_os_str().is_empty()) {
            fs::create_dir_all(dir).map_err(|e| write_error(dir, e))?;
        }
        remove_stale_temporaries(&dest);
        let tmp = temporary_name(&dest);
        Ok(PendingFile { path: path.to_path_buf(), dest, tmp, committed: false })
    }

    /// Where the contents go until [`Self::commit`].
    pub fn temporary(&self) -> &Path {
        &self.tmp
    }

    pub fn commit(mut self) -> Result<(), WriteError> {
        self.committed = true;
        fs::rename(&self.tmp, &self.dest).map_err(|e| {
            let _ = fs::remove_file(&self.tmp);
            write_error(&self.path, e)
        })
    }
}

impl Drop for PendingFile {
    fn drop(&mut self) {
        if !self.committed {
            let _ = fs::remove_file(&self.tmp);
        }
    }
}

/// Fails now if [`write_atomically`] could not write `path` later: PATH is not a regular file (or a
/// symlink to one), or its folder cannot be created or written. Creates nothing, leaves no file.
pub fn check_writable(path: &Path) -> Result<(), WriteError> {
    let dest = destination(path)?;
    let dir = dest.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    probe_dir(dir).map_err(|e| write_error(path, e))
}

/// Fails now if files cannot be written into the folder `dir` (or created with it when missing): it
/// or an ancestor exists as something other than a folder, or is not writable. Creates nothing.
pub fn check_writable_dir(dir: &Path) -> Result<(), WriteError> {
    match fs::metadata(dir) {
        Ok(meta) if !meta.is_dir() => Err(WriteError::NotAFolder { path: dir.display().to_string() }),
        _ => probe_dir(dir).map_err(|e| write_error(dir, e)),
    }
}

/// Creates and removes a file in the nearest existing folder of `dir` (itself or an ancestor): what
/// writing there, or creating `dir` there, needs.
fn probe_dir(dir: &Path) -> std::io::Result<()> {
    let mut existing = dir;
    while let Err(e) = fs::metadata(existing) {
        existing = match existing.parent() {
            Some(p) if !p.as_os_str().is_empty() => p,
            _ if existing.is_relative() && existing != Path::new(".") => Path::new("."),
            _ => return Err(e),
        };
    }
    if !existing.is_dir() {
        return Err(std::io::Error::other(format!("{} is not a folder", existing.display())));
    }
    let probe = temporary_name(&existing.join(".vidm-write-check"));
    fs::File::create(&probe)?;
    fs::remove_file(&probe)
}

pub fn save_png(path: &Path, img: &Rgb8) -> Result<(), WriteError> {
    write_atomically(path, |tmp| {
        image::save_buffer_with_format(
            tmp,
            &img.data,
            img.width as u32,
            img.height as u32,
            image::ExtendedColorType::Rgb8,
            image::ImageFormat::Png,
        )
        .map_err(WriteFailure::from)
    })
}

/// Tiles equally sized images: `rows` of columns, left to right.
pub fn grid(rows: &[Vec<&Rgb8>]) -> Rgb8 {
    let (w, h) = (rows[0][0].width, rows[0][0].height);
    let cols = rows.iter().map(|r| r.len()).max().unwrap_or(0);
    let mut out = Rgb8 { width: w * cols, height: h * rows.len(), data: vec![0; w * cols * h * rows.len() * 3] };
    for (r, row) in rows.iter().enumerate() {
        for (c, img) in row.iter().enumerate() {
            assert_eq!((img.width, img.height), (w, h), "grid tiles must share a size");
            for y in 0..h {
                let dst = ((r * h + y) * out.width + c * w) * 3;
                out.data[dst..dst + w * 3].copy_from_slice(&img.data[y * w * 3..(y + 1) * w * 3]);
            }
        }
    }
    out
}

/// A named tensor for `save_safetensors`.
pub enum DumpTensor {
    F32(Vec<f32>, Vec<usize>),
    I64(Vec<i64>, Vec<usize>),
    U8(Vec<u8>, Vec<usize>),
}

pub fn save_safetensors(path: &Path, tensors: &[(String, DumpTensor)]) -> Result<(), WriteError> {
    use safetensors::tensor::TensorView;
    use safetensors::Dtype;
    let bytes: Vec<(String, Dtype, Vec<usize>, Vec<u8>)> = tensors
        .iter()
        .map(|(name, t)| match t {
            DumpTensor::F32(v, s) => (name.clone(), Dtype::F32, s.clone(), bytemuck::cast_slice(v).to_vec()),
            DumpTensor::I64(v, s) => (name.clone(), Dtype::I64, s.clone(), bytemuck::cast_slice(v).to_vec()),
            DumpTensor::U8(v, s) => (name.clone(), Dtype::U8, s.clone(), v.clone()),
        })
        .collect();
    let views = bytes
        .iter()
        .map(|(n, d, s, b)| TensorView::new(*d, s.clone(), b).map(|v| (n.clone(), v)))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| write_error(path, e))?;
    write_atomically(path, |tmp| Ok(safetensors::serialize_to_file(views, None, tmp)?))
}

/// Why tapped tensors could not be dumped.
#[derive(Debug, thiserror::Error)]
pub enum DumpError {
    #[error("reading the tapped tensors back: {0}")]
    Gpu(#[from] crate::gpu::GpuError),
    #[error(transparent)]
    Write(#[from] WriteError),
}

/// Reads tapped device tensors (the bisect mode's op outputs) into a safetensors file, each named
/// `<group>/<tap>` with its shape and dtype.
pub fn dump_taps(gpu: &crate::gpu::Gpu, path: &Path, groups: &[(&str, &[(String, crate::gpu::Tensor)])]) -> Result<(), DumpError> {
    use crate::gpu::DType;
    let mut tensors = Vec::new();
    for (group, taps) in groups {
        for (name, t) in taps.iter() {
            let value = match t.dtype {
                DType::F32 | DType::F16 => DumpTensor::F32(t.read_f32(gpu)?, t.shape.clone()),
                DType::U32 => DumpTensor::I64(t.read_u32(gpu)?.into_iter().map(i64::from).collect(), t.shape.clone()),
            };
            let key = format!("{group}/{name}");
            if !tensors.iter().any(|(k, _)| *k == key) {
                tensors.push((key, value));
            }
        }
    }
    Ok(save_safetensors(path, &tensors)?)
}
