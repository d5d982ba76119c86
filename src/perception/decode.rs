//! Decoding the detect head of an Ultralytics YOLOv8-seg ONNX export into detections with
//! masks, as Ultralytics' own post-processing does. The detector takes three tensors from the
//! network ([`super::detector`] cuts the export's box decoding off the graph):
//! - the head `[1, 4·16 + nc, N]`: per anchor, four distributions over 16 distance bins (left,
//!   top, right, bottom, in strides) and `nc` class logits;
//! - the mask coefficients `[1, 32, N]`;
//! - the mask prototypes `[1, 32, mh, mw]`.
//!
//! The anchors are the cell centres of the stride-8, 16 and 32 grids over the input, row by
//! row, in that order. Only an anchor whose best class logit clears the confidence threshold
//! has its box decoded, the export's own steps on it alone (distribution focal loss: softmax
//! over the bins, then their expected index; then `dist2bbox`); the export decodes all `N`.
//! Then class-aware greedy NMS (IoU 0.7 by default, at most 300 kept). A mask follows
//! Ultralytics' default (`retina_masks=False`) step by step, so that it is the mask
//! Ultralytics would give: `coefficients . prototypes`
//! at prototype resolution, zeroed outside the box (scaled to the prototypes, whole cells),
//! bilinearly upsampled to the network input and taken above 0; then the letterbox padding is
//! cut off and the rest resized bilinearly to the source image and taken above 0.5. Any class
//! count and input size work: they are read from the tensor shapes. Pure.

use super::letterbox::{linear_taps, Letterbox};

/// Distance bins per box side (Ultralytics' `reg_max`).
pub const BINS: usize = 16;

/// Mask coefficients per anchor.
pub const COEFFICIENTS: usize = 32;

/// Strides of the detect head's three grids (P3, P4, P5), in input pixels.
pub const STRIDES: [u32; 3] = [8, 16, 32];

/// Post-processing settings (Ultralytics' predict defaults).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DecodeSettings {
    /// Minimum class score.
    pub conf: f32,
    /// NMS IoU threshold.
    pub iou: f32,
    /// Most detections kept.
    pub max_det: usize,
}

impl Default for DecodeSettings {
    fn default() -> Self {
        Self {
            conf: 0.25,
            iou: 0.7,
            max_det: 300,
        }
    }
}

/// The model's outputs did not have the YOLOv8-seg layout.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("not a YOLOv8-seg output: {0}")]
pub struct LayoutError(pub String);

/// One detection in source-image pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct Detection {
    /// Best class score.
    pub score: f32,
    /// Its class.
    pub class: usize,
    /// Box `[x1, y1, x2, y2]` in source pixels, clipped to the image.
    pub bbox: [f32; 4],
    /// The same box in network-input pixels, as the network gave it (the mask is cut to it).
    pub bbox_input: [f32; 4],
    /// The 32 mask coefficients.
    pub coefficients: Vec<f32>,
}

/// One output tensor: its dimensions and its values, row-major.
#[derive(Debug, Clone, Copy)]
pub struct View<'a> {
    /// Dimensions.
    pub shape: &'a [usize],
    /// Values.
    pub data: &'a [f32],
}

impl<'a> From<&'a (Vec<usize>, Vec<f32>)> for View<'a> {
    fn from(t: &'a (Vec<usize>, Vec<f32>)) -> Self {
        View {
            shape: &t.0,
            data: &t.1,
        }
    }
}

fn iou(a: &[f32; 4], b: &[f32; 4]) -> f32 {
    let iw = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let ih = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = iw * ih;
    let area = |r: &[f32; 4]| (r[2] - r[0]).max(0.0) * (r[3] - r[1]).max(0.0);
    let union = area(a) + area(b) - inter;
    if union <= 0.0 {
        0.0
    } else {
        inter / union
    }
}

/// Each anchor's centre (x, y) in grid cells and its stride, for an input of `size` (width,
/// height) pixels: Ultralytics' `make_anchors` (cell offset 0.5), grid by grid.
pub fn anchors(size: (u32, u32)) -> Vec<(f32, f32, f32)> {
    STRIDES
        .iter()
        .flat_map(|&s| {
            let (w, h) = (size.0 / s, size.1 / s);
            (0..h)
                .flat_map(move |y| (0..w).map(move |x| (x as f32 + 0.5, y as f32 + 0.5, s as f32)))
        })
        .collect()
}

