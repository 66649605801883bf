//! Locating entries of a torch.save zip inside the memory-mapped file.
//! The `zip` crate parses the directory; entry bytes are never copied. Each entry comes with the
//! CRC-32 the directory records, which [`verify_crc`] checks when the entry's bytes are first read.

use std::io::Cursor;
use std::ops::Range;
use std::path::Path;

use zip::{CompressionMethod, ZipArchive};

use super::CheckpointError;

/// A stored zip entry: its name, where its bytes lie in the file, and the CRC-32 the zip records.
#[derive(Clone, Debug)]
pub struct Entry {
    pub name: String,
    pub bytes: Range<usize>,
    pub crc32: u32,
}

/// Fails unless `bytes` (the entry's data) have the CRC-32 the zip directory records for it.
pub fn verify_crc(path: &Path, entry: &Entry, bytes: &[u8]) -> Result<(), CheckpointError> {
    check_crc(path, entry, crc32fast::hash(bytes))
}

/// Fails unless `found`, the CRC-32 of the entry's data, is the one the zip directory records.
pub fn check_crc(path: &Path, entry: &Entry, found: u32) -> Result<(), CheckpointError> {
    if found == entry.crc32 {
        return Ok(());
    }
    Err(CheckpointError::Crc { path: path.to_owned(), entry: entry.name.clone(), expected: entry.crc32, found })
}

pub struct Archive<'a> {
    path: &'a Path,
    file: &'a [u8],
    zip: ZipArchive<Cursor<&'a [u8]>>,
    /// Everything before `data.pkl` in its entry name, e.g. `archive/`.
    prefix: String,
}

impl<'a> Archive<'a> {
    pub fn open(path: &'a Path, file: &'a [u8]) -> Result<Self, CheckpointError> {
        let zip = ZipArchive::new(Cursor::new(file)).map_err(|source| CheckpointError::Zip { path: path.to_owned(), source })?;
        let pickle_name = zip
            .file_names()
            .filter_map(Result::ok)
            .find(|name| name == "data.pkl" || name.ends_with("/data.pkl"))
            .ok_or_else(|| CheckpointError::MissingDataPkl { path: path.to_owned() })?;
        let prefix = pickle_name.trim_end_matches("data.pkl").to_string();
        Ok(Archive { path, file, zip, prefix })
    }

    /// The pickle's bytes, their CRC-32 checked.
    pub fn data_pkl(&mut self) -> Result<&'a [u8], CheckpointError> {
        let name = format!("{}data.pkl", self.prefix);
        let entry = self.entry(&name)?.ok_or_else(|| self.missing(&name))?;
        verify_crc(self.path, &entry, &self.file[entry.bytes.clone()])?;
        Ok(&self.file[entry.bytes])
    }

    /// Storage `key`'s entry (its bytes are checked when read, see `Checkpoint::read_f32`).
    pub fn storage(&mut self, key: &str) -> Result<Entry, CheckpointError> {
        let name = format!("{}data/{key}", self.prefix);
        self.entry(&name)?.ok_or_else(|| self.missing(&name))
    }

    /// Rejects files written on a big-endian machine; old files lack the entry.
    pub fn check_byte_order(&mut self) -> Result<(), CheckpointError> {
        let name = format!("{}byteorder", self.prefix);
        let Some(entry) = self.entry(&name)? else {
            return Ok(());
        };
        verify_crc(self.path, &entry, &self.file[entry.bytes.clone()])?;
        match &self.file[entry.bytes] {
            b"little" => Ok(()),
            order => Err(CheckpointError::ByteOrder { path: self.path.to_owned(), order: String::from_utf8_lossy(order).into_owned() }),
        }
    }

    /// A stored entry's data, checked to lie inside the file.
    fn entry(&mut self, name: &str) -> Result<Option<Entry>, CheckpointError> {
        let Some(index) = self.zip.index_for_name(name) else {
            return Ok(None);
        };
        let path = self.path;
        let zip_error = |source| CheckpointError::Zip { path: path.to_owned(), source };
        let entry = self.zip.by_index_raw(index).map_err(zip_error)?;
        if entry.compression() != CompressionMethod::Stored {
            return Err(CheckpointError::CompressedEntry {
                path: path.to_owned(),
                entry: name.to_string(),
                method: entry.compression().to_string(),
            });
        }
        let start = entry.data_start().and_then(|start| usize::try_from(start).ok());
        let len = usize::try_from(entry.compressed_size()).ok();
        let end = start.zip(len).and_then(|(start, len)| start.checked_add(len));
        let crc32 = entry.crc32();
        match start.zip(end) {
            Some((start, end)) if end <= self.file.len() => Ok(Some(Entry { name: name.to_string(), bytes: start..end, crc32 })),
            _ => Err(CheckpointError::EntryOutOfBounds { path: path.to_owned(), entry: name.to_string() }),
        }
    }

    fn missing(&self, entry: &str) -> CheckpointError {
        CheckpointError::MissingEntry { path: self.path.to_owned(), entry: entry.to_string() }
    }
}
