//! The files a run reads and the files it will write, checked against each other before any work:
//! an output that is one of the run's inputs would destroy that input (a frame replaced by its
//! mask, the weights by a dump) and still exit 0, and two outputs on one path would leave one of
//! them lost. Paths are compared as the files they name: symlinks resolved, an existing file by its
//! device and inode, a file not there yet by its canonical folder and its name.
//!
//! A folder output is listed as the files it will receive; each writer module says which
//! (`segment::outputs`, `factor::export::outputs`, `inpaint::outputs`, `demo::outputs`), from
//! the same path functions it writes with.

use crate::setting::{Setting, Worded, Words};
use std::collections::HashMap;
use std::fmt;
use std::fs;
use std::path::{Component, Path, PathBuf};

/// What a run's file is, for messages: a named kind (`frame`, `env PNG`) or the setting that
/// gave it (the weights: `--weights` to the CLI, `options.weights` to C).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    Named(&'static str),
    Setting(Setting),
}

impl From<&'static str> for Role {
    fn from(name: &'static str) -> Role {
        Role::Named(name)
    }
}

impl From<Setting> for Role {
    fn from(setting: Setting) -> Role {
        Role::Setting(setting)
    }
}

impl Role {
    pub fn word(self, words: Words) -> &'static str {
        match self {
            Role::Named(name) => name,
            Role::Setting(setting) => setting.word(words),
        }
    }
}

/// A file of a run, with what it is for messages.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RunFile {
    pub path: PathBuf,
    pub role: Role,
}

/// A run's input files and output files (see the module docs).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct RunFiles {
    pub inputs: Vec<RunFile>,
    pub outputs: Vec<RunFile>,
}

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum OverlapError {
    #[error("{}", self.in_words(Words::Rust))]
    OutputIsInput { output: PathBuf, output_role: Role, input: PathBuf, input_role: Role },
    #[error("{}", self.in_words(Words::Rust))]
    SharedOutput { first: PathBuf, first_role: Role, second: PathBuf, second_role: Role },
}

impl Worded for OverlapError {
    fn write_in(&self, words: Words, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            OverlapError::OutputIsInput { output, output_role, input, input_role } => write!(
                f,
                "{} ({}, an output) is {} ({}, an input): the run would overwrite its own input; write the output elsewhere",
                output.display(),
                output_role.word(words),
                input.display(),
                input_role.word(words)
            ),
            OverlapError::SharedOutput { first, first_role, second, second_role } => write!(
                f,
                "{} ({}) and {} ({}) are one file: two outputs of the run would overwrite each other",
                first.display(),
                first_role.word(words),
                second.display(),
                second_role.word(words)
            ),
        }
    }
}

/// What a path names, for comparing paths.
#[derive(Clone, Debug, Hash, PartialEq, Eq)]
enum Identity {
    /// An existing file: its device and inode (its canonical path where there are none).
    #[cfg(unix)]
    Inode(u64, u64),
    /// A file not there yet (or, without inodes, an existing one): where it is or would be made.
    Path(PathBuf),
}

/// A path through a missing folder and `..` (`new/../a.png`) names the file it resolves to: writing
/// it creates `new` and then writes there.
fn identity(path: &Path) -> Identity {
    #[cfg(unix)]
    let inode = |meta: fs::Metadata| {
        use std::os::unix::fs::MetadataExt;
        Identity::Inode(meta.dev(), meta.ino())
    };
    #[cfg(unix)]
    if let Ok(meta) = fs::metadata(path) {
        return inode(meta);
    }
    let resolved = resolved(path);
    #[cfg(unix)]
    if let Ok(meta) = fs::metadata(&resolved) {
        return inode(meta);
    }
    Identity::Path(resolved)
}

/// `path` made absolute, each existing prefix canonicalised (symlinks resolved) and `.` and `..`
/// applied to the result, so every spelling of a missing file gives one path.
fn resolved(path: &Path) -> PathBuf {
    let absolute = std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
    let mut resolved = PathBuf::new();
    for component in absolute.components() {
        match component {
            Component::CurDir => {}
            Component::ParentDir => _ = resolved.pop(),
            other => {
                resolved.push(other);
                if let Ok(canonical) = fs::canonicalize(&resolved) {
                    resolved = canonical;
                }
            }
        }
    }
    resolved
}

impl RunFile {
    pub fn new(role: impl Into<Role>, path: impl Into<PathBuf>) -> RunFile {
        RunFile { path: path.into(), role: role.into() }
    }
}

impl RunFiles {
    pub fn new() -> RunFiles {
        RunFiles::default()
    }

