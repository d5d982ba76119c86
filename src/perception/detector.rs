//! The YOLOv8-seg detector on `tract-onnx`: loads any Ultralytics YOLOv8-seg ONNX export
//! (any class count; the input size is read from the model), optimizes it once, and runs the
//! three stages apart so that the caller can time them: [`Detector::preprocess`] (letterbox),
//! [`Detector::infer`] (the network), [`Detector::postprocess`] (boxes, NMS, masks).
//! The network runs up to the detect head: the export's box decoding, which decodes every
//! anchor, is cut off the graph, and [`decode`] decodes the few anchors that score.
//! The network's matrix products run on the shared compute pool ([`crate::threads`]).

use std::path::{Path, PathBuf};

use tract_linalg::multithread::{multithread_tract_scope, Executor};
use tract_onnx::prelude::*;

use super::decode::{self, DecodeSettings, Detection, LayoutError};
use super::letterbox::Letterbox;
use crate::threads::{self, ComputePool};

pub mod profile;

/// Why the detector could not be built or run.
#[derive(Debug, thiserror::Error)]
pub enum DetectorError {
    /// The model file could not be read.
    #[error("{path}: cannot read the model: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The file is not an ONNX model tract can run, or not a YOLOv8-seg export.
    #[error(
        "{path}: not a usable YOLOv8-seg ONNX model: {message}. Export one with Ultralytics: \
         `yolo export model=best.pt format=onnx imgsz=256,320` (see models/README.md)"
    )]
    Model {
        /// The file.
        path: PathBuf,
        /// What was wrong.
        message: String,
    },
    /// The image does not match what the detector was asked to work on.
    #[error("image is {got} bytes, expected {want} (RGB8 {w}x{h})")]
    Image {
        /// Bytes given.
        got: usize,
        /// Bytes expected.
        want: usize,
        /// Width (px).
        w: u32,
        /// Height (px).
        h: u32,
    },
    /// The network failed while running.
    #[error("inference failed: {0}")]
    Run(String),
    /// The outputs were not YOLOv8-seg outputs.
    #[error(transparent)]
    Layout(#[from] LayoutError),
}

type Plan = Arc<TypedSimplePlan>;

/// The committed avocado model (`models/avocado-yolov8n-seg.onnx`, see `models/README.md`),
/// built in so that the application runs wherever its binary is.
pub const BUILTIN_MODEL: &[u8] = include_bytes!("../../models/avocado-yolov8n-seg.onnx");

/// Name of the built-in model in messages.
pub const BUILTIN_MODEL_NAME: &str = "built-in models/avocado-yolov8n-seg.onnx";

/// A loaded, optimized YOLOv8-seg network.
pub struct Detector {
    plan: Plan,
    /// Network input (width, height) in pixels.
    input: (u32, u32),
    /// Number of classes the model scores.
    classes: usize,
    /// Where the network's matrix products run.
    pool: ComputePool,
    executor: Executor,
    /// Post-processing thresholds.
    pub settings: DecodeSettings,
}

impl std::fmt::Debug for Detector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Detector")
            .field("input", &self.input)
            .field("classes", &self.classes)
            .field("threads", &self.threads())
            .field("settings", &self.settings)
            .finish()
    }
}

/// A letterboxed input ready for [`Detector::infer`].
#[derive(Debug)]
pub struct Input {
    /// The geometry that maps it back to the image.
    pub letterbox: Letterbox,
    tensor: Tensor,
}

/// The network's raw outputs (see [`decode`] for their layout).
#[derive(Debug)]
pub struct RawOutput {
    letterbox: Letterbox,
    head: (Vec<usize>, Vec<f32>),
    coefficients: (Vec<usize>, Vec<f32>),
    protos: (Vec<usize>, Vec<f32>),
}

/// One detected instance: its box and score, and its mask over the whole source image.
#[derive(Debug, Clone, PartialEq)]
pub struct Instance {
    /// Box, score and class.
    pub detection: Detection,
    /// Row-major mask of the source image's size.
    pub mask: Vec<bool>,
}

impl Instance {
    /// Pixels in the mask.
    pub fn mask_area(&self) -> usize {
        self.mask.iter().filter(|&&m| m).count()
    }
}

