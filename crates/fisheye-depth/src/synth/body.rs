//! Arms and hands in front of the cameras (varied scenes): capsules for the upper arm, forearm
//! and fingers and a sphere for the palm, posed in the body frame (x right, y down, z forward)
//! by a deterministic reach-in, hold, withdraw schedule, and moved to the world with the
//! frame's `world_from_body`. Also the exact ray-capsule intersection the renderer uses.
//!
//! Body parts are curved: each has one label (from [`BODY_FIRST_LABEL`]) that is NOT planar.

use glam::{DAffine3, DVec3};

use super::prng::SplitMix64;
use super::scene::BODY_FIRST_LABEL;

/// Body parts per arm: upper arm, forearm, palm, fingers, thumb.
pub const PARTS_PER_ARM: usize = 5;
/// Body parts in a frame at most (two arms).
pub const MAX_BODY_PARTS: usize = 2 * PARTS_PER_ARM;
/// The schedule is drawn for this long; later the arms stay down.
const SCHEDULE_S: f64 = 1200.0;

/// A capsule (the points within `radius` of the segment `a`..`b`) in the world frame; a sphere
/// when `a == b`. `u` and `v` are unit vectors perpendicular to the axis, fixed to the part,
/// that anchor its skin texture.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BodyPart {
    pub a: DVec3,
    pub b: DVec3,
    pub radius: f64,
    pub label: u16,
    pub albedo: f32,
    pub u: DVec3,
    pub v: DVec3,
}

impl BodyPart {
    /// Distance along `direction` (any length; the result is in units of `direction`) from
    /// `origin` to the first point of the capsule's surface, `None` when missed or when the
    /// origin is inside.
    pub fn intersect(&self, origin: DVec3, direction: DVec3) -> Option<f64> {
        if self.signed_distance(origin) <= 0.0 {
            return None;
        }
        let mut best = f64::INFINITY;
        let dd = direction.length_squared();
        // The capsule is the union of the two end spheres and the cylinder between them; the
        // first entry into a union is the first entry into any of its parts (the cylinder's end
        // discs lie inside the spheres, so only its side matters).
        for centre in [self.a, self.b] {
            let oc = origin - centre;
            let half_b = oc.dot(direction);
            let c = oc.length_squared() - self.radius * self.radius;
            let discriminant = half_b * half_b - dd * c;
            if c > 0.0 && discriminant >= 0.0 {
                let t = (-half_b - discriminant.sqrt()) / dd;
                if t > 0.0 && t < best {
                    best = t;
                }
            }
        }
        let axis = self.b - self.a;
        let axis_sq = axis.length_squared();
        if axis_sq > 0.0 {
            let oa = origin - self.a;
            let axis_dir = axis.dot(direction);
            let axis_oa = axis.dot(oa);
            let qa = axis_sq * dd - axis_dir * axis_dir;
            let qb = axis_sq * oa.dot(direction) - axis_oa * axis_dir;
            let qc = axis_sq * oa.length_squared()
                - axis_oa * axis_oa
                - self.radius * self.radius * axis_sq;
            let discriminant = qb * qb - qa * qc;
            if qa > 0.0 && qc > 0.0 && discriminant >= 0.0 {
                let t = (-qb - discriminant.sqrt()) / qa;
                let along = axis_oa + t * axis_dir;
                if t > 0.0 && t < best && along >= 0.0 && along <= axis_sq {
                    best = t;
                }
            }
        }
        best.is_finite().then_some(best)
    }

    /// Outward unit normal at a surface point.
    pub fn normal(&self, point: DVec3) -> DVec3 {
        (point - self.closest_on_axis(point)) / self.radius
    }

    /// The point of the axis segment nearest to `point`.
    pub fn closest_on_axis(&self, point: DVec3) -> DVec3 {
        let axis = self.b - self.a;
        let axis_sq = axis.length_squared();
        if axis_sq == 0.0 {
            return self.a;
        }
        let s = ((point - self.a).dot(axis) / axis_sq).clamp(0.0, 1.0);
        self.a + axis * s
    }

    /// Distance from `point` to the surface (negative inside).
    pub fn signed_distance(&self, point: DVec3) -> f64 {
        (point - self.closest_on_axis(point)).length() - self.radius
    }

    /// Centre and radius of a sphere holding the part.
    pub fn bounding_sphere(&self) -> (DVec3, f64) {
        (
            (self.a + self.b) * 0.5,
            (self.b - self.a).length() * 0.5 + self.radius,
        )
    }

