//! Camera frames: one in-memory type, one wire protocol, and the sources that produce them
//! (a live stream speaking the protocol, as the SITL camera serves it, and a recorded-frames
//! directory replay).
//!
//! # Frame protocol (version 1)
//! A stream of frames, each a 48-byte little-endian header followed by the images:
//!
//! | bytes | field |
//! | --- | --- |
//! | 0..4 | magic `AVOF` |
//! | 4..6 | version, u16 = 1 |
//! | 6..8 | header length, u16 = 48 |
//! | 8..12, 12..16 | width, height (px), u32 |
//! | 16..32 | fx, fy, cx, cy (px), f32 |
//! | 32..36 | depth scale (metres per depth unit), f32 |
//! | 36..44 | capture time, Unix microseconds, u64 |
//! | 44..48 | sequence number, u32 |
//!
//! then `width * height * 3` bytes of RGB8 and `width * height` u16 depth values (Z16,
//! little-endian, aligned to colour; 0 = no data).
//!
//! Servers: the SITL camera (`avoharvest-sitl camera`, `serve`) and, for a real Intel
//! RealSense, `tools/realsense_bridge.py` (its constants and a frame it recorded are checked
//! against this decoder by `tests/realsense_bridge.rs`).
//!
//! A frame is at most [`MAX_FRAME_PIXELS`] (3840 x 2160) and [`MAX_SIDE`] pixels a side: a
//! larger header, or one whose intrinsics are not finite, is refused before anything is
//! allocated. The images are read as they arrive, so a header that claims more than the
//! stream then holds costs only what did arrive.
//!
//! # Recorded frames
//! A directory holding `color.png` (RGB8), `depth.png` (16-bit grey) and `intrinsics.yaml`
//! (`width, height, fx, fy, cx, cy, depth_scale_m`), or a directory of such directories,
//! replayed in name order (what `avoharvest-sitl render` writes).

use serde::{Deserialize, Serialize};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use crate::model::camera::Intrinsics;
use crate::time::Timestamp;

/// First four bytes of every frame.
pub const MAGIC: &[u8; 4] = b"AVOF";
/// Protocol version this decoder reads and the encoder writes.
pub const VERSION: u16 = 1;
/// Header size of protocol version 1.
pub const HEADER_LEN: usize = 48;
/// Largest frame side accepted (from the wire, or a recorded frame's `intrinsics.yaml`).
pub const MAX_SIDE: u32 = 8192;
/// Most pixels a frame may have: 4K UHD, four times the D435's largest colour mode (1920 x
/// 1080); a frame of this size is 41.5 MB on the wire.
pub const MAX_FRAME_PIXELS: u32 = 3840 * 2160;
/// What the image buffers first reserve; they grow (doubling) as bytes arrive.
const FIRST_RESERVE: usize = 64 * 1024;

/// A colour image with depth aligned to it.
#[derive(Debug, Clone, PartialEq)]
pub struct RgbdFrame {
    /// Colour intrinsics (depth is aligned to colour).
    pub intrinsics: Intrinsics,
    /// Metres per depth unit (0.001 for millimetres).
    pub depth_scale_m: f64,
    /// RGB8, row-major.
    pub color: Vec<u8>,
    /// Depth, row-major; 0 = no data.
    pub depth: Vec<u16>,
    /// Capture time on the companion's clock (the epoch when unknown, e.g. a still): the
    /// vehicle pose at capture is `VehicleState::pose_at(frame.capture)`.
    pub capture: Timestamp,
    /// Sequence number from the source.
    pub seq: u32,
}

impl RgbdFrame {
    /// Share of the pixels with a depth reading (0..1; 0 for an empty frame).
    pub fn valid_depth_share(&self) -> f64 {
        if self.depth.is_empty() {
            return 0.0;
        }
        let valid = self.depth.iter().filter(|&&d| d != 0).count();
        valid as f64 / self.depth.len() as f64
    }
}

/// A frame could not be read.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    /// Transport or file error.
    #[error("{what}: {source}")]
    Io {
        /// What was being read.
        what: String,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The bytes or files are not a frame.
    #[error("{what}: {why}")]
    Format {
        /// What was being read.
        what: String,
        /// What is wrong.
        why: String,
    },
}

