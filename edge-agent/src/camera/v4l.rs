//! Video4Linux2 camera source built on the pure-Rust `linuxvideo` crate.
//!
//! Opens a capture device, negotiates one of the raw formats YUYV, RGB3 or GREY (or MJPG,
//! decoded with `image`), streams through memory-mapped buffers and converts every frame to
//! the [`PixelFormat`] the agent asked for. Linux only.
#![cfg(target_os = "linux")]

use std::io;
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use linuxvideo::controls::Cid;
use linuxvideo::format::{FrameSizes, PixFormat, PixelFormat as FourCc};
use linuxvideo::stream::ReadStream;
use linuxvideo::{BufType, CapabilityFlags, Device, Fract, VideoCaptureDevice};
use rustix::event::{PollFd, PollFlags, Timespec, poll};
use rustix::io::Errno;

use super::{Camera, CameraError, CapturedFrame, PixelFormat};

/// Size of one step of the V4L2 `EXPOSURE_ABSOLUTE` control, in microseconds.
const EXPOSURE_STEP_US: u32 = 100;
/// Value of the `EXPOSURE_AUTO` menu control that selects manual exposure.
const EXPOSURE_MANUAL: i32 = 1;
/// Wait for a frame before the device is declared stalled: 3 s, over 2 frames at the
/// slowest allowed 1 fps plus the longest allowed 0.1 s exposure.
const FRAME_TIMEOUT: Timespec = Timespec {
    tv_sec: 3,
    tv_nsec: 0,
};

/// What the agent wants from one V4L2 capture device.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct V4lConfig {
    /// Device node, e.g. `/dev/video0`.
    pub device: PathBuf,
    /// Frame width in pixels, 16..=4096.
    pub width: u32,
    /// Frame height in pixels, 16..=4096.
    pub height: u32,
    /// Pixel layout of the delivered frames.
    pub format: PixelFormat,
    /// Frame rate in frames per second, 1..=240; `None` keeps the driver's default.
    pub fps: Option<u32>,
    /// Manual exposure time in microseconds, 1..=100_000; `None` keeps auto exposure.
    pub exposure_us: Option<u32>,
}

impl V4lConfig {
    /// Checks every field's range; the error names the first bad field and its value.
    pub fn validate(&self) -> Result<(), CameraError> {
        let fields = [
            ("width", Some(self.width), 16, 4096),
            ("height", Some(self.height), 16, 4096),
            ("fps", self.fps, 1, 240),
            ("exposure_us", self.exposure_us, 1, 100_000),
        ];
        for (field, value, lo, hi) in fields {
            if let Some(v) = value.filter(|v| !(lo..=hi).contains(v)) {
                let reason = format!("config field `{field}` = {v} is outside {lo}..={hi}");
                return Err(inconsistent(&self.device, reason));
            }
        }
        Ok(())
    }
}

/// Driver pixel formats this module can convert from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Source {
    /// Packed 4:2:2 `Y0 U Y1 V`, BT.601 limited range.
    Yuyv,
    /// Packed `R G B`, 3 bytes per pixel.
    Rgb24,
    /// 8-bit luma, 1 byte per pixel.
    Grey,
    /// Motion JPEG, one JPEG image per buffer.
    Mjpeg,
}

impl Source {
    /// The V4L2 fourcc and the bytes per pixel (0 for compressed MJPG).
    fn layout(self) -> (FourCc, usize) {
        match self {
            Source::Yuyv => (FourCc::YUYV, 2),
            Source::Rgb24 => (FourCc::RGB3, 3),
            Source::Grey => (FourCc::from_fourcc(*b"GREY"), 1),
            Source::Mjpeg => (FourCc::MJPG, 0),
        }
    }

    /// Formats to try for `want`, best (cheapest, lossless) first.
    fn preference(want: PixelFormat) -> [Source; 4] {
        match want {
            PixelFormat::Rgb8 => [Source::Rgb24, Source::Yuyv, Source::Mjpeg, Source::Grey],
            PixelFormat::Gray8 => [Source::Grey, Source::Yuyv, Source::Rgb24, Source::Mjpeg],
        }
    }
}

/// A running memory-mapped stream and what is needed to decode its buffers.
struct Stream {
    /// The streaming device; dropping it stops streaming and unmaps the buffers.
    stream: ReadStream,
    /// Negotiated driver format.
    source: Source,
    /// Bytes from one row to the next in the driver's buffer (0 for MJPG).
    stride: usize,
}

/// A V4L2 camera; reopens the device on the next [`Camera::capture`] after any device error.
pub struct V4lCamera {
    /// Validated configuration.
    config: V4lConfig,
    /// The open stream, `None` after a device error until it is reopened.
    stream: Option<Stream>,
}

