//! Camera sources behind one trait, and the thread that streams the newest frame.
//!
//! Sources: `sim` (the twin camera rendering the twin robot's true pose), `pattern`
//! (a cheap moving test pattern, for benchmarks), `folder:DIR` (replay of PNG/PGM/TIFF
//! files), `v4l:/dev/videoN` (cargo feature `v4l`) and `gige:ADDRESS` (GigE Vision through
//! Aravis, cargo feature `gige`; opened by address, never by a broadcast discovery).
//!
//! The capture thread publishes each frame into a `watch` channel: a client that is
//! still sending the previous frame simply gets the newest one next (the unsent one is
//! replaced, memory stays bounded).

use std::path::PathBuf;
use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};

use bytes::Bytes;
use tcpcal_protocol::frame::{FrameHeader, PixelFormat, encode_frame};
use tcpcal_protocol::image::{BacklightReport, CheckPurpose, LightSummary};
use tcpcal_vision::CameraResponse;
use tokio::sync::watch;

use crate::hub::BridgeClock;
use crate::twin::Twin;

pub mod backlight;
mod check_service;
pub mod feed;
mod folder;
#[cfg(feature = "gige")]
pub mod gige;
pub mod live;
pub mod response_arg;
pub mod settings;
mod sim;
#[cfg(feature = "v4l")]
mod v4l;

pub use check_service::backlight_answer;

/// Default frame rate of the paced sources (the reference camera's 25 fps).
pub const DEFAULT_FPS: f64 = 25.0;
/// Default binning of the frames sent to observers.
pub const DEFAULT_OBSERVER_BINNING: u8 = 2;

/// Why a camera cannot deliver.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CameraError {
    /// The source text is not one of the known kinds.
    #[error("unknown camera {0:?}: use sim, pattern, folder:DIR, v4l:/dev/videoN or gige:ADDRESS")]
    UnknownSource(String),
    /// This kind needs a cargo feature the bridge was built without.
    #[error("camera {0} needs tcpcal-bridge built with --features {1}")]
    NotBuilt(String, &'static str),
    /// The device or files cannot be opened or read.
    #[error("camera {source_name}: {message}")]
    Device {
        /// Which source.
        source_name: String,
        /// What happened and what to do.
        message: String,
    },
}

/// One mono8 image from a source.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Image {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Row-major mono8 pixels.
    pub pixels: Vec<u8>,
}

/// A camera. Opened and used on the capture thread only (GigE handles are not `Send`).
pub trait CameraSource {
    /// The source in words, e.g. `gige:127.0.0.1`.
    fn describe(&self) -> String;
    /// Image size in pixels.
    fn size(&self) -> (u32, u32);
    /// Nominal frame rate.
    fn fps(&self) -> f64;
    /// Blocks until the next image (paced sources sleep to keep their rate).
    fn grab(&mut self) -> Result<Image, CameraError>;
    /// The camera's settings, when they can be read and set (`None`: a source such as a
    /// folder or a V4L2 device whose exposure and gamma cannot be set from here).
    fn controls(&mut self) -> Option<&mut dyn settings::CameraControls> {
        None
    }
}

/// Which source to open, parsed from the command line.
#[derive(Debug, Clone, PartialEq)]
pub enum CameraSpec {
    /// The twin camera.
    Sim,
    /// A moving test pattern of the given size.
    Pattern {
        /// Width in pixels.
        width: u32,
        /// Height in pixels.
        height: u32,
    },
    /// Replay of the images in a folder.
    Folder(PathBuf),
    /// A V4L2 device.
    V4l(PathBuf),
    /// A GigE Vision camera at this address.
    Gige(String),
}