    /// The part moved by `transform` (a rigid motion).
    #[must_use]
    pub fn transformed(&self, transform: &DAffine3) -> Self {
        Self {
            a: transform.transform_point3(self.a),
            b: transform.transform_point3(self.b),
            u: transform.transform_vector3(self.u),
            v: transform.transform_vector3(self.v),
            ..*self
        }
    }
}

/// One reach: the hand moves in from the rest pose, holds near `target` (drifting slowly) and
/// goes back.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Reach {
    start_s: f64,
    entering_s: f64,
    hold_s: f64,
    withdraw_s: f64,
    /// Palm centre while holding, in the body frame.
    target: DVec3,
    /// Drift of the hand while holding (amplitude per axis, metres) and its frequency.
    drift: DVec3,
    drift_hz: f64,
    /// Finger direction (unit, body frame).
    pointing: DVec3,
}

impl Reach {
    fn end_s(&self) -> f64 {
        self.start_s + self.entering_s + self.hold_s + self.withdraw_s
    }

    /// How far the arm is out at `time_s`: 0 at rest, 1 holding, smooth in between.
    fn weight(&self, time_s: f64) -> f64 {
        let t = time_s - self.start_s;
        let w = if t <= 0.0 || time_s >= self.end_s() {
            0.0
        } else if t < self.entering_s {
            t / self.entering_s
        } else if t < self.entering_s + self.hold_s {
            1.0
        } else {
            1.0 - (t - self.entering_s - self.hold_s) / self.withdraw_s
        };
        w * w * (3.0 - 2.0 * w)
    }
}

/// The arms of one sequence: skin, proportions and when each hand reaches into view.
#[derive(Clone, Debug, PartialEq)]
pub struct Arms {
    albedo: f32,
    upper_radius_m: f64,
    forearm_radius_m: f64,
    /// Reaches of the right (0) and left (1) arm, in time order.
    reaches: [Vec<Reach>; 2],
}

impl Arms {
    /// The arms of a sequence seeded by `seed`: on average about 40 % of the time at least one
    /// hand is out in front of the cameras.
    pub fn new(seed: u64) -> Self {
        let mut rng = SplitMix64::for_stream(seed, 5);
        let albedo = rng.range(0.35, 0.7) as f32;
        let upper_radius_m = rng.range(0.042, 0.05);
        let forearm_radius_m = rng.range(0.03, 0.038);
        let mut reaches = [Vec::new(), Vec::new()];
        let mut time_s = rng.range(0.0, 4.0);
        while time_s < SCHEDULE_S {
            let which = rng.below(10);
            let sides: &[usize] = match which {
                0..=4 => &[0],
                5..=7 => &[1],
                _ => &[0, 1],
            };
            let entering_s = rng.range(0.8, 1.6);
            let hold_s = rng.range(1.0, 3.5);
            let withdraw_s = rng.range(0.8, 1.6);
            for &side in sides {
                let sign = if side == 0 { 1.0 } else { -1.0 };
                let depth = rng.range(0.2, 0.8);
                // Further out, the hand may be higher and further to the side.
                let target = DVec3::new(
                    sign * rng.range(-0.05, 0.12 + 0.2 * depth),
                    rng.range(0.02, 0.32) - 0.1 * depth,
                    depth,
                );
                let pointing =
                    DVec3::new(sign * rng.range(-0.5, 0.3), rng.range(-0.2, 0.4), 1.0).normalize();
                reaches[side].push(Reach {
                    start_s: time_s,
                    entering_s,
                    hold_s,
                    withdraw_s,
                    target,
                    drift: DVec3::new(
                        rng.range(0.0, 0.08),
                        rng.range(0.0, 0.06),
                        rng.range(0.0, 0.08).min(depth - 0.2),
                    ),
                    drift_hz: rng.range(0.15, 0.5),
                    pointing,
                });
            }
            time_s += entering_s + hold_s + withdraw_s + rng.range(3.0, 10.0);
        }
        Self {
            albedo,
            upper_radius_m,
            forearm_radius_m,
            reaches,
        }
    }

