//! Detector input preprocessing exactly as Ultralytics' `LetterBox` (centred, scale-up
//! allowed, pad value 114) followed by RGB, /255, CHW float: the geometry, the bilinear resize
//! (OpenCV INTER_LINEAR sampling: pixel centres, edge clamp) and the inverse mapping of
//! coordinates back to the original image. Pure.

/// Pad value Ultralytics fills the letterbox border with.
pub const PAD_VALUE: u8 = 114;

/// The two source samples and the weight of the second for output sample `d` of a bilinear
/// resize by `scale` (source size / output size) from `n` samples, as OpenCV's INTER_LINEAR
/// and PyTorch's `interpolate(bilinear, align_corners=False)` both compute it:
/// `src = (d + 0.5) * scale - 0.5`, clamped to the edge samples.
pub(crate) fn linear_taps(d: usize, scale: f64, n: usize) -> (usize, usize, f64) {
    let s = ((d as f64 + 0.5) * scale - 0.5).max(0.0);
    let i0 = (s.floor() as usize).min(n - 1);
    let i1 = (i0 + 1).min(n - 1);
    (i0, i1, (s - i0 as f64).clamp(0.0, 1.0))
}

/// How an image maps into the square (or rectangular) network input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Letterbox {
    /// Source image size (px).
    pub src: (u32, u32),
    /// Network input size (px).
    pub dst: (u32, u32),
    /// Resize factor (input px per source px).
    pub gain: f64,
    /// Left and top padding (px).
    pub pad: (u32, u32),
    /// Size of the resized image inside the input (px).
    pub inner: (u32, u32),
}

impl Letterbox {
    /// Geometry for `src` (w, h) into `dst` (w, h), as `LetterBox(new_shape, auto=False,
    /// scaleup=True, center=True)`.
    pub fn new(src: (u32, u32), dst: (u32, u32)) -> Self {
        let (sw, sh) = (f64::from(src.0), f64::from(src.1));
        let gain = (f64::from(dst.0) / sw).min(f64::from(dst.1) / sh);
        // Python's round() (ties to even), as Ultralytics computes these.
        let inner = (
            (sw * gain).round_ties_even() as u32,
            (sh * gain).round_ties_even() as u32,
        );
        let dw = f64::from(dst.0 - inner.0) / 2.0;
        let dh = f64::from(dst.1 - inner.1) / 2.0;
        // Ultralytics: top = round(dh - 0.1), left = round(dw - 0.1).
        let pad = (
            (dw - 0.1).round_ties_even().max(0.0) as u32,
            (dh - 0.1).round_ties_even().max(0.0) as u32,
        );
        Self {
            src,
            dst,
            gain,
            pad,
            inner,
        }
    }

    /// Source-image coordinates of a point given in network-input coordinates.
    pub fn to_source(&self, x: f64, y: f64) -> (f64, f64) {
        (
            (x - f64::from(self.pad.0)) / self.gain,
            (y - f64::from(self.pad.1)) / self.gain,
        )
    }

    /// Network-input coordinates of a source-image point.
    pub fn to_input(&self, x: f64, y: f64) -> (f64, f64) {
        (
            x * self.gain + f64::from(self.pad.0),
            y * self.gain + f64::from(self.pad.1),
        )
    }

    /// The RGB8 image as the network's input tensor: 3 x H x W floats in [0, 1], row-major
    /// per channel. Rows are made in parallel when this is called on a compute pool
    /// ([`crate::threads::map`]); the answer is the same on any thread count.
    pub fn tensor(&self, rgb: &[u8]) -> Vec<f32> {
        let (sw, sh) = (self.src.0 as usize, self.src.1 as usize);
        let (dw, dh) = (self.dst.0 as usize, self.dst.1 as usize);
        let (iw, ih) = (self.inner.0 as usize, self.inner.1 as usize);
        let (px, py) = (self.pad.0 as usize, self.pad.1 as usize);
        let plane = dw * dh;
        let mut out = vec![f32::from(PAD_VALUE) / 255.0; 3 * plane];
        let (fx, fy) = (sw as f64 / iw as f64, sh as f64 / ih as f64);
        // Byte offsets of the two taps and the second's weight, per output column.
        let xs: Vec<(usize, usize, f64)> = (0..iw)
            .map(|x| {
                let (x0, x1, wx) = linear_taps(x, fx, sw);
                (x0 * 3, x1 * 3, wx)
            })
            .collect();
        // Every output is a whole number over 255: one table instead of a division each.
        let level: [f32; 256] = std::array::from_fn(|v| (v as f64 / 255.0) as f32);
        let (r, rest) = out.split_at_mut(plane);
        let (g, b) = rest.split_at_mut(plane);
        let rows = r.chunks_mut(dw).zip(g.chunks_mut(dw)).zip(b.chunks_mut(dw));
        let inner_rows: Vec<_> = rows.enumerate().skip(py).take(ih).collect();
        crate::threads::map(inner_rows, |(row, ((r, g), b))| {
            let (y0, y1, wy) = linear_taps(row - py, fy, sh);
            let row0 = &rgb[y0 * sw * 3..(y0 + 1) * sw * 3];
            let row1 = &rgb[y1 * sw * 3..(y1 + 1) * sw * 3];
            for (c, plane_row) in [r, g, b].into_iter().enumerate() {
                for (o, &(x0, x1, wx)) in plane_row[px..px + iw].iter_mut().zip(&xs) {
                    let p = |row: &[u8], x: usize| f64::from(row[x + c]);
                    let top = p(row0, x0) * (1.0 - wx) + p(row0, x1) * wx;
                    let bot = p(row1, x0) * (1.0 - wx) + p(row1, x1) * wx;
                    // cv2 rounds to uint8 before Ultralytics divides by 255.
                    *o = level[round_half_away(top * (1.0 - wy) + bot * wy)];
                }
            }
        });
        out
    }
}

