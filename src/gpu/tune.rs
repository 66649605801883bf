//! Schedules: which variant a kernel family with several (conv, attention) records at a shape.
//!
//! Two phases, as TensorRT's builder and runtime. Recording only looks a shape up in the adapter's
//! table (read from its cache file, `$XDG_CACHE_HOME/vidm/schedules-<key>.json`, when the file
//! belongs to this adapter, driver and engine build): it never times, writes or prints, and a shape
//! the table lacks records the family's default. Tuning is its own phase (`Tuner::tuning`, which
//! `vidm tune`, `vidm bench --tune` and a factorizer built with `SchedulePolicy::Tune` open): while
//! it is open, recordings on the adapter time every candidate of each new shape, within a budget,
//! and keep the fastest; `Tuner::save` writes the table. Every candidate of a family gives the same
//! bits (ops::conv and ops::attention test it), so the table changes speed, never results. Keys
//! hold the geometry, channels, spatial size, storage types and fusion, not the batch or frame
//! count, so a frame alone, in a batch or in a stream push records the same schedules.

use super::{GpuError, Recorder, SHADER_FAMILIES};
use crate::setting::{Setting, Worded, Words};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::Instant;

/// Seconds `vidm tune` (and `SchedulePolicy::Tune` without a budget) spends timing candidates;
/// shapes past it keep the default, unmeasured.
pub const DEFAULT_TUNE_BUDGET_S: f64 = 600.0;
/// Timed runs per candidate after its warm-up run; the fastest counts.
const TIMED_RUNS: usize = 2;

/// How a `Gpu` picks schedules (`AdapterRequest::schedules`, else `VIDM_SCHEDULE`).
#[derive(Clone, Debug, Default, PartialEq)]
pub enum SchedulePolicy {
    /// The cached table where it matches the adapter, driver and engine build, else each family's
    /// default (`cached`, the default). Nothing is timed.
    #[default]
    Cached,
    /// Each family's default for the device type, whatever the table holds (`default`).
    Defaults,
    /// Like `Cached`, after tuning at build for at most `budget_s` seconds (`tune` or
    /// `tune:SECONDS`); the table is saved for later processes.
    Tune { budget_s: f64 },
    /// `family=schedule,...`: the named families run the named schedule at every shape; the
    /// others as `Cached`.
    Forced(BTreeMap<String, String>),
}

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum KernelScheduleError {
    /// A spec none of the forms; `from_env`: it came from `VIDM_SCHEDULE`, not a setting.
    #[error("{}", self.in_words(Words::Rust))]
    Spec { given: String, from_env: bool },
    #[error("schedule '{given}' for {family} at {shape}: the candidates are {}", candidates.join(", "))]
    Unknown { family: String, shape: String, given: String, candidates: Vec<String> },
}

impl Worded for KernelScheduleError {
    fn write_in(&self, words: Words, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            KernelScheduleError::Spec { given, from_env } => write!(
                f,
                "{} '{given}': expected cached, default, tune, tune:SECONDS (up to {}) or family=schedule[,family=schedule] (families: {})",
                if *from_env { "VIDM_SCHEDULE" } else { Setting::Schedules.word(words) },
                crate::limits::MAX_TUNE_BUDGET_S,
                TUNED_FAMILIES.join(", ")
            ),
            other => std::fmt::Display::fmt(other, f),
        }
    }
}

/// The families with several schedules.
pub const TUNED_FAMILIES: &[&str] = &["attention", "conv"];