/// The expected bin of one side's distribution (`bins`, logits): softmax, then the sum of
/// index times probability, as the export's 1x1 convolution with weights 0..15 does.
fn expected_bin(bins: impl Iterator<Item = f32> + Clone) -> f32 {
    let max = bins.clone().fold(f32::NEG_INFINITY, f32::max);
    let (mut sum, mut weighted) = (0f32, 0f32);
    for (t, l) in bins.enumerate() {
        let e = (l - max).exp();
        sum += e;
        weighted += t as f32 * e;
    }
    weighted / sum
}

/// The box of anchor `i` (`anchor` = its centre in cells and its stride) from the head's
/// values (`n` anchors): centre x, y, width, height in input pixels. The export's steps:
/// each side's expected bin is its distance from the anchor in cells; `dist2bbox` makes the
/// corners, then the centre and size, which the stride scales.
pub(crate) fn anchor_box(head: &[f32], n: usize, i: usize, anchor: (f32, f32, f32)) -> [f32; 4] {
    let (ax, ay, stride) = anchor;
    let side = |j: usize| expected_bin((0..BINS).map(move |t| head[(j * BINS + t) * n + i]));
    let (x1, y1) = (ax - side(0), ay - side(1));
    let (x2, y2) = (ax + side(2), ay + side(3));
    [
        (x1 + x2) / 2.0 * stride,
        (y1 + y2) / 2.0 * stride,
        (x2 - x1) * stride,
        (y2 - y1) * stride,
    ]
}

/// Boxes, scores and NMS from the detect head and the mask coefficients (see the module
/// documentation for their layout); `lb.dst` is the network input the anchors lie on.
pub fn detections(
    head: View<'_>,
    coefficients: View<'_>,
    lb: &Letterbox,
    s: &DecodeSettings,
) -> Result<Vec<Detection>, LayoutError> {
    let (c, n) = match head.shape {
        [1, c, n] if *c > 4 * BINS => (*c, *n),
        shape => {
            return Err(LayoutError(format!(
                "head shape {shape:?}, expected [1, {} + classes, anchors]",
                4 * BINS
            )))
        }
    };
    if head.data.len() != c * n {
        return Err(LayoutError(format!(
            "head has {} values for shape {:?}",
            head.data.len(),
            head.shape
        )));
    }
    if coefficients.shape != [1, COEFFICIENTS, n] || coefficients.data.len() != COEFFICIENTS * n {
        return Err(LayoutError(format!(
            "mask coefficients shape {:?} ({} values), expected [1, {COEFFICIENTS}, {n}]",
            coefficients.shape,
            coefficients.data.len()
        )));
    }
    let anchors = anchors(lb.dst);
    if anchors.len() != n {
        return Err(LayoutError(format!(
            "{n} anchors for a {}x{} input, expected {} (strides {STRIDES:?})",
            lb.dst.0,
            lb.dst.1,
            anchors.len()
        )));
    }
    let nc = c - 4 * BINS;
    let at = |row: usize, i: usize| head.data[row * n + i];
    // Sigmoid is monotonic: an anchor is scored only when its logit is near the threshold's.
    let conf_logit = (s.conf / (1.0 - s.conf)).ln() - 1e-3;
    let mut cands: Vec<Detection> = Vec::new();
    for (i, &anchor) in anchors.iter().enumerate() {
        let (class, logit) = (0..nc)
            .map(|k| (k, at(4 * BINS + k, i)))
            .fold((0, f32::NEG_INFINITY), |b, x| if x.1 > b.1 { x } else { b });
        if logit.partial_cmp(&conf_logit) != Some(std::cmp::Ordering::Greater) {
            continue;
        }
        let score = 1.0 / (1.0 + (-logit).exp());
        // NaN scores fail this test too.
        if score.partial_cmp(&s.conf) != Some(std::cmp::Ordering::Greater) {
            continue;
        }
        let [cx, cy, w, h] = anchor_box(head.data, n, i, anchor);
        let (sx1, sy1) = lb.to_source(f64::from(cx - w / 2.0), f64::from(cy - h / 2.0));
        let (sx2, sy2) = lb.to_source(f64::from(cx + w / 2.0), f64::from(cy + h / 2.0));
        let (sw, sh) = (f64::from(lb.src.0), f64::from(lb.src.1));
        let bbox = [
            sx1.clamp(0.0, sw) as f32,
            sy1.clamp(0.0, sh) as f32,
            sx2.clamp(0.0, sw) as f32,
            sy2.clamp(0.0, sh) as f32,
        ];
        cands.push(Detection {
            score,
            class,
            bbox,
            bbox_input: [cx - w / 2.0, cy - h / 2.0, cx + w / 2.0, cy + h / 2.0],
            coefficients: (0..COEFFICIENTS)
                .map(|k| coefficients.data[k * n + i])
                .collect(),
        });
    }
    cands.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut keep: Vec<Detection> = Vec::new();
    for d in cands {
        if keep.len() == s.max_det {
            break;
        }
        // Class-aware: boxes of different classes never suppress each other.
        if keep
            .iter()
            .all(|k| k.class != d.class || iou(&k.bbox, &d.bbox) <= s.iou)
        {
            keep.push(d);
        }
    }
    Ok(keep)
}

