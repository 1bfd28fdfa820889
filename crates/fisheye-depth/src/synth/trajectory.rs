//! A smooth head trajectory: walking around inside the room's free ellipse at about 1.6 m with a
//! small step bob, looking around (yaw rates up to about 60 deg/s) and up and down. Sums of
//! sinusoids, so position and orientation are smooth (C-infinity) at any frame rate.

use std::f64::consts::TAU;

use glam::{DAffine3, DMat3, DVec3};

use super::prng::SplitMix64;
use super::scene::Room;

/// Eye height of a standing person (metres).
pub const EYE_HEIGHT_M: f64 = 1.6;
/// Frames (30 Hz, 10 minutes) at which [`Trajectory::varied`] checks the head's clearance.
pub const CLEARANCE_CHECKED_FRAMES: u64 = 18_000;
/// The bound on |yaw rate| the trajectory is built to respect.
pub const MAX_YAW_RATE_RAD_S: f64 = 60.0 * std::f64::consts::PI / 180.0;

#[derive(Clone, Copy, Debug, PartialEq)]
struct Wave {
    amplitude: f64,
    angular_frequency: f64,
    phase: f64,
}

impl Wave {
    fn random(rng: &mut SplitMix64, amplitude: (f64, f64), frequency_hz: (f64, f64)) -> Self {
        Self {
            amplitude: rng.range(amplitude.0, amplitude.1),
            angular_frequency: TAU * rng.range(frequency_hz.0, frequency_hz.1),
            phase: rng.range(0.0, TAU),
        }
    }
    fn at(&self, time_s: f64) -> f64 {
        self.amplitude * (self.angular_frequency * time_s + self.phase).sin()
    }
    fn max_rate(&self) -> f64 {
        self.amplitude.abs() * self.angular_frequency
    }
}

/// The head's pose over time, in the body convention of the rig (x right, y down, z forward).
#[derive(Clone, Debug, PartialEq)]
pub struct Trajectory {
    centre: DVec3,
    walk_x: [Wave; 2],
    walk_y: [Wave; 2],
    bob: Wave,
    yaw0: f64,
    yaw_drift_rad_s: f64,
    yaw: [Wave; 2],
    pitch0: f64,
    pitch: [Wave; 2],
    /// Looking down at desks and the floor now and then (varied scenes; amplitude 0 otherwise):
    /// `amplitude * max(0, sin)^3` added to the pitch.
    look_down: Wave,
    roll: Wave,
}

impl Trajectory {
    /// A trajectory inside `room`; the same seed always gives the same trajectory.
    pub fn new(room: &Room, seed: u64) -> Self {
        let mut rng = SplitMix64::for_stream(seed, 2);
        // Each axis is a 0.65 + 0.35 mix, so it stays within 0.95 of the semi-axis.
        let reach = 0.95;
        let ax = room.walk_semi_axes.x * reach;
        let ay = room.walk_semi_axes.y * reach;
        let walk_x = [
            Wave::random(&mut rng, (0.65 * ax, 0.65 * ax), (0.03, 0.06)),
            Wave::random(&mut rng, (0.35 * ax, 0.35 * ax), (0.08, 0.14)),
        ];
        let walk_y = [
            Wave::random(&mut rng, (0.65 * ay, 0.65 * ay), (0.03, 0.06)),
            Wave::random(&mut rng, (0.35 * ay, 0.35 * ay), (0.08, 0.14)),
        ];
        // Normalise the x/y excursions so that the sum stays inside the ellipse:
        // (x/ax)^2 + (y/ay)^2 <= 1 needs |x|/ax, |y|/ay <= 1/sqrt 2.
        let shrink = std::f64::consts::FRAC_1_SQRT_2;
        let walk_x = walk_x.map(|w| Wave {
            amplitude: w.amplitude * shrink,
            ..w
        });
        let walk_y = walk_y.map(|w| Wave {
            amplitude: w.amplitude * shrink,
            ..w
        });
        let bob = Wave::random(&mut rng, (0.015, 0.015), (1.6, 2.0));
        let yaw_drift_rad_s = rng.range(-0.25, 0.25);
        let mut yaw = [
            Wave::random(&mut rng, (0.8, 1.6), (0.06, 0.12)),
            Wave::random(&mut rng, (0.15, 0.35), (0.25, 0.45)),
        ];
        let budget = MAX_YAW_RATE_RAD_S - yaw_drift_rad_s.abs();
        let yaw_rate = yaw[0].max_rate() + yaw[1].max_rate();
        if yaw_rate > budget {
            for wave in &mut yaw {
                wave.amplitude *= budget / yaw_rate;
            }
        }
        Self {
            centre: DVec3::new(
                room.walk_centre.x,
                room.walk_centre.y,
                EYE_HEIGHT_M + rng.range(-0.08, 0.08),
            ),
            walk_x,
            walk_y,
            bob,
            yaw0: rng.range(0.0, TAU),
            yaw_drift_rad_s,
            yaw,
            pitch0: rng.range(-0.1, 0.05),
            pitch: [
                Wave::random(&mut rng, (0.1, 0.25), (0.05, 0.12)),
                Wave::random(&mut rng, (0.05, 0.05), (0.3, 0.5)),
            ],
            roll: Wave::random(&mut rng, (0.04, 0.04), (0.05, 0.15)),
            look_down: Wave {
                amplitude: 0.0,
                angular_frequency: 0.0,
                phase: 0.0,
            },
        }
    }