/// `v.round()` as an index, for `v` in 0..=255: halves away from zero, as `f64::round`, but
/// without its library call (the letterbox rounds every one of its samples).
fn round_half_away(v: f64) -> usize {
    let whole = v as usize;
    // `v - whole` is exact: `whole` is 0, or at least half of `v` (Sterbenz).
    whole + usize::from(v - whole as f64 >= 0.5)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn d435_frame_into_640_and_320_squares() {
        let l = Letterbox::new((640, 480), (640, 640));
        assert_eq!((l.gain, l.inner, l.pad), (1.0, (640, 480), (0, 80)));
        let l = Letterbox::new((640, 480), (320, 320));
        assert_eq!((l.gain, l.inner, l.pad), (0.5, (320, 240), (0, 40)));
        let (x, y) = l.to_source(160.0, 160.0);
        assert_eq!((x, y), (320.0, 240.0));
        assert_eq!(l.to_input(x, y), (160.0, 160.0));
        // Odd padding: Ultralytics puts the extra pixel at the bottom/right.
        let l = Letterbox::new((100, 51), (100, 100));
        assert_eq!((l.inner, l.pad), ((100, 51), (0, 24)));
    }

    #[test]
    fn rounding_takes_halves_away_from_zero_as_f64_round() {
        for v in [
            0.0,
            0.25,
            0.5,
            1.5,
            2.5,
            2.4999999999999996,
            254.5,
            255.0,
            127.49999999999999,
        ] {
            assert_eq!(round_half_away(v), v.round() as usize, "{v}");
        }
        // Every quarter (the weights of a 2:1 resize) and a sweep of awkward fractions.
        for i in 0..=(255 * 4) {
            let v = i as f64 / 4.0;
            assert_eq!(round_half_away(v), v.round() as usize, "{v}");
        }
        for i in 0..100_000 {
            let v = (i as f64 * 0.002_550_1).min(255.0);
            assert_eq!(round_half_away(v), v.round() as usize, "{v}");
        }
    }

    /// The letterbox sample by sample, straight from its definition (the reference the
    /// row-wise [`Letterbox::tensor`] must equal bit for bit).
    fn reference_tensor(l: &Letterbox, rgb: &[u8]) -> Vec<f32> {
        let (sw, sh) = (l.src.0 as usize, l.src.1 as usize);
        let (dw, dh) = (l.dst.0 as usize, l.dst.1 as usize);
        let (iw, ih) = (l.inner.0 as usize, l.inner.1 as usize);
        let mut out = vec![f32::from(PAD_VALUE) / 255.0; 3 * dw * dh];
        let (fx, fy) = (sw as f64 / iw as f64, sh as f64 / ih as f64);
        for y in 0..ih {
            let (y0, y1, wy) = linear_taps(y, fy, sh);
            for x in 0..iw {
                let (x0, x1, wx) = linear_taps(x, fx, sw);
                for c in 0..3 {
                    let p = |xx: usize, yy: usize| f64::from(rgb[(yy * sw + xx) * 3 + c]);
                    let top = p(x0, y0) * (1.0 - wx) + p(x1, y0) * wx;
                    let bot = p(x0, y1) * (1.0 - wx) + p(x1, y1) * wx;
                    let v = (top * (1.0 - wy) + bot * wy).round();
                    let at = (y + l.pad.1 as usize) * dw + x + l.pad.0 as usize;
                    out[c * dw * dh + at] = (v / 255.0) as f32;
                }
            }
        }
        out
    }

    #[test]
    fn tensor_equals_the_per_sample_definition_at_any_gain() {
        // A deterministic, busy image (every channel different, edges everywhere).
        let (w, h) = (97u32, 61u32);
        let rgb: Vec<u8> = (0..w * h * 3)
            .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
            .collect();
        for threads in [1, 2] {
            let pool = crate::threads::ComputePool::new(threads).unwrap();
            for dst in [(320, 256), (64, 64), (200, 40), (97, 61), (41, 96)] {
                let l = Letterbox::new((w, h), dst);
                let fast = pool.run(|| l.tensor(&rgb));
                let slow = reference_tensor(&l, &rgb);
                assert_eq!(fast.len(), slow.len());
                let differ = fast
                    .iter()
                    .zip(&slow)
                    .filter(|(a, b)| a.to_bits() != b.to_bits());
                assert_eq!(differ.count(), 0, "{dst:?} on {threads} threads");
            }
        }
    }

    #[test]
    fn tensor_is_chw_rgb_over_255_with_grey_padding() {
        // 2x2 image: red, green / blue, white; into a 4x4 input (gain 2, no padding).
        let rgb = [255, 0, 0, 0, 255, 0, 0, 0, 255, 255, 255, 255];
        let l = Letterbox::new((2, 2), (4, 4));
        let t = l.tensor(&rgb);
        assert_eq!(t.len(), 3 * 16);
        // Top-left input pixel maps onto the red source pixel exactly.
        assert_eq!((t[0], t[16], t[32]), (1.0, 0.0, 0.0));
        // Input (1, 0) lies a quarter of the way from red to green: R = 0.75, G = 0.25.
        assert!(
            (t[1] - 191.0 / 255.0).abs() < 1e-6 && (t[17] - 64.0 / 255.0).abs() < 1e-6,
            "{} {}",
            t[1],
            t[17]
        );
        // A wide image gets grey rows.
        let l = Letterbox::new((4, 2), (4, 4));
        let t = l.tensor(&[0u8; 4 * 2 * 3]);
        assert_eq!(t[0], 114.0 / 255.0);
        assert_eq!(t[4], 0.0);
    }
}