impl SchedulePolicy {
    pub fn parse(spec: &str) -> Result<SchedulePolicy, KernelScheduleError> {
        let spec = spec.trim();
        let bad = || KernelScheduleError::Spec { given: spec.into(), from_env: false };
        match spec {
            "" | "cached" => return Ok(SchedulePolicy::Cached),
            "default" => return Ok(SchedulePolicy::Defaults),
            "tune" => return Ok(SchedulePolicy::Tune { budget_s: DEFAULT_TUNE_BUDGET_S }),
            _ => {}
        }
        if let Some(seconds) = spec.strip_prefix("tune:") {
            let budget_s: f64 = seconds.trim().parse().map_err(|_| bad())?;
            crate::limits::tune_budget(budget_s).map_err(|_| bad())?;
            return Ok(SchedulePolicy::Tune { budget_s });
        }
        let mut forced = BTreeMap::new();
        for part in spec.split(',') {
            let (family, schedule) = part.split_once('=').ok_or_else(bad)?;
            let (family, schedule) = (family.trim(), schedule.trim());
            if !TUNED_FAMILIES.contains(&family) || schedule.is_empty() {
                return Err(bad());
            }
            forced.insert(family.to_string(), schedule.to_string());
        }
        Ok(SchedulePolicy::Forced(forced))
    }

    /// The policy's spec, as `parse` reads it.
    pub fn spec(&self) -> String {
        match self {
            SchedulePolicy::Cached => "cached".into(),
            SchedulePolicy::Defaults => "default".into(),
            SchedulePolicy::Tune { budget_s } => format!("tune:{budget_s}"),
            SchedulePolicy::Forced(f) => f.iter().map(|(k, v)| format!("{k}={v}")).collect::<Vec<_>>().join(","),
        }
    }

    /// `VIDM_SCHEDULE`, else cached.
    pub fn from_env() -> Result<SchedulePolicy, KernelScheduleError> {
        SchedulePolicy::parse(&std::env::var("VIDM_SCHEDULE").unwrap_or_default()).map_err(|e| match e {
            KernelScheduleError::Spec { given, .. } => KernelScheduleError::Spec { given, from_env: true },
            other => other,
        })
    }
}

/// What a cache file belongs to: the adapter, its driver, and the engine build whose kernels were timed.
#[derive(Clone, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct AdapterKey {
    pub name: String,
    pub backend: String,
    pub vendor: u32,
    pub device: u32,
    pub driver: String,
    pub driver_info: String,
    /// The crate version and a hash of every shader's source: a changed kernel is timed anew.
    pub engine: String,
}

impl AdapterKey {
    pub fn of(info: &wgpu::AdapterInfo) -> AdapterKey {
        let shaders = SHADER_FAMILIES.iter().fold(FNV_OFFSET, |h, (name, source)| fnv1a(fnv1a(h, name.as_bytes()), source.as_bytes()));
        AdapterKey {
            name: info.name.clone(),
            backend: format!("{:?}", info.backend),
            vendor: info.vendor,
            device: info.device,
            driver: info.driver.clone(),
            driver_info: info.driver_info.clone(),
            engine: format!("vidm {} shaders {shaders:016x}", env!("CARGO_PKG_VERSION")),
        }
    }

    /// `schedules-<adapter>-<hash of the whole key>.json`.
    pub fn file_name(&self) -> String {
        let text = serde_json::to_string(self).expect("a key serializes");
        let slug: String =
            self.name.chars().map(|c| if c.is_ascii_alphanumeric() { c.to_ascii_lowercase() } else { '-' }).take(40).collect();
        format!("schedules-{slug}-{:016x}.json", fnv1a(FNV_OFFSET, text.as_bytes()))
    }
}

const FNV_OFFSET: u64 = 0xcbf29ce484222325;

/// FNV-1a: a stable hash for file names (std's hasher is not promised stable across releases).
fn fnv1a(mut h: u64, bytes: &[u8]) -> u64 {
    for &b in bytes {
        h = (h ^ b as u64).wrapping_mul(0x100000001b3);
    }
    h
}

/// A short name of the schedules recordings pick now, so two runs can be compared: the same id,
/// the same kernel at every shape. 0 (`defaults`) is every family's default.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct TableId(pub u32);

impl std::fmt::Display for TableId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.0 {
            0 => f.write_str("defaults"),
            id => write!(f, "{id:08x}"),
        }
    }
}