fn model_err(path: &Path, e: impl std::fmt::Display) -> DetectorError {
    DetectorError::Model {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// The static `[1, 3, H, W]` input size of the model, when it has one.
fn static_input(model: &InferenceModel) -> Option<(u32, u32)> {
    let fact = model.input_fact(0).ok()?;
    let shape = fact.shape.as_concrete_finite().ok()??;
    match *shape {
        [1, 3, h, w] => Some((u32::try_from(w).ok()?, u32::try_from(h).ok()?)),
        _ => None,
    }
}

/// The detect head's raw outputs in an export whose first output is Ultralytics'
/// `cat(dbox, cls.sigmoid(), mask coefficients)`: the tensor the box distributions and class
/// logits are split from (`[1, 64 + nc, N]`) and the mask coefficients (`[1, 32, N]`). Found
/// by the graph's shape (a concatenation of three, the second a sigmoid of the second part of
/// a split), not by node names, which differ between exports.
fn detect_head(model: &InferenceModel) -> Result<[OutletId; 2], String> {
    let refuse = |what: &str| {
        Err(format!(
            "output0 is not a YOLOv8-seg detect head ({what}; expected the concatenation of \
             decoded boxes, sigmoid class scores and mask coefficients)"
        ))
    };
    let out0 = model.outputs[0];
    let cat = model.node(out0.node);
    if !cat.op.name().contains("Concat") || cat.inputs.len() != 3 {
        return refuse(&format!(
            "made by {} of {} inputs",
            cat.op.name(),
            cat.inputs.len()
        ));
    }
    let sigmoid = model.node(cat.inputs[1].node);
    if sigmoid.op.name() != "Sigmoid" || sigmoid.inputs.len() != 1 {
        return refuse(&format!("its class scores made by {}", sigmoid.op.name()));
    }
    let split = model.node(sigmoid.inputs[0].node);
    if !split.op.name().contains("Split") || sigmoid.inputs[0].slot != 1 {
        return refuse(&format!("its class logits made by {}", split.op.name()));
    }
    Ok([split.inputs[0], cat.inputs[2]])
}

/// Output `i` of a run: its shape and values.
fn output(out: &TVec<TValue>, i: usize) -> Result<(Vec<usize>, Vec<f32>), DetectorError> {
    let t = out
        .get(i)
        .ok_or_else(|| DetectorError::Run(format!("output {i} missing")))?;
    let v = t
        .try_as_plain_ram()
        .and_then(|p| p.as_slice::<f32>().map(<[f32]>::to_vec))
        .map_err(|e| DetectorError::Run(format!("output {i}: {e:#}")))?;
    Ok((t.shape().to_vec(), v))
}

impl Detector {
    /// Loads and optimizes the model at `path`. A model exported with dynamic axes runs at
    /// `fallback_input` (width, height), which must then be a multiple of 32.
    pub fn load(
        path: &Path,
        fallback_input: (u32, u32),
        settings: DecodeSettings,
    ) -> Result<Self, DetectorError> {
        let bytes = std::fs::read(path).map_err(|source| DetectorError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_bytes(&bytes, path, fallback_input, settings)
    }

    /// The built-in avocado model.
    pub fn builtin(settings: DecodeSettings) -> Result<Self, DetectorError> {
        Self::from_bytes(
            BUILTIN_MODEL,
            Path::new(BUILTIN_MODEL_NAME),
            (640, 640),
            settings,
        )
    }

    /// As [`Detector::load`], from the file's bytes (`path` names it in messages).
    pub fn from_bytes(
        bytes: &[u8],
        path: &Path,
        fallback_input: (u32, u32),
        settings: DecodeSettings,
    ) -> Result<Self, DetectorError> {
        let t0 = std::time::Instant::now();
        let mut model = tract_onnx::onnx()
            .model_for_read(&mut std::io::Cursor::new(bytes))
            .map_err(|e| model_err(path, format!("{e:#}")))?;
        if model.inputs.len() != 1 || model.outputs.len() != 2 {
            return Err(model_err(
                path,
                format!(
                    "{} inputs and {} outputs, expected 1 image input and 2 outputs \
                     (boxes, mask prototypes)",
                    model.inputs.len(),
                    model.outputs.len()
                ),
            ));
        }
        let [head, coefficients] = detect_head(&model).map_err(|e| model_err(path, e))?;
        let protos = model.outputs[1];
        model
            .select_output_outlets(&[head, coefficients, protos])
            .map_err(|e| model_err(path, format!("{e:#}")))?;
        let input = match static_input(&model) {
            Some(i) => i,
            None => {
                let (w, h) = fallback_input;
                if w == 0 || h == 0 || w % 32 != 0 || h % 32 != 0 {
                    return Err(model_err(
                        path,
                        format!("dynamic input size and fallback {w}x{h} is not a multiple of 32"),
                    ));
                }
                model
                    .set_input_fact(0, f32::fact([1, 3, h as usize, w as usize]).into())
                    .map_err(|e| model_err(path, format!("{e:#}")))?;
                (w, h)
            }
        };
        let parsed_ms = t0.elapsed().as_secs_f64() * 1e3;
        let plan = model
            .into_optimized()
            .and_then(|m| m.into_runnable())
            .map_err(|e| model_err(path, format!("{e:#}")))?;
        let pool = threads::shared().clone();
        let mut det = Self {
            plan,
            input,
            classes: 0,
            executor: pool.tract_executor(),
            pool,
            settings,
        };
        // One run on a blank image proves the output layout now rather than mid-flight.
        let raw = det
            .preprocess(&vec![0; (input.0 * input.1 * 3) as usize], input)
            .and_then(|i| det.infer(i))
            .map_err(|e| model_err(path, e))?;
        match (raw.head.0.as_slice(), raw.coefficients.0.as_slice()) {
            ([1, c, n], [1, k, m])
                if *c > 4 * decode::BINS && *k == decode::COEFFICIENTS && n == m =>
            {
                det.classes = c - 4 * decode::BINS
            }
            (h, c) => {
                return Err(model_err(
                    path,
                    format!(
                        "head {h:?} and mask coefficients {c:?}, expected [1, {} + classes, \
                         anchors] and [1, {}, anchors]",
                        4 * decode::BINS,
                        decode::COEFFICIENTS
                    ),
                ))
            }
        }
        if !matches!(raw.protos.0.as_slice(), [1, k, _, _] if *k == decode::COEFFICIENTS) {
            return Err(model_err(
                path,
                format!(
                    "second output is {:?}, expected [1, 32, h, w] mask prototypes",
                    raw.protos.0
                ),
            ));
        }
        tracing::info!(
            "detector: {} loaded ({}x{} input, {} classes) in {:.0} ms ({parsed_ms:.0} ms parsing)",
            path.display(),
            input.0,
            input.1,
            det.classes,
            t0.elapsed().as_secs_f64() * 1e3
        );
        Ok(det)
    }

    /// Network input (width, height) in pixels.
    pub fn input_size(&self) -> (u32, u32) {
        self.input
    }

    /// Number of classes the model scores.
    pub fn classes(&self) -> usize {
        self.classes
    }

    /// Runs the network's matrix products on `pool` (the default is the shared pool; a
    /// benchmark or a determinism test picks its own size).
    pub fn set_pool(&mut self, pool: &ComputePool) {
        self.executor = pool.tract_executor();
        self.pool = pool.clone();
    }

    /// Threads the network runs on.
    pub fn threads(&self) -> usize {
        self.pool.threads()
    }

    /// The pool the network and the masks are computed on (where the pose stage runs too).
    pub fn pool(&self) -> &ComputePool {
        &self.pool
    }

    /// Letterboxes an RGB8 image of `size` (width, height) into the network input.
    pub fn preprocess(&self, rgb: &[u8], size: (u32, u32)) -> Result<Input, DetectorError> {
        let want = size.0 as usize * size.1 as usize * 3;
        if rgb.len() != want || size.0 == 0 || size.1 == 0 {
            return Err(DetectorError::Image {
                got: rgb.len(),
                want,
                w: size.0,
                h: size.1,
            });
        }
        let letterbox = Letterbox::new(size, self.input);
        let data = self.pool.run(|| letterbox.tensor(rgb));
        let (w, h) = (self.input.0 as usize, self.input.1 as usize);
        let tensor = Tensor::from_shape(&[1, 3, h, w], &data)
            .map_err(|e| DetectorError::Run(format!("{e:#}")))?;
        Ok(Input { letterbox, tensor })
    }

    /// Runs the network.
    pub fn infer(&self, input: Input) -> Result<RawOutput, DetectorError> {
        self.run_network(input, |plan, inputs| plan.run(inputs))
    }

    /// Runs the network once through `run` (a plain run, or one that times its nodes). With
    /// more than one thread the whole network runs on one of the pool's threads, so that each
    /// matrix product splits from inside the pool and wakes only the others (handed in from
    /// the caller's thread, every product woke the whole pool and the caller slept). One
    /// network at a time per pool ([`ComputePool::install_alone`]): a pool thread waiting
    /// inside one product must not take up another caller's network, or tract's per-thread
    /// scratch is borrowed twice and it panics. With one thread it runs on the caller's.
    fn run_network(
        &self,
        input: Input,
        run: impl FnOnce(&Plan, TVec<TValue>) -> TractResult<TVec<TValue>> + Send,
    ) -> Result<RawOutput, DetectorError> {
        let Input { letterbox, tensor } = input;
        let network = || {
            multithread_tract_scope(self.executor.clone(), || {
                run(&self.plan, tvec!(tensor.into()))
            })
        };
        let out = self
            .pool
            .install_alone(network)
            .map_err(|e| DetectorError::Run(format!("{e:#}")))?;
        Ok(RawOutput {
            letterbox,
            head: output(&out, 0)?,
            coefficients: output(&out, 1)?,
            protos: output(&out, 2)?,
        })
    }

    /// Boxes, NMS and one source-resolution mask per kept detection, best score first; the
    /// masks are made in parallel on the detector's pool.
    pub fn postprocess(&self, raw: &RawOutput) -> Result<Vec<Instance>, DetectorError> {
        let dets = decode::detections(
            (&raw.head).into(),
            (&raw.coefficients).into(),
            &raw.letterbox,
            &self.settings,
        )?;
        self.pool
            .run(|| {
                threads::map(dets, |d| {
                    let mask = decode::mask(&d, &raw.protos.0, &raw.protos.1, &raw.letterbox)?;
                    Ok(Instance { detection: d, mask })
                })
            })
            .into_iter()
            .collect()
    }

    /// All three stages.
    pub fn detect(&self, rgb: &[u8], size: (u32, u32)) -> Result<Vec<Instance>, DetectorError> {
        let raw = self.infer(self.preprocess(rgb, size)?)?;
        self.postprocess(&raw)
    }
}

#[cfg(test)]
mod fuzz;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_head_decodes_every_anchor_as_the_export_does() {
        // The export's whole graph, box decoding included, on the same input.
        let whole = tract_onnx::onnx()
            .model_for_read(&mut std::io::Cursor::new(BUILTIN_MODEL))
            .and_then(|m| m.into_optimized())
            .and_then(|m| m.into_runnable())
            .unwrap();
        let det = Detector::builtin(DecodeSettings::default()).unwrap();
        let img = image::open(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/fixtures/ultralytics/00019.png"
        ))
        .unwrap()
        .to_rgb8();
        let input = det.preprocess(img.as_raw(), img.dimensions()).unwrap();
        let out0 = whole.run(tvec!(input.tensor.clone().into())).unwrap();
        let (shape, want) = output(&out0, 0).unwrap();
        let raw = det.infer(input).unwrap();
        let (n, nc) = (shape[2], det.classes());
        assert_eq!(shape, [1, 4 + nc + decode::COEFFICIENTS, raw.head.0[2]]);
        let anchors = decode::anchors(det.input_size());
        let mut scored = 0;
        for (i, &anchor) in anchors.iter().enumerate() {
            let got = decode::anchor_box(&raw.head.1, n, i, anchor);
            for (r, g) in got.iter().enumerate() {
                let w = want[r * n + i];
                assert!(
                    (g - w).abs() < 2e-3,
                    "anchor {i} row {r}: {g} vs the export's {w}"
                );
            }
            for k in 0..nc {
                let logit = raw.head.1[(4 * decode::BINS + k) * n + i];
                let score = 1.0 / (1.0 + (-logit).exp());
                let w = want[(4 + k) * n + i];
                assert!(
                    (score - w).abs() < 1e-5,
                    "anchor {i} class {k}: {score} vs {w}"
                );
                scored += usize::from(w > 0.25);
            }
            for c in 0..decode::COEFFICIENTS {
                let (g, w) = (raw.coefficients.1[c * n + i], want[(4 + nc + c) * n + i]);
                assert!(
                    (g - w).abs() < 1e-4,
                    "anchor {i} coefficient {c}: {g} vs {w}"
                );
            }
        }
        assert!(
            scored > 5,
            "only {scored} anchors score on a frame with fruit"
        );
    }

    #[test]
    fn a_model_without_the_detect_head_is_refused_with_what_was_found() {
        // The tiny model's graph, its first output replaced by the mask prototypes' producer.
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/fixtures/tiny-3class-dynamic.onnx"
        );
        let mut model = tract_onnx::onnx().model_for_path(path).unwrap();
        assert!(detect_head(&model).is_ok());
        let protos = model.outputs[1];
        model.select_output_outlets(&[protos, protos]).unwrap();
        let e = detect_head(&model).unwrap_err();
        assert!(e.contains("not a YOLOv8-seg detect head"), "{e}");
    }
}