    /// A trajectory of a varied scene: walks over the room's whole walk rectangle (so the head
    /// passes close to the furniture, the clutter and the walls), looks further down and up,
    /// and keeps the head origin at least `clearance_m` from every surface at every frame of
    /// the first [`CLEARANCE_CHECKED_FRAMES`]: a walk that comes closer is shrunk towards the
    /// walk centre and checked again (a bounded, deterministic number of times; the last try
    /// stands still at the centre).
    pub fn varied(room: &Room, seed: u64, clearance_m: f64) -> Self {
        const TRIES: u32 = 24;
        let mut rng = SplitMix64::for_stream(seed, 4);
        let ax = room.walk_semi_axes.x * 0.97;
        let ay = room.walk_semi_axes.y * 0.97;
        let walk_x = [
            Wave::random(&mut rng, (0.65 * ax, 0.65 * ax), (0.03, 0.06)),
            Wave::random(&mut rng, (0.35 * ax, 0.35 * ax), (0.08, 0.14)),
        ];
        let walk_y = [
            Wave::random(&mut rng, (0.65 * ay, 0.65 * ay), (0.03, 0.06)),
            Wave::random(&mut rng, (0.35 * ay, 0.35 * ay), (0.08, 0.14)),
        ];
        let bob = Wave::random(&mut rng, (0.015, 0.015), (1.6, 2.0));
        let yaw_drift_rad_s = rng.range(-0.25, 0.25);
        let mut yaw = [
            Wave::random(&mut rng, (0.8, 1.6), (0.06, 0.12)),
            Wave::random(&mut rng, (0.15, 0.35), (0.25, 0.45)),
        ];
        let budget = MAX_YAW_RATE_RAD_S - yaw_drift_rad_s.abs();
        let yaw_rate = yaw[0].max_rate() + yaw[1].max_rate();
        if yaw_rate > budget {
            for wave in &mut yaw {
                wave.amplitude *= budget / yaw_rate;
            }
        }
        let mut trajectory = Self {
            centre: DVec3::new(
                room.walk_centre.x,
                room.walk_centre.y,
                EYE_HEIGHT_M + rng.range(-0.1, 0.06),
            ),
            walk_x,
            walk_y,
            bob,
            yaw0: rng.range(0.0, TAU),
            yaw_drift_rad_s,
            yaw,
            // Positive pitch looks down: at most about 0.15 + 0.25 + 0.05 + 0.5 rad = 54 deg.
            pitch0: rng.range(-0.05, 0.15),
            pitch: [
                Wave::random(&mut rng, (0.1, 0.25), (0.05, 0.12)),
                Wave::random(&mut rng, (0.05, 0.05), (0.3, 0.5)),
            ],
            roll: Wave::random(&mut rng, (0.04, 0.06), (0.05, 0.15)),
            look_down: Wave::random(&mut rng, (0.25, 0.5), (0.03, 0.07)),
        };
        for attempt in 1..=TRIES {
            if trajectory.clear_of(room, clearance_m) {
                break;
            }
            let scale = if attempt == TRIES {
                0.0
            } else {
                0.88_f64.powi(attempt as i32)
            };
            for (wave, full) in trajectory
                .walk_x
                .iter_mut()
                .zip(walk_x)
                .chain(trajectory.walk_y.iter_mut().zip(walk_y))
            {
                wave.amplitude = full.amplitude * scale;
            }
        }
        trajectory
    }

    /// Whether the head origin keeps `clearance_m` from every surface of `room` at the frames
    /// the clearance check covers.
    pub fn clear_of(&self, room: &Room, clearance_m: f64) -> bool {
        (0..CLEARANCE_CHECKED_FRAMES).all(|frame| {
            let time_s = super::timestamp_ns(frame) as f64 * 1e-9;
            room.clearance(self.position(time_s)) >= clearance_m
        })
    }