fn fmt_err(what: &str, why: impl Into<String>) -> SourceError {
    SourceError::Format {
        what: what.to_string(),
        why: why.into(),
    }
}

/// Something that yields camera frames.
pub trait FrameSource {
    /// The next frame, or `None` at the end (replay exhausted, stream closed).
    fn next_frame(&mut self) -> Result<Option<RgbdFrame>, SourceError>;
}

/// Serialises a frame in protocol version 1.
pub fn encode(f: &RgbdFrame) -> Vec<u8> {
    let k = &f.intrinsics;
    let mut out = Vec::with_capacity(HEADER_LEN + f.color.len() + 2 * f.depth.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&VERSION.to_le_bytes());
    out.extend_from_slice(&(HEADER_LEN as u16).to_le_bytes());
    out.extend_from_slice(&k.width.to_le_bytes());
    out.extend_from_slice(&k.height.to_le_bytes());
    for v in [k.fx, k.fy, k.cx, k.cy, f.depth_scale_m] {
        out.extend_from_slice(&(v as f32).to_le_bytes());
    }
    out.extend_from_slice(&f.capture.unix_us().to_le_bytes());
    out.extend_from_slice(&f.seq.to_le_bytes());
    out.extend_from_slice(&f.color);
    for d in &f.depth {
        out.extend_from_slice(&d.to_le_bytes());
    }
    out
}

/// Writes one frame to a stream.
pub fn write_frame(w: &mut impl Write, f: &RgbdFrame) -> std::io::Result<()> {
    w.write_all(&encode(f))
}

/// Reads one frame; `Ok(None)` on a clean end of stream before a header.
pub fn read_frame(r: &mut impl Read, what: &str) -> Result<Option<RgbdFrame>, SourceError> {
    let io = |source| SourceError::Io {
        what: what.to_string(),
        source,
    };
    let mut h = [0u8; HEADER_LEN];
    let mut got = 0;
    while got < HEADER_LEN {
        match r.read(&mut h[got..]) {
            Ok(0) if got == 0 => return Ok(None),
            Ok(0) => return Err(fmt_err(what, "stream ended inside a frame header")),
            Ok(n) => got += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(io(e)),
        }
    }
    if &h[0..4] != MAGIC {
        return Err(fmt_err(what, "not an AVOF frame (bad magic)"));
    }
    let u16_at = |i: usize| u16::from_le_bytes([h[i], h[i + 1]]);
    let u32_at = |i: usize| u32::from_le_bytes([h[i], h[i + 1], h[i + 2], h[i + 3]]);
    let f32_at = |i: usize| f64::from(f32::from_le_bytes([h[i], h[i + 1], h[i + 2], h[i + 3]]));
    if u16_at(4) != VERSION || usize::from(u16_at(6)) != HEADER_LEN {
        return Err(fmt_err(
            what,
            format!(
                "protocol version {} / header {} not supported (want 1 / 48)",
                u16_at(4),
                u16_at(6)
            ),
        ));
    }
    let (w, hgt) = (u32_at(8), u32_at(12));
    check_size(w, hgt).map_err(|why| fmt_err(what, why))?;
    let intrinsics = Intrinsics {
        width: w,
        height: hgt,
        fx: f32_at(16),
        fy: f32_at(20),
        cx: f32_at(24),
        cy: f32_at(28),
    };
    let depth_scale_m = f32_at(32);
    let k = &intrinsics;
    let positive = |x: f64| x > 0.0 && x.is_finite();
    if !(positive(k.fx) && positive(k.fy) && positive(depth_scale_m)) {
        return Err(fmt_err(
            what,
            "focal lengths and depth scale must be positive",
        ));
    }
    if !(k.cx.is_finite() && k.cy.is_finite()) {
        return Err(fmt_err(what, "the principal point must be finite"));
    }
    let capture = Timestamp::from_unix_us(u64::from_le_bytes(
        h[36..44].try_into().map_err(|_| fmt_err(what, "header"))?,
    ));
    let seq = u32_at(44);
    let n = w as usize * hgt as usize;
    let color = read_exactly(r, n * 3).map_err(io)?;
    let raw = read_exactly(r, n * 2).map_err(io)?;
    let depth = raw
        .chunks_exact(2)
        .map(|c| u16::from_le_bytes([c[0], c[1]]))
        .collect();
    Ok(Some(RgbdFrame {
        intrinsics,
        depth_scale_m,
        color,
        depth,
        capture,
        seq,
    }))
}

