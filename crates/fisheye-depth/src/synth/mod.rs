//! The synthetic fisheye camera: procedurally generated indoor rooms, a walking-and-looking-around
//! head trajectory at 30 Hz, and a ray caster through any Kannala-Brandt camera that yields the
//! image together with exact ground truth (z-depth, planar surface labels, pose). Also a stand-in
//! teacher output ([`teacher`]) for the distillation code.
//!
//! Everything is seeded with a self-contained generator ([`prng`]): the same settings give the
//! same frames, byte for byte.

pub mod body;
pub mod prng;
pub mod render;
pub mod scene;
pub mod teacher;
pub mod texture;
pub mod trajectory;
mod varied;

use glam::DAffine3;

pub use body::{Arms, BodyPart};
pub use render::{Exposure, FrameOut, Renderer, NORMAL_EXPOSURE_US};
pub use scene::{Room, SceneKind};
pub use teacher::{Teacher, TeacherDistortion};
pub use trajectory::Trajectory;

use crate::camera::KannalaBrandt;
use crate::capture::FrameMeta;

/// Frame rate of the synthetic camera.
pub const FRAME_RATE_HZ: u64 = 30;

/// Timestamp of frame `index` in nanoseconds (30 Hz from 0, rounded down to whole ns).
pub fn timestamp_ns(index: u64) -> u64 {
    index * 1_000_000_000 / FRAME_RATE_HZ
}

/// Imaging conditions of a synthetic sequence: `synth --condition`, `synthetic:<condition>`
/// sources and dataset files (one definition; clap's names are the ones `name` gives).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum Condition {
    /// Well exposed, noise-free.
    #[default]
    Normal,
    /// Under-exposed by about 2 stops with shot and read noise.
    LowLight,
    /// High gain: highlights clip and lamps bloom.
    OverExposed,
    /// Every texture replaced by its material's flat colour.
    Textureless,
}

impl Condition {
    pub const ALL: [Condition; 4] = [
        Condition::Normal,
        Condition::LowLight,
        Condition::OverExposed,
        Condition::Textureless,
    ];

    /// The name used on the command line and in dataset files.
    pub fn name(self) -> &'static str {
        match self {
            Condition::Normal => "normal",
            Condition::LowLight => "low-light",
            Condition::OverExposed => "over-exposed",
            Condition::Textureless => "textureless",
        }
    }

    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|c| c.name() == name)
    }

    /// Exposure time and analogue gain of the condition.
    pub fn exposure(self) -> Exposure {
        match self {
            Condition::Normal | Condition::Textureless => Exposure {
                exposure_us: NORMAL_EXPOSURE_US,
                gain: 1.0,
            },
            Condition::LowLight => Exposure {
                exposure_us: 1000.0,
                gain: 2.0,
            },
            Condition::OverExposed => Exposure {
                exposure_us: NORMAL_EXPOSURE_US,
                gain: 2.5,
            },
        }
    }
}

/// Why a synthetic frame could not be rendered.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum SynthError {
    #[error("{buffer} buffer holds {found} values, expected {expected}")]
    BufferSize {
        buffer: &'static str,
        expected: usize,
        found: usize,
    },
    #[error("camera index {index} out of range ({count} cameras)")]
    NoSuchCamera { index: usize, count: usize },
}

/// Settings of a synthetic sequence.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SynthSettings {
    /// Seeds the trajectory, the sensor noise and the teacher's distortions.
    pub seed: u64,
    /// Seeds the room layout.
    pub room: u64,
    pub condition: Condition,
    /// Render the image with 2x2 jittered rays per pixel (anti-aliased, ~4x slower).
    pub supersample: bool,
    /// Standard rooms, or varied ones with clutter, close walks and arms.
    pub scene: SceneKind,
}

impl Default for SynthSettings {
    fn default() -> Self {
        Self {
            seed: 0,
            room: 0,
            condition: Condition::Normal,
            supersample: false,
            scene: SceneKind::Standard,
        }
    }
}

/// Ground truth of one rendered frame besides the per-pixel buffers.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameTruth {
    pub meta: FrameMeta,
    pub world_from_camera: DAffine3,
    pub world_from_body: DAffine3,
}

/// One or more cameras on a head walking through one room.
pub struct SyntheticRig {
    settings: SynthSettings,
    room: Room,
    trajectory: Trajectory,
    /// The arms of a varied scene.
    arms: Option<Arms>,
    /// This frame's body parts in the world (reused).
    body_parts: Vec<BodyPart>,
    cameras: Vec<(Renderer, DAffine3)>,
}

/// Cameras keep at least this far from every surface in varied scenes (metres).
pub const CAMERA_CLEARANCE_M: f64 = 0.15;
/// The head origin keeps at least this far from every surface in varied scenes (metres).
pub const HEAD_CLEARANCE_M: f64 = 0.25;