    /// Position of the head origin at `time_s`.
    pub fn position(&self, time_s: f64) -> DVec3 {
        self.centre
            + DVec3::new(
                self.walk_x[0].at(time_s) + self.walk_x[1].at(time_s),
                self.walk_y[0].at(time_s) + self.walk_y[1].at(time_s),
                self.bob.at(time_s),
            )
    }

    /// Yaw rate bound of this trajectory (rad/s).
    pub fn max_yaw_rate_rad_s(&self) -> f64 {
        self.yaw_drift_rad_s.abs() + self.yaw[0].max_rate() + self.yaw[1].max_rate()
    }

    /// Pose of the head (body frame: x right, y down, z forward) in the world at `time_s`.
    pub fn world_from_body(&self, time_s: f64) -> DAffine3 {
        let position = self.position(time_s);
        let yaw = self.yaw0
            + self.yaw_drift_rad_s * time_s
            + self.yaw[0].at(time_s)
            + self.yaw[1].at(time_s);
        let mut pitch = self.pitch0 + self.pitch[0].at(time_s) + self.pitch[1].at(time_s);
        if self.look_down.amplitude > 0.0 {
            let wave = (self.look_down.angular_frequency * time_s + self.look_down.phase)
                .sin()
                .max(0.0);
            pitch += self.look_down.amplitude * wave * wave * wave;
        }
        let roll = self.roll.at(time_s);
        DAffine3::from_mat3_translation(look_rotation(yaw, pitch, roll), position)
    }
}

/// World-from-camera rotation for a camera (x right, y down, z forward) in a z-up world, looking
/// along `yaw` (from +x towards +y), tilted down by `pitch` and rolled about its forward axis.
pub fn look_rotation(yaw: f64, pitch: f64, roll: f64) -> DMat3 {
    let (sin_yaw, cos_yaw) = yaw.sin_cos();
    let (sin_pitch, cos_pitch) = pitch.sin_cos();
    let forward = DVec3::new(cos_pitch * cos_yaw, cos_pitch * sin_yaw, -sin_pitch);
    let right = DVec3::new(sin_yaw, -cos_yaw, 0.0);
    let down = forward.cross(right);
    let (sin_roll, cos_roll) = roll.sin_cos();
    let rolled_right = right * cos_roll + down * sin_roll;
    let rolled_down = down * cos_roll - right * sin_roll;
    DMat3::from_cols(rolled_right, rolled_down, forward)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stays_in_the_walk_ellipse_and_within_the_yaw_rate() {
        for seed in 0..10 {
            let room = Room::generate(seed);
            let trajectory = Trajectory::new(&room, seed * 31 + 1);
            assert!(trajectory.max_yaw_rate_rad_s() <= MAX_YAW_RATE_RAD_S + 1e-12);
            let mut previous_yaw: Option<f64> = None;
            for frame in 0..900 {
                let time_s = f64::from(frame) / 30.0;
                let pose = trajectory.world_from_body(time_s);
                let offset = pose.translation.truncate() - room.walk_centre;
                let inside = (offset / room.walk_semi_axes).length_squared();
                assert!(inside <= 1.0, "seed {seed} frame {frame}: {inside}");
                assert!((pose.translation.z - EYE_HEIGHT_M).abs() < 0.1);
                let forward = pose.matrix3.z_axis;
                let yaw = forward.y.atan2(forward.x);
                if let Some(previous) = previous_yaw {
                    let mut step = yaw - previous;
                    step = (step + std::f64::consts::PI).rem_euclid(TAU) - std::f64::consts::PI;
                    // Roll and pitch move the forward axis a little too: small slack.
                    assert!(
                        step.abs() * 30.0 < MAX_YAW_RATE_RAD_S * 1.2,
                        "{seed} {frame}"
                    );
                }
                previous_yaw = Some(yaw);
            }
        }
    }

    #[test]
    fn look_rotation_is_a_rotation_with_camera_axes() {
        let rotation = look_rotation(0.0, 0.0, 0.0);
        assert!((rotation.z_axis - DVec3::X).length() < 1e-15);
        assert!((rotation.y_axis - DVec3::NEG_Z).length() < 1e-15);
        let rotation = look_rotation(0.7, 0.2, 0.1);
        assert!((rotation.determinant() - 1.0).abs() < 1e-12);
        assert!((rotation.transpose() * rotation - DMat3::IDENTITY).abs_diff_eq(DMat3::ZERO, 1e-12));
    }
}
