//! The ray caster: one ray per pixel centre through the Kannala-Brandt model (computed once, in
//! f64) gives exact z-depth and the surface label; the image is shaded from the same ray or from
//! a 2x2 jittered set of rays per pixel (supersampling), then exposed under a [`Condition`].
//!
//! Speed: rays are grouped in 16x16 tiles, each bounded by a cone; per frame every tile keeps
//! only the boxes (and body parts) whose bounding sphere meets its cone, so a ray is tested
//! against a handful of them instead of all.
//!
//! Besides the room's boxes a frame may hold curved body parts (capsules, [`BodyPart`]): they
//! are culled like the boxes, hit exactly and shaded with their true normal.

mod cast;
mod sensor;
mod shade;

use glam::{DAffine3, DVec2, DVec3};

use super::body::BodyPart;
use super::scene::Room;
use super::{Condition, SynthError};
use crate::camera::{KannalaBrandt, RayTable};
use cast::{build_tiles, cast, Candidate, CullSphere, Tile};
use shade::{shade, LampGroup};

pub(super) const TILE_PX: usize = 16;

/// Sub-pixel sample offsets of the supersampled image: a rotated 2x2 grid (pixel units).
const SUBPIXEL_OFFSETS: [(f64, f64); 4] = [
    (-0.125, -0.375),
    (0.375, -0.125),
    (0.125, 0.375),
    (-0.375, 0.125),
];
/// Exposure time of the `normal` condition; radiance 1 then exposes to full scale at gain 1.
pub const NORMAL_EXPOSURE_US: f32 = 8000.0;

/// The buffers one frame is written into; depth and labels are optional.
pub struct FrameOut<'a> {
    /// Gray image, row-major, `width * height` bytes.
    pub image: &'a mut [u8],
    /// z-depth in metres at each pixel centre; NaN where the pixel is invalid.
    pub depth_m: Option<&'a mut [f32]>,
    /// Surface label at each pixel centre; 0 where the pixel is invalid.
    pub labels: Option<&'a mut [u16]>,
}

/// Exposure settings a condition implies, reported in the frame metadata.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Exposure {
    pub exposure_us: f32,
    pub gain: f32,
}

/// Ray caster for one camera. Holds every per-pixel table and all scratch memory, so rendering a
/// frame allocates nothing once the first frame is done.
pub struct Renderer {
    width: usize,
    height: usize,
    /// Unit rays of pixel centres in the camera frame; zero where the pixel is invalid.
    rays: Vec<DVec3>,
    /// The RayTable's validity (inside the calibration's valid range).
    pixel_valid: Vec<bool>,
    /// Valid pixels whose z-depth is defined (ray in front of the camera).
    depth_valid: Vec<bool>,
    /// Four sub-pixel rays per pixel when supersampling, else empty.
    sub_rays: Vec<[f32; 3]>,
    tiles: Vec<Tile>,
    /// Candidate boxes of all tiles, `tile_offsets[t]..tile_offsets[t + 1]`, each tile's sorted
    /// by the nearest distance its box can be at.
    candidates: Vec<Candidate>,
    /// Bounding spheres of the boxes for culling, several per elongated box.
    spheres: Vec<CullSphere>,
    /// Distance from the camera to the nearest point of each box, then of each body part, this
    /// frame.
    box_nearest_m: Vec<f64>,
    tile_offsets: Vec<usize>,
    radiance: Vec<f32>,
    lamp_groups: Vec<LampGroup>,
    blur_scratch: Vec<f32>,
    /// One running sum per image column of the vertical blur pass.
    column_sums: Vec<f32>,
    bloom: Vec<f32>,
}

impl Renderer {
    /// Precomputes the rays of `camera`; `supersample` adds four jittered rays per pixel for an
    /// anti-aliased image.
    pub fn new(camera: &KannalaBrandt, supersample: bool) -> Self {
        let width = camera.width() as usize;
        let height = camera.height() as usize;
        let table = RayTable::new(camera);
        let pixel_count = width * height;
        let mut rays = vec![DVec3::ZERO; pixel_count];
        let mut depth_valid = vec![false; pixel_count];
        for (index, ray) in rays.iter_mut().enumerate() {
            if !table.valid()[index] {
                continue;
            }
            let pixel = DVec2::new((index % width) as f64, (index / width) as f64);
            if let Some(unit) = camera.unproject(pixel) {
                *ray = unit;
                depth_valid[index] = !table.z_plane_rays()[index][2].is_nan();
            }
        }
        let pixel_valid: Vec<bool> = table.valid().to_vec();
        let mut sub_rays = Vec::new();
        if supersample {
            sub_rays.reserve(pixel_count * 4);
            for (index, centre) in rays.iter().enumerate() {
                let pixel = DVec2::new((index % width) as f64, (index / width) as f64);
                for (dx, dy) in SUBPIXEL_OFFSETS {
                    let ray = camera
                        .unproject(pixel + DVec2::new(dx, dy))
                        .unwrap_or(*centre);
                    sub_rays.push([ray.x as f32, ray.y as f32, ray.z as f32]);
                }
            }
        }
        let pixel_angle = 1.0 / camera.params().fx.min(camera.params().fy);
        let tiles = build_tiles(width, height, &rays, &pixel_valid, 2.0 * pixel_angle);
        let tile_count = tiles.len();
        Self {
            width,
            height,
            rays,
            pixel_valid,
            depth_valid,
            sub_rays,
            tiles,
            candidates: Vec::new(),
            spheres: Vec::new(),
            box_nearest_m: Vec::new(),
            tile_offsets: Vec::with_capacity(tile_count + 1),
            radiance: vec![0.0; pixel_count],
            lamp_groups: Vec::new(),
            blur_scratch: Vec::new(),
            column_sums: Vec::new(),
            bloom: Vec::new(),
        }
    }