impl Serialize for TableId {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

/// The measured choice at one shape.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Choice {
    pub schedule: String,
    /// Each candidate's fastest run.
    pub times_ms: BTreeMap<String, f64>,
}

/// family -> shape -> choice.
pub type Choices = BTreeMap<String, BTreeMap<String, Choice>>;

#[derive(Serialize, Deserialize)]
struct CacheFile {
    adapter: AdapterKey,
    choices: Choices,
}

/// Where cache files go: `$XDG_CACHE_HOME/vidm`, else `$HOME/.cache/vidm`.
pub fn default_cache_dir() -> Option<PathBuf> {
    let nonempty = |v: &str| std::env::var_os(v).filter(|s| !s.is_empty()).map(PathBuf::from);
    nonempty("XDG_CACHE_HOME").or_else(|| nonempty("HOME").map(|h| h.join(".cache"))).map(|d| d.join("vidm"))
}

/// An open tuning phase.
struct Tuning {
    budget_s: f64,
    /// Seconds spent timing so far.
    spent_s: f64,
    /// The best rate any measurement reached, to estimate what the next one costs.
    best_flops_per_s: f64,
    report: TuneReport,
}

/// What a tuning phase did.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct TuneReport {
    /// Shapes timed now.
    pub measured: usize,
    /// Shapes already in the table.
    pub known: usize,
    /// Shapes left at the default: past the budget.
    pub skipped: usize,
    /// Seconds spent timing.
    pub spent_s: f64,
    /// Candidates that failed (a device limit), with why.
    pub failures: Vec<String>,
}

/// What the process knows of one adapter: shared by every tuner of that key and cache file, so two
/// devices on one adapter never record a shape two ways.
#[derive(Default)]
struct Memo {
    choices: Choices,
    tuning: Option<Tuning>,
}

pub struct Tuner {
    policy: SchedulePolicy,
    key: AdapterKey,
    file: Option<PathBuf>,
    memo: Arc<Mutex<Memo>>,
    /// Why the cache file was not used, if it was not.
    cache_note: Option<String>,
    /// A guess of the adapter's rate before anything was measured (low: it only makes the first
    /// estimate cautious).
    first_guess_flops_per_s: f64,
}

/// A tuner's lock even after a panic while it was held (a C or Python host catches panics and goes
/// on; the memo stays consistent, as it is only written after a measurement completes).
fn locked<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// The process's memos, by cache file and adapter.
type Memos = Mutex<HashMap<(Option<PathBuf>, AdapterKey), Arc<Mutex<Memo>>>>;

fn memos() -> &'static Memos {
    static MEMOS: OnceLock<Memos> = OnceLock::new();
    MEMOS.get_or_init(Default::default)
}

impl Tuner {
    /// The tuner of an adapter, its cache file under `dir` (none: tuned choices live only in this process).
    pub fn new(info: &wgpu::AdapterInfo, policy: SchedulePolicy, dir: Option<&Path>) -> Tuner {
        let guess = if info.device_type == wgpu::DeviceType::Cpu { 2e9 } else { 2e11 };
        Tuner::for_key(AdapterKey::of(info), policy, dir, guess)
    }

    fn for_key(key: AdapterKey, policy: SchedulePolicy, dir: Option<&Path>, first_guess_flops_per_s: f64) -> Tuner {
        let file = dir.map(|d| d.join(key.file_name()));
        let mut cache_note = None;
        let memo = locked(memos())
            .entry((file.clone(), key.clone()))
            .or_insert_with(|| {
                let choices = file.as_deref().map(|f| load(f, &key, &mut cache_note)).unwrap_or_default();
                Arc::new(Mutex::new(Memo { choices, tuning: None }))
            })
            .clone();
        if let Some(note) = &cache_note {
            log::warn!("{note}");
        }
        Tuner { policy, key, file, memo, cache_note, first_guess_flops_per_s }
    }

    pub fn policy(&self) -> &SchedulePolicy {
        &self.policy
    }

    pub fn cache_file(&self) -> Option<&Path> {
        self.file.as_deref()
    }

