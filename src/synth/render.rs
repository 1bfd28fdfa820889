//! The ray caster: one ray per pixel centre through the Kannala-Brandt model (computed once, in
//! f64) gives exact z-depth and the surface label; the image is shaded from the same ray or from
//! a 2x2 jittered set of rays per pixel (supersampling), then exposed under a [`Condition`].
//!
//! Speed: rays are grouped in 16x16 tiles, each bounded by a cone; per frame every tile keeps
//! only the boxes whose bounding sphere meets its cone, so a ray is tested against a handful of
//! boxes instead of all of them.

use glam::{DAffine3, DVec2, DVec3};

use super::prng::SplitMix64;
use super::scene::{face_uv, Material, Room, ROOM_FIRST_LABEL};
use super::texture;
use super::{Condition, SynthError};
use crate::camera::{KannalaBrandt, RayTable};

const TILE_PX: usize = 16;
/// Sub-pixel sample offsets of the supersampled image: a rotated 2x2 grid (pixel units).
const SUBPIXEL_OFFSETS: [(f64, f64); 4] = [
    (-0.125, -0.375),
    (0.375, -0.125),
    (0.125, 0.375),
    (-0.375, 0.125),
];
/// Hits closer than this to the ray origin are ignored (the camera is never inside a box).
const MIN_HIT_DISTANCE_M: f64 = 1e-9;
/// Light that reaches every surface regardless of the lamps (linear units).
const AMBIENT: f32 = 0.2;
/// Size of the lamps as area lights (metres): softens the inverse-square falloff near them.
const LAMP_SOFTENING_M: f64 = 0.5;
/// Electrons collected from a white surface at the normal exposure: sets the shot noise.
const ELECTRONS_AT_UNIT_RADIANCE: f32 = 1200.0;
/// Read noise of the sensor (electrons, standard deviation).
const READ_NOISE_ELECTRONS: f32 = 4.0;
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

struct Tile {
    x0: usize,
    y0: usize,
    x1: usize,
    y1: usize,
    /// Mean ray direction in the camera frame (unit); zero when the tile has no valid pixel.
    direction: DVec3,
    cos_half_angle: f64,
    sin_half_angle: f64,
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
    tile_offsets: Vec<usize>,
    radiance: Vec<f32>,
    lamp_groups: Vec<LampGroup>,
    blur_scratch: Vec<f32>,
    bloom: Vec<f32>,
}

/// Four lamps side by side (f32, structure of arrays) so that shading handles them in one
/// vector step; unused slots have power 0.
#[derive(Clone, Copy, Default)]
struct LampGroup {
    x: [f32; 4],
    y: [f32; 4],
    z: [f32; 4],
    power: [f32; 4],
}

#[derive(Clone, Copy)]
struct Candidate {
    box_index: u16,
    /// No point of the box is closer to the camera than this (metres).
    nearest_m: f64,
}

#[derive(Clone, Copy)]
struct CullSphere {
    centre: DVec3,
    radius: f64,
    box_index: u16,
}

/// Boxes are cut along their longest side into pieces at most this many times as long as their
/// second side for culling, so that a tall shelf board is not one huge sphere.
const CULL_PIECE_ASPECT: f64 = 2.0;

