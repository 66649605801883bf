//! Whole datasets: a manifest of clips, split into shards that any scheduler can run side by side
//! (a Slurm array task or a Kubernetes Indexed Job pod per shard), resumable, one bad clip reported
//! and skipped.
//!
//! Manifest: one clip per line, `FRAMES MASKS [NAME]`, fields separated by tabs when the line has
//! one (so paths may hold spaces), else by whitespace; relative paths are relative to the
//! manifest's folder; `#` starts a comment line. FRAMES is a frame folder or a video file; MASKS a
//! mask folder or a masks video (for a video). NAME (the clip's output folder under `--out`)
//! defaults to the frames path with its separators as `_`. For a factorizer with a segmenter
//! ([`read_frames_manifest`], `vidm batch --segmenter`) the lines are `FRAMES [NAME]`. Shard `I/N`
//! takes the clips whose index (0-based, counting clip lines only) is I modulo N.
//!
//! A shard's clips run through one [`run_pipeline`]: one inpainter (one engine) for all of them,
//! decoding ahead of and writing behind the inpainting.

use crate::pipeline::factor::export::{is_finished, write_factored};
use crate::pipeline::factor::pipeline::{run_pipeline, BusyTimes, ClipJob, PipelineOptions, Throughput};
use crate::pipeline::factor::source::ClipInput;
use crate::pipeline::factor::{FactorError, Factorizer};
use crate::pipeline::output::{write_atomically, WriteError};
use crate::pipeline::video::VideoRange;
use crate::setting::{Worded, Words};
use serde::Serialize;
use std::path::{Component, Path, PathBuf};
use std::str::FromStr;
use std::sync::Arc;
use std::time::Instant;

#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ManifestEntry {
    /// 1-based line number in the manifest.
    pub line: usize,
    /// A frame folder or a video file.
    pub frames: PathBuf,
    /// A mask folder or masks video; None in a frames-only manifest (the segmenter makes them).
    pub masks: Option<PathBuf>,
    pub name: String,
}

impl ManifestEntry {
    /// The clip as a pipeline job writing into `out/<name>/`.
    pub fn job(&self, out: &Path) -> ClipJob {
        ClipJob {
            name: self.name.clone(),
            input: ClipInput { frames: self.frames.clone(), masks: self.masks.clone() },
            out: out.join(&self.name),
        }
    }
}

/// A file name made of `path`'s normal components.
fn folder_name(path: &str) -> String {
    let parts: Vec<String> = Path::new(path)
        .components()
        .filter_map(|c| match c {
            Component::Normal(s) => Some(
                s.to_string_lossy().chars().map(|ch| if ch.is_ascii_alphanumeric() || "-_.".contains(ch) { ch } else { '_' }).collect(),
            ),
            _ => None,
        })
        .collect();
    parts.join("_")
}