    /// Why the cache file was ignored (also logged as a warning), if it was.
    pub fn cache_note(&self) -> Option<&str> {
        self.cache_note.as_deref()
    }

    /// The id of what recordings pick now: the policy's forced schedules and the table's choices.
    pub fn table_id(&self) -> TableId {
        let forced = match &self.policy {
            SchedulePolicy::Defaults => return TableId(0),
            SchedulePolicy::Forced(_) => self.policy.spec(),
            _ => String::new(),
        };
        let choices = self.choices();
        if forced.is_empty() && choices.is_empty() {
            return TableId(0);
        }
        let mut h = fnv1a(FNV_OFFSET, forced.as_bytes());
        for (family, shapes) in &choices {
            for (shape, choice) in shapes {
                h = [family, shape, &choice.schedule].iter().fold(h, |h, part| fnv1a(fnv1a(h, part.as_bytes()), b"\0"));
            }
        }
        // Folded to 32 bits, never 0 (the defaults' id).
        TableId(((h >> 32) as u32 ^ h as u32).max(1))
    }

    /// Every choice known for this adapter, tuned here or read from the cache.
    pub fn choices(&self) -> Choices {
        locked(&self.memo).choices.clone()
    }

    /// Runs `f` with a tuning phase open on this adapter: shapes its recordings meet that the table
    /// lacks are timed (all of them when `fresh`, the table forgotten first) while `budget_s`
    /// lasts. Nothing is written; `save` writes the table.
    pub fn tuning<T>(&self, budget_s: f64, fresh: bool, f: impl FnOnce() -> T) -> (T, TuneReport) {
        {
            let mut memo = locked(&self.memo);
            if fresh {
                memo.choices.clear();
            }
            memo.tuning = Some(Tuning { budget_s, spent_s: 0.0, best_flops_per_s: 0.0, report: TuneReport::default() });
        }
        let out = f();
        let tuning = locked(&self.memo).tuning.take().expect("the phase opened above");
        (out, TuneReport { spent_s: tuning.spent_s, ..tuning.report })
    }

    /// Writes the table to the cache file (merged with what another process added) and returns its path.
    pub fn save(&self) -> Result<PathBuf, SaveError> {
        let file = self.file.clone().ok_or(SaveError::NoCacheDir)?;
        let choices = self.choices();
        save(&file, &self.key, &choices).map_err(|source| SaveError::Write { file: file.clone(), source })?;
        Ok(file)
    }