    /// Appends the visible body parts at `time_s`, moved to the world by `world_from_body`.
    pub fn parts_at(&self, time_s: f64, world_from_body: &DAffine3, parts: &mut Vec<BodyPart>) {
        for (side, reaches) in self.reaches.iter().enumerate() {
            // The reach in progress, if any (reaches of one arm never overlap).
            let index = reaches.partition_point(|reach| reach.end_s() <= time_s);
            let Some(reach) = reaches.get(index) else {
                continue;
            };
            let weight = reach.weight(time_s);
            if weight <= 0.0 {
                continue;
            }
            let first = parts.len();
            self.arm(side, reach, time_s, weight, parts);
            for part in &mut parts[first..] {
                *part = part.transformed(world_from_body);
            }
        }
    }

    /// The parts of one arm in the body frame.
    fn arm(&self, side: usize, reach: &Reach, time_s: f64, weight: f64, parts: &mut Vec<BodyPart>) {
        let sign = if side == 0 { 1.0 } else { -1.0 };
        let shoulder = DVec3::new(sign * 0.19, 0.27, -0.1);
        // At rest the arm hangs down beside the body, behind the cameras.
        let rest_palm = DVec3::new(sign * 0.24, 0.85, -0.08);
        let rest_pointing = DVec3::Y;
        let phase = std::f64::consts::TAU * reach.drift_hz * (time_s - reach.start_s);
        let drift = DVec3::new(
            reach.drift.x * phase.sin(),
            reach.drift.y * (0.7 * phase + 1.0).sin(),
            reach.drift.z * (0.5 * phase + 2.0).sin(),
        );
        let palm = rest_palm.lerp(reach.target + drift, weight);
        let pointing = rest_pointing.lerp(reach.pointing, weight).normalize();
        let wrist = palm - pointing * 0.06;
        // The elbow bends down and out.
        let elbow = elbow(shoulder, wrist, DVec3::new(sign * 0.5, 1.0, -0.2));
        let side_dir = pointing.cross(DVec3::Y).normalize_or(DVec3::X);
        let first_label = BODY_FIRST_LABEL + (side * PARTS_PER_ARM) as u16;
        let make = |index: usize, a: DVec3, b: DVec3, radius: f64| {
            let axis = (b - a).normalize_or(pointing);
            let u = axis.any_orthonormal_vector();
            BodyPart {
                a,
                b,
                radius,
                label: first_label + index as u16,
                albedo: self.albedo,
                u,
                v: axis.cross(u),
            }
        };
        parts.push(make(0, shoulder, elbow, self.upper_radius_m));
        parts.push(make(1, elbow, wrist, self.forearm_radius_m));
        parts.push(make(2, palm, palm, 0.045));
        parts.push(make(
            3,
            palm + pointing * 0.04,
            palm + pointing * 0.11,
            0.022,
        ));
        parts.push(make(
            4,
            palm + side_dir * (sign * 0.035),
            palm + side_dir * (sign * 0.06) + pointing * 0.04,
            0.013,
        ));
    }
}

/// Upper arm and forearm lengths (metres).
const UPPER_ARM_M: f64 = 0.3;
const FOREARM_M: f64 = 0.27;

