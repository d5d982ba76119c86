//! Self-collision model: the UAV chassis and both arms as simple `parry3d` shapes.
//!
//! Arms are capsules along the polyline of their joint origins plus a sphere for the
//! end-effector; the chassis is a list of named cuboids and capsules. parry3d speaks `glam`
//! (f32, mm here); this module is the only place that converts from nalgebra.
//!
//! Each pair of shapes goes to parry's query for that pair, behind a bounding-box pre-test:
//! every rounded shape is its core (a capsule's segment, a ball's centre) grown by its radius,
//! so two touch when their cores are no farther apart than the radii together. parry answers
//! that exactly for the cores: its closed-form segment-segment closest points, its point
//! projections, and GJK between a segment and a cuboid (two polytopes, where it ends in a few
//! steps, or sooner once it proves them farther apart than the radius, or nearer). The planner runs thousands of tests per plan; GJK on the rounded shapes themselves
//! spends most of its iterations creeping along their curved surfaces.

use nalgebra::Point3;
use parry3d::math::{Pose, Rotation, Vector};
use parry3d::query::details::closest_points_segment_segment;
use parry3d::query::gjk::{self, CsoPoint, GJKResult, VoronoiSimplex};
use parry3d::query::{ClosestPoints, PointQuery};
use parry3d::shape::{Capsule, Cuboid, Shape};

use crate::model::robot::config::{ChassisConfig, ShapeGeometry};

/// Most capsules an arm has (4 links).
const MAX_SEGMENTS: usize = 4;

fn vec3(p: &Point3<f64>) -> Vector {
    Vector::new(p.x as f32, p.y as f32, p.z as f32)
}

fn arr3(a: &[f64; 3]) -> Vector {
    Vector::new(a[0] as f32, a[1] as f32, a[2] as f32)
}

/// Axis-aligned box for the cheap pre-test before parry's exact one.
#[derive(Debug, Clone, Copy)]
struct Aabb {
    min: Vector,
    max: Vector,
}

impl Aabb {
    fn overlaps(&self, o: &Aabb) -> bool {
        self.min.cmple(o.max).all() && o.min.cmple(self.max).all()
    }
}

#[derive(Debug, Clone)]
enum Geometry {
    /// The box, and the pose of the arm frame in the box's frame (the inverse of the box's
    /// pose, kept for the queries).
    Cuboid(Cuboid, Pose),
    Capsule(Capsule),
}

impl Geometry {
    fn shape(&self) -> &dyn Shape {
        match self {
            Geometry::Cuboid(c, _) => c,
            Geometry::Capsule(c) => c,
        }
    }

    /// True when the arm part touches this obstacle.
    fn touches(&self, part: Part) -> bool {
        match (self, part) {
            (Geometry::Capsule(c), part) => Part::Capsule(c).touches(part),
            (Geometry::Cuboid(b, box_from_arm), Part::Capsule(c)) => {
                // GJK stops as soon as it proves the two farther apart than the radius, or
                // nearer. It starts from the support point towards the segment's middle (in
                // the box's frame, where the box is centred).
                let towards = (*box_from_arm * c.segment.a.midpoint(c.segment.b))
                    .try_normalize()
                    .unwrap_or(Vector::X);
                let mut simplex = VoronoiSimplex::new();
                simplex.reset(CsoPoint::from_shapes(box_from_arm, b, &c.segment, towards));
                let r =
                    gjk::closest_points(box_from_arm, b, &c.segment, c.radius, false, &mut simplex);
                !matches!(r, GJKResult::NoIntersection(_))
            }
            (Geometry::Cuboid(b, box_from_arm), Part::Ball(center, r)) => {
                b.distance_to_local_point(*box_from_arm * center, true) <= r
            }
        }
    }
}

/// One part of an arm, or a capsule obstacle, in the arm frame.
#[derive(Debug, Clone, Copy)]
enum Part<'a> {
    Capsule(&'a Capsule),
    /// Centre and radius.
    Ball(Vector, f32),
}