    /// The schedule to record at `shape` among `candidates` (the first is the family's default).
    /// Outside a tuning phase this only looks the shape up. In one, `flops` (what one run of a
    /// candidate computes) keeps measurements in the budget, and `time` returns one candidate's
    /// seconds per run (`time_recording`); one that fails is left out.
    pub fn choose<S: Copy>(
        &self,
        family: &str,
        shape: &str,
        candidates: &[S],
        name: impl Fn(S) -> String,
        flops: f64,
        mut time: impl FnMut(S) -> Result<f64, GpuError>,
    ) -> Result<S, GpuError> {
        let named = |wanted: &str| candidates.iter().copied().find(|&c| name(c) == wanted);
        match &self.policy {
            SchedulePolicy::Defaults => return Ok(candidates[0]),
            SchedulePolicy::Forced(forced) if forced.contains_key(family) => {
                let given = &forced[family];
                // A second part refines a schedule where a shape has it: `tiled` picks the first
                // `tiled/...` (its default mode), `tiled/on_load` picks `tiled` where nothing refines it.
                let head = given.split('/').next().unwrap_or(given);
                let refined = || candidates.iter().copied().find(|&c| name(c).split('/').next() == Some(given.as_str()));
                return named(given).or_else(|| named(head)).or_else(refined).ok_or_else(|| {
                    GpuError::from(KernelScheduleError::Unknown {
                        family: family.into(),
                        shape: shape.into(),
                        given: given.clone(),
                        candidates: candidates.iter().map(|&c| name(c)).collect(),
                    })
                });
            }
            _ => {}
        }
        if candidates.len() == 1 {
            return Ok(candidates[0]);
        }
        let mut memo = locked(&self.memo);
        let known = memo.choices.get(family).and_then(|f| f.get(shape)).and_then(|c| named(&c.schedule));
        let Some(tuning) = memo.tuning.as_mut() else { return Ok(known.unwrap_or(candidates[0])) };
        if let Some(known) = known {
            tuning.report.known += 1;
            return Ok(known);
        }
        let rate = if tuning.best_flops_per_s > 0.0 { tuning.best_flops_per_s } else { self.first_guess_flops_per_s };
        let estimate_s = flops / rate * (1 + TIMED_RUNS) as f64 * candidates.len() as f64;
        if tuning.spent_s + estimate_s > tuning.budget_s {
            tuning.report.skipped += 1;
            return Ok(candidates[0]);
        }
        log::info!("timing {} {family} schedules at {shape} (about {estimate_s:.1} s)", candidates.len());
        let started = Instant::now();
        let mut times = Vec::with_capacity(candidates.len());
        let mut failures = Vec::new();
        for &c in candidates {
            // A candidate this device cannot run (a limit) is not a choice; the recording itself
            // reports the error if the default fails too.
            match time(c) {
                Ok(s) => times.push((c, s)),
                Err(e) => failures.push(format!("{family} {shape}: {} failed: {e}", name(c))),
            }
        }
        tuning.spent_s += started.elapsed().as_secs_f64();
        tuning.report.failures.extend(failures);
        if times.is_empty() {
            return Ok(candidates[0]);
        }
        let (best, best_s) = times.iter().copied().fold((candidates[0], f64::INFINITY), |b, t| if t.1 < b.1 { t } else { b });
        tuning.best_flops_per_s = tuning.best_flops_per_s.max(flops / best_s);
        tuning.report.measured += 1;
        let choice = Choice { schedule: name(best), times_ms: times.iter().map(|&(c, s)| (name(c), s * 1e3)).collect() };
        memo.choices.entry(family.to_string()).or_default().insert(shape.to_string(), choice);
        Ok(best)
    }
}

#[derive(Debug, thiserror::Error)]
pub enum SaveError {
    #[error("no folder for the schedule cache: set XDG_CACHE_HOME or HOME")]
    NoCacheDir,
    #[error("could not write the schedule cache {}: {source}", file.display())]
    Write { file: PathBuf, source: std::io::Error },
}

/// The file's choices when it is this adapter's, else none (and a note saying why).
fn load(file: &Path, key: &AdapterKey, note: &mut Option<String>) -> Choices {
    let text = match std::fs::read_to_string(file) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Choices::new(),
        Err(e) => {
            *note = Some(format!("ignoring the schedule cache {}: {e}", file.display()));
            return Choices::new();
        }
    };
    match serde_json::from_str::<CacheFile>(&text) {
        Ok(c) if c.adapter == *key => c.choices,
        Ok(c) => {
            *note = Some(format!(
                "ignoring the schedule cache {}: it was measured on {} ({} {}, {}), not this adapter ({} {}, {})",
                file.display(),
                c.adapter.name,
                c.adapter.driver,
                c.adapter.driver_info,
                c.adapter.engine,
                key.driver,
                key.driver_info,
                key.engine
            ));
            Choices::new()
        }
        Err(e) => {
            *note = Some(format!("ignoring the schedule cache {}: not a schedule cache ({e}); `vidm tune` rewrites it", file.display()));
            Choices::new()
        }
    }
}