/// Refuses a frame size outside [`MAX_SIDE`] and [`MAX_FRAME_PIXELS`].
fn check_size(w: u32, h: u32) -> Result<(), String> {
    let pixels = u64::from(w) * u64::from(h);
    if w == 0 || h == 0 || w > MAX_SIDE || h > MAX_SIDE || pixels > u64::from(MAX_FRAME_PIXELS) {
        return Err(format!(
            "frame size {w}x{h} out of range (at most {MAX_SIDE} a side and \
             {MAX_FRAME_PIXELS} pixels)"
        ));
    }
    Ok(())
}

/// Reads exactly `len` bytes into a buffer that grows as they arrive, so that a stream that
/// ends early costs what it sent, not what the header claimed.
fn read_exactly(r: &mut impl Read, len: usize) -> std::io::Result<Vec<u8>> {
    let mut buf = Vec::with_capacity(len.min(FIRST_RESERVE));
    r.take(len as u64).read_to_end(&mut buf)?;
    if buf.len() < len {
        return Err(std::io::Error::new(
            std::io::ErrorKind::UnexpectedEof,
            format!("stream ended {} bytes into a {len}-byte image", buf.len()),
        ));
    }
    Ok(buf)
}

/// Frames from any byte stream speaking the protocol (a TCP connection to the SITL camera).
pub struct StreamSource<R: Read> {
    reader: R,
    name: String,
}

impl<R: Read> StreamSource<R> {
    /// Reads frames from `reader`; `name` appears in errors.
    pub fn new(reader: R, name: &str) -> Self {
        Self {
            reader,
            name: name.to_string(),
        }
    }
}

impl<R: Read> FrameSource for StreamSource<R> {
    fn next_frame(&mut self) -> Result<Option<RgbdFrame>, SourceError> {
        read_frame(&mut self.reader, &self.name)
    }
}

/// `intrinsics.yaml` of a recorded frame: read here, written by the simulator's recorder.
#[derive(Debug, Serialize, Deserialize)]
pub struct IntrinsicsFile {
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// Focal length x (px).
    pub fx: f64,
    /// Focal length y (px).
    pub fy: f64,
    /// Principal point x (px).
    pub cx: f64,
    /// Principal point y (px).
    pub cy: f64,
    /// Metres per depth unit.
    pub depth_scale_m: f64,
}

/// Reads one recorded frame directory (`color.png`, `depth.png`, `intrinsics.yaml`).
pub fn load_frame_dir(dir: &Path) -> Result<RgbdFrame, SourceError> {
    load_frame_files(
        &dir.join("color.png"),
        &dir.join("depth.png"),
        &dir.join("intrinsics.yaml"),
    )
}

/// Reads a frame from a colour PNG, a 16-bit depth PNG aligned to it and its intrinsics file.
pub fn load_frame_files(
    color: &Path,
    depth: &Path,
    intrinsics: &Path,
) -> Result<RgbdFrame, SourceError> {
    let text = crate::config::read_yaml_file(intrinsics).map_err(|source| SourceError::Io {
        what: intrinsics.display().to_string(),
        source,
    })?;
    let k: IntrinsicsFile = crate::config::parse_yaml(&text)
        .map_err(|e| fmt_err(&intrinsics.display().to_string(), e.message))?;
    check_size(k.width, k.height).map_err(|why| fmt_err(&intrinsics.display().to_string(), why))?;
    let what = format!("{} + {}", color.display(), depth.display());
    load_images(color, depth, &k, &what)
}