impl V4lCamera {
    /// Validates `config`, opens the device and starts streaming.
    pub fn open(config: V4lConfig) -> Result<Self, CameraError> {
        config.validate()?;
        let stream = Some(start(&config)?);
        Ok(Self { config, stream })
    }
}

impl Camera for V4lCamera {
    /// Waits for the next fresh frame (stale queued frames are dropped first).
    ///
    /// `capture_time_s` is the UNIX time at which the buffer was dequeued: `linuxvideo` 0.3
    /// does not expose the kernel buffer timestamp, so it is late by the readout and transfer
    /// time plus half the exposure. `Ok(None)` means the driver delivered an unusable frame
    /// (error flag, truncated or undecodable payload).
    fn capture(&mut self) -> Result<Option<CapturedFrame>, CameraError> {
        let stream = match &mut self.stream {
            Some(stream) => stream,
            None => self.stream.insert(start(&self.config)?),
        };
        let result = stream.next_frame(&self.config);
        if result.is_err() {
            self.stream = None;
        }
        result.map_err(|e| unreadable(&self.config.device, format!("capture failed: {e}")))
    }
}

impl Stream {
    /// Drops stale frames, waits for a new one and converts it.
    fn next_frame(&mut self, config: &V4lConfig) -> io::Result<Option<CapturedFrame>> {
        while !self.stream.will_block()? {
            self.stream.dequeue(|_| Ok(()))?;
        }
        self.wait_readable()?;
        let capture_time_s = unix_now_s();
        let (source, stride) = (self.source, self.stride);
        let data = self.stream.dequeue(|buf| {
            let dev = config.device.display();
            if buf.is_error() {
                tracing::warn!(device = %dev, "driver flagged the frame as corrupt");
                return Ok(None);
            }
            let data = convert(source, config, &buf, stride);
            Ok(data
                .map_err(|e| tracing::warn!(device = %dev, "frame dropped: {e}"))
                .ok())
        })?;
        Ok(data.map(|data| CapturedFrame {
            width: config.width,
            height: config.height,
            format: config.format,
            data,
            capture_time_s,
        }))
    }

    /// Blocks until a buffer is ready; fails with `TimedOut` after [`FRAME_TIMEOUT`].
    fn wait_readable(&self) -> io::Result<()> {
        loop {
            let mut fds = [PollFd::new(&self.stream, PollFlags::IN)];
            match poll(&mut fds, Some(&FRAME_TIMEOUT)) {
                Ok(0) => {
                    let msg = format!("no frame within {} s", FRAME_TIMEOUT.tv_sec);
                    return Err(io::Error::new(io::ErrorKind::TimedOut, msg));
                }
                Ok(_) => return Ok(()),
                Err(Errno::INTR) => continue,
                Err(e) => return Err(e.into()),
            }
        }
    }
}

/// Opens the device, applies controls, negotiates format and size, and starts streaming.
fn start(config: &V4lConfig) -> Result<Stream, CameraError> {
    let path = &config.device;
    let io_err = |what: &str, e: io::Error| unreadable(path, format!("{what}: {e}"));
    let mut device = Device::open(path).map_err(|e| io_err("cannot open V4L2 device", e))?;
    let caps = device
        .capabilities()
        .map_err(|e| io_err("cannot query capabilities", e))?
        .device_capabilities();
    if !caps.contains(CapabilityFlags::VIDEO_CAPTURE | CapabilityFlags::STREAMING) {
        let reason = "not a streaming video capture device".to_string();
        return Err(inconsistent(path, reason));
    }
    let source = choose_source(&device, config)?;
    apply_exposure(&mut device, config);
    let format = PixFormat::new(config.width, config.height, source.layout().0);
    let capture = device
        .video_capture(format)
        .map_err(|e| io_err("cannot set capture format", e))?;
    let stride = check_negotiated(&capture, config, source)?;
    if let Some(fps) = config.fps {
        apply_fps(&capture, config, fps);
    }
    let stream = capture
        .into_stream()
        .map_err(|e| io_err("cannot start streaming", e))?;
    tracing::info!(device = %path.display(), ?source, config.width, config.height, "streaming");
    Ok(Stream {
        stream,
        source,
        stride,
    })
}

/// Picks the preferred offered format that lists the requested size, else the first offered.
fn choose_source(device: &Device, config: &V4lConfig) -> Result<Source, CameraError> {
    let offered = (device.formats(BufType::VIDEO_CAPTURE))
        .map(|desc| desc.map(|d| d.pixel_format()))
        .collect::<io::Result<Vec<_>>>()
        .map_err(|e| unreadable(&config.device, format!("cannot list formats: {e}")))?;
    let usable: Vec<Source> = Source::preference(config.format)
        .into_iter()
        .filter(|s| offered.contains(&s.layout().0))
        .collect();
    let fits = |s: &&Source| supports_size(device, s.layout().0, config.width, config.height);
    let reason = || format!("driver offers {offered:?}, none of YUYV, RGB3, GREY, MJPG");
    let source = usable.iter().find(fits).or(usable.first());
    source
        .copied()
        .ok_or_else(|| inconsistent(&config.device, reason()))
}