/// The mask of `det` at source-image resolution (row-major, `lb.src` size).
pub fn mask(
    det: &Detection,
    proto_shape: &[usize],
    protos: &[f32],
    lb: &Letterbox,
) -> Result<Vec<bool>, LayoutError> {
    let (k, mh, mw) = match proto_shape {
        [1, k, mh, mw] if *k == det.coefficients.len() => (*k, *mh, *mw),
        _ => {
            return Err(LayoutError(format!(
                "output1 shape {proto_shape:?}, expected [1, 32, h, w]"
            )))
        }
    };
    if protos.len() != k * mh * mw {
        return Err(LayoutError(format!(
            "output1 has {} values for shape {proto_shape:?}",
            protos.len()
        )));
    }
    // Mask logits on the prototype grid.
    let (iw, ih) = (lb.dst.0 as usize, lb.dst.1 as usize);
    let (sw, sh) = (lb.src.0 as usize, lb.src.1 as usize);
    // The box at prototype resolution; a cell (x, y) is kept when x1 <= x < x2, y1 <= y < y2.
    let (rx, ry) = (mw as f32 / iw as f32, mh as f32 / ih as f32);
    let [bx1, by1, bx2, by2] = det.bbox_input;
    let keep = |x: usize, y: usize| {
        let (x, y) = (x as f32, y as f32);
        x >= bx1 * rx && x < bx2 * rx && y >= by1 * ry && y < by2 * ry
    };
    // Logits of the cropped cells only, with a one-cell margin for the upsampling.
    let cell = |v: f32, r: f32, n: usize| ((v * r).max(0.0) as usize).min(n);
    let (cx0, cx1) = (
        cell(bx1, rx, mw).saturating_sub(1),
        (cell(bx2, rx, mw) + 1).min(mw),
    );
    let (cy0, cy1) = (
        cell(by1, ry, mh).saturating_sub(1),
        (cell(by2, ry, mh) + 1).min(mh),
    );
    let mut logit = vec![0f32; mh * mw];
    for y in cy0..cy1 {
        for x in (cx0..cx1).filter(|&x| keep(x, y)) {
            logit[y * mw + x] = det
                .coefficients
                .iter()
                .enumerate()
                .map(|(c, coef)| coef * protos[(c * mh + y) * mw + x])
                .sum();
        }
    }
    // Upsampled to the input and thresholded, over the input pixels the cells can reach.
    let (ux, uy) = (mw as f64 / iw as f64, mh as f64 / ih as f64);
    let span = |c0: usize, c1: usize, r: f64, n: usize| {
        let lo = ((c0 as f64 - 1.0) / r).floor().max(0.0) as usize;
        let hi = (((c1 as f64 + 1.0) / r).ceil() as usize).min(n);
        (lo, hi)
    };
    let (ix0, ix1) = span(cx0, cx1, ux, iw);
    let (iy0, iy1) = span(cy0, cy1, uy, ih);
    let xt: Vec<_> = (ix0..ix1).map(|x| linear_taps(x, ux, mw)).collect();
    let (rw, rh) = (ix1 - ix0, iy1 - iy0);
    let mut input_mask = vec![false; rw * rh];
    for y in iy0..iy1 {
        let (y0, y1, wy) = linear_taps(y, uy, mh);
        for (i, &(x0, x1, wx)) in xt.iter().enumerate() {
            let g = |x: usize, y: usize| f64::from(logit[y * mw + x]);
            let l = (g(x0, y0) * (1.0 - wx) + g(x1, y0) * wx) * (1.0 - wy)
                + (g(x0, y1) * (1.0 - wx) + g(x1, y1) * wx) * wy;
            input_mask[(y - iy0) * rw + i] = l > 0.0;
        }
    }
    let m_at = |x: usize, y: usize| {
        if (ix0..ix1).contains(&x) && (iy0..iy1).contains(&y) {
            f64::from(u8::from(input_mask[(y - iy0) * rw + x - ix0]))
        } else {
            0.0
        }
    };
    // Ultralytics' scale_image: keep input rows/cols int(pad) .. int(size - pad), resize that
    // to the source size (OpenCV bilinear), threshold at 0.5.
    let pad_w = (iw as f64 - sw as f64 * lb.gain) / 2.0;
    let pad_h = (ih as f64 - sh as f64 * lb.gain) / 2.0;
    let (left, top) = (pad_w as usize, pad_h as usize);
    let (right, bottom) = ((iw as f64 - pad_w) as usize, (ih as f64 - pad_h) as usize);
    let (kw, kh) = (right - left, bottom - top);
    let (fx, fy) = (kw as f64 / sw as f64, kh as f64 / sh as f64);
    let mut out = vec![false; sw * sh];
    // Source pixels whose taps can touch the computed input region.
    let back = |i: usize, pad: usize, f: f64, n: usize| {
        (((i as f64 - pad as f64) / f).max(0.0) as usize).min(n)
    };
    let (u0, u1) = (
        back(ix0, left, fx, sw).saturating_sub(2),
        (back(ix1, left, fx, sw) + 2).min(sw),
    );
    let (v0, v1) = (
        back(iy0, top, fy, sh).saturating_sub(2),
        (back(iy1, top, fy, sh) + 2).min(sh),
    );
    for v in v0..v1 {
        let (y0, y1, wy) = linear_taps(v, fy, kh);
        for u in u0..u1 {
            let (x0, x1, wx) = linear_taps(u, fx, kw);
            let g = |x: usize, y: usize| m_at(x + left, y + top);
            let val = (g(x0, y0) * (1.0 - wx) + g(x1, y0) * wx) * (1.0 - wy)
                + (g(x0, y1) * (1.0 - wx) + g(x1, y1) * wx) * wy;
            out[v * sw + u] = val > 0.5;
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 64x64 input: 8x8 anchors at stride 8, then 4x4 at 16, then 2x2 at 32 (84 in all).
    const SIDE: u32 = 64;

    /// One anchor's entry: its index, its distances to the box sides (left, top, right,
    /// bottom, in strides; a whole or a half number of bins) and its class logits.
    struct Cand {
        anchor: usize,
        dist: [f32; 4],
        logits: Vec<f32>,
    }

    /// The head and mask coefficients for `nc` classes with `cands` set and every other
    /// anchor scoring nothing. A whole distance is one bin far above the rest; a half one,
    /// two equal neighbours.
    /// A tensor's dimensions and values.
    type Owned = (Vec<usize>, Vec<f32>);

    fn head(nc: usize, cands: &[Cand]) -> (Owned, Owned) {
        let n = anchors((SIDE, SIDE)).len();
        let c = 4 * BINS + nc;
        let mut data = vec![0f32; c * n];
        for i in 0..n {
            for k in 0..nc {
                data[(4 * BINS + k) * n + i] = -20.0;
            }
        }
        for cand in cands {
            for (j, d) in cand.dist.iter().enumerate() {
                let lo = d.floor() as usize;
                data[(j * BINS + lo) * n + cand.anchor] = 40.0;
                if d.fract() != 0.0 {
                    data[(j * BINS + lo + 1) * n + cand.anchor] = 40.0;
                }
            }
            for (k, l) in cand.logits.iter().enumerate() {
                data[(4 * BINS + k) * n + cand.anchor] = *l;
            }
        }
        let coef: Vec<f32> = (0..COEFFICIENTS * n).map(|v| v as f32).collect();
        ((vec![1, c, n], data), (vec![1, COEFFICIENTS, n], coef))
    }

    fn run(nc: usize, cands: &[Cand]) -> Vec<Detection> {
        let (h, c) = head(nc, cands);
        let lb = Letterbox::new((SIDE, SIDE), (SIDE, SIDE));
        detections((&h).into(), (&c).into(), &lb, &DecodeSettings::default()).unwrap()
    }

    fn logit(p: f32) -> f32 {
        (p / (1.0 - p)).ln()
    }

    #[test]
    fn anchors_are_the_cell_centres_grid_by_grid() {
        let a = anchors((SIDE, 32));
        assert_eq!(a.len(), 8 * 4 + 4 * 2 + 2);
        assert_eq!(a[0], (0.5, 0.5, 8.0));
        assert_eq!(a[9], (1.5, 1.5, 8.0), "row by row");
        assert_eq!(a[32], (0.5, 0.5, 16.0));
        assert_eq!(a[41], (1.5, 0.5, 32.0));
    }

    #[test]
    fn a_box_is_its_anchor_less_and_plus_the_expected_distances_in_strides() {
        // Anchor (3, 2) of the stride-8 grid: centre (3.5, 2.5) cells.
        let d = run(
            1,
            &[Cand {
                anchor: 2 * 8 + 3,
                dist: [1.0, 2.0, 2.5, 1.0],
                logits: vec![logit(0.9)],
            }],
        );
        assert_eq!(d.len(), 1);
        let want = [20.0, 4.0, 48.0, 28.0];
        for (g, w) in d[0].bbox_input.iter().zip(want) {
            assert!((g - w).abs() < 1e-4, "{:?}", d[0].bbox_input);
        }
        assert_eq!(d[0].bbox, d[0].bbox_input, "no letterbox, inside the image");
        assert!((d[0].score - 0.9).abs() < 1e-6);
        // Coefficient k of anchor i is row k, column i.
        let n = 84;
        assert_eq!(d[0].coefficients[0], 19.0);
        assert_eq!(d[0].coefficients[31], (31 * n + 19) as f32);
        // The last anchor: (1, 1) of the stride-32 grid, centre 48 px.
        let d = run(
            1,
            &[Cand {
                anchor: 83,
                dist: [0.5, 0.5, 0.5, 0.5],
                logits: vec![logit(0.5)],
            }],
        );
        for (g, w) in d[0].bbox_input.iter().zip([32.0, 32.0, 64.0, 64.0]) {
            assert!((g - w).abs() < 1e-4, "{:?}", d[0].bbox_input);
        }
    }

    #[test]
    fn nms_is_class_aware_and_thresholds_confidence() {
        // Three anchors of one row giving the same box [20, 4, 48, 28].
        let same_box = |x: usize, logits: Vec<f32>| Cand {
            anchor: 2 * 8 + x,
            dist: [x as f32 - 2.0, 2.0, 5.5 - x as f32, 1.0],
            logits,
        };
        let d = run(
            2,
            &[
                same_box(3, vec![logit(0.9), -20.0]),
                same_box(4, vec![logit(0.8), -20.0]), // same class, IoU 1: suppressed
                same_box(5, vec![-20.0, logit(0.7)]), // other class: kept
                Cand {
                    anchor: 50,
                    dist: [1.0; 4],
                    logits: vec![logit(0.2), logit(0.1)], // below 0.25
                },
                Cand {
                    anchor: 60,
                    dist: [1.0; 4],
                    logits: vec![f32::NAN, f32::NAN],
                },
            ],
        );
        assert_eq!(d.len(), 2);
        assert_eq!((d[0].class, d[1].class), (0, 1));
        assert!((d[0].score - 0.9).abs() < 1e-6 && (d[1].score - 0.7).abs() < 1e-6);
        for (g, w) in d[1].bbox.iter().zip([20.0, 4.0, 48.0, 28.0]) {
            assert!((g - w).abs() < 1e-4, "{:?}", d[1].bbox);
        }
    }

    #[test]
    fn boxes_go_back_through_the_letterbox_and_are_clipped() {
        // 64x32 source into the 64x64 input: 16 px of padding above and below.
        let (h, c) = head(
            1,
            &[Cand {
                anchor: 2 * 8 + 1,
                dist: [3.0, 2.0, 1.0, 1.0],
                logits: vec![logit(0.9)],
            }],
        );
        let lb = Letterbox::new((SIDE, 32), (SIDE, SIDE));
        let d = detections((&h).into(), (&c).into(), &lb, &DecodeSettings::default()).unwrap();
        // Input box [-12, 4, 20, 28]: source [-12, -12, 20, 12], clipped at 0.
        for (g, w) in d[0].bbox.iter().zip([0.0, 0.0, 20.0, 12.0]) {
            assert!((g - w).abs() < 1e-4, "{:?}", d[0].bbox);
        }
        assert!((d[0].bbox_input[0] + 12.0).abs() < 1e-4);
    }

    #[test]
    fn masks_come_from_prototypes_cropped_to_the_box() {
        // 320 input, 80x80 prototypes (stride 4), source 640x480 (gain 0.5, 40 px top pad).
        let lb = Letterbox::new((640, 480), (320, 320));
        let (mh, mw) = (80, 80);
        let mut protos = vec![-1f32; 32 * mh * mw];
        // Prototype 0 is positive over proto cells x 20..40, y 20..40 (input 80..160).
        for y in 20..40 {
            for x in 20..40 {
                protos[y * mw + x] = 1.0;
            }
        }
        let mut coefficients = vec![0f32; 32];
        coefficients[0] = 4.0;
        // A box larger than the blob on the left, cutting it on the right.
        let det = Detection {
            score: 0.9,
            class: 0,
            bbox: [100.0, 40.0, 280.0, 300.0],
            bbox_input: [50.0, 60.0, 140.0, 190.0],
            coefficients,
        };
        let m = mask(&det, &[1, 32, mh, mw], &protos, &lb).unwrap();
        let at = |u: usize, v: usize| m[v * 640 + u];
        // Input (120, 120) = source (240, 160): inside blob and box.
        assert!(at(240, 160));
        // Source (300, 160) is inside the blob (input 150) but outside the box.
        assert!(!at(300, 160));
        // Source (240, 60): input y 70, above the blob.
        assert!(!at(240, 60));
        let area = m.iter().filter(|b| **b).count();
        // Blob in source pixels: x 160..320, y 80..240, box-cropped at x 280: ~120 x 160.
        assert!(
            (area as f64 - 120.0 * 160.0).abs() < 0.1 * 120.0 * 160.0,
            "area {area}"
        );
    }

    #[test]
    fn wrong_layouts_are_errors() {
        let lb = Letterbox::new((SIDE, SIDE), (SIDE, SIDE));
        let ((hs, hd), (cs, cd)) = head(3, &[]);
        let go = |hs: &[usize], hd: &[f32], cs: &[usize], cd: &[f32]| {
            detections(
                View {
                    shape: hs,
                    data: hd,
                },
                View {
                    shape: cs,
                    data: cd,
                },
                &lb,
                &DecodeSettings::default(),
            )
        };
        assert_eq!(go(&hs, &hd, &cs, &cd), Ok(vec![]));
        // No class rows.
        assert!(go(&[1, 64, 84], &hd[..64 * 84], &cs, &cd).is_err());
        // Values short of the shape.
        assert!(go(&hs, &hd[..10], &cs, &cd).is_err());
        assert!(go(&hs, &hd, &cs, &cd[..10]).is_err());
        assert!(go(&hs, &hd, &[1, 16, 84], &cd[..16 * 84]).is_err());
        // Anchors that are not this input's.
        assert!(go(&[1, 67, 10], &hd[..670], &[1, 32, 10], &cd[..320]).is_err());
        let det = Detection {
            score: 1.0,
            class: 0,
            bbox: [0.0; 4],
            bbox_input: [0.0; 4],
            coefficients: vec![0.0; 32],
        };
        assert!(mask(&det, &[1, 16, 4, 4], &[0.0; 256], &lb).is_err());
    }
}