/// Reads a colour PNG, a 16-bit depth PNG and intrinsics into a frame, checking that sizes match.
fn load_images(
    color: &Path,
    depth: &Path,
    k: &IntrinsicsFile,
    what: &str,
) -> Result<RgbdFrame, SourceError> {
    let open = |p: &Path| {
        std::fs::File::open(p)
            .map(std::io::BufReader::new)
            .map_err(|source| SourceError::Io {
                what: p.display().to_string(),
                source,
            })
    };
    let png_err = |p: &Path, e: image::ImageError| fmt_err(&p.display().to_string(), e.to_string());
    // The headers first: a PNG may declare 2^31 pixels a side in 33 bytes, and nothing is
    // decoded until both sizes are the one intrinsics.yaml gives.
    let c_size = png_size(open(color)?).map_err(|e| png_err(color, e))?;
    let d_size = png_size(open(depth)?).map_err(|e| png_err(depth, e))?;
    if c_size != (k.width, k.height) || d_size != (k.width, k.height) {
        return Err(fmt_err(
            what,
            format!(
                "colour {c_size:?} and depth {d_size:?} must both be {}x{} as intrinsics.yaml says",
                k.width, k.height
            ),
        ));
    }
    let c = decode_png(open(color)?, c_size).map_err(|e| png_err(color, e))?;
    let d = decode_png(open(depth)?, d_size).map_err(|e| png_err(depth, e))?;
    let c = match c {
        image::DynamicImage::ImageRgb8(c) => c,
        other => other.to_rgb8(),
    };
    let d = match d {
        image::DynamicImage::ImageLuma16(d) => d,
        _ => {
            return Err(fmt_err(
                &depth.display().to_string(),
                "depth must be a 16-bit greyscale PNG (Z16)",
            ))
        }
    };
    if !(k.fx > 0.0 && k.fy > 0.0 && k.depth_scale_m > 0.0) {
        return Err(fmt_err(
            what,
            "intrinsics.yaml: fx, fy and depth_scale_m must be > 0",
        ));
    }
    Ok(RgbdFrame {
        intrinsics: Intrinsics {
            width: k.width,
            height: k.height,
            fx: k.fx,
            fy: k.fy,
            cx: k.cx,
            cy: k.cy,
        },
        depth_scale_m: k.depth_scale_m,
        color: c.into_raw(),
        depth: d.into_raw(),
        capture: Timestamp::default(),
        seq: 0,
    })
}

/// The size a PNG declares, from its header alone.
fn png_size(r: impl std::io::BufRead + std::io::Seek) -> image::ImageResult<(u32, u32)> {
    image::io::Reader::with_format(r, image::ImageFormat::Png).into_dimensions()
}

/// Decodes a PNG that declares `size` (checked by [`png_size`]), refusing one that then
/// declares more, and letting the decoder allocate no more than that size needs at the
/// widest PNG pixel (RGBA, 16 bits a channel), plus room for its own buffers.
fn decode_png(
    r: impl std::io::BufRead + std::io::Seek,
    (w, h): (u32, u32),
) -> image::ImageResult<image::DynamicImage> {
    let mut reader = image::io::Reader::with_format(r, image::ImageFormat::Png);
    let mut limits = image::io::Limits::default();
    limits.max_image_width = Some(w);
    limits.max_image_height = Some(h);
    limits.max_alloc = Some(u64::from(w) * u64::from(h) * 8 + PNG_DECODER_ROOM);
    reader.limits(limits);
    reader.decode()
}

/// What the PNG decoder may allocate beyond the image: its inflate window and row buffers.
const PNG_DECODER_ROOM: u64 = 4 << 20;

/// Replays recorded frame directories in name order.
pub struct ReplayDir {
    dirs: Vec<PathBuf>,
    next: usize,
}

impl ReplayDir {
    /// `root` is one frame directory or a directory of them.
    pub fn open(root: &Path) -> Result<Self, SourceError> {
        if root.join("color.png").is_file() {
            return Ok(Self {
                dirs: vec![root.to_path_buf()],
                next: 0,
            });
        }
        let entries = std::fs::read_dir(root).map_err(|source| SourceError::Io {
            what: root.display().to_string(),
            source,
        })?;
        let mut dirs: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.join("color.png").is_file())
            .collect();
        dirs.sort();
        if dirs.is_empty() {
            return Err(fmt_err(
                &root.display().to_string(),
                "holds no frame (color.png, depth.png, intrinsics.yaml)",
            ));
        }
        Ok(Self { dirs, next: 0 })
    }
}