impl CameraSpec {
    /// Parses `sim`, `pattern[:WxH]`, `folder:DIR`, `v4l:/dev/videoN`, `gige:ADDRESS`.
    pub fn parse(text: &str) -> Result<Self, CameraError> {
        let (kind, arg) = text.split_once(':').unwrap_or((text, ""));
        match kind {
            "sim" if arg.is_empty() => Ok(CameraSpec::Sim),
            "pattern" => {
                if arg.is_empty() {
                    return Ok(CameraSpec::Pattern {
                        width: 2048,
                        height: 2048,
                    });
                }
                let (w, h) = arg
                    .split_once('x')
                    .ok_or_else(|| CameraError::UnknownSource(text.into()))?;
                match (w.parse(), h.parse()) {
                    (Ok(width), Ok(height))
                        if width > 0 && height > 0 && width <= 16384 && height <= 16384 =>
                    {
                        Ok(CameraSpec::Pattern { width, height })
                    }
                    _ => Err(CameraError::UnknownSource(text.into())),
                }
            }
            "folder" if !arg.is_empty() => Ok(CameraSpec::Folder(arg.into())),
            "v4l" if !arg.is_empty() => Ok(CameraSpec::V4l(arg.into())),
            "gige" if !arg.is_empty() => Ok(CameraSpec::Gige(arg.into())),
            _ => Err(CameraError::UnknownSource(text.into())),
        }
    }

    /// Opens the source (on the capture thread).
    pub fn open(
        &self,
        fps: f64,
        twin: Option<Arc<Twin>>,
    ) -> Result<Box<dyn CameraSource>, CameraError> {
        match self {
            CameraSpec::Sim => {
                let twin = twin.ok_or_else(|| CameraError::Device {
                    source_name: "sim".into(),
                    message: "the sim camera needs the twin robot (--robot sim); with a real robot use gige:, v4l: or folder:".into(),
                })?;
                Ok(Box::new(sim::SimCamera::new(twin, fps)))
            }
            CameraSpec::Pattern { width, height } => {
                Ok(Box::new(sim::Pattern::new(*width, *height, fps)))
            }
            CameraSpec::Folder(dir) => Ok(Box::new(folder::FolderCamera::open(dir, fps)?)),
            #[cfg(feature = "v4l")]
            CameraSpec::V4l(path) => Ok(Box::new(v4l::V4lCamera::open(path)?)),
            #[cfg(not(feature = "v4l"))]
            CameraSpec::V4l(path) => Err(CameraError::NotBuilt(
                format!("v4l:{}", path.display()),
                "v4l",
            )),
            #[cfg(feature = "gige")]
            CameraSpec::Gige(addr) => Ok(Box::new(gige::GigeCamera::open(addr, fps)?)),
            #[cfg(not(feature = "gige"))]
            CameraSpec::Gige(addr) => Err(CameraError::NotBuilt(format!("gige:{addr}"), "gige")),
        }
    }
}

/// A captured frame, encoded once for all clients (full and binned, raw or JPEG).
#[derive(Debug)]
pub struct FramePacket {
    /// The header of the full-resolution frame.
    pub header: FrameHeader,
    /// The full-resolution pixels (for the session log).
    pub pixels: Arc<Vec<u8>>,
    full: Bytes,
    binned: OnceLock<(FrameHeader, Vec<u8>)>,
    binned_message: OnceLock<Bytes>,
    jpeg: [OnceLock<Option<Bytes>>; live::QUALITY_LADDER.len()],
}

impl FramePacket {
    fn new(header: FrameHeader, pixels: Vec<u8>) -> Self {
        let full = Bytes::from(encode_frame(&header, &pixels));
        Self {
            header,
            pixels: Arc::new(pixels),
            full,
            binned: OnceLock::new(),
            binned_message: OnceLock::new(),
            jpeg: Default::default(),
        }
    }

    /// The frame at `binning` (computed once; the bridge has one observer binning).
    fn view(&self, binning: u8) -> (FrameHeader, &[u8]) {
        if binning <= 1 {
            return (self.header, &self.pixels);
        }
        let (header, px) = self
            .binned
            .get_or_init(|| bin(&self.header, &self.pixels, binning));
        (*header, px)
    }

