//! Perception: from a colour image, its aligned depth and the detector's instance masks to
//! fruit poses. So far the pose stage (the paper's point-cloud pipeline, with a
//! visible-surface correction); the detector and camera sources come next.

pub mod pose;
