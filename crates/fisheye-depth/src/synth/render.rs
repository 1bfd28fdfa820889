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

use glam::{DAffine3, DVec2, DVec3};

use super::body::{BodyPart, MAX_BODY_PARTS};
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

/// Sensor noise draws its standard normal values from a table of this many (a power of two),
/// indexed by `GAUSSIAN_INDEX_BITS` random bits: several pixels per random draw, no arithmetic.
const GAUSSIAN_INDEX_BITS: u32 = 12;
const GAUSSIAN_INDEX_MASK: u64 = (1 << GAUSSIAN_INDEX_BITS) - 1;
const GAUSSIANS_PER_DRAW: u32 = 64 / GAUSSIAN_INDEX_BITS;

/// Standard normal values (sums of twelve uniforms, then shifted and scaled to mean 0 and
/// variance 1 exactly), made once with IEEE-exact arithmetic only.
fn gaussian_table() -> &'static [f32] {
    static TABLE: std::sync::OnceLock<Vec<f32>> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        let mut rng = SplitMix64::new(0x6A05_5C1A_7AB1);
        let mut values: Vec<f64> = (0..1_usize << GAUSSIAN_INDEX_BITS)
            .map(|_| (0..12).map(|_| rng.next_f64()).sum::<f64>() - 6.0)
            .collect();
        let count = values.len() as f64;
        let mean = values.iter().sum::<f64>() / count;
        let variance = values.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / count;
        let scale = 1.0 / variance.sqrt();
        for value in &mut values {
            *value = (*value - mean) * scale;
        }
        values.into_iter().map(|v| v as f32).collect()
    })
}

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
    /// Index of a box, or of a body part plus the number of boxes.
    box_index: u16,
    /// No point of the box is closer to the camera than this (metres).
    nearest_m: f64,
}

/// A bounding sphere as seen from this frame's camera position: what the cone test of every
/// tile needs, computed once per frame.
#[derive(Clone, Copy)]
struct CullSphere {
    to_centre: DVec3,
    distance: f64,
    sin_radius: f64,
    cos_radius: f64,
    /// The camera is inside the sphere: every tile keeps the box.
    contains_camera: bool,
    box_index: u16,
}

impl CullSphere {
    /// The sphere of `radius` about `centre` as seen from `origin`, standing for primitive
    /// `box_index` (boxes first, then body parts).
    fn seen_from(origin: DVec3, centre: DVec3, radius: f64, box_index: u16) -> Self {
        let to_centre = centre - origin;
        let distance_sq = to_centre.length_squared();
        let distance = distance_sq.sqrt();
        let contains_camera = distance_sq <= radius * radius;
        let sin_radius = if contains_camera {
            1.0
        } else {
            radius / distance
        };
        Self {
            to_centre,
            distance,
            sin_radius,
            cos_radius: (1.0 - sin_radius * sin_radius).sqrt(),
            contains_camera,
            box_index,
        }
    }
}

/// Boxes are cut along their longest side into pieces at most this many times as long as their
/// second side for culling, so that a tall shelf board is not one huge sphere.
const CULL_PIECE_ASPECT: f64 = 2.0;

#[derive(Clone, Copy)]
struct Hit {
    distance: f64,
    label: u16,
    /// Index of the box hit, `usize::MAX` for the room shell, the number of boxes plus the body
    /// part's index for a body part.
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

