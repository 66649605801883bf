//! The state dict a DeepLabV3 is read from: `module.` prefixes dropped, `aux_classifier.*`
//! ignored, every tensor taken checked for shape, and every tensor left over reported. Or, for
//! the bench, keys and shapes alone with random values (see `shapes.rs`).

use super::layers::{fold_batch_norm, Conv, ConvSpec};
use super::DeepLabError;
use crate::checkpoint::{Checkpoint, CheckpointError};
use crate::rng::Normal;
use std::cell::{Cell, RefCell};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Training-only heads torchvision saves beside the model.
const IGNORED_PREFIX: &str = "aux_classifier.";
/// BatchNorm's step counter: not needed for inference.
const IGNORED_SUFFIX: &str = ".num_batches_tracked";

/// Where the values come from.
enum Source {
    File {
        checkpoint: Checkpoint,
        /// Prepended to a key to find it in the file (`module.` from DataParallel, or nothing).
        prefix: &'static str,
    },
    /// Keys and shapes; values drawn when read (He-scaled convs, identity BatchNorms, zero biases).
    Random { shapes: BTreeMap<String, Vec<usize>>, rng: RefCell<Normal> },
}

/// Values for a random model's tensor: conv weights N(0, 2 / fan_in) (He), so activations keep
/// their scale through the ReLUs; BatchNorms the identity (weight and running_var 1); biases and
/// running means 0.
fn random_values(key: &str, shape: &[usize], rng: &mut Normal) -> Vec<f32> {
    let n = shape.iter().product();
    match shape {
        [_, cin, k, _] => {
            let scale = (2.0 / (cin * k * k) as f32).sqrt();
            rng.fill(n).into_iter().map(|v| v * scale).collect()
        }
        _ if key.ends_with(".running_var") || key.ends_with(".weight") => vec![1.0; n],
        _ => vec![0.0; n],
    }
}

pub struct StateDict {
    path: PathBuf,
    source: Source,
    names: Vec<String>,
    used: RefCell<BTreeSet<String>>,
    convs: Cell<usize>,
}

impl StateDict {
    pub fn open(path: &Path) -> Result<StateDict, DeepLabError> {
        let checkpoint = Checkpoint::open(path).map_err(|error| match error {
            CheckpointError::NoStateDict { problem, .. } => DeepLabError::NotAStateDict { path: path.to_owned(), found: problem },
            other => DeepLabError::Checkpoint(other),
        })?;
        let all: Vec<String> = checkpoint.names().into_iter().map(str::to_string).collect();
        let prefix = if !all.is_empty() && all.iter().all(|name| name.starts_with("module.")) { "module." } else { "" };
        let names = all
            .iter()
            .map(|name| name[prefix.len()..].to_string())
            .filter(|name| !name.starts_with(IGNORED_PREFIX) && !name.ends_with(IGNORED_SUFFIX))
            .collect();
        let source = Source::File { checkpoint, prefix };
        Ok(StateDict { path: path.to_owned(), source, names, used: RefCell::new(BTreeSet::new()), convs: Cell::new(0) })
    }

