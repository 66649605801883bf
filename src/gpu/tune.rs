//! Schedules chosen by measurement. A kernel family with several schedules (conv, attention) asks
//! the tuner which one to record for a shape. The first time, the tuner times every candidate on
//! this adapter and keeps the fastest, in memory (shared by every `Gpu` of the process, so two
//! devices never record a shape two ways) and in a cache file per adapter, driver and engine build
//! (`$XDG_CACHE_HOME/vidm/schedules-<key>.json`), so later processes record the same choice.
//!
//! Measuring is bounded: a process spends at most its budget (`DEFAULT_BUDGET_S`) timing, shapes
//! it cannot afford take the family's default and stay unmeasured, and a later process (or
//! `vidm bench --tune`, unbounded) measures them. `VIDM_SCHEDULE` forces choices instead.

use super::{GpuError, Recorder, SHADER_FAMILIES};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::Instant;

/// Seconds a process spends timing candidates before it takes defaults.
pub const DEFAULT_BUDGET_S: f64 = 5.0;
/// Timed runs per candidate after its warm-up run; the fastest counts.
const TIMED_RUNS: usize = 2;

/// How a `Gpu` picks schedules (`VIDM_SCHEDULE`, or `AdapterRequest::schedule`).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub enum SchedulePolicy {
    /// Measured at first use, cached (the default; `measure`).
    #[default]
    Measure,
    /// Each family's built-in choice for the device type, nothing timed (`default`).
    Defaults,
    /// `family=schedule,...`: the named families run the named schedule at every shape; the others are measured.
    Forced(BTreeMap<String, String>),
}

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum ScheduleError {
    #[error("schedule '{given}': expected measure, default, or family=schedule[,family=schedule] (families: {})", TUNED_FAMILIES.join(", "))]
    Spec { given: String },
    #[error("schedule '{given}' for {family} at {shape}: the candidates are {}", candidates.join(", "))]
    Unknown { family: String, shape: String, given: String, candidates: Vec<String> },
}

/// The families that ask the tuner.
pub const TUNED_FAMILIES: &[&str] = &["attention", "conv"];

