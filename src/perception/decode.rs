//! Decoding an Ultralytics YOLOv8-seg ONNX export's two outputs into detections with masks,
//! as Ultralytics' own post-processing does:
//! - `output0` is `[1, 4 + nc + 32, N]`: per candidate box centre x, y, width, height (input
//!   pixels), `nc` class scores (already sigmoid), 32 mask coefficients;
//! - `output1` is `[1, 32, mh, mw]`: the mask prototypes.
//!
//! Candidates below the confidence threshold go, then class-aware greedy NMS (IoU 0.7 by
//! default, at most 300 kept); a mask is `sigmoid(coefficients . prototypes)`, cropped to its
//! box and taken above 0.5, sampled here directly at every source-image pixel through the
//! letterbox (bilinear on the prototypes). Any class count and input size work: they are read
//! from the tensor shapes. Pure.

use super::letterbox::Letterbox;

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
    let mut logit = vec![0f32; mh * mw];
    for (c, &coef) in det.coefficients.iter().enumerate() {
        if coef == 0.0 {
            continue;
        }
        for (l, p) in logit
            .iter_mut()
            .zip(&protos[c * mh * mw..(c + 1) * mh * mw])
        {
            *l += coef * p;
        }
    }
    let (sw, sh) = (lb.src.0 as usize, lb.src.1 as usize);
    let (sx, sy) = (
        mw as f64 / f64::from(lb.dst.0),
        mh as f64 / f64::from(lb.dst.1),
    );
    let mut out = vec![false; sw * sh];
    let [x1, y1, x2, y2] = det.bbox.map(f64::from);
    for v in (y1.floor().max(0.0) as usize)..(y2.ceil() as usize).min(sh) {
        for u in (x1.floor().max(0.0) as usize)..(x2.ceil() as usize).min(sw) {
            let (cu, cv) = (u as f64 + 0.5, v as f64 + 0.5);
            if cu < x1 || cu > x2 || cv < y1 || cv > y2 {
                continue;
            }
            let (ix, iy) = lb.to_input(cu, cv);
            // Bilinear on prototype cell centres, clamped at the edges.
            let (px, py) = (
                (ix * sx - 0.5).clamp(0.0, (mw - 1) as f64),
                (iy * sy - 0.5).clamp(0.0, (mh - 1) as f64),
            );
            let (x0, y0) = (px.floor() as usize, py.floor() as usize);
            let (x1i, y1i) = ((x0 + 1).min(mw - 1), (y0 + 1).min(mh - 1));
            let (fx, fy) = ((px - x0 as f64) as f32, (py - y0 as f64) as f32);
            let g = |x: usize, y: usize| logit[y * mw + x];
            let l = (g(x0, y0) * (1.0 - fx) + g(x1i, y0) * fx) * (1.0 - fy)
                + (g(x0, y1i) * (1.0 - fx) + g(x1i, y1i) * fx) * fy;
            // sigmoid(l) > 0.5  <=>  l > 0
            out[v * sw + u] = l > 0.0;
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
            coefficients: vec![0.0; 32],
        };
        assert!(mask(&det, &[1, 16, 4, 4], &[0.0; 256], &lb).is_err());
    }
}