impl FrameSource for ReplayDir {
    fn next_frame(&mut self) -> Result<Option<RgbdFrame>, SourceError> {
        let Some(dir) = self.dirs.get(self.next) else {
            return Ok(None);
        };
        let mut f = load_frame_dir(dir)?;
        f.seq = self.next as u32;
        self.next += 1;
        Ok(Some(f))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame() -> RgbdFrame {
        RgbdFrame {
            intrinsics: Intrinsics {
                width: 3,
                height: 2,
                fx: 615.0,
                fy: 615.5,
                cx: 1.5,
                cy: 1.0,
            },
            depth_scale_m: 0.001,
            color: (0..18).collect(),
            depth: vec![0, 1, 300, 65535, 2, 3],
            capture: Timestamp::from_unix_us(1_797_000_000_123_456),
            seq: 7,
        }
    }

    #[test]
    fn the_valid_depth_share_counts_pixels_with_a_reading() {
        let mut f = frame();
        assert!((f.valid_depth_share() - 5.0 / 6.0).abs() < 1e-12);
        f.depth.fill(0);
        assert_eq!(f.valid_depth_share(), 0.0);
        f.depth.clear();
        assert_eq!(f.valid_depth_share(), 0.0);
    }

    #[test]
    fn protocol_round_trips_and_ends_cleanly() {
        let f = frame();
        let mut bytes = encode(&f);
        bytes.extend(encode(&f));
        assert_eq!(bytes.len(), 2 * (HEADER_LEN + 18 + 12));
        let mut s = StreamSource::new(&bytes[..], "test");
        let back = s.next_frame().unwrap().unwrap();
        assert_eq!(back.color, f.color);
        assert_eq!(back.depth, f.depth);
        assert_eq!((back.capture, back.seq), (f.capture, 7));
        assert!(
            (back.intrinsics.fy - 615.5).abs() < 1e-4 && (back.depth_scale_m - 0.001).abs() < 1e-9
        );
        assert!(s.next_frame().unwrap().is_some());
        assert!(s.next_frame().unwrap().is_none());
    }

    #[test]
    fn garbage_and_truncation_are_errors() {
        let f = encode(&frame());
        let e = read_frame(
            &mut &b"NOPE and some more bytes to fill a header.........."[..],
            "x",
        )
        .unwrap_err();
        assert!(e.to_string().contains("bad magic"), "{e}");
        let e = read_frame(&mut &f[..20], "x").unwrap_err();
        assert!(e.to_string().contains("inside a frame header"), "{e}");
        assert!(read_frame(&mut &f[..f.len() - 1], "x").is_err());
        let mut huge = f.clone();
        huge[8..12].copy_from_slice(&100_000u32.to_le_bytes());
        assert!(read_frame(&mut &huge[..], "x")
            .unwrap_err()
            .to_string()
            .contains("out of range"));
    }

    #[test]
    fn replay_reads_what_was_recorded_and_says_what_is_missing() {
        let dir = std::env::temp_dir().join(format!("avoharvest-replay-{}", std::process::id()));
        let one = dir.join("f0");
        std::fs::create_dir_all(&one).unwrap();
        let f = frame();
        image::RgbImage::from_raw(3, 2, f.color.clone())
            .unwrap()
            .save(one.join("color.png"))
            .unwrap();
        image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(3, 2, f.depth.clone())
            .unwrap()
            .save(one.join("depth.png"))
            .unwrap();
        std::fs::write(
            one.join("intrinsics.yaml"),
            "width: 3\nheight: 2\nfx: 615\nfy: 615.5\ncx: 1.5\ncy: 1\ndepth_scale_m: 0.001\n",
        )
        .unwrap();
        let mut r = ReplayDir::open(&dir).unwrap();
        let back = r.next_frame().unwrap().unwrap();
        assert_eq!((back.color, back.depth), (f.color, f.depth));
        assert!(r.next_frame().unwrap().is_none());
        std::fs::write(
            one.join("intrinsics.yaml"),
            "width: 4\nheight: 2\nfx: 615\nfy: 615\ncx: 1\ncy: 1\ndepth_scale_m: 0.001\n",
        )
        .unwrap();
        let e = load_frame_dir(&one).unwrap_err().to_string();
        assert!(e.contains("must both be 4x2"), "{e}");
        assert!(ReplayDir::open(&dir.join("nothing")).is_err());
        std::fs::remove_dir_all(&dir).ok();
    }
}

#[cfg(test)]
mod fuzz;