impl Part<'_> {
    /// True when the two parts touch.
    fn touches(self, other: Part) -> bool {
        match (self, other) {
            (Part::Capsule(a), Part::Capsule(b)) => !matches!(
                closest_points_segment_segment(
                    &Pose::IDENTITY,
                    &a.segment,
                    &b.segment,
                    a.radius + b.radius
                ),
                ClosestPoints::Disjoint
            ),
            (Part::Capsule(c), Part::Ball(center, r))
            | (Part::Ball(center, r), Part::Capsule(c)) => {
                c.segment.distance_to_local_point(center, true) <= c.radius + r
            }
            (Part::Ball(a, ra), Part::Ball(b, rb)) => a.distance(b) <= ra + rb,
        }
    }
}

/// One named chassis obstacle.
#[derive(Debug, Clone)]
pub struct Obstacle {
    /// Name from the configuration.
    pub name: String,
    geometry: Geometry,
    pose: Pose,
    aabb: Aabb,
}

impl Obstacle {
    /// Corners of the obstacle's bounding box in the arm frame (mm), for drawing.
    pub fn bounds_mm(&self) -> ([f64; 3], [f64; 3]) {
        let (a, b) = (self.aabb.min, self.aabb.max);
        (
            [a.x as f64, a.y as f64, a.z as f64],
            [b.x as f64, b.y as f64, b.z as f64],
        )
    }

    /// A polyline outline of the obstacle for drawing: cuboid corners or capsule axis ends (mm).
    pub fn outline_points(&self) -> Vec<[f64; 3]> {
        match &self.geometry {
            Geometry::Cuboid(c, _) => {
                let h = c.half_extents;
                let mut out = Vec::with_capacity(8);
                for sx in [-1.0, 1.0] {
                    for sy in [-1.0, 1.0] {
                        for sz in [-1.0, 1.0] {
                            let p = self.pose * Vector::new(sx * h.x, sy * h.y, sz * h.z);
                            out.push([p.x as f64, p.y as f64, p.z as f64]);
                        }
                    }
                }
                out
            }
            Geometry::Capsule(c) => [c.segment.a, c.segment.b]
                .iter()
                .map(|p| [p.x as f64, p.y as f64, p.z as f64])
                .collect(),
        }
    }

    /// Capsule radius, or zero for a cuboid (drawing).
    pub fn radius_mm(&self) -> f64 {
        match &self.geometry {
            Geometry::Cuboid(..) => 0.0,
            Geometry::Capsule(c) => c.radius as f64,
        }
    }
}

/// An arm in one configuration, as collision shapes.
#[derive(Debug, Clone)]
pub struct ArmShape {
    segments: [Capsule; MAX_SEGMENTS],
    n: usize,
    tip: Vector,
    tip_radius: f32,
    aabbs: [Aabb; MAX_SEGMENTS + 1],
}

impl ArmShape {
    /// Capsules along `points` (joint origins, base first) with one radius per link, and a
    /// sphere of `ee_radius` at the last point (all mm).
    pub fn new(points: &[Point3<f64>], radii: &[f64], ee_radius: f64) -> Self {
        debug_assert!(points.len() == radii.len() + 1 && radii.len() <= MAX_SEGMENTS);
        let zero = Capsule::new(Vector::ZERO, Vector::ZERO, 0.0);
        let mut segments = [zero; MAX_SEGMENTS];
        let mut aabbs = [Aabb {
            min: Vector::ZERO,
            max: Vector::ZERO,
        }; MAX_SEGMENTS + 1];
        let n = radii.len();
        for i in 0..n {
            let (a, b, r) = (vec3(&points[i]), vec3(&points[i + 1]), radii[i] as f32);
            segments[i] = Capsule::new(a, b, r);
            aabbs[i] = Aabb {
                min: a.min(b) - Vector::splat(r),
                max: a.max(b) + Vector::splat(r),
            };
        }
        let tip = vec3(&points[n]);
        let r = ee_radius as f32;
        aabbs[n] = Aabb {
            min: tip - Vector::splat(r),
            max: tip + Vector::splat(r),
        };
        Self {
            segments,
            n,
            tip,
            tip_radius: r,
            aabbs,
        }
    }

