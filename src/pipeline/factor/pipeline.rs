//! Clips factorized as a bounded pipeline: a decode thread reads and prepares frames ahead (frame
//! folders or videos), the calling thread runs the one inpainter on them for every clip (its
//! engine loaded and its programs recorded once), and a writer thread writes the outputs behind.
//! The channels between them are bounded, so each stage works while the others do and memory stays
//! a few frames per stage, whatever the clips' lengths.

use crate::pipeline::clip::{list_images, paired_files, stem, FRAME, FRAME_EXTENSIONS, MASK};
use crate::pipeline::factor::export::{self, factor_grid, write_frame, write_points, VIDEO_FILES};
use crate::pipeline::factor::settings::DEFAULT_FPS;
use crate::pipeline::factor::source::{segmenter_masks, video_frame_name, ClipInput, FrameSource, MaskMaker, ReadOptions};
use crate::pipeline::factor::window::{Window, TARGETS_PER_CALL};
use crate::pipeline::factor::{FactorError, Factored, Factorizer};
use crate::pipeline::image::{Point, Rgb8};
use crate::pipeline::preprocess::PreparedFrame;
use crate::pipeline::run_files::RunFiles;
use crate::pipeline::video::{VideoRange, VideoWriter};
use crate::setting::Setting;
use std::path::PathBuf;
use std::sync::mpsc::{channel, sync_channel, Receiver, Sender, SyncSender};
use std::time::{Duration, Instant};

/// Frames the decode stage may be ahead of the inpainter (besides the window's).
const DECODE_AHEAD: usize = 2 * TARGETS_PER_CALL;
/// Batches of results the writer may be behind.
const WRITE_BEHIND: usize = 2;

/// A clip to factorize into `out`.
#[derive(Clone, Debug)]
pub struct ClipJob {
    pub name: String,
    pub input: ClipInput,
    pub out: PathBuf,
}

impl ClipJob {
    /// The clip's input files and the files its output folder will receive (see [`RunFiles`]).
    /// A video's frames are named by their index ([`video_frame_name`]): at most one per mask of a
    /// mask folder, and the first stands for them all when no input could be a frame's output.
    pub fn files(&self, out_video: bool) -> Result<RunFiles, FactorError> {
        let (input, mut files) = (&self.input, RunFiles::new());
        let names: Vec<String> = match (&input.masks, input.is_video()) {
            (Some(masks), false) => {
                let pairs = paired_files(&input.frames, masks)?;
                pairs.iter().for_each(|(f, m)| _ = files.input(FRAME, f).input(MASK, m));
                pairs.iter().map(|(f, _)| stem(f)).collect()
            }
            (None, false) => {
                let frames = list_images(&input.frames, FRAME_EXTENSIONS)?;
                files.inputs(FRAME, &frames);
                frames.iter().map(|f| stem(f)).collect()
            }
            (masks, true) => {
                files.input(Setting::Video, &input.frames);
                let mask_files = match masks {
                    Some(dir) if dir.is_dir() => list_images(dir, &["png"])?,
                    Some(video) => {
                        files.input("masks video", video);
                        Vec::new()
                    }
                    None => Vec::new(),
                };
                let frames = mask_files.len();
                files.inputs(MASK, mask_files);
                (0..frames.max(1)).map(video_frame_name).collect()
            }
        };
        export::outputs(&mut files, &self.out, &names, out_video);
        Ok(files)
    }
}

#[derive(Clone, Debug)]
pub struct PipelineOptions {
    pub read: ReadOptions,
    /// Also write `env.mp4` and `grid.mp4` beside the PNG folders.
    pub out_video: bool,
    /// The whole run's own files (the weights, a manifest, the batch's summary): checked with each
    /// clip's [`ClipJob::files`] before the clip is read.
    pub run_files: RunFiles,
}

impl PipelineOptions {
    /// What `factorizer` reads and writes: frames at its size and dilation, `range` of each video,
    /// `fps` in place of a clip's own (a frame folder's is [`DEFAULT_FPS`] without it); the range
    /// and fps checked before any clip.
    pub fn of(
        factorizer: &Factorizer,
        range: VideoRange,
        fps: Option<f64>,
        out_video: bool,
        run_files: RunFiles,
    ) -> Result<PipelineOptions, FactorError> {
        range.check().map_err(|e| FactorError::Video(Box::new(e)))?;
        fps.map(crate::limits::fps).transpose()?;
        let (size, dilation) = (factorizer.inpainter().image_size(), factorizer.dilation);
        Ok(PipelineOptions { read: ReadOptions { range, fps, folder_fps: DEFAULT_FPS, size, dilation }, out_video, run_files })
    }
}