#[derive(Clone, Copy)]
struct Hit {
    distance: f64,
    label: u16,
    /// Index of the box hit, `usize::MAX` for the room shell.
    box_index: usize,
    axis: usize,
    /// 0 for the face at the box's (or room's) minimum along `axis`, 1 at its maximum.
    side: usize,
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
            tile_offsets: Vec::with_capacity(tile_count + 1),
            radiance: vec![0.0; pixel_count],
            lamp_groups: Vec::new(),
            blur_scratch: Vec::new(),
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
        let pixel_count = self.width * self.height;
        check_len("image", out.image.len(), pixel_count)?;
        if let Some(depth) = &out.depth_m {
            check_len("depth", depth.len(), pixel_count)?;
        }
        if let Some(labels) = &out.labels {
            check_len("labels", labels.len(), pixel_count)?;
        }
        self.cull(room, world_from_camera);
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
        for (tile_index, tile) in self.tiles.iter().enumerate() {
            let candidates =
                &self.candidates[self.tile_offsets[tile_index]..self.tile_offsets[tile_index + 1]];
            for y in tile.y0..tile.y1 {
                for x in tile.x0..tile.x1 {
                    let index = y * self.width + x;
                    if !self.pixel_valid[index] {
                        self.radiance[index] = 0.0;
                        if let Some(depth) = depth_m.as_deref_mut() {
                            depth[index] = f32::NAN;
                        }
                        if let Some(labels) = labels.as_deref_mut() {
                            labels[index] = 0;
                        }
                        continue;
                    }
                    let ray = self.rays[index];
                    let direction = rotation * ray;
                    let hit = cast(room, candidates, origin, direction);
                    let depth_valid = self.depth_valid[index];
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
                    self.radiance[index] = if self.sub_rays.is_empty() {
                        shade(room, lamps, &hit, origin, direction, textured)
                    } else {
                        let mut sum = 0.0;
                        for sub in &self.sub_rays[index * 4..index * 4 + 4] {
                            let sub =
                                DVec3::new(f64::from(sub[0]), f64::from(sub[1]), f64::from(sub[2]));
                            let direction = rotation * sub;
                            let hit = cast(room, candidates, origin, direction);
                            sum += shade(room, lamps, &hit, origin, direction, textured);
                        }
                        sum * 0.25
                    };
                }
            }
        }
        self.expose(condition, noise_stream, image);
        Ok(())
    }

    /// Keeps, per tile, the boxes one of whose bounding spheres meets the tile's cone of rays,
    /// nearest first.
    fn cull(&mut self, room: &Room, world_from_camera: &DAffine3) {
        let origin = world_from_camera.translation;
        self.spheres.clear();
        for (index, scene_box) in room.boxes.iter().enumerate() {
            let extent = scene_box.max - scene_box.min;
            let axis = if extent.x >= extent.y && extent.x >= extent.z {
                0
            } else if extent.y >= extent.z {
                1
            } else {
                2
            };
            let mut sorted = [extent.x, extent.y, extent.z];
            sorted.sort_unstable_by(f64::total_cmp);
            let pieces = (sorted[2] / (sorted[1].max(1e-3) * CULL_PIECE_ASPECT))
                .ceil()
                .clamp(1.0, 16.0);
            let mut piece_extent = extent;
            piece_extent[axis] /= pieces;
            let radius = piece_extent.length() * 0.5;
            for piece in 0..pieces as usize {
                let mut centre = scene_box.min + piece_extent * 0.5;
                centre[axis] += piece_extent[axis] * piece as f64;
                self.spheres.push(CullSphere {
                    centre,
                    radius,
                    box_index: index as u16,
                });
            }
        }
        self.candidates.clear();
        self.tile_offsets.clear();
        self.tile_offsets.push(0);
        for tile in &self.tiles {
            let start = self.candidates.len();
            if tile.direction != DVec3::ZERO {
                let direction = world_from_camera.matrix3 * tile.direction;
                let mut last_box = u16::MAX;
                for sphere in &self.spheres {
                    if sphere.box_index == last_box {
                        continue;
                    }
                    let to_centre = sphere.centre - origin;
                    let distance_sq = to_centre.length_squared();
                    let keep = if distance_sq <= sphere.radius * sphere.radius {
                        true
                    } else {
                        let distance = distance_sq.sqrt();
                        let sin_sphere = sphere.radius / distance;
                        let cos_sphere = (1.0 - sin_sphere * sin_sphere).sqrt();
                        let cos_sum =
                            tile.cos_half_angle * cos_sphere - tile.sin_half_angle * sin_sphere;
                        to_centre.dot(direction) >= distance * cos_sum
                    };
                    if keep {
                        last_box = sphere.box_index;
                        let scene_box = &room.boxes[usize::from(sphere.box_index)];
                        let closest = origin.clamp(scene_box.min, scene_box.max);
                        self.candidates.push(Candidate {
                            box_index: sphere.box_index,
                            nearest_m: (closest - origin).length(),
                        });
                    }
                }
            }
            self.candidates[start..].sort_unstable_by(|a, b| a.nearest_m.total_cmp(&b.nearest_m));
            self.tile_offsets.push(self.candidates.len());
        }
    }

    /// Turns radiance into 8-bit pixels under the condition's exposure, noise and bloom.
    fn expose(&mut self, condition: Condition, noise_stream: (u64, u64), image: &mut [u8]) {
        let Exposure { exposure_us, gain } = condition.exposure();
        let scale = exposure_us / NORMAL_EXPOSURE_US * gain;
        match condition {
            Condition::Normal | Condition::Textureless => {
                for (pixel, &radiance) in image.iter_mut().zip(&self.radiance) {
                    *pixel = encode(radiance * scale);
                }
            }
            Condition::LowLight => {
                // Shot noise (Poisson, as a Gaussian of variance = mean) and read noise, in
                // electrons, then the analogue gain.
                let mut rng = SplitMix64::for_stream(noise_stream.0, noise_stream.1);
                let electrons_per_radiance =
                    ELECTRONS_AT_UNIT_RADIANCE * exposure_us / NORMAL_EXPOSURE_US;
                let to_signal = gain / ELECTRONS_AT_UNIT_RADIANCE;
                for ((pixel, &radiance), &valid) in
                    image.iter_mut().zip(&self.radiance).zip(&self.pixel_valid)
                {
                    if !valid {
                        *pixel = 0;
                        continue;
                    }
                    let electrons = radiance * electrons_per_radiance;
                    let noisy = electrons
                        + electrons.max(0.0).sqrt() * rng.next_gaussian_f32()
                        + READ_NOISE_ELECTRONS * rng.next_gaussian_f32();
                    *pixel = encode(noisy * to_signal);
                }
            }
            Condition::OverExposed => {
                // Charge beyond full scale spreads to the neighbours (blooming): blur the excess
                // with three box passes (close to a Gaussian) and add it back.
                let pixel_count = self.radiance.len();
                self.bloom.clear();
                self.bloom
                    .extend(self.radiance.iter().map(|&r| (r * scale - 1.0).max(0.0)));
                self.blur_scratch.resize(pixel_count, 0.0);
                for _ in 0..3 {
                    box_blur(
                        &mut self.bloom,
                        &mut self.blur_scratch,
                        self.width,
                        self.height,
                        9,
                    );
                }
                for ((pixel, &radiance), &bloom) in
                    image.iter_mut().zip(&self.radiance).zip(&self.bloom)
                {
                    *pixel = encode(radiance * scale + 0.8 * bloom);
                }
            }
        }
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

/// Linear exposure to 8 bits with a square-root tone curve (close to sRGB's, and exact in IEEE
/// arithmetic everywhere).
fn encode(linear: f32) -> u8 {
    (linear.clamp(0.0, 1.0).sqrt() * 255.0 + 0.5) as u8
}

fn build_tiles(
    width: usize,
    height: usize,
    rays: &[DVec3],
    valid: &[bool],
    margin_rad: f64,
) -> Vec<Tile> {
    let mut tiles = Vec::new();
    for y0 in (0..height).step_by(TILE_PX) {
        for x0 in (0..width).step_by(TILE_PX) {
            let (x1, y1) = ((x0 + TILE_PX).min(width), (y0 + TILE_PX).min(height));
            let mut sum = DVec3::ZERO;
            for y in y0..y1 {
                for x in x0..x1 {
                    if valid[y * width + x] {
                        sum += rays[y * width + x];
                    }
                }
            }
            let direction = sum.normalize_or_zero();
            let mut cos_min: f64 = 1.0;
            for y in y0..y1 {
                for x in x0..x1 {
                    if valid[y * width + x] {
                        cos_min = cos_min.min(rays[y * width + x].dot(direction));
                    }
                }
            }
            let half_angle =
                (cos_min.clamp(-1.0, 1.0).acos() + margin_rad).min(std::f64::consts::FRAC_PI_2);
            tiles.push(Tile {
                x0,
                y0,
                x1,
                y1,
                direction,
                cos_half_angle: half_angle.cos(),
                sin_half_angle: half_angle.sin(),
            });
        }
    }
    tiles
}

/// The nearest surface along a ray from inside the room.
#[inline]
fn cast(room: &Room, candidates: &[Candidate], origin: DVec3, direction: DVec3) -> Hit {
    let mut best = Hit {
        distance: f64::INFINITY,
        label: 0,
        box_index: usize::MAX,
        axis: 0,
        side: 0,
    };
    let inverse = direction.recip();
    // The room shell, from inside: the first wall the ray leaves through (multiplications here;
    // the winner's distance is divided out exactly at the end).
    for axis in 0..3 {
        let d = direction[axis];
        let (bound, side) = if d > 0.0 {
            (room.size[axis], 1)
        } else if d < 0.0 {
            (0.0, 0)
        } else {
            continue;
        };
        let distance = (bound - origin[axis]) * inverse[axis];
        if distance < best.distance {
            best = Hit {
                distance,
                label: ROOM_FIRST_LABEL + (2 * axis + side) as u16,
                box_index: usize::MAX,
                axis,
                side,
            };
        }
    }
    if best.label != 0 {
        let bound = if best.side == 1 {
            room.size[best.axis]
        } else {
            0.0
        };
        best.distance = (bound - origin[best.axis]) / direction[best.axis];
    }
    for candidate in candidates {
        // Sorted nearest first: no later box can be closer than the best hit.
        if candidate.nearest_m >= best.distance {
            break;
        }
        let index = candidate.box_index;
        let scene_box = &room.boxes[usize::from(index)];
        let t_min = (scene_box.min - origin) * inverse;
        let t_max = (scene_box.max - origin) * inverse;
        let near = t_min.min(t_max);
        let far = t_min.max(t_max);
        let entry = near.max_element();
        if entry > MIN_HIT_DISTANCE_M && entry <= far.min_element() && entry < best.distance {
            let axis = if near.x >= near.y && near.x >= near.z {
                0
            } else if near.y >= near.z {
                1
            } else {
                2
            };
            // Entering through the min face when moving towards +axis.
            let side = usize::from(direction[axis] < 0.0);
            // Recompute along the entry axis with a division, as for the room shell.
            let bound = if side == 0 {
                scene_box.min[axis]
            } else {
                scene_box.max[axis]
            };
            best = Hit {
                distance: (bound - origin[axis]) / direction[axis],
                label: scene_box.first_label + (2 * axis + side) as u16,
                box_index: usize::from(index),
                axis,
                side,
            };
        }
    }
    best
}

/// Radiance leaving the hit point towards the camera: albedo times (ambient + lamps with inverse
/// square falloff and Lambert's cosine); emissive surfaces give their own radiance.
fn shade(
    room: &Room,
    lamps: &[LampGroup],
    hit: &Hit,
    origin: DVec3,
    direction: DVec3,
    textured: bool,
) -> f32 {
    if hit.label == 0 {
        return 0.0;
    }
    let point = origin + direction * hit.distance;
    let (material, normal_sign) = if hit.box_index == usize::MAX {
        // Room faces look inwards.
        (
            room.face_materials[2 * hit.axis + hit.side],
            if hit.side == 0 { 1.0 } else { -1.0 },
        )
    } else {
        (
            room.boxes[hit.box_index].material,
            if hit.side == 0 { -1.0 } else { 1.0 },
        )
    };
    if let Material::Emissive { radiance } = material {
        return radiance;
    }
    let uv = face_uv(hit.axis, point);
    let albedo = if !textured {
        material.mean_albedo()
    } else if hit.box_index == usize::MAX && hit.axis < 2 {
        let face = 2 * hit.axis + hit.side;
        room.decals
            .iter()
            .find(|decal| {
                decal.face == face
                    && uv.x >= decal.min.x
                    && uv.y >= decal.min.y
                    && uv.x < decal.max.x
                    && uv.y < decal.max.y
            })
            .map_or_else(
                || texture::albedo(material, uv),
                |decal| texture::decal_albedo(decal.kind, decal.min, decal.max, uv),
            )
    } else {
        texture::albedo(material, uv)
    };
    let mut normal = [0.0_f32; 3];
    normal[hit.axis] = normal_sign;
    let (px, py, pz) = (point.x as f32, point.y as f32, point.z as f32);
    let softening_sq = (LAMP_SOFTENING_M * LAMP_SOFTENING_M) as f32;
    let mut irradiance = AMBIENT;
    for group in lamps {
        let mut contribution = [0.0_f32; 4];
        for (slot, contribution) in contribution.iter_mut().enumerate() {
            let (dx, dy, dz) = (group.x[slot] - px, group.y[slot] - py, group.z[slot] - pz);
            let facing = (dx * normal[0] + dy * normal[1] + dz * normal[2]).max(0.0);
            // Softened inverse square: the lamps are small area lights, not points, so surfaces
            // right next to them do not blow up.
            let distance_sq = dx * dx + dy * dy + dz * dz + softening_sq;
            *contribution = group.power[slot] * facing / (distance_sq * distance_sq.sqrt());
        }
        irradiance += contribution[0] + contribution[1] + contribution[2] + contribution[3];
    }
    albedo * irradiance
}

/// One pass of a separable box blur of radius `radius` (clamped at the edges).
fn box_blur(values: &mut [f32], scratch: &mut [f32], width: usize, height: usize, radius: usize) {
    let norm = 1.0 / (2 * radius + 1) as f32;
    for y in 0..height {
        let row = &values[y * width..(y + 1) * width];
        let out = &mut scratch[y * width..(y + 1) * width];
        let mut sum: f32 = (0..=2 * radius)
            .map(|i| row[(i as isize - radius as isize).clamp(0, width as isize - 1) as usize])
            .sum();
        for (x, value) in out.iter_mut().enumerate() {
            *value = sum * norm;
            let add = (x + radius + 1).min(width - 1);
            let remove = (x as isize - radius as isize).max(0) as usize;
            sum += row[add] - row[remove];
        }
    }
    for x in 0..width {
        let at = |y: isize| scratch[y.clamp(0, height as isize - 1) as usize * width + x];
        let mut sum: f32 = (-(radius as isize)..=radius as isize).map(at).sum();
        for y in 0..height {
            values[y * width + x] = sum * norm;
            sum += at((y + radius + 1) as isize) - at(y as isize - radius as isize);
        }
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
        renderer.cull(&room, &pose);
        let mean = renderer.candidates.len() as f64 / renderer.tiles.len() as f64;
        assert!(mean < room.boxes.len() as f64 * 0.5, "{mean}");
    }
}