    /// Every part with its bounding box; the end-effector ball last.
    fn parts(&self) -> impl Iterator<Item = (Part<'_>, &Aabb)> {
        let links = self.segments[..self.n]
            .iter()
            .zip(&self.aabbs)
            .map(|(c, b)| (Part::Capsule(c), b));
        let ee = std::iter::once((Part::Ball(self.tip, self.tip_radius), &self.aabbs[self.n]));
        links.chain(ee)
    }
}

/// The chassis obstacles and the arm-vs-arm test.
#[derive(Debug, Clone)]
pub struct CollisionModel {
    obstacles: Vec<Obstacle>,
}

impl CollisionModel {
    /// Builds the obstacles from a validated configuration.
    pub fn new(cfg: &ChassisConfig) -> Self {
        let obstacles = cfg
            .shapes
            .iter()
            .map(|s| {
                let (geometry, pose) = match &s.geometry {
                    ShapeGeometry::Cuboid {
                        center_mm,
                        half_extents_mm,
                        rpy_deg,
                    } => {
                        let [r, p, y] = rpy_deg.map(|d| d.to_radians() as f32);
                        let rot = Rotation::from_rotation_z(y)
                            * Rotation::from_rotation_y(p)
                            * Rotation::from_rotation_x(r);
                        let pose = Pose::from_parts(arr3(center_mm), rot);
                        (
                            Geometry::Cuboid(Cuboid::new(arr3(half_extents_mm)), pose.inverse()),
                            pose,
                        )
                    }
                    ShapeGeometry::Capsule {
                        a_mm,
                        b_mm,
                        radius_mm,
                    } => (
                        Geometry::Capsule(Capsule::new(arr3(a_mm), arr3(b_mm), *radius_mm as f32)),
                        Pose::IDENTITY,
                    ),
                };
                let bb = geometry.shape().compute_aabb(&pose);
                Obstacle {
                    name: s.name.clone(),
                    geometry,
                    pose,
                    aabb: Aabb {
                        min: bb.mins,
                        max: bb.maxs,
                    },
                }
            })
            .collect();
        Self { obstacles }
    }

    /// The chassis obstacles.
    pub fn obstacles(&self) -> &[Obstacle] {
        &self.obstacles
    }

    /// The first chassis obstacle the arm touches, if any.
    pub fn arm_vs_chassis(&self, arm: &ArmShape) -> Option<&Obstacle> {
        for (part, bb) in arm.parts() {
            for o in &self.obstacles {
                if bb.overlaps(&o.aabb) && o.geometry.touches(part) {
                    return Some(o);
                }
            }
        }
        None
    }

    /// The first chassis obstacle a sphere touches, if any: an end-effector at `center` collides
    /// whatever the joints, so callers can skip the IK.
    pub fn ball_vs_chassis(&self, center: &Point3<f64>, radius: f64) -> Option<&Obstacle> {
        let c = vec3(center);
        let r = radius as f32;
        let bb = Aabb {
            min: c - Vector::splat(r),
            max: c + Vector::splat(r),
        };
        self.obstacles
            .iter()
            .find(|o| bb.overlaps(&o.aabb) && o.geometry.touches(Part::Ball(c, r)))
    }

