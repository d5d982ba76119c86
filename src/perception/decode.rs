//! Decoding an Ultralytics YOLOv8-seg ONNX export's two outputs into detections with masks,
//! as Ultralytics' own post-processing does:
//! - `output0` is `[1, 4 + nc + 32, N]`: per candidate box centre x, y, width, height (input
//!   pixels), `nc` class scores (already sigmoid), 32 mask coefficients;
//! - `output1` is `[1, 32, mh, mw]`: the mask prototypes.
//!
//! Candidates below the confidence threshold go, then class-aware greedy NMS (IoU 0.7 by
//! default, at most 300 kept). A mask follows Ultralytics' default (`retina_masks=False`)
//! step by step, so that it is the mask Ultralytics would give: `coefficients . prototypes`
//! at prototype resolution, zeroed outside the box (scaled to the prototypes, whole cells),
//! bilinearly upsampled to the network input and taken above 0; then the letterbox padding is
//! cut off and the rest resized bilinearly to the source image and taken above 0.5. Any class
//! count and input size work: they are read from the tensor shapes. Pure.

use super::letterbox::{linear_taps, Letterbox};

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

/// Boxes, scores and NMS from `output0` (`shape` = its dimensions, `data` row-major).
pub fn detections(
    shape: &[usize],
    data: &[f32],
    lb: &Letterbox,
    s: &DecodeSettings,
) -> Result<Vec<Detection>, LayoutError> {
    let (c, n) = match shape {
        [1, c, n] if *c > 36 => (*c, *n),
        _ => {
            return Err(LayoutError(format!(
                "output0 shape {shape:?}, expected [1, 4 + classes + 32, anchors]"
            )))
        }
    };
    if data.len() != c * n {
        return Err(LayoutError(format!(
            "output0 has {} values for shape {shape:?}",
            data.len()
        )));
    }
    let nc = c - 4 - 32;
    let at = |row: usize, i: usize| data[row * n + i];
    let mut cands: Vec<Detection> = Vec::new();
    for i in 0..n {
        let (class, score) = (0..nc)
            .map(|k| (k, at(4 + k, i)))
            .fold((0, f32::NEG_INFINITY), |b, x| if x.1 > b.1 { x } else { b });
        // NaN scores fail this test too.
        if score.partial_cmp(&s.conf) != Some(std::cmp::Ordering::Greater) {
            continue;
        }
        let (cx, cy, w, h) = (at(0, i), at(1, i), at(2, i), at(3, i));
        let (x1, y1) = lb.to_source(f64::from(cx - w / 2.0), f64::from(cy - h / 2.0));
        let (x2, y2) = lb.to_source(f64::from(cx + w / 2.0), f64::from(cy + h / 2.0));
        let (sw, sh) = (f64::from(lb.src.0), f64::from(lb.src.1));
        let bbox = [
            x1.clamp(0.0, sw) as f32,
            y1.clamp(0.0, sh) as f32,
            x2.clamp(0.0, sw) as f32,
            y2.clamp(0.0, sh) as f32,
        ];
        cands.push(Detection {
            score,
            class,
            bbox,
            bbox_input: [cx - w / 2.0, cy - h / 2.0, cx + w / 2.0, cy + h / 2.0],
            coefficients: (0..32).map(|k| at(4 + nc + k, i)).collect(),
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

    /// output0 for `nc` classes from candidate rows (cx, cy, w, h, scores..., coefs...).
    fn output0(nc: usize, cands: &[Vec<f32>]) -> (Vec<usize>, Vec<f32>) {
        let c = 4 + nc + 32;
        let n = cands.len();
        let mut data = vec![0f32; c * n];
        for (i, cand) in cands.iter().enumerate() {
            for (r, v) in cand.iter().enumerate() {
                data[r * n + i] = *v;
            }
        }
        (vec![1, c, n], data)
    }

    fn cand(cx: f32, cy: f32, w: f32, h: f32, scores: &[f32]) -> Vec<f32> {
        let mut v = vec![cx, cy, w, h];
        v.extend_from_slice(scores);
        v.extend(std::iter::repeat_n(0.0, 32));
        v
    }

    #[test]
    fn nms_is_class_aware_and_thresholds_confidence() {
        let lb = Letterbox::new((640, 480), (640, 640));
        let (shape, data) = output0(
            2,
            &[
                cand(100.0, 180.0, 50.0, 60.0, &[0.9, 0.0]),
                cand(102.0, 182.0, 50.0, 60.0, &[0.8, 0.0]), // same class, IoU ~0.87: suppressed
                cand(101.0, 181.0, 50.0, 60.0, &[0.0, 0.7]), // other class: kept
                cand(400.0, 300.0, 40.0, 40.0, &[0.2, 0.1]), // below 0.25
            ],
        );
        let d = detections(&shape, &data, &lb, &DecodeSettings::default()).unwrap();
        assert_eq!(d.len(), 2);
        assert_eq!((d[0].class, d[1].class), (0, 1));
        // Back in source pixels: the 80 px top padding is removed.
        assert_eq!(d[0].bbox, [75.0, 70.0, 125.0, 130.0]);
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
        let lb = Letterbox::new((640, 480), (640, 640));
        assert!(detections(
            &[1, 84, 8400],
            &vec![0.0; 84 * 8400],
            &lb,
            &DecodeSettings::default()
        )
        .is_ok());
        assert!(detections(&[1, 30, 10], &[0.0; 300], &lb, &DecodeSettings::default()).is_err());
        assert!(detections(&[1, 37, 10], &[0.0; 5], &lb, &DecodeSettings::default()).is_err());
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