    pub fn width(&self) -> usize {
        self.width
    }
    pub fn height(&self) -> usize {
        self.height
    }
    pub fn supersampled(&self) -> bool {
        !self.sub_rays.is_empty()
    }

    /// Renders `room` seen from `world_from_camera` under `condition` into `out`. `noise_stream`
    /// seeds the sensor noise of this frame.
    pub fn render(
        &mut self,
        room: &Room,
        world_from_camera: &DAffine3,
        condition: Condition,
        noise_stream: (u64, u64),
        out: FrameOut<'_>,
    ) -> Result<(), SynthError> {
        self.render_with_bodies(room, &[], world_from_camera, condition, noise_stream, out)
    }

    /// Like [`Renderer::render`], with the body parts `bodies` (in the world frame, at most
    /// [`MAX_BODY_PARTS`] for an allocation-free frame) in the room too.
    pub fn render_with_bodies(
        &mut self,
        room: &Room,
        bodies: &[BodyPart],
        world_from_camera: &DAffine3,
        condition: Condition,
        noise_stream: (u64, u64),
        out: FrameOut<'_>,
    ) -> Result<(), SynthError> {
        let pixel_count = self.width * self.height;
        check_len("image", out.image.len(), pixel_count)?;
        if let Some(depth) = &out.depth_m {
            check_len("depth", depth.len(), pixel_count)?;
        }
        if let Some(labels) = &out.labels {
            check_len("labels", labels.len(), pixel_count)?;
        }
        self.cull(room, bodies, world_from_camera);
        self.lamp_groups.clear();
        for lamps in room.lamps.chunks(4) {
            let mut group = LampGroup::default();
            for (slot, lamp) in lamps.iter().enumerate() {
                group.x[slot] = lamp.position.x as f32;
                group.y[slot] = lamp.position.y as f32;
                group.z[slot] = lamp.position.z as f32;
                group.power[slot] = lamp.power;
            }
            self.lamp_groups.push(group);
        }
        let lamps = &self.lamp_groups[..];
        let textured = condition != Condition::Textureless;
        let FrameOut {
            image,
            mut depth_m,
            mut labels,
        } = out;
        let rotation = world_from_camera.matrix3;
        let origin = world_from_camera.translation;
        let width = self.width;
        for (tile_index, tile) in self.tiles.iter().enumerate() {
            let candidates =
                &self.candidates[self.tile_offsets[tile_index]..self.tile_offsets[tile_index + 1]];
            for y in tile.y0..tile.y1 {
                let row = y * width + tile.x0..y * width + tile.x1;
                let pixels = self.rays[row.clone()]
                    .iter()
                    .zip(&self.pixel_valid[row.clone()])
                    .zip(&self.depth_valid[row.clone()])
                    .zip(&mut self.radiance[row.clone()]);
                for (index, (((&ray, &pixel_valid), &depth_valid), radiance)) in row.zip(pixels) {
                    if !pixel_valid {
                        *radiance = 0.0;
                        if let Some(depth) = depth_m.as_deref_mut() {
                            depth[index] = f32::NAN;
                        }
                        if let Some(labels) = labels.as_deref_mut() {
                            labels[index] = 0;
                        }
                        continue;
                    }
                    let direction = rotation * ray;
                    let hit = cast(room, bodies, candidates, origin, direction);
                    if let Some(depth) = depth_m.as_deref_mut() {
                        depth[index] = if depth_valid {
                            (hit.distance * ray.z) as f32
                        } else {
                            f32::NAN
                        };
                    }
                    if let Some(labels) = labels.as_deref_mut() {
                        labels[index] = if depth_valid { hit.label } else { 0 };
                    }
                    *radiance = if self.sub_rays.is_empty() {
                        shade(room, bodies, lamps, &hit, origin, direction, textured)
                    } else {
                        let mut sum = 0.0;
                        for sub in &self.sub_rays[index * 4..index * 4 + 4] {
                            let sub =
                                DVec3::new(f64::from(sub[0]), f64::from(sub[1]), f64::from(sub[2]));
                            let direction = rotation * sub;
                            let hit = cast(room, bodies, candidates, origin, direction);
                            sum += shade(room, bodies, lamps, &hit, origin, direction, textured);
                        }
                        sum * 0.25
                    };
                }
            }
        }
        self.expose(condition, noise_stream, image);
        Ok(())
    }
}

fn check_len(buffer: &'static str, found: usize, expected: usize) -> Result<(), SynthError> {
    if found == expected {
        Ok(())
    } else {
        Err(SynthError::BufferSize {
            buffer,
            expected,
            found,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::synth::Trajectory;

    #[test]
    fn tiles_keep_few_candidates() {
        let camera = Config::synthetic_default().cameras[0].model;
        let room = Room::generate(0);
        let pose = Trajectory::new(&room, 0).world_from_body(0.0);
        let mut renderer = Renderer::new(&camera, false);
        renderer.cull(&room, &[], &pose);
        let mean = renderer.candidates.len() as f64 / renderer.tiles.len() as f64;
        assert!(mean < room.boxes.len() as f64 * 0.5, "{mean}");
    }
}