impl SyntheticRig {
    /// A rig of `cameras` (each with its pose in the body frame) in the room of `settings.room`.
    pub fn new(cameras: &[(KannalaBrandt, DAffine3)], settings: SynthSettings) -> Self {
        let (room, trajectory) = match settings.scene {
            SceneKind::Standard => {
                let room = Room::generate(settings.room);
                let trajectory = Trajectory::new(&room, settings.seed);
                (room, trajectory)
            }
            SceneKind::Varied => {
                let room = Room::generate_varied(settings.room);
                let rig_radius = cameras
                    .iter()
                    .map(|(_, body_from_camera)| body_from_camera.translation.length())
                    .fold(0.0, f64::max);
                let clearance = HEAD_CLEARANCE_M.max(CAMERA_CLEARANCE_M + rig_radius);
                let trajectory = Trajectory::varied(&room, settings.seed, clearance);
                (room, trajectory)
            }
        };
        Self::with_room(cameras, settings, room, trajectory)
    }

    /// A rig in a given room on a given trajectory (for tests and custom scenes); a varied
    /// scene adds the arms of `settings.seed`.
    pub fn with_room(
        cameras: &[(KannalaBrandt, DAffine3)],
        settings: SynthSettings,
        room: Room,
        trajectory: Trajectory,
    ) -> Self {
        let cameras = cameras
            .iter()
            .map(|(camera, body_from_camera)| {
                (
                    Renderer::new(camera, settings.supersample),
                    *body_from_camera,
                )
            })
            .collect();
        Self {
            settings,
            room,
            trajectory,
            arms: (settings.scene == SceneKind::Varied).then(|| Arms::new(settings.seed)),
            body_parts: Vec::with_capacity(body::MAX_BODY_PARTS),
            cameras,
        }
    }

    pub fn settings(&self) -> SynthSettings {
        self.settings
    }
    pub fn room(&self) -> &Room {
        &self.room
    }
    pub fn trajectory(&self) -> &Trajectory {
        &self.trajectory
    }
    pub fn arms(&self) -> Option<&Arms> {
        self.arms.as_ref()
    }
    pub fn camera_count(&self) -> usize {
        self.cameras.len()
    }
    /// Width and height of camera `index` in pixels.
    pub fn size(&self, index: usize) -> Option<(usize, usize)> {
        self.cameras
            .get(index)
            .map(|(renderer, _)| (renderer.width(), renderer.height()))
    }

    /// Pose of the head at frame `frame`.
    pub fn world_from_body(&self, frame: u64) -> DAffine3 {
        self.trajectory
            .world_from_body(timestamp_ns(frame) as f64 * 1e-9)
    }

    /// Renders frame `frame` of camera `camera` into `out`.
    pub fn render(
        &mut self,
        camera: usize,
        frame: u64,
        out: FrameOut<'_>,
    ) -> Result<FrameTruth, SynthError> {
        let count = self.cameras.len();
        let world_from_body = self.world_from_body(frame);
        let (renderer, body_from_camera) =
            self.cameras
                .get_mut(camera)
                .ok_or(SynthError::NoSuchCamera {
                    index: camera,
                    count,
                })?;
        let world_from_camera = world_from_body * *body_from_camera;
        let condition = self.settings.condition;
        self.body_parts.clear();
        if let Some(arms) = &self.arms {
            arms.parts_at(
                timestamp_ns(frame) as f64 * 1e-9,
                &world_from_body,
                &mut self.body_parts,
            );
        }
        // Each camera and frame has its own noise stream.
        let stream = frame.wrapping_mul(16).wrapping_add(camera as u64);
        renderer.render_with_bodies(
            &self.room,
            &self.body_parts,
            &world_from_camera,
            condition,
            (self.settings.seed, stream),
            out,
        )?;
        let exposure = condition.exposure();
        Ok(FrameTruth {
            meta: FrameMeta {
                sequence: frame,
                timestamp_ns: timestamp_ns(frame),
                exposure_us: Some(exposure.exposure_us),
                gain: Some(exposure.gain),
            },
            world_from_camera,
            world_from_body,
        })
    }
}

#[cfg(all(test, feature = "clap"))]
mod condition_tests {
    use clap::ValueEnum;

    use super::Condition;

    #[test]
    fn the_command_line_names_are_the_dataset_names() {
        for condition in Condition::ALL {
            let possible = condition
                .to_possible_value()
                .expect("every condition is a value");
            assert_eq!(possible.get_name(), condition.name());
            assert_eq!(Condition::from_name(condition.name()), Some(condition));
        }
        assert_eq!(Condition::value_variants(), Condition::ALL.as_slice());
    }
}
