//! Locating entries of a torch.save zip inside the memory-mapped file.
//! The `zip` crate parses the directory; entry bytes are never copied.

use std::io::Cursor;
use std::ops::Range;
use std::path::Path;

use zip::{CompressionMethod, ZipArchive};

use super::CheckpointError;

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

    pub fn data_pkl(&mut self) -> Result<&'a [u8], CheckpointError> {
        let name = format!("{}data.pkl", self.prefix);
        let range = self.entry(&name)?.ok_or_else(|| self.missing(&name))?;
        Ok(&self.file[range])
    }

    /// Byte range of storage `key` in the file.
    pub fn storage(&mut self, key: &str) -> Result<Range<usize>, CheckpointError> {
        let name = format!("{}data/{key}", self.prefix);
        self.entry(&name)?.ok_or_else(|| self.missing(&name))
    }

    /// Rejects files written on a big-endian machine; old files lack the entry.
    pub fn check_byte_order(&mut self) -> Result<(), CheckpointError> {
        let name = format!("{}byteorder", self.prefix);
        let Some(range) = self.entry(&name)? else {
            return Ok(());
        };
        match &self.file[range] {
            b"little" => Ok(()),
            order => Err(CheckpointError::ByteOrder { path: self.path.to_owned(), order: String::from_utf8_lossy(order).into_owned() }),
        }
    }

    /// Byte range of a stored entry's data, checked to lie inside the file.
    fn entry(&mut self, name: &str) -> Result<Option<Range<usize>>, CheckpointError> {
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
        match start.zip(end) {
            Some((start, end)) if end <= self.file.len() => Ok(Some(start..end)),
            _ => Err(CheckpointError::EntryOutOfBounds { path: path.to_owned(), entry: name.to_string() }),
        }
    }

    fn missing(&self, entry: &str) -> CheckpointError {
        CheckpointError::MissingEntry { path: self.path.to_owned(), entry: entry.to_string() }
    }
}