    pub fn input(&mut self, role: impl Into<Role>, path: impl Into<PathBuf>) -> &mut RunFiles {
        self.inputs.push(RunFile::new(role, path));
        self
    }

    pub fn output(&mut self, role: impl Into<Role>, path: impl Into<PathBuf>) -> &mut RunFiles {
        self.outputs.push(RunFile::new(role, path));
        self
    }

    pub fn inputs<P: Into<PathBuf>>(&mut self, role: impl Into<Role>, paths: impl IntoIterator<Item = P>) -> &mut RunFiles {
        let role = role.into();
        paths.into_iter().for_each(|p| _ = self.input(role, p));
        self
    }

    /// Adds `other`'s inputs and outputs (a whole run's files to one clip's).
    pub fn extend(&mut self, other: &RunFiles) -> &mut RunFiles {
        self.inputs.extend(other.inputs.iter().cloned());
        self.outputs.extend(other.outputs.iter().cloned());
        self
    }

    /// Fails when an output is one of the inputs, or two outputs are one file; creates nothing.
    pub fn check(&self) -> Result<(), OverlapError> {
        let inputs: HashMap<Identity, &RunFile> = self.inputs.iter().map(|f| (identity(&f.path), f)).collect();
        let mut outputs: HashMap<Identity, &RunFile> = HashMap::with_capacity(self.outputs.len());
        for output in &self.outputs {
            let id = identity(&output.path);
            if let Some(input) = inputs.get(&id) {
                return Err(OverlapError::OutputIsInput {
                    output: output.path.clone(),
                    output_role: output.role,
                    input: input.path.clone(),
                    input_role: input.role,
                });
            }
            if let Some(first) = outputs.insert(id, output) {
                return Err(OverlapError::SharedOutput {
                    first: first.path.clone(),
                    first_role: first.role,
                    second: output.path.clone(),
                    second_role: output.role,
                });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("vidm-run-files-{}-{name}", std::process::id()));
        let _ = fs::remove_dir_all(&d);
        fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn an_output_on_an_input_is_refused_by_both_names() {
        let d = dir("input");
        fs::write(d.join("a.png"), "frame").unwrap();
        let mut files = RunFiles::new();
        files.input("frame", d.join("a.png")).output("mask PNG", d.join("new/a.png")).output("grid", d.join("grid.png"));
        assert_eq!(files.check(), Ok(()));
        // The same file by another spelling: through `..` and a symlinked folder.
        std::os::unix::fs::symlink(&d, d.join("link")).unwrap();
        let other = d.join("new/../link/./a.png");
        files.output("mask PNG", &other);
        let e = files.check().unwrap_err();
        assert_eq!(
            e,
            OverlapError::OutputIsInput {
                output: other.clone(),
                output_role: Role::Named("mask PNG"),
                input: d.join("a.png"),
                input_role: Role::Named("frame")
            }
        );
        let message = e.to_string();
        assert!(message.contains(other.to_str().unwrap()) && message.contains("(frame, an input)"), "{message}");
        // A hard link is the same file too.
        let mut files = RunFiles::new();
        fs::hard_link(d.join("a.png"), d.join("hard.png")).unwrap();
        files.input(Setting::Weights, d.join("a.png")).output("--dump", d.join("hard.png"));
        assert!(matches!(files.check(), Err(OverlapError::OutputIsInput { input_role: Role::Setting(Setting::Weights), .. })));
    }

    #[test]
    fn two_outputs_on_one_path_are_refused_even_before_they_exist() {
        let d = dir("outputs");
        std::os::unix::fs::symlink(d.join("env"), d.join("agent")).unwrap();
        fs::create_dir_all(d.join("env")).unwrap();
        let mut files = RunFiles::new();
        files.output("env PNG", d.join("env/x.png")).output("agent PNG", d.join("agent/y.png"));
        assert_eq!(files.check(), Ok(()));
        files.output("agent PNG", d.join("agent/x.png"));
        let e = files.check().unwrap_err();
        assert!(
            matches!(e, OverlapError::SharedOutput { first_role: Role::Named("env PNG"), second_role: Role::Named("agent PNG"), .. }),
            "{e}"
        );
        // Two spellings of a missing file in a missing folder, one through a symlink and `..`.
        let mut files = RunFiles::new();
        files.output("--json", d.join("env/not/yet/there.json")).output("summary", d.join("agent/not/../not/yet/there.json"));
        assert!(matches!(files.check(), Err(OverlapError::SharedOutput { .. })));
    }
}