/// Why a manifest could not be read; every message names the file (and the line).
#[derive(Debug, thiserror::Error)]
pub enum ManifestError {
    #[error("{}: cannot read the manifest: {source}", path.display())]
    Read { path: PathBuf, source: std::io::Error },
    #[error("{}:{line}: expected {expected}, got {fields} fields", path.display())]
    Fields { path: PathBuf, line: usize, fields: usize, expected: &'static str },
    #[error("{}:{line}: clip name {name:?} is not a plain folder name", path.display())]
    Name { path: PathBuf, line: usize, name: String },
    #[error("{}:{line}: clip name {name:?} is the name of a batch summary file (batch-shard-I-of-N.json); name the clip otherwise", path.display())]
    SummaryName { path: PathBuf, line: usize, name: String },
    #[error("{}:{line}: clip name {name:?} is already used on line {first}", path.display())]
    Duplicate { path: PathBuf, line: usize, name: String, first: usize },
    #[error("{}: no clips in the manifest", path.display())]
    Empty { path: PathBuf },
}

/// The manifest's clips as `factorizer` runs them: `FRAMES [NAME]` lines when its segmenter makes
/// the masks, else `FRAMES MASKS [NAME]`.
pub fn read_manifest_for(factorizer: &Factorizer, path: &Path) -> Result<Vec<ManifestEntry>, ManifestError> {
    parse_manifest(path, factorizer.segmenter().is_none())
}

/// A manifest of `FRAMES MASKS [NAME]` lines.
pub fn read_manifest(path: &Path) -> Result<Vec<ManifestEntry>, ManifestError> {
    parse_manifest(path, true)
}

/// A manifest of `FRAMES [NAME]` lines, for a factorizer whose segmenter makes the masks.
pub fn read_frames_manifest(path: &Path) -> Result<Vec<ManifestEntry>, ManifestError> {
    parse_manifest(path, false)
}

fn parse_manifest(path: &Path, with_masks: bool) -> Result<Vec<ManifestEntry>, ManifestError> {
    let text = std::fs::read_to_string(path).map_err(|source| ManifestError::Read { path: path.to_path_buf(), source })?;
    let base = path.parent().unwrap_or(Path::new(""));
    let mut entries: Vec<ManifestEntry> = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let (path, line_no) = (path.to_path_buf(), i + 1);
        let trimmed = line.trim();
        if trimmed.is_empty() || trimmed.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = if trimmed.contains('\t') {
            trimmed.split('\t').map(str::trim).filter(|f| !f.is_empty()).collect()
        } else {
            trimmed.split_whitespace().collect()
        };
        let (frames, masks, name) = match (with_masks, &fields[..]) {
            (true, [f, m]) => (*f, Some(*m), folder_name(f)),
            (true, [f, m, n]) => (*f, Some(*m), n.to_string()),
            (false, [f]) => (*f, None, folder_name(f)),
            (false, [f, n]) => (*f, None, n.to_string()),
            _ => {
                let expected = if with_masks {
                    "`FRAMES MASKS [NAME]` (a frame folder or video, a mask folder or masks video)"
                } else {
                    "`FRAMES [NAME]` (no MASKS: the segmenter makes the masks)"
                };
                return Err(ManifestError::Fields { path, line: line_no, fields: fields.len(), expected });
            }
        };
        if name.is_empty() || name == "." || name == ".." || name.contains(['/', '\\']) {
            return Err(ManifestError::Name { path, line: line_no, name });
        }
        if Shard::is_summary_name(&name) {
            return Err(ManifestError::SummaryName { path, line: line_no, name });
        }
        if let Some(other) = entries.iter().find(|e| e.name == name) {
            return Err(ManifestError::Duplicate { path, line: line_no, name, first: other.line });
        }
        entries.push(ManifestEntry { line: line_no, frames: base.join(frames), masks: masks.map(|m| base.join(m)), name });
    }
    if entries.is_empty() {
        return Err(ManifestError::Empty { path: path.to_path_buf() });
    }
    Ok(entries)
}

/// Shard `index` of `count` (0-based, as `SLURM_ARRAY_TASK_ID` and `JOB_COMPLETION_INDEX` are).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

/// A `--shard` that is not `I/N` with 0 <= I < N.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
#[error("shard {0:?}: expected I/N with 0 <= I < N, e.g. 0/4")]
pub struct ShardError(pub String);

impl FromStr for Shard {
    type Err = ShardError;

