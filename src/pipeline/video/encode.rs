//! Frames to an H.264 MP4: raw RGB piped into `ffmpeg`, encoded by libx264 (yuv420p, CRF 18, the
//! index at the front so players start at once), written to a temporary name and renamed when the
//! last frame is in, so a failed or interrupted run leaves no half-written video.

use super::{ffmpeg_file, log_text, summarise, VideoError};
use crate::pipeline::image::Rgb8;
use crate::pipeline::output::PendingFile;
use ffmpeg_sidecar::child::FfmpegChild;
use ffmpeg_sidecar::command::FfmpegCommand;
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::ChildStdin;
use std::thread::JoinHandle;

pub struct VideoWriter {
    path: PathBuf,
    /// Taken by `finish`.
    file: Option<PendingFile>,
    child: FfmpegChild,
    stdin: Option<ChildStdin>,
    /// Drains ffmpeg's log (so it never blocks on a full pipe), keeping the error lines.
    log: Option<JoinHandle<Vec<String>>>,
    width: usize,
    height: usize,
    frames: usize,
}

impl VideoWriter {
    /// A video at `path` of `width` x `height` frames at `fps` (odd sizes are padded by a black
    /// row or column: yuv420p needs even ones).
    pub fn create(path: &Path, width: usize, height: usize, fps: f64) -> Result<VideoWriter, VideoError> {
        let file = PendingFile::begin(path)?;
        let output = ffmpeg_file(file.temporary())?;
        let mut command = FfmpegCommand::new();
        command
            .hide_banner()
            .args(["-nostats", "-f", "rawvideo", "-pix_fmt", "rgb24", "-video_size", &format!("{width}x{height}")])
            .args(["-framerate", &fps.to_string()])
            .input("-")
            .args(["-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-c:v", "libx264", "-preset", "fast", "-crf", "18", "-pix_fmt", "yuv420p"])
            .args(["-movflags", "+faststart", "-f", "mp4", "-y"])
            .output(output);
        let file = Some(file);
        let mut child = command.spawn().map_err(|source| VideoError::NoFfmpeg { path: path.to_path_buf(), source })?;
        let stdin = child.take_stdin();
        let log = child.take_stderr().map(|stderr| {
            std::thread::spawn(move || {
                let lines = BufReader::new(stderr).lines().map_while(Result::ok);
                lines.filter(|l| l.contains("[error]") || l.contains("[fatal]")).map(|l| log_text(&l)).collect()
            })
        });
        Ok(VideoWriter { path: path.to_path_buf(), file, child, stdin, log, width, height, frames: 0 })
    }

    /// Appends a frame of the video's size.
    pub fn write(&mut self, frame: &Rgb8) -> Result<(), VideoError> {
        if (frame.width, frame.height) != (self.width, self.height) {
            let message = format!("frame {} is {}x{}, the video {}x{}", self.frames, frame.width, frame.height, self.width, self.height);
            return Err(VideoError::Encode { path: self.path.clone(), message });
        }
        let stdin = self.stdin.as_mut().expect("stdin is open until finish");
        if let Err(e) = stdin.write_all(&frame.data) {
            self.stdin = None;
            let _ = self.child.wait();
            let errors = self.log.take().and_then(|l| l.join().ok()).unwrap_or_default();
            let message = if errors.is_empty() { e.to_string() } else { summarise(&errors) };
            return Err(VideoError::Encode { path: self.path.clone(), message });
        }
        self.frames += 1;
        Ok(())
    }

    /// Frames written so far.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// Ends the video and renames it into place.
    pub fn finish(mut self) -> Result<PathBuf, VideoError> {
        self.stdin = None;
        let status = self.child.wait().map_err(|e| VideoError::Encode { path: self.path.clone(), message: e.to_string() })?;
        let errors = self.log.take().and_then(|l| l.join().ok()).unwrap_or_default();
        if !status.success() || !errors.is_empty() {
            let message = if errors.is_empty() { format!("ffmpeg exited with {status}") } else { summarise(&errors) };
            return Err(VideoError::Encode { path: self.path.clone(), message });
        }
        self.file.take().expect("finish runs once").commit()?;
        Ok(self.path.clone())
    }
}

impl Drop for VideoWriter {
    /// An unfinished video is abandoned: the encoder stopped, its temporary removed.
    fn drop(&mut self) {
        if self.stdin.take().is_some() {
            let _ = self.child.kill();
        }
        let _ = self.child.wait();
    }
}