    /// Keeps, per tile, the boxes one of whose bounding spheres meets the tile's cone of rays,
    /// nearest first.
    fn cull(&mut self, room: &Room, bodies: &[BodyPart], world_from_camera: &DAffine3) {
        let origin = world_from_camera.translation;
        self.spheres.clear();
        self.box_nearest_m.clear();
        // Room for the body parts of any later frame, so that they never make it allocate.
        self.spheres.reserve(room.boxes.len() * 4 + MAX_BODY_PARTS);
        self.box_nearest_m
            .reserve(room.boxes.len() + MAX_BODY_PARTS);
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
                self.spheres
                    .push(CullSphere::seen_from(origin, centre, radius, index as u16));
            }
            let closest = origin.clamp(scene_box.min, scene_box.max);
            self.box_nearest_m.push((closest - origin).length());
        }
        for (index, part) in bodies.iter().enumerate() {
            let (centre, radius) = part.bounding_sphere();
            self.spheres.push(CullSphere::seen_from(
                origin,
                centre,
                radius,
                (room.boxes.len() + index) as u16,
            ));
            self.box_nearest_m
                .push(part.signed_distance(origin).max(0.0));
        }
        self.candidates.clear();
        if !bodies.is_empty() {
            self.candidates.reserve(self.tiles.len() * MAX_BODY_PARTS);
        }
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
                    let keep = sphere.contains_camera || {
                        let cos_sum = tile.cos_half_angle * sphere.cos_radius
                            - tile.sin_half_angle * sphere.sin_radius;
                        sphere.to_centre.dot(direction) >= sphere.distance * cos_sum
                    };
                    if keep {
                        last_box = sphere.box_index;
                        self.candidates.push(Candidate {
                            box_index: sphere.box_index,
                            nearest_m: self.box_nearest_m[usize::from(sphere.box_index)],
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
                // electrons, then the analogue gain. Both are Gaussian, so one draw of their
                // summed variance stands for the two.
                let gaussians = gaussian_table();
                let mut rng = SplitMix64::for_stream(noise_stream.0, noise_stream.1);
                let electrons_per_radiance =
                    ELECTRONS_AT_UNIT_RADIANCE * exposure_us / NORMAL_EXPOSURE_US;
                let to_signal = gain / ELECTRONS_AT_UNIT_RADIANCE;
                let read_variance = READ_NOISE_ELECTRONS * READ_NOISE_ELECTRONS;
                let mut bits = 0_u64;
                let mut bits_left = 0_u32;
                for ((pixel, &radiance), &valid) in
                    image.iter_mut().zip(&self.radiance).zip(&self.pixel_valid)
                {
                    if !valid {
                        *pixel = 0;
                        continue;
                    }
                    if bits_left == 0 {
                        bits = rng.next_u64();
                        bits_left = GAUSSIANS_PER_DRAW;
                    }
                    let gaussian = gaussians[(bits & GAUSSIAN_INDEX_MASK) as usize];
                    bits >>= GAUSSIAN_INDEX_BITS;
                    bits_left -= 1;
                    let electrons = radiance * electrons_per_radiance;
                    let sigma = (electrons.max(0.0) + read_variance).sqrt();
                    *pixel = encode((electrons + sigma * gaussian) * to_signal);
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
                        &mut self.column_sums,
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

/// The smaller of two distances by one comparison (`f64::min` also orders NaN, which costs
/// several instructions per call; a NaN here only makes the slab test fail).
#[inline]
fn lesser(a: f64, b: f64) -> f64 {
    if a < b {
        a
    } else {
        b
    }
}

#[inline]
fn greater(a: f64, b: f64) -> f64 {
    if a > b {
        a
    } else {
        b
    }
}

/// The nearest surface along a ray from inside the room.
#[inline]
fn cast(
    room: &Room,
    bodies: &[BodyPart],
    candidates: &[Candidate],
    origin: DVec3,
    direction: DVec3,
) -> Hit {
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
        let Some(scene_box) = room.boxes.get(usize::from(index)) else {
            let part = &bodies[usize::from(index) - room.boxes.len()];
            if let Some(distance) = part.intersect(origin, direction) {
                if distance > MIN_HIT_DISTANCE_M && distance < best.distance {
                    best = Hit {
                        distance,
                        label: part.label,
                        box_index: usize::from(index),
                        axis: 0,
                        side: 0,
                    };
                }
            }
            continue;
        };
        let t_min = (scene_box.min - origin) * inverse;
        let t_max = (scene_box.max - origin) * inverse;
        let near = DVec3::new(
            lesser(t_min.x, t_max.x),
            lesser(t_min.y, t_max.y),
            lesser(t_min.z, t_max.z),
        );
        let entry = greater(greater(near.x, near.y), near.z);
        let exit = lesser(
            lesser(greater(t_min.x, t_max.x), greater(t_min.y, t_max.y)),
            greater(t_min.z, t_max.z),
        );
        if entry > MIN_HIT_DISTANCE_M && entry <= exit && entry < best.distance {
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
    bodies: &[BodyPart],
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
    if hit.box_index != usize::MAX && hit.box_index >= room.boxes.len() {
        let part = &bodies[hit.box_index - room.boxes.len()];
        return shade_curved(part, lamps, point, textured);
    }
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
    // Faces are axis-aligned: only the lamps' offset along the normal's axis decides whether
    // they face the surface.
    let (px, py, pz) = (point.x as f32, point.y as f32, point.z as f32);
    let along_normal = [px, py, pz][hit.axis];
    let softening_sq = (LAMP_SOFTENING_M * LAMP_SOFTENING_M) as f32;
    let mut irradiance = AMBIENT;
    for group in lamps {
        let lamp_along = [&group.x, &group.y, &group.z][hit.axis];
        let mut contribution = [0.0_f32; 4];
        for (slot, contribution) in contribution.iter_mut().enumerate() {
            let (dx, dy, dz) = (group.x[slot] - px, group.y[slot] - py, group.z[slot] - pz);
            let facing = ((lamp_along[slot] - along_normal) * normal_sign).max(0.0);
            // Softened inverse square: the lamps are small area lights, not points, so surfaces
            // right next to them do not blow up.
            let distance_sq = dx * dx + dy * dy + dz * dz + softening_sq;
            *contribution = group.power[slot] * facing / (distance_sq * distance_sq.sqrt());
        }
        irradiance += contribution[0] + contribution[1] + contribution[2] + contribution[3];
    }
    albedo * irradiance
}

/// Shading of a curved body part with its true normal: the same ambient, softened
/// inverse-square falloff and Lambert's cosine as the boxes; a skin tone with mild
/// low-frequency blotches fixed to the part.
fn shade_curved(part: &BodyPart, lamps: &[LampGroup], point: DVec3, textured: bool) -> f32 {
    let normal = part.normal(point);
    let albedo = if textured {
        let local = point - part.a;
        let along = local.dot(part.u.cross(part.v));
        let uv = DVec2::new(
            local.dot(part.u) * 7.0 + along * 3.0,
            local.dot(part.v) * 7.0 + along * 5.0,
        );
        part.albedo
            * (0.86
                + 0.2 * texture::value_noise(41, uv)
                + 0.06 * texture::value_noise(42, uv * 6.0))
    } else {
        part.albedo
    };
    let (px, py, pz) = (point.x as f32, point.y as f32, point.z as f32);
    let (nx, ny, nz) = (normal.x as f32, normal.y as f32, normal.z as f32);
    let softening_sq = (LAMP_SOFTENING_M * LAMP_SOFTENING_M) as f32;
    let mut irradiance = AMBIENT;
    for group in lamps {
        for slot in 0..4 {
            let (dx, dy, dz) = (group.x[slot] - px, group.y[slot] - py, group.z[slot] - pz);
            // The lamp's offset along the normal (distance times the cosine).
            let facing = (dx * nx + dy * ny + dz * nz).max(0.0);
            let distance_sq = dx * dx + dy * dy + dz * dz + softening_sq;
            irradiance += group.power[slot] * facing / (distance_sq * distance_sq.sqrt());
        }
    }
    albedo * irradiance
}

/// One pass of a separable box blur of radius `radius` (clamped at the edges).
fn box_blur(
    values: &mut [f32],
    scratch: &mut [f32],
    column_sums: &mut Vec<f32>,
    width: usize,
    height: usize,
    radius: usize,
) {
    let norm = 1.0 / (2 * radius + 1) as f32;
    let last_x = width - 1;
    for (row, out) in values
        .chunks_exact(width)
        .zip(scratch.chunks_exact_mut(width))
    {
        let mut sum: f32 = (0..=2 * radius)
            .map(|i| row[i.saturating_sub(radius).min(last_x)])
            .sum();
        for (x, value) in out.iter_mut().enumerate() {
            *value = sum * norm;
            let add = (x + radius + 1).min(last_x);
            let remove = x.saturating_sub(radius);
            sum += row[add] - row[remove];
        }
    }
    // Vertically, whole rows at a time: one running sum per column, read and written in order
    // (the same additions in the same order as a column-by-column pass).
    let row_at = |y: isize| {
        let y = y.clamp(0, height as isize - 1) as usize;
        &scratch[y * width..(y + 1) * width]
    };
    column_sums.clear();
    column_sums.resize(width, 0.0);
    for y in -(radius as isize)..=radius as isize {
        for (sum, &value) in column_sums.iter_mut().zip(row_at(y)) {
            *sum += value;
        }
    }
    for (y, out) in values.chunks_exact_mut(width).enumerate() {
        for (value, &sum) in out.iter_mut().zip(column_sums.iter()) {
            *value = sum * norm;
        }
        let add = row_at((y + radius + 1) as isize);
        let remove = row_at(y as isize - radius as isize);
        for ((sum, &added), &removed) in column_sums.iter_mut().zip(add).zip(remove) {
            *sum += added - removed;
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
        renderer.cull(&room, &[], &pose);
        let mean = renderer.candidates.len() as f64 / renderer.tiles.len() as f64;
        assert!(mean < room.boxes.len() as f64 * 0.5, "{mean}");
    }
}