/// Merges `choices` into the file (another process may have added shapes) and replaces it whole.
fn save(file: &Path, key: &AdapterKey, choices: &Choices) -> Result<(), std::io::Error> {
    let mut merged = load(file, key, &mut None);
    for (family, shapes) in choices {
        merged.entry(family.clone()).or_default().extend(shapes.iter().map(|(s, c)| (s.clone(), c.clone())));
    }
    let dir = file.parent().expect("a cache file has a folder");
    std::fs::create_dir_all(dir)?;
    let text = serde_json::to_string_pretty(&CacheFile { adapter: key.clone(), choices: merged }).expect("choices serialize");
    let partial = dir.join(format!(".{}.{}", file.file_name().unwrap().to_string_lossy(), std::process::id()));
    std::fs::write(&partial, text)?;
    std::fs::rename(&partial, file)
}

/// Seconds per run of what `record` records into a fresh recorder like `like` (same device and
/// activation type): one warm-up run (pipelines compile), then the fastest of `TIMED_RUNS`.
pub fn time_recording(like: &Recorder, record: impl FnOnce(&mut Recorder) -> Result<(), GpuError>) -> Result<f64, GpuError> {
    let mut scratch = like.scratch();
    record(&mut scratch)?;
    let (program, _) = scratch.finish()?;
    let gpu = like.gpu;
    program.run(gpu)?;
    let mut best = f64::INFINITY;
    for _ in 0..TIMED_RUNS {
        let t = Instant::now();
        program.run(gpu)?;
        best = best.min(t.elapsed().as_secs_f64());
    }
    Ok(best)
}