/// A clip factorized and written.
#[derive(Clone, Debug, PartialEq)]
pub struct ClipDone {
    pub frames: usize,
    pub fps: f64,
    /// The frames' notices (empty or whole-frame masks), each naming its frame.
    pub notices: Vec<String>,
    pub videos: Vec<PathBuf>,
}

/// Busy time per stage (they overlap: the sum may exceed the wall time).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BusyTimes {
    /// Reading and decoding frames and masks, pre-processing them.
    pub decode: Duration,
    /// The inpainter's calls (for VIDM, the engine's report splits them further).
    pub inpaint: Duration,
    /// Grids, PNGs, videos and points.csv.
    pub write: Duration,
    pub wall: Duration,
}

/// What a pipeline run did, for the clips-and-frames-per-hour line.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Throughput {
    /// Clips done (failed ones not counted).
    pub clips: usize,
    /// Frames factorized in them.
    pub frames: usize,
    pub times: BusyTimes,
}

impl std::fmt::Display for Throughput {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let t = &self.times;
        let wall = t.wall.as_secs_f64().max(1e-9);
        let per_hour = |n: usize| n as f64 * 3600.0 / wall;
        writeln!(
            f,
            "throughput: {} clips, {} frames in {wall:.2} s: {:.0} clips/h, {:.0} frames/h",
            self.clips,
            self.frames,
            per_hour(self.clips),
            per_hour(self.frames)
        )?;
        let share = |d: Duration| format!("{:.2} s ({:.0}%)", d.as_secs_f64(), 100.0 * d.as_secs_f64() / wall);
        writeln!(
            f,
            "stage busy time (share of the wall time; stages overlap): decode/prepare {}, inpaint {}, write {}",
            share(t.decode),
            share(t.inpaint),
            share(t.write)
        )
    }
}

enum Decoded {
    Start { fps: f64 },
    Frame { name: String, frame: PreparedFrame },
    End,
    Failed(FactorError),
}

enum ToWrite {
    Start { job: usize, fps: f64 },
    Frames { names: Vec<String>, factored: Vec<Factored> },
    End,
    Failed { job: usize, error: FactorError },
}

/// The decode stage: every job's frames in order, each clip opened by [`FrameSource`].
/// A clip whose files overlap ([`ClipJob::files`] with the run's) fails before it is read.
fn decode_stage(
    jobs: &[ClipJob],
    opts: &PipelineOptions,
    mut segment: Option<&mut MaskMaker<'_>>,
    tx: SyncSender<(usize, Decoded)>,
) -> Duration {
    let mut busy = Duration::ZERO;
    for (job, clip) in jobs.iter().enumerate() {
        let started = Instant::now();
        let checked = clip.files(opts.out_video).and_then(|mut files| Ok(files.extend(&opts.run_files).check()?));
        let opened = checked.and_then(|()| FrameSource::open(&clip.input, &opts.read, segment.is_some()));
        busy += started.elapsed();
        let mut source = match opened {
            Ok(source) => source,
            Err(e) => {
                if tx.send((job, Decoded::Failed(e))).is_err() {
                    return busy;
                }
                continue;
            }
        };
        if tx.send((job, Decoded::Start { fps: source.fps })).is_err() {
            return busy;
        }
        loop {
            let started = Instant::now();
            let next = source.next(segment.as_deref_mut());
            busy += started.elapsed();
            let (message, last) = match next {
                Ok(Some((name, frame))) => (Decoded::Frame { name, frame }, false),
                Ok(None) => (Decoded::End, true),
                Err(e) => (Decoded::Failed(e), true),
            };
            if tx.send((job, message)).is_err() {
                return busy;
            }
            if last {
                break;
            }
        }
    }
    busy
}

/// One clip being written.
struct ClipOutput {
    job: usize,
    fps: f64,
    names: Vec<String>,
    rows: Vec<(Vec<usize>, Option<Point>)>,
    notices: Vec<String>,
    /// env.mp4 and grid.mp4, opened at the first frame.
    videos: Option<[VideoWriter; 2]>,
    error: Option<FactorError>,
}

