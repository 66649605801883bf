//! Writing results: PNGs and safetensors, each to a temporary name first and renamed, so a crash
//! never leaves a half-written file.

use super::image::Rgb8;
use std::path::Path;

#[derive(Debug, thiserror::Error)]
#[error("cannot write {path}: {message}")]
pub struct WriteError {
    pub path: String,
    pub message: String,
}

fn write_error(path: &Path, e: impl std::fmt::Display) -> WriteError {
    WriteError { path: path.display().to_string(), message: e.to_string() }
}

/// Runs `write` on `path` + ".partial", then renames it into place.
pub fn write_atomically(path: &Path, write: impl FnOnce(&Path) -> Result<(), String>) -> Result<(), WriteError> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| write_error(dir, e))?;
    }
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".partial");
    let tmp = std::path::PathBuf::from(tmp);
    if let Err(e) = write(&tmp) {
        let _ = std::fs::remove_file(&tmp);
        return Err(write_error(path, e));
    }
    std::fs::rename(&tmp, path).map_err(|e| write_error(path, e))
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
        .map_err(|e| e.to_string())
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
    write_atomically(path, |tmp| safetensors::serialize_to_file(views, None, tmp).map_err(|e| e.to_string()))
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
