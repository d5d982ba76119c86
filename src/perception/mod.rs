//! Perception: from a colour image and its aligned depth to fruit poses. The detector
//! (`tract-onnx` running an Ultralytics YOLOv8-seg export) with its pre- and post-processing
//! (letterbox, output decoding with NMS and prototype masks), the pose stage (the paper's
//! point-cloud pipeline, with a visible-surface correction), the peduncle seen above each
//! fruit (a robust 3D line fit in the depth, the fixer's grasp point on it), the located
//! fruits in the arm frame, the overlay picture, the camera sources (frame protocol, stream
//! and replay), and the worker thread that runs the pipeline off the async runtime.

pub mod decode;
pub mod detector;
pub mod fruits;
pub mod letterbox;
pub mod overlay;
pub mod peduncle;
pub mod pipeline;
pub mod pose;
pub mod source;
pub mod worker;