struct Writer<'a> {
    jobs: &'a [ClipJob],
    out_video: bool,
    inpainter: String,
    description: String,
}

impl Writer<'_> {
    fn frames(&self, clip: &mut ClipOutput, factored: &[Factored]) -> Result<(), FactorError> {
        let out = &self.jobs[clip.job].out;
        let video = |e| FactorError::Video(Box::new(e));
        for f in factored {
            let name = &clip.names[f.target()];
            let grid = factor_grid(f, name, &self.description);
            write_frame(out, name, f, &grid, &self.description)?;
            if self.out_video {
                if clip.videos.is_none() {
                    let open = |file: &str, img: &Rgb8| VideoWriter::create(&out.join(file), img.width, img.height, clip.fps);
                    let [env, grid_video] = VIDEO_FILES;
                    clip.videos = Some([open(env, &f.env).map_err(video)?, open(grid_video, &grid).map_err(video)?]);
                }
                let [env, grid_video] = clip.videos.as_mut().expect("opened above");
                env.write(&f.env).map_err(video)?;
                grid_video.write(&grid).map_err(video)?;
            }
            clip.rows.push((f.order.clone(), f.point));
            if let Some(n) = f.notice() {
                clip.notices.push(format!("{name}: {n}"));
            }
        }
        Ok(())
    }

    fn finish(&self, clip: ClipOutput) -> Result<ClipDone, FactorError> {
        if let Some(e) = clip.error {
            return Err(e);
        }
        let mut videos = Vec::new();
        for v in clip.videos.into_iter().flatten() {
            videos.push(v.finish().map_err(|e| FactorError::Video(Box::new(e)))?);
        }
        let out = &self.jobs[clip.job].out;
        write_points(out, &clip.names, clip.rows.iter().map(|(o, p)| (o.as_slice(), *p)), &self.inpainter)?;
        Ok(ClipDone { frames: clip.rows.len(), fps: clip.fps, notices: clip.notices, videos })
    }

    /// The write stage: outcomes go to `done` as each clip ends.
    fn run(&self, rx: Receiver<ToWrite>, done: Sender<(usize, Result<ClipDone, FactorError>)>) -> Duration {
        let mut busy = Duration::ZERO;
        let mut clip: Option<ClipOutput> = None;
        for message in rx {
            let started = Instant::now();
            match message {
                ToWrite::Start { job, fps } => {
                    clip =
                        Some(ClipOutput { job, fps, names: Vec::new(), rows: Vec::new(), notices: Vec::new(), videos: None, error: None })
                }
                ToWrite::Frames { names, factored } => {
                    if let Some(c) = clip.as_mut().filter(|c| c.error.is_none()) {
                        c.names.extend(names);
                        if let Err(e) = self.frames(c, &factored) {
                            c.error = Some(e);
                        }
                    }
                }
                ToWrite::End => {
                    if let Some(c) = clip.take() {
                        let job = c.job;
                        let _ = done.send((job, self.finish(c)));
                    }
                }
                ToWrite::Failed { job, error } => {
                    clip = None;
                    let _ = done.send((job, Err(error)));
                }
            }
            busy += started.elapsed();
        }
        busy
    }
}

/// The clip the inpainter works on.
struct Current {
    job: usize,
    window: Window,
    names: Vec<String>,
    /// Names already sent to the writer.
    sent: usize,
    failed: bool,
}

