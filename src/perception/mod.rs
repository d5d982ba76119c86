//! Perception: from a colour image, its aligned depth and the detector's instance masks to
//! fruit poses. Here so far: the detector's pre- and post-processing (Ultralytics letterbox,
//! YOLOv8-seg output decoding with NMS and prototype masks) and the pose stage (the paper's
//! point-cloud pipeline, with a visible-surface correction), and the camera sources (frame
//! protocol, stream and recorded-frames replay). The ONNX runtime (tract) comes next.

pub mod decode;
pub mod letterbox;
pub mod pose;
pub mod source;