    /// True when the two arms touch each other.
    pub fn arm_vs_arm(&self, a: &ArmShape, b: &ArmShape) -> bool {
        a.parts()
            .any(|(pa, ba)| b.parts().any(|(pb, bb)| ba.overlaps(bb) && pa.touches(pb)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use parry3d::query::intersection_test;
    use parry3d::shape::Ball;

    /// A test with every radius grown by its argument (mm).
    type Check<'a> = &'a dyn Fn(f32) -> bool;

    /// A fixed spread of points in a 300 mm cube (no randomness needed).
    fn point(k: usize) -> Vector {
        let c = |m: usize| ((k * m + 7) % 301) as f32 - 150.0;
        Vector::new(c(37), c(101), c(163))
    }

    /// Each pair test against parry's general intersection test on the rounded shapes
    /// themselves (GJK through the query dispatcher), over a fixed spread of poses: where the
    /// general test finds the shapes shrunk by `EPS` touching, the pair test must too, and
    /// where the pair test finds them touching, the general test must with them grown by
    /// `EPS` (the two may round differently closer than that).
    #[test]
    fn pair_tests_agree_with_parrys_general_intersection_test() {
        const EPS: f32 = 0.01;
        let general = |p1: &Pose, s1: &dyn Shape, p2: &Pose, s2: &dyn Shape| {
            intersection_test(p1, s1, p2, s2).unwrap().intersecting
        };
        let cuboid = Cuboid::new(Vector::new(40.0, 25.0, 60.0));
        let box_pose = Pose::from_parts(
            Vector::new(10.0, -20.0, 5.0),
            Rotation::from_rotation_z(0.3) * Rotation::from_rotation_y(-0.2),
        );
        let id = Pose::IDENTITY;
        let mut outcomes = [0usize; 2];
        for k in 0..3000 {
            let (a0, a1, b0, b1) = (
                point(4 * k),
                point(4 * k + 1),
                point(4 * k + 2),
                point(4 * k + 3),
            );
            let (ra, rb) = (2.0 + (k % 37) as f32, 1.0 + (k % 23) as f32);
            let (ca, cb) = (a0, b0);
            // (pair test, general test) with every radius grown by `dr`.
            let cases: [(Check, Check); 5] = [
                (
                    &|dr| {
                        let (a, b) = (Capsule::new(a0, a1, ra + dr), Capsule::new(b0, b1, rb + dr));
                        Part::Capsule(&a).touches(Part::Capsule(&b))
                    },
                    &|dr| {
                        let (a, b) = (Capsule::new(a0, a1, ra + dr), Capsule::new(b0, b1, rb + dr));
                        general(&id, &a, &id, &b)
                    },
                ),
                (
                    &|dr| {
                        Part::Capsule(&Capsule::new(a0, a1, ra + dr))
                            .touches(Part::Ball(cb, rb + dr))
                    },
                    &|dr| {
                        let a = Capsule::new(a0, a1, ra + dr);
                        general(&id, &a, &Pose::from_translation(cb), &Ball::new(rb + dr))
                    },
                ),
                (
                    &|dr| Part::Ball(ca, ra + dr).touches(Part::Ball(cb, rb + dr)),
                    &|dr| {
                        let (pa, pb) = (Pose::from_translation(ca), Pose::from_translation(cb));
                        general(&pa, &Ball::new(ra + dr), &pb, &Ball::new(rb + dr))
                    },
                ),
                (
                    &|dr| {
                        let g = Geometry::Cuboid(cuboid, box_pose.inverse());
                        g.touches(Part::Capsule(&Capsule::new(a0, a1, ra + dr)))
                    },
                    &|dr| general(&box_pose, &cuboid, &id, &Capsule::new(a0, a1, ra + dr)),
                ),
                (
                    &|dr| {
                        Geometry::Cuboid(cuboid, box_pose.inverse())
                            .touches(Part::Ball(cb, rb + dr))
                    },
                    &|dr| {
                        let ball = Ball::new(rb + dr);
                        general(&box_pose, &cuboid, &Pose::from_translation(cb), &ball)
                    },
                ),
            ];
            for (i, (pair, gjk)) in cases.iter().enumerate() {
                let touch = pair(0.0);
                outcomes[usize::from(touch)] += 1;
                if gjk(-EPS) {
                    assert!(
                        touch,
                        "case {i}, k = {k}: parry's general test finds a touch"
                    );
                }
                if touch {
                    assert!(
                        gjk(EPS),
                        "case {i}, k = {k}: parry's general test finds no touch"
                    );
                }
            }
        }
        // Both answers come up often.
        assert!(outcomes.iter().all(|&n| n > 1000), "{outcomes:?}");
    }
}