/// Factorizes `jobs` in order through the pipeline (cropped frames: a whole-frame factorizer's
/// clips fail by name, unread); the factorizer's segmenter, if it has one,
/// makes the masks of clips given none (on the decode thread, its time in the report's segment
/// stage). `on_frames(total)` after each inpainter call, `on_clip(job, outcome)` as each clip is
/// written or fails (a failure is its message, naming the file).
pub fn run_pipeline(
    factorizer: &mut Factorizer,
    jobs: &[ClipJob],
    opts: &PipelineOptions,
    on_frames: &mut dyn FnMut(usize),
    on_clip: &mut dyn FnMut(usize, Result<ClipDone, FactorError>),
) -> Throughput {
    if factorizer.full_frame {
        for (job, clip) in jobs.iter().enumerate() {
            on_clip(job, Err(FactorError::PipelineFullFrame(clip.input.frames.display().to_string())));
        }
        return Throughput::default();
    }
    let started = Instant::now();
    let mut segmenter = factorizer.segmenter.take();
    let mut segmented = (0, Duration::ZERO);
    let mut masks_of = segmenter.as_mut().map(|s| segmenter_masks(s, &mut segmented));
    let segment: Option<&mut MaskMaker<'_>> = masks_of.as_mut().map(|m| m as _);
    let writer = Writer {
        jobs,
        out_video: opts.out_video,
        inpainter: factorizer.inpainter().name().to_string(),
        description: factorizer.inpainter().describe(),
    };
    let per_sample = factorizer.frames_per_sample();
    let (decoded_tx, decoded_rx) = sync_channel(DECODE_AHEAD);
    let (write_tx, write_rx) = sync_channel(WRITE_BEHIND);
    let (done_tx, done_rx) = channel();
    let mut throughput = Throughput::default();
    let mut report = |job: usize, outcome: Result<ClipDone, FactorError>| {
        if let Ok(done) = &outcome {
            throughput.clips += 1;
            throughput.frames += done.frames;
        }
        on_clip(job, outcome);
    };
    let (decode, write, inpaint) = std::thread::scope(|scope| {
        let decoder = scope.spawn(|| decode_stage(jobs, opts, segment, decoded_tx));
        let writing = scope.spawn(|| writer.run(write_rx, done_tx));
        let mut inpaint = Duration::ZERO;
        let mut frames_done = 0;
        let mut current: Option<Current> = None;
        for (job, message) in decoded_rx {
            let send = |m: ToWrite| write_tx.send(m).is_ok();
            let fail = |c: &mut Current, e: FactorError| {
                c.failed = true;
                send(ToWrite::Failed { job: c.job, error: e });
            };
            match message {
                Decoded::Start { fps } => match Window::new(per_sample, fps) {
                    Ok(window) => {
                        current = Some(Current { job, window, names: Vec::new(), sent: 0, failed: false });
                        send(ToWrite::Start { job, fps });
                    }
                    Err(e) => {
                        current = None;
                        send(ToWrite::Failed { job, error: e });
                    }
                },
                Decoded::Failed(e) => match current.as_mut().filter(|c| c.job == job) {
                    Some(c) if c.failed => {}
                    Some(c) => fail(c, e),
                    None => {
                        send(ToWrite::Failed { job, error: e });
                    }
                },
                message @ (Decoded::Frame { .. } | Decoded::End) => {
                    let Some(c) = current.as_mut().filter(|c| c.job == job && !c.failed) else { continue };
                    let last = matches!(message, Decoded::End);
                    if let Decoded::Frame { name, frame } = message {
                        c.names.push(name);
                        c.window.push(frame);
                    }
                    if last && c.window.seen() < per_sample {
                        let e = FactorError::TooFewFrames {
                            place: jobs[job].input.frames.display().to_string(),
                            count: c.window.seen(),
                            frames: c.names.join(", "),
                            need: per_sample,
                        };
                        fail(c, e);
                        continue;
                    }
                    if last || c.window.ready() {
                        let call = Instant::now();
                        let result = c.window.factorize(factorizer, last);
                        inpaint += call.elapsed();
                        match result {
                            Ok(factored) => {
                                frames_done += factored.len();
                                on_frames(frames_done);
                                let names = c.names[c.sent..].to_vec();
                                c.sent = c.names.len();
                                send(ToWrite::Frames { names, factored });
                                if last {
                                    send(ToWrite::End);
                                }
                            }
                            Err(e) => fail(c, e),
                        }
                    }
                }
            }
            while let Ok((job, outcome)) = done_rx.try_recv() {
                report(job, outcome);
            }
        }
        drop(write_tx);
        for (job, outcome) in done_rx.iter() {
            report(job, outcome);
        }
        (decoder.join().expect("the decode stage does not panic"), writing.join().expect("the write stage does not panic"), inpaint)
    });
    drop(masks_of);
    factorizer.segmenter = segmenter;
    factorizer.segmented.0 += segmented.0;
    factorizer.segmented.1 += segmented.1;
    throughput.times = BusyTimes { decode, inpaint, write, wall: started.elapsed() };
    throughput
}
