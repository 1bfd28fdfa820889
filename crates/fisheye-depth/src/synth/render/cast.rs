//! Ray casting: the 16x16 tiles of rays with their bounding cones, the per-frame culling of boxes
//! and body parts against them (bounding spheres, nearest first), and the nearest hit along a
//! ray.

use glam::{DAffine3, DVec3};

use super::super::body::{BodyPart, MAX_BODY_PARTS};
use super::super::scene::{Room, ROOM_FIRST_LABEL};
use super::{Renderer, TILE_PX};

/// Hits closer than this to the ray origin are ignored (the camera is never inside a box).
pub(super) const MIN_HIT_DISTANCE_M: f64 = 1e-9;

pub(super) struct Tile {
    pub(super) x0: usize,
    pub(super) y0: usize,
    pub(super) x1: usize,
    pub(super) y1: usize,
    /// Mean ray direction in the camera frame (unit); zero when the tile has no valid pixel.
    pub(super) direction: DVec3,
    pub(super) cos_half_angle: f64,
    pub(super) sin_half_angle: f64,
}

#[derive(Clone, Copy)]
pub(super) struct Candidate {
    /// Index of a box, or of a body part plus the number of boxes.
    pub(super) box_index: u16,
    /// No point of the box is closer to the camera than this (metres).
    pub(super) nearest_m: f64,
}

/// A bounding sphere as seen from this frame's camera position: what the cone test of every
/// tile needs, computed once per frame.
#[derive(Clone, Copy)]
pub(super) struct CullSphere {
    pub(super) to_centre: DVec3,
    pub(super) distance: f64,
    pub(super) sin_radius: f64,
    pub(super) cos_radius: f64,
    /// The camera is inside the sphere: every tile keeps the box.
    pub(super) contains_camera: bool,
    pub(super) box_index: u16,
}

impl CullSphere {
    /// The sphere of `radius` about `centre` as seen from `origin`, standing for primitive
    /// `box_index` (boxes first, then body parts).
    pub(super) fn seen_from(origin: DVec3, centre: DVec3, radius: f64, box_index: u16) -> Self {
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
pub(super) const CULL_PIECE_ASPECT: f64 = 2.0;

#[derive(Clone, Copy)]
pub(super) struct Hit {
    pub(super) distance: f64,
    pub(super) label: u16,
    /// Index of the box hit, `usize::MAX` for the room shell, the number of boxes plus the body
    /// part's index for a body part.
    pub(super) box_index: usize,
    pub(super) axis: usize,
    /// 0 for the face at the box's (or room's) minimum along `axis`, 1 at its maximum.
    pub(super) side: usize,
}

pub(super) fn build_tiles(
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
pub(super) fn lesser(a: f64, b: f64) -> f64 {
    if a < b {
        a
    } else {
        b
    }
}

#[inline]
pub(super) fn greater(a: f64, b: f64) -> f64 {
    if a > b {
        a
    } else {
        b
    }
}

/// The nearest surface along a ray from inside the room.
#[inline]
pub(super) fn cast(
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

impl Renderer {
    /// Keeps, per tile, the boxes one of whose bounding spheres meets the tile's cone of rays,
    /// nearest first.
    pub(super) fn cull(&mut self, room: &Room, bodies: &[BodyPart], world_from_camera: &DAffine3) {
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
}