    /// A state dict of `shapes` with random values drawn from `seed`; `what` stands for its path.
    pub fn random(what: &str, shapes: Vec<(String, Vec<usize>)>, seed: u64) -> StateDict {
        let names = shapes.iter().map(|(name, _)| name.clone()).collect();
        let source = Source::Random { shapes: shapes.into_iter().collect(), rng: RefCell::new(Normal::new(seed)) };
        StateDict { path: PathBuf::from(what), source, names, used: RefCell::new(BTreeSet::new()), convs: Cell::new(0) }
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn names(&self) -> &[String] {
        &self.names
    }

    pub fn shape(&self, key: &str) -> Option<&[usize]> {
        match &self.source {
            Source::File { checkpoint, prefix } => checkpoint.info(&format!("{prefix}{key}")).map(|info| info.shape.as_slice()),
            Source::Random { shapes, .. } => shapes.get(key).map(Vec::as_slice),
        }
    }

    pub fn has(&self, key: &str) -> bool {
        self.shape(key).is_some()
    }

    fn error(&self, key: &str, problem: String) -> DeepLabError {
        DeepLabError::Tensor { path: self.path.clone(), key: key.to_string(), problem }
    }

    /// Fails unless the tensor `key` has `shape`; reads nothing.
    fn expect(&self, key: &str, shape: &[usize]) -> Result<(), DeepLabError> {
        let found = self.shape(key).ok_or_else(|| self.error(key, format!("missing (expected shape {shape:?})")))?;
        if found != shape {
            return Err(self.error(key, format!("has shape {found:?}, expected {shape:?}")));
        }
        Ok(())
    }

    /// The tensor `key`, which must have `shape`.
    pub fn tensor(&self, key: &str, shape: &[usize]) -> Result<Vec<f32>, DeepLabError> {
        self.expect(key, shape)?;
        self.used.borrow_mut().insert(key.to_string());
        match &self.source {
            Source::File { checkpoint, prefix } => Ok(checkpoint.read_weight_f32(&format!("{prefix}{key}"))?),
            Source::Random { rng, .. } => Ok(random_values(key, shape, &mut rng.borrow_mut())),
        }
    }

    /// `cout` of conv `key`, checked against the architecture's `k`x`k` kernel from `cin` channels
    /// before anything is read (the file's shape is what it would allocate).
    fn conv_shape(&self, key: &str, cin: usize, k: usize, groups: usize) -> Result<usize, DeepLabError> {
        let per_group = cin / groups;
        let grouped = if groups > 1 { format!(" in {groups} groups") } else { String::new() };
        let expected = format!("expected [C, {per_group}, {k}, {k}] (a {k}x{k} conv from {cin} channels{grouped})");
        let shape = self.shape(key).ok_or_else(|| self.error(key, format!("missing, {expected}")))?;
        match *shape {
            [cout, p, k1, k2] if [p, k1, k2] == [per_group, k, k] && cout % groups == 0 => Ok(cout),
            _ => Err(self.error(key, format!("has shape {shape:?}, {expected}"))),
        }
    }

    /// Conv `conv` (`k`x`k`, no bias) followed by BatchNorm `bn`, folded; every shape is checked
    /// before any tensor is read.
    pub fn conv_bn(&self, conv: &str, bn: &str, eps: f64, cin: usize, k: usize, spec: ConvSpec) -> Result<Conv, DeepLabError> {
        let key = format!("{conv}.weight");
        let cout = self.conv_shape(&key, cin, k, spec.groups)?;
        const BATCH_NORM: [&str; 4] = ["weight", "bias", "running_mean", "running_var"];
        BATCH_NORM.iter().try_for_each(|name| self.expect(&format!("{bn}.{name}"), &[cout]))?;
        let mut weight = self.tensor(&key, &[cout, cin / spec.groups, k, k])?;
        let read = |name: &str| self.tensor(&format!("{bn}.{name}"), &[cout]);
        let (gamma, beta, mean, var) = (read("weight")?, read("bias")?, read("running_mean")?, read("running_var")?);
        let mut bias = vec![0.0; cout];
        fold_batch_norm(&mut weight, &mut bias, &gamma, &beta, &mean, &var, eps);
        Ok(Conv { id: self.next_id(), cin, cout, k, spec, weight, bias })
    }

    /// Conv `conv` (`k`x`k`) with its own bias and no BatchNorm.
    pub fn conv_bias(&self, conv: &str, cin: usize, k: usize, spec: ConvSpec) -> Result<Conv, DeepLabError> {
        let key = format!("{conv}.weight");
        let cout = self.conv_shape(&key, cin, k, spec.groups)?;
        self.expect(&format!("{conv}.bias"), &[cout])?;
        let weight = self.tensor(&key, &[cout, cin / spec.groups, k, k])?;
        let bias = self.tensor(&format!("{conv}.bias"), &[cout])?;
        Ok(Conv { id: self.next_id(), cin, cout, k, spec, weight, bias })
    }

    fn next_id(&self) -> usize {
        self.convs.replace(self.convs.get() + 1)
    }

    /// The largest `n` such that `format(i)` is a key for every `i < n`.
    pub fn count(&self, format: impl Fn(usize) -> String) -> usize {
        (0..).take_while(|&i| self.has(&format(i))).count()
    }

    /// Fails if any tensor was not taken by the model `architecture`.
    pub fn finish(&self, architecture: &str) -> Result<(), DeepLabError> {
        let used = self.used.borrow();
        let unexpected: Vec<String> = self.names.iter().filter(|name| !used.contains(*name)).cloned().collect();
        if unexpected.is_empty() {
            return Ok(());
        }
        Err(DeepLabError::Unexpected { path: self.path.clone(), architecture: architecture.to_string(), keys: unexpected })
    }
}