    /// The binary message for a client: full resolution for `binning` 1, else each
    /// output pixel the mean of `binning` x `binning` sensor pixels (computed once).
    pub fn message(&self, binning: u8) -> Bytes {
        if binning <= 1 {
            return self.full.clone();
        }
        self.binned_message
            .get_or_init(|| {
                let (header, px) = self.view(binning);
                Bytes::from(encode_frame(&header, px))
            })
            .clone()
    }

    /// The frame at `binning` as a JPEG message at `step` of [`live::QUALITY_LADDER`]
    /// (encoded once per step for all observers; CPU work: call it off the runtime).
    /// `None` when the encoder refuses the image.
    pub fn jpeg_message(&self, binning: u8, step: usize) -> Option<Bytes> {
        let quality = *live::QUALITY_LADDER.get(step)?;
        self.jpeg[step]
            .get_or_init(|| {
                let (header, px) = self.view(binning);
                let jpeg = encode_jpeg(header.width, header.height, px, quality)?;
                let header = FrameHeader {
                    format: PixelFormat::Jpeg,
                    ..header
                };
                Some(Bytes::from(encode_frame(&header, &jpeg)))
            })
            .clone()
    }
}

/// A grayscale baseline JPEG of `pixels` (`None` when the encoder refuses the size).
pub fn encode_jpeg(width: u32, height: u32, pixels: &[u8], quality: u8) -> Option<Vec<u8>> {
    let (w, h) = (u16::try_from(width).ok()?, u16::try_from(height).ok()?);
    let mut out = Vec::with_capacity(pixels.len() / 8);
    jpeg_encoder::Encoder::new(&mut out, quality)
        .encode(pixels, w, h, jpeg_encoder::ColorType::Luma)
        .ok()?;
    Some(out)
}

/// Mean of n x n blocks (the partial blocks at the right and bottom edges are dropped).
pub fn bin(header: &FrameHeader, pixels: &[u8], n: u8) -> (FrameHeader, Vec<u8>) {
    let n = usize::from(n.max(1));
    let (w, h) = (header.width as usize, header.height as usize);
    let (bw, bh) = ((w / n).max(1), (h / n).max(1));
    let mut out = vec![0u8; bw * bh];
    let mut acc = vec![0u32; bw];
    for by in 0..bh {
        acc.iter_mut().for_each(|a| *a = 0);
        for y in by * n..((by + 1) * n).min(h) {
            let row = &pixels[y * w..(y + 1) * w];
            for (bx, a) in acc.iter_mut().enumerate() {
                let start = bx * n;
                let end = (start + n).min(w);
                *a += row[start..end].iter().map(|&p| u32::from(p)).sum::<u32>();
            }
        }
        let count = (n * n) as u32;
        for (o, a) in out[by * bw..(by + 1) * bw].iter_mut().zip(&acc) {
            *o = u8::try_from((a + count / 2) / count).unwrap_or(u8::MAX);
        }
    }
    let header = FrameHeader {
        width: bw as u32,
        height: bh as u32,
        binning: n as u8,
        ..*header
    };
    (header, out)
}

/// What clients need to know about the running camera.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraInfo {
    /// The source in words.
    pub source: String,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Nominal frame rate.
    pub fps: f64,
    /// Unix time (us) of frame timestamp 0.
    pub clock_origin_unix_us: u64,
}

/// A running capture thread: the newest frame and the source's description.
#[derive(Debug, Clone)]
pub struct CameraFeed {
    /// Always the newest frame (None before the first).
    pub frames: watch::Receiver<Option<Arc<FramePacket>>>,
    /// The source.
    pub info: CameraInfo,
    /// Requests to the capture thread (the only one that may touch the camera).
    commands: std::sync::mpsc::Sender<CameraCommand>,
    /// The camera's response as the integrator told it (`--camera-response`).
    told: Option<CameraResponse>,
    /// The light of the newest backlight check (the history keeps it beside the result
    /// of the run it came before).
    last_light: Arc<std::sync::Mutex<Option<LightSummary>>>,
}

