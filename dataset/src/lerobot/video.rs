//! Video cameras through the system's `ffmpeg`: [`VideoWriter`] encodes an export's frames
//! (`dataset export --format lerobot --video av1|h264`), as LeRobot's own writer does (AV1 by
//! SVT-AV1, yuv420p, a keyframe every 2 frames, CRF 30; or H.264 by x264 at CRF 23).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};

use crate::error::{DatasetError, Result};

/// The codec of an export's video cameras.
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VideoCodec {
    /// AV1 (SVT-AV1), LeRobot's default.
    Av1,
    /// H.264 (x264): decodes everywhere.
    H264,
}

impl VideoCodec {
    /// The name `info.json` records (`video.codec`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Av1 => "av1",
            Self::H264 => "h264",
        }
    }

    fn encoder_args(self) -> &'static [&'static str] {
        match self {
            Self::Av1 => &["-c:v", "libsvtav1", "-g", "2", "-crf", "30", "-preset", "8"],
            Self::H264 => &[
                "-c:v", "libx264", "-g", "2", "-crf", "23", "-preset", "medium",
            ],
        }
    }
}

/// One camera's MP4 file, fed raw RGB frames on an `ffmpeg` process's stdin.
pub struct VideoWriter {
    path: PathBuf,
    log: PathBuf,
    child: Child,
    stdin: Option<ChildStdin>,
    frame_len: usize,
}

impl VideoWriter {
    /// Starts encoding `[height, width]` RGB frames at `fps` into `path` (its parent must exist);
    /// `ffmpeg`'s messages go to `log`.
    pub fn start(
        path: &Path,
        log: &Path,
        codec: VideoCodec,
        [height, width]: [u32; 2],
        fps: u32,
    ) -> Result<Self> {
        let log_file = std::fs::File::create(log).map_err(|e| DatasetError::io(log, e))?;
        let mut child = Command::new("ffmpeg")
            .args([
                "-v", "error", "-nostdin", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24",
            ])
            .args([
                "-s",
                &format!("{width}x{height}"),
                "-r",
                &fps.to_string(),
                "-i",
                "-",
            ])
            .args(codec.encoder_args())
            .args(["-pix_fmt", "yuv420p", "-f", "mp4"])
            .arg(path)
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::from(log_file))
            .spawn()
            .map_err(|e| {
                DatasetError::io(
                    path,
                    std::io::Error::new(
                        e.kind(),
                        format!("cannot run ffmpeg (needed for --video; install it): {e}"),
                    ),
                )
            })?;
        let stdin = child.stdin.take();
        Ok(Self {
            path: path.to_path_buf(),
            log: log.to_path_buf(),
            child,
            stdin,
            frame_len: crate::image::rgb_len(width, height),
        })
    }

    /// Appends one `[height, width, 3]` frame.
    pub fn push(&mut self, rgb: &[u8]) -> Result<()> {
        if rgb.len() != self.frame_len {
            return Err(DatasetError::invalid(
                self.path.display().to_string(),
                format!(
                    "a frame of {} bytes, expected {}",
                    rgb.len(),
                    self.frame_len
                ),
            ));
        }
        let stdin = self.stdin.as_mut().expect("open until finish");
        if let Err(e) = stdin.write_all(rgb) {
            return Err(self.failed(&format!("writing a frame: {e}")));
        }
        Ok(())
    }

    /// Closes the stream and waits for `ffmpeg` to write the file.
    pub fn finish(mut self) -> Result<()> {
        drop(self.stdin.take());
        let status = self
            .child
            .wait()
            .map_err(|e| DatasetError::io(&self.path, e))?;
        if !status.success() {
            return Err(self.failed(&format!("ffmpeg exited with {status}")));
        }
        std::fs::remove_file(&self.log).map_err(|e| DatasetError::io(&self.log, e))
    }

    fn failed(&self, what: &str) -> DatasetError {
        let said = std::fs::read_to_string(&self.log).unwrap_or_default();
        DatasetError::Image {
            location: self.path.display().to_string(),
            message: format!("{what}: {}", said.trim()),
        }
    }
}
