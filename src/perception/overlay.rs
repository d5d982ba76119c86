//! The detection overlay: each fruit's mask tinted over the colour image, its box, its pose
//! axes (x red, y green, z blue, half the box size long) projected with the intrinsics, and
//! its rank and score. Returns the picture; writing it is the caller's business.

use image::RgbImage;
use nalgebra::{Point3, Vector3};
use plotters::prelude::*;

use super::detector::Instance;
use super::fruits::Fruit;
use crate::model::camera::Camera;
use crate::plot::{err, text, PlotError};

const PALETTE: [(u8, u8, u8); 6] = [
    (255, 64, 200),
    (0, 220, 255),
    (255, 200, 0),
    (120, 255, 80),
    (255, 120, 40),
    (170, 120, 255),
];

/// Draws `fruits` (closest first, numbered from 1) over `rgb` (the camera's image size);
/// `instances` supplies the masks (each fruit names its instance).
pub fn draw(
    rgb: &[u8],
    camera: &Camera,
    instances: &[Instance],
    fruits: &[Fruit],
) -> Result<RgbImage, PlotError> {
    let (w, h) = (camera.intrinsics.width, camera.intrinsics.height);
    let mut buf = rgb.to_vec();
    if buf.len() != (w * h * 3) as usize {
        return Err(PlotError::new(format!(
            "image has {} bytes, the intrinsics say {w}x{h} RGB8",
            buf.len()
        )));
    }
    for (n, f) in fruits.iter().enumerate() {
        let (r, g, b) = PALETTE[n % PALETTE.len()];
        let Some(inst) = instances.get(f.instance) else {
            continue;
        };
        for (px, _) in buf.chunks_exact_mut(3).zip(&inst.mask).filter(|(_, &m)| m) {
            px[0] = ((u16::from(px[0]) + u16::from(r)) / 2) as u8;
            px[1] = ((u16::from(px[1]) + u16::from(g)) / 2) as u8;
            px[2] = ((u16::from(px[2]) + u16::from(b)) / 2) as u8;
        }
    }
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        for (n, f) in fruits.iter().enumerate() {
            let (r, g, b) = PALETTE[n % PALETTE.len()];
            let c = RGBColor(r, g, b);
            let [x1, y1, x2, y2] = f.bbox_px.map(|v| v.round() as i32);
            root.draw(&Rectangle::new([(x1, y1), (x2, y2)], c.stroke_width(2)))
                .map_err(err)?;
            let o = f.pose.center_m;
            let px = |p: &Point3<f64>| {
                camera
                    .project(p)
                    .map(|(u, v)| (u.round() as i32, v.round() as i32))
            };
            for (axis, color) in [(0, RED), (1, GREEN), (2, BLUE)] {
                let len = f.pose.extents_m[axis] / 2.0;
                let tip = o + f.pose.axes * (Vector3::ith(axis, 1.0) * len);
                if let (Some(a), Some(t)) = (px(&o), px(&tip)) {
                    root.draw(&PathElement::new(vec![a, t], color.stroke_width(2)))
                        .map_err(err)?;
                }
            }
            let label = format!("{} {:.2}", n + 1, f.score);
            text(&root, x1, (y1 - 10).max(0), &label, 1, &c)?;
        }
        root.present().map_err(err)?;
    }
    RgbImage::from_raw(w, h, buf).ok_or_else(|| PlotError::new("overlay buffer size"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::perception::decode::Detection;
    use crate::perception::pose::FruitPose;
    use nalgebra::Rotation3;

    #[test]
    fn masks_boxes_and_axes_are_drawn_and_a_wrong_size_is_refused() {
        let cam = Camera::new(&Config::builtin().unwrap().camera);
        let (w, h) = (
            cam.intrinsics.width as usize,
            cam.intrinsics.height as usize,
        );
        let rgb = vec![0u8; w * h * 3];
        let mut mask = vec![false; w * h];
        for v in 200..280 {
            for u in 280..360 {
                mask[v * w + u] = true;
            }
        }
        let bbox = [280.0, 200.0, 360.0, 280.0];
        let inst = Instance {
            detection: Detection {
                score: 0.9,
                class: 0,
                bbox,
                bbox_input: [0.0; 4],
                coefficients: vec![],
            },
            mask,
        };
        let c = Point3::new(0.0, 0.0, 0.5);
        let fruit = Fruit {
            instance: 0,
            score: 0.9,
            class: 0,
            bbox_px: bbox,
            mask_area_px: 6400,
            pose: FruitPose {
                center_m: c,
                centroid_m: c,
                axes: Rotation3::identity(),
                euler_rad: [0.0; 3],
                extents_m: [0.06, 0.06, 0.06],
                points: 6400,
                candidates: 6400,
                hidden_share: 0.0,
            },
            position_arm_m: c,
            feasible: true,
            peduncle: Err(crate::perception::peduncle::PeduncleError::TooFewPoints(0)),
            peduncle_arm_m: None,
            shape_grasp_arm_m: c,
            at_frame_edge: false,
        };
        let img = draw(&rgb, &cam, &[inst], std::slice::from_ref(&fruit)).unwrap();
        assert_eq!(img.dimensions(), (w as u32, h as u32));
        // Inside the mask, tinted with the first colour (halfway from black).
        assert_eq!(img.get_pixel(300, 260).0, [127, 32, 100]);
        // Outside, untouched.
        assert_eq!(img.get_pixel(10, 470).0, [0, 0, 0]);
        // The x axis runs right from the centre (the image centre), in red.
        let p = img.get_pixel(330, 240).0;
        assert!(p[0] > 200 && p[1] < 50, "{p:?}");
        assert!(draw(&rgb[..10], &cam, &[], &[fruit]).is_err());
    }
}