/// One line per choice, for `vidm info` and `vidm tune`.
pub fn choices_report(choices: &Choices) -> String {
    let mut out = String::new();
    for (family, shapes) in choices {
        for (shape, c) in shapes {
            let times: Vec<String> = c.times_ms.iter().map(|(s, ms)| format!("{s} {ms:.3} ms")).collect();
            out += &format!("  {family:<10} {shape:<52} {:<16} ({})\n", c.schedule, times.join(", "));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn key(driver_info: &str) -> AdapterKey {
        AdapterKey {
            name: "Test Adapter".into(),
            backend: "Vulkan".into(),
            vendor: 1,
            device: 2,
            driver: "test".into(),
            driver_info: driver_info.into(),
            engine: "vidm test".into(),
        }
    }

    fn temp_dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("vidm-tune-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    /// Times from a table; counts the calls.
    fn pick(tuner: &Tuner, shape: &str, table: &[(u32, f64)], calls: &mut usize) -> u32 {
        let candidates: Vec<u32> = table.iter().map(|t| t.0).collect();
        tuner
            .choose(
                "conv",
                shape,
                &candidates,
                |c| format!("s{c}"),
                1.0,
                |c| {
                    *calls += 1;
                    Ok(table.iter().find(|t| t.0 == c).unwrap().1)
                },
            )
            .unwrap()
    }

    #[test]
    fn recording_outside_a_tuning_phase_times_nothing_and_writes_nothing() {
        let dir = temp_dir("pure");
        let tuner = Tuner::for_key(key("pure"), SchedulePolicy::Cached, Some(&dir), 1e12);
        let mut calls = 0;
        assert_eq!(pick(&tuner, "a", &[(0, 3e-3), (1, 1e-3)], &mut calls), 0, "the default");
        assert_eq!(calls, 0);
        assert!(tuner.choices().is_empty());
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 0);
    }

    #[test]
    fn a_tuning_phase_keeps_the_fastest_and_a_later_process_reads_what_was_saved() {
        let dir = temp_dir("kept");
        let tuner = Tuner::for_key(key("1.0"), SchedulePolicy::Cached, Some(&dir), 1e12);
        let mut calls = 0;
        assert_eq!(tuner.table_id().to_string(), "defaults", "nothing tuned yet");
        let (picked, report) = tuner.tuning(60.0, false, || pick(&tuner, "a", &[(0, 3e-3), (1, 1e-3), (2, 2e-3)], &mut calls));
        assert_eq!(picked, 1);
        assert_eq!((calls, report.measured, report.skipped), (3, 1, 0));
        assert_eq!(pick(&tuner, "a", &[(0, 3e-3), (1, 9.0), (2, 2e-3)], &mut calls), 1, "looked up, not re-timed");
        assert_eq!(calls, 3);
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 0, "a phase writes nothing");
        let file = tuner.save().unwrap();
        let saved: CacheFile = serde_json::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
        assert_eq!(saved.choices["conv"]["a"].schedule, "s1");
        assert_eq!(saved.choices["conv"]["a"].times_ms["s0"], 3.0);
        // A fresh process: no memo, the file only.
        locked(memos()).clear();
        let later = Tuner::for_key(key("1.0"), SchedulePolicy::Cached, Some(&dir), 1e12);
        assert_eq!(pick(&later, "a", &[(0, 1e-3), (1, 5e-3)], &mut calls), 1);
        assert_eq!(calls, 3);
        assert_eq!(later.cache_note(), None);
        assert_ne!(later.table_id(), TableId(0));
        assert_eq!(later.table_id(), tuner.table_id(), "the saved table, the same id");
        let defaults = Tuner::for_key(key("1.0"), SchedulePolicy::Defaults, Some(&dir), 1e12);
        assert_eq!(pick(&defaults, "a", &[(0, 1e-3), (1, 5e-3)], &mut calls), 0, "defaults ignore the table");
        assert_eq!(defaults.table_id(), TableId(0));
        let (_, again) = later.tuning(60.0, true, || pick(&later, "a", &[(0, 1e-3), (1, 5e-3)], &mut calls));
        assert_eq!((calls, again.measured), (5, 1), "a fresh phase times known shapes again");
    }

    #[test]
    fn a_forced_schedule_runs_without_timing() {
        let forced = SchedulePolicy::parse("conv=s2").unwrap();
        let tuner = Tuner::for_key(key("forced"), forced, None, 1e12);
        let mut calls = 0;
        let (picked, _) = tuner.tuning(60.0, false, || pick(&tuner, "a", &[(0, 1e-3), (1, 1e-3), (2, 5e-3)], &mut calls));
        assert_eq!((picked, calls), (2, 0));
        let refine = |spec: &str, names: &[&'static str]| -> &'static str {
            let tuner = Tuner::for_key(key("forced"), SchedulePolicy::parse(spec).unwrap(), None, 1e12);
            names[tuner.choose("conv", "b", &(0..names.len()).collect::<Vec<_>>(), |c| names[c].to_string(), 1.0, |_| Ok(1.0)).unwrap()]
        };
        assert_eq!(refine("conv=tiled", &["register/apply", "tiled/on_load", "tiled/apply"]), "tiled/on_load");
        assert_eq!(refine("conv=tiled/apply", &["register", "tiled"]), "tiled");
        assert_eq!(refine("conv=tiled/apply", &["tiled/on_load", "tiled/apply"]), "tiled/apply");
        let unknown = Tuner::for_key(key("forced"), SchedulePolicy::parse("conv=s9").unwrap(), None, 1e12);
        let err = unknown.choose("conv", "a", &[0u32, 1], |c| format!("s{c}"), 1.0, |_| Ok(1.0)).unwrap_err();
        assert!(err.to_string().contains("schedule 's9' for conv at a: the candidates are s0, s1"), "{err}");
    }

    #[test]
    fn specs_parse_and_print_back() {
        for (spec, policy) in [
            ("", SchedulePolicy::Cached),
            ("cached", SchedulePolicy::Cached),
            ("default", SchedulePolicy::Defaults),
            ("tune", SchedulePolicy::Tune { budget_s: DEFAULT_TUNE_BUDGET_S }),
            ("tune:2.5", SchedulePolicy::Tune { budget_s: 2.5 }),
        ] {
            assert_eq!(SchedulePolicy::parse(spec), Ok(policy.clone()), "{spec}");
            assert_eq!(SchedulePolicy::parse(&policy.spec()), Ok(policy));
        }
        for bad in ["tiled", "conv=", "gemm=tiled", "conv=tiled,", "tune:", "tune:-1", "tune:nan", "tune:1e300", "measure"] {
            assert_eq!(SchedulePolicy::parse(bad), Err(KernelScheduleError::Spec { given: bad.into(), from_env: false }), "{bad}");
        }
    }

    #[test]
    fn a_corrupt_cache_is_ignored_with_a_note_and_rewritten_by_save() {
        let dir = temp_dir("corrupt");
        let file = dir.join(key("corrupt").file_name());
        std::fs::write(&file, "{\"adapter\": 7").unwrap();
        let tuner = Tuner::for_key(key("corrupt"), SchedulePolicy::Cached, Some(&dir), 1e12);
        let note = tuner.cache_note().unwrap();
        assert!(note.contains("not a schedule cache") && note.contains(&*file.to_string_lossy()), "{note}");
        let mut calls = 0;
        assert_eq!(tuner.tuning(60.0, false, || pick(&tuner, "a", &[(0, 2e-3), (1, 1e-3)], &mut calls)).0, 1);
        assert_eq!(std::fs::read_to_string(&file).unwrap(), "{\"adapter\": 7", "untouched until saved");
        tuner.save().unwrap();
        let saved: CacheFile = serde_json::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
        assert_eq!(saved.choices["conv"]["a"].schedule, "s1");
    }

    #[test]
    fn a_cache_from_another_driver_is_not_used() {
        let dir = temp_dir("driver");
        let old = Tuner::for_key(key("driver 1"), SchedulePolicy::Cached, Some(&dir), 1e12);
        let mut calls = 0;
        assert_eq!(old.tuning(60.0, false, || pick(&old, "a", &[(0, 2e-3), (1, 1e-3)], &mut calls)).0, 1);
        let saved = old.save().unwrap();
        // The new driver has a file name of its own; a file copied over its name is refused by the key it holds.
        let new = Tuner::for_key(key("driver 2"), SchedulePolicy::Cached, Some(&dir), 1e12);
        assert_eq!(pick(&new, "a", &[(0, 1e-3), (1, 2e-3)], &mut calls), 0);
        locked(memos()).clear();
        std::fs::copy(saved, new.cache_file().unwrap()).unwrap();
        let copied = Tuner::for_key(key("driver 2"), SchedulePolicy::Cached, Some(&dir), 1e12);
        assert!(copied.cache_note().unwrap().contains("measured on Test Adapter (test driver 1"), "{:?}", copied.cache_note());
        assert!(copied.choices().is_empty());
    }

    #[test]
    fn a_candidate_that_fails_is_left_out() {
        let tuner = Tuner::for_key(key("fails"), SchedulePolicy::Cached, None, 1e12);
        let limit = || GpuError::Limit { what: "test".into(), needed: 2, allowed: 1 };
        let time = |c: u32| if c == 0 { Err(limit()) } else { Ok(c as f64) };
        let ((picked, none), report) = tuner.tuning(60.0, false, || {
            let picked = tuner.choose("conv", "a", &[0u32, 2, 1], |c| format!("s{c}"), 1.0, time).unwrap();
            (picked, tuner.choose("conv", "b", &[3u32, 4], |c| format!("s{c}"), 1.0, |_| Err(limit())).unwrap())
        });
        assert_eq!(picked, 1);
        assert!(report.failures.iter().any(|n| n.contains("conv a: s0 failed: test needs 2")), "{:?}", report.failures);
        assert_eq!(none, 3, "the default, whose recording then reports the error");
        assert!(!tuner.choices()["conv"].contains_key("b"));
    }

    #[test]
    fn shapes_past_the_budget_take_the_default_unmeasured() {
        // 1e12 FLOPs at a first guess of 1e9/s: far past 5 s.
        let tuner = Tuner::for_key(key("budget"), SchedulePolicy::Cached, None, 1e9);
        let (picked, report) = tuner.tuning(5.0, false, || {
            tuner.choose("conv", "big", &[4u32, 1], |c| format!("s{c}"), 1e12, |_| panic!("timed past the budget")).unwrap()
        });
        assert_eq!((picked, report.skipped), (4, 1));
        assert!(tuner.choices().is_empty());
    }
}