/// Whether the driver lists `width`x`height` for `fourcc`; `true` if it cannot say.
fn supports_size(device: &Device, fourcc: FourCc, width: u32, height: u32) -> bool {
    let on_step = |v: u32, min: u32, max: u32, step: u32| {
        (min..=max).contains(&v) && (v - min).is_multiple_of(step.max(1))
    };
    match device.frame_sizes(fourcc) {
        Ok(FrameSizes::Discrete(sizes)) => sizes
            .iter()
            .any(|s| s.width() == width && s.height() == height),
        Ok(FrameSizes::Stepwise(s) | FrameSizes::Continuous(s)) => {
            on_step(width, s.min_width(), s.max_width(), s.step_width())
                && on_step(height, s.min_height(), s.max_height(), s.step_height())
        }
        Err(_) => true,
    }
}

/// Checks the driver's answer to the format request; returns the row stride in bytes.
fn check_negotiated(
    capture: &VideoCaptureDevice,
    config: &V4lConfig,
    source: Source,
) -> Result<usize, CameraError> {
    let got = capture.format();
    let (fourcc, bpp) = source.layout();
    let (w, h) = (config.width, config.height);
    if (got.pixel_format(), got.width(), got.height()) != (fourcc, w, h) {
        let (gw, gh, gf) = (got.width(), got.height(), got.pixel_format());
        let reason = format!("requested {w}x{h} {fourcc:?}, driver negotiated {gw}x{gh} {gf:?}");
        return Err(inconsistent(&config.device, reason));
    }
    Ok((bpp * w as usize).max(got.bytes_per_line() as usize))
}

/// Switches to manual exposure of `config.exposure_us`; only warns when that is not possible.
fn apply_exposure(device: &mut Device, config: &V4lConfig) {
    let Some(us) = config.exposure_us else { return };
    let warn = |msg: String| tracing::warn!(device = %config.device.display(), "exposure: {msg}");
    let Some(desc) = device
        .controls()
        .filter_map(Result::ok)
        .find(|d| d.id() == Cid::EXPOSURE_ABSOLUTE)
    else {
        return warn(format!("no EXPOSURE_ABSOLUTE control, {us} µs ignored"));
    };
    if let Err(e) = device.write_control_raw(Cid::EXPOSURE_AUTO, EXPOSURE_MANUAL) {
        warn(format!("cannot select manual exposure: {e}"));
    }
    let steps = ((us + EXPOSURE_STEP_US / 2) / EXPOSURE_STEP_US) as i32; // us <= 100_000
    let value = steps.clamp(desc.minimum(), desc.maximum());
    if value != steps {
        let got = value * EXPOSURE_STEP_US as i32;
        warn(format!("{us} µs clamped to {got} µs"));
    }
    if let Err(e) = device.write_control_raw(Cid::EXPOSURE_ABSOLUTE, value) {
        warn(format!("cannot set {us} µs: {e}"));
    }
}

/// Requests `fps` frames per second; warns if the driver refuses or picks another rate.
fn apply_fps(capture: &VideoCaptureDevice, config: &V4lConfig, fps: u32) {
    let device = config.device.display();
    match capture.set_frame_interval(Fract::new(1, fps)) {
        Ok(got) if u64::from(got.numerator()) * u64::from(fps) == u64::from(got.denominator()) => {}
        Ok(got) => tracing::warn!(%device, "asked for {fps} fps, driver chose a {got} s interval"),
        Err(e) => tracing::warn!(%device, "cannot set {fps} fps: {e}"),
    }
}

/// Converts one driver buffer (`stride` bytes per row) to `config.format`, tightly packed.
fn convert(src: Source, config: &V4lConfig, buf: &[u8], stride: usize) -> Result<Vec<u8>, String> {
    let (w, h) = (config.width, config.height);
    if src == Source::Mjpeg {
        return decode_mjpeg(buf, w, h, config.format);
    }
    let row = src.layout().1 * w as usize;
    let need = stride * (h as usize - 1) + row;
    if buf.len() < need {
        return Err(format!("{} bytes in buffer, frame needs {need}", buf.len()));
    }
    let rows = buf.chunks(stride).take(h as usize);
    let packed: Vec<u8> = rows.flat_map(|r| &r[..row]).copied().collect();
    let mut out = Vec::new();
    match (src, config.format) {
        (Source::Yuyv, PixelFormat::Rgb8) => yuyv_to_rgb(&packed, w, h, &mut out),
        (Source::Yuyv, PixelFormat::Gray8) => yuyv_to_gray(&packed, w, h, &mut out),
        (Source::Rgb24, PixelFormat::Gray8) => out = packed.chunks_exact(3).map(luma).collect(),
        (Source::Grey, PixelFormat::Rgb8) => out = packed.iter().flat_map(|&y| [y; 3]).collect(),
        _ => out = packed,
    }
    Ok(out)
}