/// The elbow of an arm from `shoulder` to `wrist` (two-bone inverse kinematics with the lengths
/// above): on the circle of possible elbows, the point furthest towards `pole`; the arm is
/// straight when the wrist is out of reach.
fn elbow(shoulder: DVec3, wrist: DVec3, pole: DVec3) -> DVec3 {
    let reach = wrist - shoulder;
    let distance = reach.length().clamp(0.05, UPPER_ARM_M + FOREARM_M);
    let along_unit = reach.normalize_or(DVec3::Y);
    let along = (UPPER_ARM_M * UPPER_ARM_M - FOREARM_M * FOREARM_M + distance * distance)
        / (2.0 * distance);
    let out = (UPPER_ARM_M * UPPER_ARM_M - along * along).max(0.0).sqrt();
    let sideways = (pole - along_unit * pole.dot(along_unit)).normalize_or(DVec3::Y);
    shoulder + along_unit * along + sideways * out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn capsule(a: DVec3, b: DVec3, radius: f64) -> BodyPart {
        BodyPart {
            a,
            b,
            radius,
            label: BODY_FIRST_LABEL,
            albedo: 0.5,
            u: DVec3::X,
            v: DVec3::Y,
        }
    }

    /// The first crossing of the surface along the ray by marching the signed distance (sphere
    /// tracing) and then bisecting: a reference that knows nothing of the closed form.
    fn marched(part: &BodyPart, origin: DVec3, direction: DVec3) -> Option<f64> {
        let unit = direction.normalize();
        let mut t = 0.0;
        for _ in 0..10_000 {
            let d = part.signed_distance(origin + unit * t);
            if d < 1e-7 {
                let (mut low, mut high) = ((t - 1e-6).max(0.0), t + 1e-6);
                while part.signed_distance(origin + unit * high) > 0.0 {
                    high += 1e-6;
                }
                for _ in 0..100 {
                    let mid = 0.5 * (low + high);
                    if part.signed_distance(origin + unit * mid) > 0.0 {
                        low = mid;
                    } else {
                        high = mid;
                    }
                }
                return Some(0.5 * (low + high) / direction.length());
            }
            t += d;
            if t > 100.0 {
                return None;
            }
        }
        None
    }

    #[test]
    fn ray_capsule_intersection_matches_a_marched_reference() {
        let mut rng = SplitMix64::new(9);
        let mut hits = 0;
        for _ in 0..4000 {
            let a = DVec3::new(
                rng.range(-0.3, 0.3),
                rng.range(-0.3, 0.3),
                rng.range(0.5, 1.0),
            );
            let b = if rng.below(4) == 0 {
                a
            } else {
                a + DVec3::new(
                    rng.range(-0.3, 0.3),
                    rng.range(-0.3, 0.3),
                    rng.range(-0.3, 0.3),
                )
            };
            let part = capsule(a, b, rng.range(0.01, 0.08));
            let origin = DVec3::new(rng.range(-0.1, 0.1), rng.range(-0.1, 0.1), 0.0);
            let target = (a + b) * 0.5
                + DVec3::new(
                    rng.range(-0.2, 0.2),
                    rng.range(-0.2, 0.2),
                    rng.range(-0.2, 0.2),
                );
            // Directions of other lengths too: the distance is in units of the direction.
            let direction = (target - origin) * rng.range(0.5, 2.0);
            let exact = part.intersect(origin, direction);
            let reference = marched(&part, origin, direction);
            match (exact, reference) {
                (Some(t), Some(r)) => {
                    hits += 1;
                    assert!((t - r).abs() < 1e-9, "{part:?} {direction}: {t} vs {r}");
                    let point = origin + direction * t;
                    assert!(part.signed_distance(point).abs() < 1e-12);
                    assert!((part.normal(point).length() - 1.0).abs() < 1e-9);
                }
                (None, None) => {}
                // A graze the march cannot resolve: the ray passes within a hair of the surface.
                (Some(t), None) => {
                    let point = origin + direction * t;
                    assert!(part.signed_distance(point).abs() < 1e-9);
                }
                (None, Some(r)) => panic!("{part:?} {direction}: missed, reference {r}"),
            }
        }
        assert!(hits > 400, "{hits}");
    }

    #[test]
    fn rays_along_the_axis_and_from_inside() {
        let part = capsule(DVec3::new(0.0, 0.0, 1.0), DVec3::new(0.0, 0.0, 2.0), 0.1);
        let t = part
            .intersect(DVec3::ZERO, DVec3::Z)
            .expect("hit the near cap");
        assert!((t - 0.9).abs() < 1e-15);
        assert_eq!(part.intersect(DVec3::new(0.0, 0.0, 1.5), DVec3::Z), None);
        let t = part
            .intersect(DVec3::new(1.0, 0.0, 1.5), DVec3::NEG_X)
            .expect("hit the side");
        assert!((t - 0.9).abs() < 1e-15);
    }

    #[test]
    fn hands_reach_into_view_for_a_share_of_the_time() {
        for seed in 0..8 {
            let arms = Arms::new(seed);
            let mut parts = Vec::new();
            let mut out = 0;
            let frames = 9000;
            for frame in 0..frames {
                parts.clear();
                arms.parts_at(f64::from(frame) / 30.0, &DAffine3::IDENTITY, &mut parts);
                assert!(parts.len() <= MAX_BODY_PARTS);
                // The palm well in front: the hand is in view.
                if parts
                    .chunks(PARTS_PER_ARM)
                    .any(|arm| arm[2].a.z > 0.15 && arm[2].a.z < 0.9)
                {
                    out += 1;
                }
                for part in &parts {
                    // Nothing comes closer than 8 cm to the head's origin (the cameras).
                    assert!(part.signed_distance(DVec3::ZERO) > 0.08, "{seed} {part:?}");
                }
            }
            let share = f64::from(out) / f64::from(frames);
            assert!((0.2..0.6).contains(&share), "seed {seed}: {share}");
        }
    }
}
