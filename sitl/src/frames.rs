//! Writing rendered frames to disk in the recorded-frames layout the companion replays:
//! `color.png` (RGB8), `depth.png` (16-bit grey, millimetres, aligned to colour),
//! `intrinsics.yaml` (pinhole intrinsics and depth scale) and `truth.json`.

use anyhow::{Context, Result};
use avoharvest::config::IntrinsicsConfig;
use serde::Serialize;
use std::path::Path;

use crate::orchard::{Frame, FruitTruth};

#[derive(Serialize)]
struct Intrinsics<'a> {
    #[serde(flatten)]
    k: &'a IntrinsicsConfig,
    /// Metres per depth unit.
    depth_scale_m: f64,
}

#[derive(Serialize)]
struct Truth<'a> {
    fruits: &'a [FruitTruth],
}

/// Writes the four files of `frame` into `dir` (created when missing).
pub fn write_frame(dir: &Path, frame: &Frame, k: &IntrinsicsConfig) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let color = image::RgbImage::from_raw(frame.width, frame.height, frame.color.clone())
        .context("colour buffer size")?;
    color
        .save(dir.join("color.png"))
        .with_context(|| format!("writing {}", dir.join("color.png").display()))?;
    let depth = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(
        frame.width,
        frame.height,
        frame.depth_mm.clone(),
    )
    .context("depth buffer size")?;
    depth
        .save(dir.join("depth.png"))
        .with_context(|| format!("writing {}", dir.join("depth.png").display()))?;
    let yaml = serde_yaml::to_string(&Intrinsics {
        k,
        depth_scale_m: 0.001,
    })?;
    std::fs::write(dir.join("intrinsics.yaml"), yaml)?;
    let json = serde_json::to_string_pretty(&Truth {
        fruits: &frame.truth,
    })?;
    std::fs::write(dir.join("truth.json"), json)?;
    Ok(())
}