    /// `I/N` with 0 <= I < N.
    fn from_str(s: &str) -> Result<Shard, ShardError> {
        let bad = || ShardError(s.to_string());
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let (index, count) = (i.trim().parse().map_err(|_| bad())?, n.trim().parse().map_err(|_| bad())?);
        if index >= count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl Shard {
    /// This shard's clips.
    pub fn select(&self, entries: &[ManifestEntry]) -> Vec<ManifestEntry> {
        entries.iter().enumerate().filter(|(i, _)| i % self.count == self.index).map(|(_, e)| e.clone()).collect()
    }

    /// Where the shard's summary goes under `out`.
    pub fn summary_path(&self, out: &Path) -> PathBuf {
        out.join(self.summary_name())
    }

    fn summary_name(&self) -> String {
        format!("batch-shard-{}-of-{}.json", self.index, self.count)
    }

    /// Whether `name` is some shard's summary file name (so no clip may take it).
    pub fn is_summary_name(name: &str) -> bool {
        let numbers = name.strip_prefix("batch-shard-").and_then(|n| n.strip_suffix(".json")).and_then(|n| n.split_once("-of-"));
        let shard = numbers.and_then(|(i, n)| Some(Shard { index: i.parse().ok()?, count: n.parse().ok()? }));
        shard.is_some_and(|s| s.summary_name() == name)
    }
}

/// What became of one clip.
#[derive(Clone, Debug)]
pub enum ClipOutcome {
    /// Factorized and written; with the frames' notices (empty or whole-frame masks).
    Done { frames: usize, notices: Vec<String> },
    /// Its output was already finished.
    Skipped,
    /// Its error, as data: each front end words it (`Worded::render`).
    Failed(Arc<FactorError>),
}

#[derive(Clone, Debug, Serialize)]
pub struct ClipFailure {
    pub clip: String,
    pub line: usize,
    /// Written into the summary JSON in the words [`BatchSummary::write_json`] is given.
    #[serde(skip)]
    pub error: Arc<FactorError>,
}

/// The shard's throughput in the summary.
#[derive(Clone, Debug, Default, Serialize, PartialEq)]
pub struct ThroughputSummary {
    pub clips: usize,
    pub frames: usize,
    pub wall_s: f64,
    pub clips_per_hour: f64,
    pub frames_per_hour: f64,
    /// Busy seconds per stage (they overlap).
    pub decode_s: f64,
    pub inpaint_s: f64,
    pub write_s: f64,
}

impl From<&Throughput> for ThroughputSummary {
    fn from(t: &Throughput) -> Self {
        let wall_s = t.times.wall.as_secs_f64();
        let per_hour = |n: usize| if wall_s > 0.0 { n as f64 * 3600.0 / wall_s } else { 0.0 };
        ThroughputSummary {
            clips: t.clips,
            frames: t.frames,
            wall_s,
            clips_per_hour: per_hour(t.clips),
            frames_per_hour: per_hour(t.frames),
            decode_s: t.times.decode.as_secs_f64(),
            inpaint_s: t.times.inpaint.as_secs_f64(),
            write_s: t.times.write.as_secs_f64(),
        }
    }
}

#[derive(Clone, Debug, Default, Serialize)]
pub struct BatchSummary {
    pub inpainter: String,
    pub shard: String,
    pub done: Vec<String>,
    pub skipped: Vec<String>,
    pub failed: Vec<ClipFailure>,
    pub throughput: ThroughputSummary,
}

impl BatchSummary {
    /// The summary as JSON, each failure's error in `words`.
    pub fn write_json(&self, path: &Path, words: Words) -> Result<(), WriteError> {
        let mut value = serde_json::to_value(self).expect("summary serialises");
        for (failure, row) in self.failed.iter().zip(value["failed"].as_array_mut().expect("failed is a list")) {
            row["error"] = failure.error.render(words).into();
        }
        let json = serde_json::to_string_pretty(&value).expect("summary serialises");
        write_atomically(path, |tmp| Ok(std::fs::write(tmp, json + "\n")?))
    }
}

/// Factorizes `entries` (a shard's clips) into `out/<name>/` through one pipeline, skipping
/// finished ones; `on_clip(entry, outcome)` after each. Returns the summary and the throughput.
pub fn run_batch(
    factorizer: &mut Factorizer,
    entries: &[ManifestEntry],
    shard: Shard,
    out: &Path,
    opts: &PipelineOptions,
    on_clip: &mut dyn FnMut(&ManifestEntry, &ClipOutcome),
) -> (BatchSummary, Throughput) {
    let mut summary = BatchSummary { inpainter: factorizer.inpainter().describe(), shard: shard.to_string(), ..Default::default() };
    let (finished, todo): (Vec<&ManifestEntry>, Vec<&ManifestEntry>) = entries.iter().partition(|e| is_finished(&out.join(&e.name)));
    for entry in finished {
        summary.skipped.push(entry.name.clone());
        on_clip(entry, &ClipOutcome::Skipped);
    }
    if factorizer.full_frame {
        let throughput = run_whole_frames(factorizer, &todo, out, opts, &mut summary, on_clip);
        summary.throughput = ThroughputSummary::from(&throughput);
        return (summary, throughput);
    }
    let jobs: Vec<ClipJob> = todo.iter().map(|e| e.job(out)).collect();
    let throughput = run_pipeline(factorizer, &jobs, opts, &mut |_| {}, &mut |job, outcome| {
        let entry = todo[job];
        let outcome = match outcome {
            Ok(done) => {
                summary.done.push(entry.name.clone());
                ClipOutcome::Done { frames: done.frames, notices: done.notices.clone() }
            }
            Err(error) => {
                let error = Arc::new(error);
                summary.failed.push(ClipFailure { clip: entry.name.clone(), line: entry.line, error: error.clone() });
                ClipOutcome::Failed(error)
            }
        };
        on_clip(entry, &outcome);
    });
    summary.throughput = ThroughputSummary::from(&throughput);
    (summary, throughput)
}

/// Whole frames (`--full-frame`) hold a clip's frames at their own size, so they run clip by clip
/// from frame folders rather than streaming through the pipeline.
fn run_whole_frames(
    factorizer: &mut Factorizer,
    todo: &[&ManifestEntry],
    out: &Path,
    opts: &PipelineOptions,
    summary: &mut BatchSummary,
    on_clip: &mut dyn FnMut(&ManifestEntry, &ClipOutcome),
) -> Throughput {
    let started = Instant::now();
    let mut throughput = Throughput::default();
    for entry in todo {
        let outcome = match whole_frame_clip(factorizer, &entry.job(out), opts, &mut throughput.times) {
            Ok(done) => {
                summary.done.push(entry.name.clone());
                throughput.clips += 1;
                if let ClipOutcome::Done { frames, .. } = &done {
                    throughput.frames += frames;
                }
                done
            }
            Err(error) => {
                let error = Arc::new(error);
                summary.failed.push(ClipFailure { clip: entry.name.clone(), line: entry.line, error: error.clone() });
                ClipOutcome::Failed(error)
            }
        };
        on_clip(entry, &outcome);
    }
    throughput.times.wall = started.elapsed();
    throughput
}

/// Whole frames take no option of streamed videos: a video range or videos written.
fn whole_frame_options(range: &VideoRange, out_video: bool) -> Result<(), FactorError> {
    if out_video || *range != VideoRange::default() {
        return Err(FactorError::WholeFrameVideoOptions);
    }
    Ok(())
}

/// A clip whole frames can be read from: a frame folder.
fn whole_frame_input(entry: &ManifestEntry) -> Result<(), FactorError> {
    if !entry.frames.is_dir() {
        return Err(FactorError::WholeFramesFromFolders(entry.frames.display().to_string()));
    }
    Ok(())
}

/// What [`run_batch`] with a whole-frame factorizer (`--full-frame`) refuses clip by clip, checked
/// before any clip runs: the video options, and a video line (named `manifest:line`).
pub fn check_whole_frames(manifest: &Path, entries: &[ManifestEntry], range: &VideoRange, out_video: bool) -> Result<(), FactorError> {
    whole_frame_options(range, out_video)?;
    entries.iter().try_for_each(|e| {
        whole_frame_input(e)
            .map_err(|source| FactorError::Frame { name: format!("{}:{}", manifest.display(), e.line), source: Box::new(source) })
    })
}

fn whole_frame_clip(
    factorizer: &mut Factorizer,
    job: &ClipJob,
    opts: &PipelineOptions,
    times: &mut BusyTimes,
) -> Result<ClipOutcome, FactorError> {
    whole_frame_options(&opts.read.range, opts.out_video)?;
    let input = &job.input;
    if input.is_video() {
        return Err(FactorError::WholeFramesFromFolders(input.frames.display().to_string()));
    }
    job.files(false)?.extend(&opts.run_files).check()?;
    let stage = Instant::now();
    let clip = match &input.masks {
        Some(masks) => factorizer.load_clip(&input.frames, masks)?,
        None => factorizer.load_frames(&input.frames)?,
    };
    times.decode += stage.elapsed();
    let stage = Instant::now();
    let factored = factorizer.factorize_clip(&clip, opts.read.fps.unwrap_or(opts.read.folder_fps), &mut |_, _| {})?;
    times.inpaint += stage.elapsed();
    let stage = Instant::now();
    let notices = factored.iter().filter_map(|f| f.notice().map(|n| format!("{}: {n}", clip.names[f.target()]))).collect();
    let inpainter = factorizer.inpainter();
    write_factored(&job.out, &clip, &factored, inpainter.name(), &inpainter.describe())?;
    times.write += stage.elapsed();
    Ok(ClipOutcome::Done { frames: factored.len(), notices })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_parse_and_split_by_index() {
        assert_eq!("1/3".parse::<Shard>(), Ok(Shard { index: 1, count: 3 }));
        for bad in ["3/3", "1", "a/2", "0/0", "-1/2"] {
            assert!(bad.parse::<Shard>().is_err(), "{bad}");
        }
        let entries: Vec<ManifestEntry> =
            (0..7).map(|i| ManifestEntry { line: i + 1, frames: PathBuf::new(), masks: None, name: i.to_string() }).collect();
        let names = |s: &str| s.parse::<Shard>().unwrap().select(&entries).into_iter().map(|e| e.name).collect::<Vec<_>>();
        assert_eq!(names("1/3"), ["1", "4"]);
        assert_eq!(names("0/1").len(), 7);
    }

    #[test]
    fn manifest_lines_name_their_clips() {
        let dir = std::env::temp_dir().join(format!("vidm-manifest-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("clips.txt");
        std::fs::write(&path, "# clips\n\nP01/raw P01/masks\n/data/my clip/raw\t/data/my clip/masks\tmine\nv/a.mp4 v/a-masks.mp4\n")
            .unwrap();
        let entries = read_manifest(&path).unwrap();
        assert_eq!(
            entries[0],
            ManifestEntry { line: 3, frames: dir.join("P01/raw"), masks: Some(dir.join("P01/masks")), name: "P01_raw".into() }
        );
        assert_eq!(
            entries[2],
            ManifestEntry { line: 5, frames: dir.join("v/a.mp4"), masks: Some(dir.join("v/a-masks.mp4")), name: "v_a.mp4".into() }
        );
        assert_eq!((entries[1].frames.as_path(), entries[1].name.as_str()), (Path::new("/data/my clip/raw"), "mine"));
        std::fs::write(&path, "a b\nc d a_x\na b\n").unwrap();
        let e = read_manifest(&path).unwrap_err().to_string();
        assert!(e.contains("clips.txt:3") && e.contains("already used on line 1"), "{e}");
        std::fs::write(&path, "a b\nc d batch-shard-0-of-1.json\n").unwrap();
        let e = read_manifest(&path).unwrap_err().to_string();
        assert!(e.contains("clips.txt:2: clip name \"batch-shard-0-of-1.json\" is the name of a batch summary file"), "{e}");
        assert!(Shard::is_summary_name("batch-shard-3-of-12.json") && !Shard::is_summary_name("batch-shard-03-of-12.json"));
        std::fs::write(&path, "only-one-field\n").unwrap();
        assert!(read_manifest(&path).unwrap_err().to_string().contains("clips.txt:1: expected"));
        std::fs::write(&path, "P01/raw\nP02/raw second\nP03/raw P03/masks P03\n").unwrap();
        let e = read_frames_manifest(&path).unwrap_err().to_string();
        assert!(e.contains("clips.txt:3: expected `FRAMES [NAME]`"), "{e}");
        std::fs::write(&path, "P01/raw\nP02/raw second\n").unwrap();
        let entries = read_frames_manifest(&path).unwrap();
        assert_eq!((entries[0].masks.as_ref(), entries[0].name.as_str()), (None, "P01_raw"));
        assert_eq!((entries[1].frames.clone(), entries[1].name.as_str()), (dir.join("P02/raw"), "second"));
    }
}