/// A request the capture thread runs between two grabs.
enum CameraCommand {
    /// A backlight check; the report (or why the camera failed) goes to `reply`.
    Backlight {
        purpose: CheckPurpose,
        told: Option<CameraResponse>,
        reply: tokio::sync::oneshot::Sender<Result<BacklightReport, CameraError>>,
    },
}

impl std::fmt::Debug for CameraCommand {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CameraCommand::Backlight { purpose, .. } => write!(f, "Backlight({purpose:?})"),
        }
    }
}

impl CameraFeed {
    /// The feed with the camera's response told (`--camera-response`): the backlight check
    /// and the session log use it.
    pub fn with_response(mut self, told: Option<CameraResponse>) -> Self {
        self.told = told;
        self
    }

    /// The camera's response as told, if it was.
    pub fn told_response(&self) -> Option<&CameraResponse> {
        self.told.as_ref()
    }

    /// The light of the newest backlight check, if one ran.
    pub fn last_light(&self) -> Option<LightSummary> {
        self.last_light
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .clone()
    }

    /// Runs a backlight check on the capture thread (frames keep streaming meanwhile);
    /// its light is kept for the history.
    pub async fn backlight_check(
        &self,
        purpose: CheckPurpose,
    ) -> Result<BacklightReport, CameraError> {
        let (reply, answer) = tokio::sync::oneshot::channel();
        let gone = || CameraError::Device {
            source_name: self.info.source.clone(),
            message: "the capture thread is not running: restart the bridge".into(),
        };
        self.commands
            .send(CameraCommand::Backlight {
                purpose,
                told: self.told.clone(),
                reply,
            })
            .map_err(|_| gone())?;
        let report = answer.await.map_err(|_| gone())??;
        *self
            .last_light
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner) = Some(LightSummary::from(&report));
        Ok(report)
    }
}

/// Opens the source on its own thread and streams from it until the process ends.
/// Fails when the source cannot be opened.
/// Frames are stamped on `clock`, the clock the robot link reports the end of moves on.
pub fn start(
    spec: CameraSpec,
    fps: f64,
    twin: Option<Arc<Twin>>,
    clock: BridgeClock,
) -> Result<CameraFeed, CameraError> {
    let (tx, rx) = watch::channel(None);
    let (info_tx, info_rx) = std::sync::mpsc::channel();
    let (commands, command_rx) = std::sync::mpsc::channel();
    let origin_unix_us = clock.origin_unix_us();
    std::thread::Builder::new()
        .name("camera".into())
        .spawn(move || {
            let mut source = match spec.open(fps, twin) {
                Ok(s) => s,
                Err(e) => {
                    let _ = info_tx.send(Err(e));
                    return;
                }
            };
            let (width, height) = source.size();
            let _ = info_tx.send(Ok(CameraInfo {
                source: source.describe(),
                width,
                height,
                fps: source.fps(),
                clock_origin_unix_us: origin_unix_us,
            }));
            capture_loop(source.as_mut(), &tx, &command_rx, clock);
        })
        .map_err(|e| CameraError::Device {
            source_name: "camera thread".into(),
            message: e.to_string(),
        })?;
    let info = info_rx.recv().map_err(|_| CameraError::Device {
        source_name: "camera thread".into(),
        message: "the capture thread ended while opening the camera".into(),
    })??;
    Ok(CameraFeed {
        frames: rx,
        info,
        commands,
        told: None,
        last_light: Arc::default(),
    })
}

/// The session log's record of the camera in use: its source, size and the response
/// told (`null`: estimated from each image).
pub fn log_record(feed: &CameraFeed) -> serde_json::Value {
    serde_json::json!({
        "op": "camera",
        "source": feed.info.source,
        "width": feed.info.width,
        "height": feed.info.height,
        "fps": feed.info.fps,
        "camera_response": feed.told_response(),
    })
}

/// Pause after a failed grab before trying again.
const RETRY_AFTER_ERROR: Duration = Duration::from_millis(500);