impl SchedulePolicy {
    pub fn parse(spec: &str) -> Result<SchedulePolicy, ScheduleError> {
        let spec = spec.trim();
        match spec {
            "" | "measure" => return Ok(SchedulePolicy::Measure),
            "default" => return Ok(SchedulePolicy::Defaults),
            _ => {}
        }
        let bad = || ScheduleError::Spec { given: spec.into() };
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

/// What the process knows of one adapter: shared by every tuner of that key and cache file.
#[derive(Default)]
struct Memo {
    choices: Choices,
    /// Seconds spent timing so far.
    spent_s: f64,
    budget_s: f64,
    /// The best rate any measurement reached, to estimate what the next one costs.
    best_flops_per_s: f64,
}

pub struct Tuner {
    policy: SchedulePolicy,
    key: AdapterKey,
    file: Option<PathBuf>,
    memo: Arc<Mutex<Memo>>,
    /// Cache files ignored, shapes measured.
    notes: Mutex<Vec<String>>,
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
    /// The tuner of an adapter, its cache file under `dir` (none: measured choices live only in this process).
    pub fn new(info: &wgpu::AdapterInfo, policy: SchedulePolicy, dir: Option<&Path>) -> Tuner {
        let guess = if info.device_type == wgpu::DeviceType::Cpu { 2e9 } else { 2e11 };
        Tuner::for_key(AdapterKey::of(info), policy, dir, guess)
    }

    fn for_key(key: AdapterKey, policy: SchedulePolicy, dir: Option<&Path>, first_guess_flops_per_s: f64) -> Tuner {
        let file = dir.map(|d| d.join(key.file_name()));
        let mut notes = Vec::new();
        let memo = locked(memos())
            .entry((file.clone(), key.clone()))
            .or_insert_with(|| {
                let choices = file.as_deref().map(|f| load(f, &key, &mut notes)).unwrap_or_default();
                Arc::new(Mutex::new(Memo { choices, budget_s: DEFAULT_BUDGET_S, ..Memo::default() }))
            })
            .clone();
        for n in &notes {
            eprintln!("vidm: {n}");
        }
        Tuner { policy, key, file, memo, notes: Mutex::new(notes), first_guess_flops_per_s }
    }

    pub fn policy(&self) -> &SchedulePolicy {
        &self.policy
    }

    pub fn cache_file(&self) -> Option<&Path> {
        self.file.as_deref()
    }

    /// What this tuner said: ignored cache files (also printed to stderr), measurements.
    pub fn notes(&self) -> Vec<String> {
        locked(&self.notes).clone()
    }

    /// Every choice known for this adapter, measured here or read from the cache.
    pub fn choices(&self) -> Choices {
        locked(&self.memo).choices.clone()
    }

    /// Forgets every choice (in memory and in the cache file) and times from now on with `budget_s`.
    pub fn retune(&self, budget_s: f64) -> Result<(), std::io::Error> {
        let mut memo = locked(&self.memo);
        *memo = Memo { budget_s, ..Memo::default() };
        match &self.file {
            Some(f) if f.exists() => std::fs::remove_file(f),
            _ => Ok(()),
        }
    }

    fn note(&self, line: String) {
        locked(&self.notes).push(line);
    }

    /// The schedule to record at `shape` among `candidates` (the first is the family's default).
    /// `flops`: what one run of a candidate computes, to keep measurements in the budget; `time`
    /// returns one candidate's seconds per run (`time_recording`); one that fails is left out.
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
                    GpuError::from(ScheduleError::Unknown {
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
        if let Some(known) = memo.choices.get(family).and_then(|f| f.get(shape)).and_then(|c| named(&c.schedule)) {
            return Ok(known);
        }
        let rate = if memo.best_flops_per_s > 0.0 { memo.best_flops_per_s } else { self.first_guess_flops_per_s };
        let estimate_s = flops / rate * (1 + TIMED_RUNS) as f64 * candidates.len() as f64;
        if memo.spent_s + estimate_s > memo.budget_s {
            return Ok(candidates[0]);
        }
        if estimate_s > 0.25 {
            eprintln!("vidm: timing {} {family} schedules at {shape} (about {estimate_s:.1} s)", candidates.len());
        }
        let started = Instant::now();
        let mut times = Vec::with_capacity(candidates.len());
        for &c in candidates {
            // A candidate this device cannot run (a limit) is not a choice; the recording itself
            // reports the error if the default fails too.
            match time(c) {
                Ok(s) => times.push((c, s)),
                Err(e) => self.note(format!("{family} {shape}: {} failed: {e}", name(c))),
            }
        }
        memo.spent_s += started.elapsed().as_secs_f64();
        if times.is_empty() {
            return Ok(candidates[0]);
        }
        let (best, best_s) = times.iter().copied().fold((candidates[0], f64::INFINITY), |b, t| if t.1 < b.1 { t } else { b });
        memo.best_flops_per_s = memo.best_flops_per_s.max(flops / best_s);
        let choice = Choice { schedule: name(best), times_ms: times.iter().map(|&(c, s)| (name(c), s * 1e3)).collect() };
        let timed: Vec<String> = times.iter().map(|&(c, s)| format!("{} {:.3} ms", name(c), s * 1e3)).collect();
        self.note(format!("tuned {family} {shape}: {} -> {}", timed.join(", "), choice.schedule));
        memo.choices.entry(family.to_string()).or_default().insert(shape.to_string(), choice);
        if let Some(f) = &self.file {
            if let Err(e) = save(f, &self.key, &memo.choices) {
                let line = format!("could not write the schedule cache {}: {e}", f.display());
                // Once per tuner: a read-only cache folder fails every shape the same way.
                if !locked(&self.notes).contains(&line) {
                    eprintln!("vidm: {line}");
                }
                self.note(line);
            }
        }
        Ok(best)
    }
}

/// The file's choices when it is this adapter's, else none (and a note saying why).
fn load(file: &Path, key: &AdapterKey, notes: &mut Vec<String>) -> Choices {
    let text = match std::fs::read_to_string(file) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Choices::new(),
        Err(e) => {
            notes.push(format!("ignoring the schedule cache {}: {e}", file.display()));
            return Choices::new();
        }
    };
    match serde_json::from_str::<CacheFile>(&text) {
        Ok(c) if c.adapter == *key => c.choices,
        Ok(c) => {
            notes.push(format!(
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
            notes.push(format!("ignoring the schedule cache {}: not a schedule cache ({e}); it will be rewritten", file.display()));
            Choices::new()
        }
    }
}

/// Merges `choices` into the file (another process may have added shapes) and replaces it whole.
fn save(file: &Path, key: &AdapterKey, choices: &Choices) -> Result<(), std::io::Error> {
    let mut merged = load(file, key, &mut Vec::new());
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

/// The process's schedule policy: `VIDM_SCHEDULE`, else measure.
pub fn policy_from_env() -> Result<SchedulePolicy, ScheduleError> {
    SchedulePolicy::parse(&std::env::var("VIDM_SCHEDULE").unwrap_or_default())
}

/// One line per choice, for `vidm info` and `vidm bench --tune`.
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
    fn measure(tuner: &Tuner, shape: &str, table: &[(u32, f64)], calls: &mut usize) -> u32 {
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
    fn the_fastest_is_kept_and_a_later_process_reads_it() {
        let dir = temp_dir("kept");
        let tuner = Tuner::for_key(key("1.0"), SchedulePolicy::Measure, Some(&dir), 1e12);
        let mut calls = 0;
        assert_eq!(measure(&tuner, "a", &[(0, 3e-3), (1, 1e-3), (2, 2e-3)], &mut calls), 1);
        assert_eq!(calls, 3);
        assert_eq!(measure(&tuner, "a", &[(0, 3e-3), (1, 9.0), (2, 2e-3)], &mut calls), 1, "remembered, not re-timed");
        assert_eq!(calls, 3);
        let file = tuner.cache_file().unwrap().to_path_buf();
        let saved: CacheFile = serde_json::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
        assert_eq!(saved.choices["conv"]["a"].schedule, "s1");
        assert_eq!(saved.choices["conv"]["a"].times_ms["s0"], 3.0);
        // A fresh process: no memo, the file only.
        locked(memos()).clear();
        let later = Tuner::for_key(key("1.0"), SchedulePolicy::Measure, Some(&dir), 1e12);
        assert_eq!(measure(&later, "a", &[(0, 1e-3), (1, 5e-3)], &mut calls), 1);
        assert_eq!(calls, 3);
        assert!(later.notes().is_empty(), "{:?}", later.notes());
    }

    #[test]
    fn a_forced_schedule_runs_without_timing() {
        let forced = SchedulePolicy::parse("conv=s2").unwrap();
        let tuner = Tuner::for_key(key("forced"), forced, None, 1e12);
        let mut calls = 0;
        assert_eq!(measure(&tuner, "a", &[(0, 1e-3), (1, 1e-3), (2, 5e-3)], &mut calls), 2);
        assert_eq!(calls, 0);
        let refine = |spec: &str, names: &[&'static str]| -> &'static str {
            let tuner = Tuner::for_key(key("forced"), SchedulePolicy::parse(spec).unwrap(), None, 1e12);
            names[tuner.choose("conv", "b", &(0..names.len()).collect::<Vec<_>>(), |c| names[c].to_string(), 1.0, |_| Ok(1.0)).unwrap()]
        };
        assert_eq!(refine("conv=tiled", &["register/apply", "tiled/on_load", "tiled/apply"]), "tiled/on_load");
        assert_eq!(refine("conv=tiled/apply", &["register", "tiled"]), "tiled");
        assert_eq!(refine("conv=tiled/apply", &["tiled/on_load", "tiled/apply"]), "tiled/apply");
        let defaults = Tuner::for_key(key("defaults"), SchedulePolicy::parse("default").unwrap(), None, 1e12);
        assert_eq!(measure(&defaults, "a", &[(3, 5e-3), (1, 1e-3)], &mut calls), 3);
        assert_eq!(calls, 0);
        let unknown = Tuner::for_key(key("forced"), SchedulePolicy::parse("conv=s9").unwrap(), None, 1e12);
        let err = unknown.choose("conv", "a", &[0u32, 1], |c| format!("s{c}"), 1.0, |_| Ok(1.0)).unwrap_err();
        assert!(err.to_string().contains("schedule 's9' for conv at a: the candidates are s0, s1"), "{err}");
        for bad in ["tiled", "conv=", "gemm=tiled", "conv=tiled,"] {
            assert_eq!(SchedulePolicy::parse(bad), Err(ScheduleError::Spec { given: bad.into() }), "{bad}");
        }
    }

    #[test]
    fn a_corrupt_cache_is_ignored_with_a_warning_and_rewritten() {
        let dir = temp_dir("corrupt");
        let file = dir.join(key("corrupt").file_name());
        std::fs::write(&file, "{\"adapter\": 7").unwrap();
        let tuner = Tuner::for_key(key("corrupt"), SchedulePolicy::Measure, Some(&dir), 1e12);
        assert!(
            tuner.notes().iter().any(|n| n.contains("not a schedule cache") && n.contains(&*file.to_string_lossy())),
            "{:?}",
            tuner.notes()
        );
        let mut calls = 0;
        assert_eq!(measure(&tuner, "a", &[(0, 2e-3), (1, 1e-3)], &mut calls), 1);
        assert_eq!(calls, 2);
        let saved: CacheFile = serde_json::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
        assert_eq!(saved.choices["conv"]["a"].schedule, "s1");
    }

    #[test]
    fn a_cache_from_another_driver_is_not_used() {
        let dir = temp_dir("driver");
        let old = Tuner::for_key(key("driver 1"), SchedulePolicy::Measure, Some(&dir), 1e12);
        let mut calls = 0;
        assert_eq!(measure(&old, "a", &[(0, 2e-3), (1, 1e-3)], &mut calls), 1);
        // The new driver has a file name of its own, so it measures; and a file copied over its
        // name is refused by the key it holds.
        let new = Tuner::for_key(key("driver 2"), SchedulePolicy::Measure, Some(&dir), 1e12);
        assert_eq!(measure(&new, "a", &[(0, 1e-3), (1, 2e-3)], &mut calls), 0);
        assert_eq!(calls, 4);
        locked(memos()).clear();
        std::fs::copy(old.cache_file().unwrap(), new.cache_file().unwrap()).unwrap();
        let copied = Tuner::for_key(key("driver 2"), SchedulePolicy::Measure, Some(&dir), 1e12);
        assert!(copied.notes().iter().any(|n| n.contains("measured on Test Adapter (test driver 1")), "{:?}", copied.notes());
        assert!(copied.choices().is_empty());
    }

    #[test]
    fn a_candidate_that_fails_is_left_out() {
        let tuner = Tuner::for_key(key("fails"), SchedulePolicy::Measure, None, 1e12);
        let limit = || GpuError::Limit { what: "test".into(), needed: 2, allowed: 1 };
        let time = |c: u32| if c == 0 { Err(limit()) } else { Ok(c as f64) };
        assert_eq!(tuner.choose("conv", "a", &[0u32, 2, 1], |c| format!("s{c}"), 1.0, time).unwrap(), 1);
        assert!(tuner.notes().iter().any(|n| n.contains("conv a: s0 failed: test needs 2")), "{:?}", tuner.notes());
        let none = tuner.choose("conv", "b", &[3u32, 4], |c| format!("s{c}"), 1.0, |_| Err(limit())).unwrap();
        assert_eq!(none, 3, "the default, whose recording then reports the error");
        assert!(!tuner.choices()["conv"].contains_key("b"));
    }

    #[test]
    fn shapes_past_the_budget_take_the_default_unmeasured() {
        // 1e12 FLOPs at a first guess of 1e9/s: far past 5 s.
        let tuner = Tuner::for_key(key("budget"), SchedulePolicy::Measure, None, 1e9);
        let picked = tuner.choose("conv", "big", &[4u32, 1], |c| format!("s{c}"), 1e12, |_| panic!("timed past the budget")).unwrap();
        assert_eq!(picked, 4);
        assert!(tuner.choices().is_empty());
    }
}