/// Converts packed YUYV (BT.601 limited range) to packed RGB8, integer arithmetic.
///
/// `src` holds `height` rows of `width.div_ceil(2) * 4` bytes; `dst` is replaced by
/// `width * height * 3` bytes. A short `src` leaves the missing pixels black.
pub fn yuyv_to_rgb(src: &[u8], width: u32, height: u32, dst: &mut Vec<u8>) {
    let (w, row) = (width as usize, width.div_ceil(2) as usize * 4);
    dst.clear();
    dst.resize(w * height as usize * 3, 0);
    for (s, d) in src.chunks_exact(row).zip(dst.chunks_exact_mut(w * 3)) {
        for (x, px) in d.chunks_exact_mut(3).enumerate() {
            let q = &s[x / 2 * 4..x / 2 * 4 + 4];
            let c = 298 * (i32::from(q[(x % 2) * 2]) - 16) + 128;
            let (u, v) = (i32::from(q[1]) - 128, i32::from(q[3]) - 128);
            let clip = |x: i32| (x >> 8).clamp(0, 255) as u8;
            let (r, g, b) = (c + 409 * v, c - 100 * u - 208 * v, c + 516 * u);
            px.copy_from_slice(&[clip(r), clip(g), clip(b)]);
        }
    }
}

/// Extracts the Y bytes of packed YUYV as Gray8 (values stay in 16..=235 limited range).
///
/// Same layout rules as [`yuyv_to_rgb`]; `dst` is replaced by `width * height` bytes.
pub fn yuyv_to_gray(src: &[u8], width: u32, height: u32, dst: &mut Vec<u8>) {
    let (w, row) = (width as usize, width.div_ceil(2) as usize * 4);
    dst.clear();
    dst.resize(w * height as usize, 0);
    for (s, d) in src.chunks_exact(row).zip(dst.chunks_exact_mut(w)) {
        for (x, y) in d.iter_mut().enumerate() {
            *y = s[x * 2];
        }
    }
}

/// BT.601 full-range luma of one `[r, g, b]` pixel, rounded.
fn luma(rgb: &[u8]) -> u8 {
    let [r, g, b] = [rgb[0], rgb[1], rgb[2]].map(u32::from);
    ((77 * r + 150 * g + 29 * b + 128) >> 8) as u8
}

/// Decodes one MJPG/JPEG buffer of `w`x`h` pixels to `format`, tightly packed.
///
/// An `AVI1` APP0 marker is inserted so that frames without Huffman tables (standard
/// for MJPG) decode with the default tables of JPEG Annex K.3.
pub fn decode_mjpeg(buf: &[u8], w: u32, h: u32, format: PixelFormat) -> Result<Vec<u8>, String> {
    let body = buf
        .strip_prefix(&[0xFF, 0xD8])
        .ok_or("no JPEG SOI marker")?;
    let jpeg = [&[0xFF, 0xD8, 0xFF, 0xE0, 0, 7][..], b"AVI1\0", body].concat();
    let img = image::load_from_memory_with_format(&jpeg, image::ImageFormat::Jpeg)
        .map_err(|e| format!("JPEG decode failed: {e}"))?;
    if (img.width(), img.height()) != (w, h) {
        let (jw, jh) = (img.width(), img.height());
        return Err(format!("JPEG is {jw}x{jh}, expected {w}x{h}"));
    }
    Ok(match format {
        PixelFormat::Rgb8 => img.to_rgb8().into_raw(),
        PixelFormat::Gray8 => img.to_luma8().into_raw(),
    })
}

/// Current wall-clock time, UNIX-epoch seconds.
fn unix_now_s() -> f64 {
    let since_epoch = SystemTime::now().duration_since(UNIX_EPOCH);
    since_epoch.map_or(0.0, |d| d.as_secs_f64())
}

/// Builds [`CameraError::Unreadable`] for `path`.
fn unreadable(path: &Path, reason: String) -> CameraError {
    let path = path.to_path_buf();
    CameraError::Unreadable { path, reason }
}

/// Builds [`CameraError::Inconsistent`] for `path`.
fn inconsistent(path: &Path, reason: String) -> CameraError {
    let path = path.to_path_buf();
    CameraError::Inconsistent { path, reason }
}

#[cfg(test)]
mod tests;