fn capture_loop(
    source: &mut dyn CameraSource,
    tx: &watch::Sender<Option<Arc<FramePacket>>>,
    commands: &std::sync::mpsc::Receiver<CameraCommand>,
    clock: BridgeClock,
) {
    let mut frame_id = 0u64;
    let mut last_error = String::new();
    let mut publish = |img: Image, stamp_us: u64| {
        if img.pixels.len() != img.width as usize * img.height as usize {
            return;
        }
        frame_id += 1;
        let header = FrameHeader {
            frame_id,
            timestamp_us: stamp_us,
            width: img.width,
            height: img.height,
            format: PixelFormat::Mono8,
            binning: 1,
        };
        tx.send_replace(Some(Arc::new(FramePacket::new(header, img.pixels))));
    };
    loop {
        while let Ok(command) = commands.try_recv() {
            run_command(source, command, &mut publish, &clock);
        }
        // Stamped when the grab starts: no frame can show a scene from before its stamp
        // (the twin samples the robot pose then; a real camera exposes after it), which is
        // what the browser needs to tell frames taken after a move from stale ones.
        let grab_started_us = clock.now_us();
        match source.grab() {
            Ok(img) => {
                publish(img, grab_started_us);
                last_error.clear();
            }
            Err(e) => {
                let text = e.to_string();
                if text != last_error {
                    eprintln!("camera: {text}; retrying");
                    last_error = text;
                }
                std::thread::sleep(RETRY_AFTER_ERROR);
            }
        }
        if tx.is_closed() && tx.receiver_count() == 0 {
            // Nobody holds the feed any more (the bridge is shutting down).
            return;
        }
    }
}

/// Runs one command on the capture thread; the frames it grabs are published, each
/// stamped no later than its grab started (the end of the grab before it).
fn run_command(
    source: &mut dyn CameraSource,
    command: CameraCommand,
    publish: &mut dyn FnMut(Image, u64),
    clock: &BridgeClock,
) {
    match command {
        CameraCommand::Backlight {
            purpose,
            told,
            reply,
        } => {
            let mut stamp = clock.now_us();
            let mut seen = |img: &Image| {
                publish(img.clone(), stamp);
                stamp = clock.now_us();
            };
            let report = backlight::check(source, purpose, told.as_ref(), &mut seen);
            let _ = reply.send(report);
        }
    }
}

/// Sleeps until `next`, then advances it by one frame period (never drifting behind by
/// more than one period).
pub(crate) fn pace(next: &mut Instant, fps: f64) {
    let period = Duration::from_secs_f64(1.0 / fps.clamp(0.1, 1000.0));
    let now = Instant::now();
    if *next > now {
        std::thread::sleep(*next - now);
        *next += period;
    } else {
        *next = now + period;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_parse() {
        assert_eq!(CameraSpec::parse("sim"), Ok(CameraSpec::Sim));
        assert_eq!(
            CameraSpec::parse("pattern:64x32"),
            Ok(CameraSpec::Pattern {
                width: 64,
                height: 32
            })
        );
        assert_eq!(
            CameraSpec::parse("gige:127.0.0.1"),
            Ok(CameraSpec::Gige("127.0.0.1".into()))
        );
        assert!(CameraSpec::parse("folder:").is_err());
        assert!(CameraSpec::parse("webcam").is_err());
        assert!(CameraSpec::parse("pattern:0x5").is_err());
    }

    #[test]
    fn binning_averages_blocks() {
        let header = FrameHeader {
            frame_id: 1,
            timestamp_us: 0,
            width: 4,
            height: 2,
            format: PixelFormat::Mono8,
            binning: 1,
        };
        let px = [0, 2, 10, 20, 4, 6, 30, 40];
        let (h, out) = bin(&header, &px, 2);
        assert_eq!((h.width, h.height, h.binning), (2, 1, 2));
        assert_eq!(out, vec![3, 25]);
    }
}
