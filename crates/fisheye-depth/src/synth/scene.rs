//! Indoor rooms built from axis-aligned boxes: the room shell (walls, floor, ceiling) seen from
//! inside, and furniture seen from outside (tables, shelves, boxes, a door, lamps). Every face of
//! every box is a plane with its own surface label, so each label region of a frame is planar.
//!
//! World frame: z up, the room spans `[0, size.x] x [0, size.y] x [0, size.z]` metres.

use glam::{DVec2, DVec3};

use super::prng::SplitMix64;

/// Label of the first room face; room faces are `1..=6` (0 means "no surface").
pub const ROOM_FIRST_LABEL: u16 = 1;
/// Label of the first furniture face (six per box, up to [`STRUCTURE_FIRST_LABEL`]).
pub const FURNITURE_FIRST_LABEL: u16 = ROOM_FIRST_LABEL + 6;
/// Label of the first face of the structural boxes of varied scenes (the partitions that make
/// L-shaped rooms, pillars): six per box, planar like the room's faces.
pub const STRUCTURE_FIRST_LABEL: u16 = 40_000;
/// Label of the first body part (arms, hands) of varied scenes: one label per capsule or
/// sphere. Labels from here on are curved, NOT planar: plane fits must skip them.
pub const BODY_FIRST_LABEL: u16 = 60_000;

/// What a synthetic sequence shows: `synth --scene` and [`super::SynthSettings::scene`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum SceneKind {
    /// One furnished box room, the walk in its free middle (the original scenes).
    #[default]
    Standard,
    /// L-shaped rooms, corridors, pillars, free-standing clutter, walks close to things,
    /// looking down, and arms and hands in front of the cameras (docs/dataset.md).
    Varied,
}

impl SceneKind {
    /// The name used on the command line and in dataset files.
    pub fn name(self) -> &'static str {
        match self {
            SceneKind::Standard => "standard",
            SceneKind::Varied => "varied",
        }
    }
}
/// Floor lamps per room at most (each is a light every pixel's shading sums).
pub(super) const MAX_FLOOR_LAMPS: usize = 2;
/// Distance from the walls within which furniture stands; the walk stays clear of it.
pub const FURNITURE_BAND_M: f64 = 1.0;

/// What a surface looks like. Albedos are linear reflectances in 0..1.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Material {
    /// Flat white paint with no texture at all.
    WhiteWall,
    /// Flat tinted paint.
    Paint { albedo: f32 },
    /// Short-pile carpet: fine and coarse value noise.
    Carpet,
    /// Wood grain running along the face's first axis.
    Wood { albedo: f32, rings_per_m: f32 },
    /// Black and white squares of `cell_m`.
    Checker { cell_m: f32 },
    /// Brown cardboard with a tape stripe.
    Cardboard,
    /// Dark painted metal.
    Metal,
    /// Emits light: a lamp's shade or panel. Not lit by other lamps.
    Emissive { radiance: f32 },
}

impl Material {
    /// The flat colour that stands for this material when textures are switched off.
    pub fn mean_albedo(self) -> f32 {
        match self {
            Material::WhiteWall => 0.82,
            Material::Paint { albedo } | Material::Wood { albedo, .. } => albedo,
            Material::Carpet => 0.38,
            Material::Checker { .. } => 0.5,
            Material::Cardboard => 0.52,
            Material::Metal => 0.2,
            Material::Emissive { radiance } => radiance,
        }
    }
}

/// An axis-aligned box. Its faces are labelled `first_label + face`, face = 2 * axis + side
/// (side 0 at `min`, 1 at `max`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SceneBox {
    pub min: DVec3,
    pub max: DVec3,
    pub material: Material,
    pub first_label: u16,
}

impl SceneBox {
    pub fn centre(&self) -> DVec3 {
        (self.min + self.max) * 0.5
    }
    pub fn bounding_radius(&self) -> f64 {
        (self.max - self.min).length() * 0.5
    }
}

/// A flat picture on a room wall: a poster or a checkerboard (same label as the wall).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Decal {
    /// Room face index 0..4 (walls only).
    pub face: usize,
    /// Rectangle in the face's texture coordinates (metres).
    pub min: DVec2,
    pub max: DVec2,
    pub kind: DecalKind,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum DecalKind {
    Poster { seed: u64 },
    Checker { cell_m: f32 },
}

/// A point light.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lamp {
    pub position: DVec3,
    /// Irradiance at 1 m on a surface facing the lamp (linear units).
    pub power: f32,
}

/// One room: its shell, its furniture, pictures and lamps, and where the camera may walk.
#[derive(Clone, Debug, PartialEq)]
pub struct Room {
    pub size: DVec3,
    /// Materials of the room faces, index = 2 * axis + side (walls 0..4, floor 4, ceiling 5).
    pub face_materials: [Material; 6],
    pub boxes: Vec<SceneBox>,
    pub decals: Vec<Decal>,
    pub lamps: Vec<Lamp>,
    /// Centre and semi-axes (x, y) of the ellipse the walk stays in, clear of all furniture.
    pub walk_centre: DVec2,
    pub walk_semi_axes: DVec2,
}

/// Texture coordinates on a face normal to `axis`: the two other coordinates, horizontal first.
pub fn face_uv(axis: usize, point: DVec3) -> DVec2 {
    match axis {
        0 => DVec2::new(point.y, point.z),
        1 => DVec2::new(point.x, point.z),
        _ => DVec2::new(point.x, point.y),
    }
}

impl Room {
    /// An empty room of the given size with white walls and one lamp: for exact-geometry tests.
    pub fn shoebox(size: DVec3) -> Self {
        Self {
            size,
            face_materials: [Material::WhiteWall; 6],
            boxes: Vec::new(),
            decals: Vec::new(),
            lamps: vec![Lamp {
                position: DVec3::new(size.x * 0.5, size.y * 0.5, size.z - 0.2),
                power: 3.0,
            }],
            walk_centre: DVec2::new(size.x * 0.5, size.y * 0.5),
            walk_semi_axes: DVec2::new(size.x * 0.25, size.y * 0.25),
        }
    }

    /// A furnished room; the same `room_seed` always gives the same room.
    pub fn generate(room_seed: u64) -> Self {
        let mut rng = SplitMix64::for_stream(room_seed, 1);
        let size = DVec3::new(
            rng.range(5.5, 8.0),
            rng.range(4.5, 6.5),
            rng.range(2.5, 3.0),
        );
        let mut builder = Builder {
            boxes: Vec::new(),
            next_label: FURNITURE_FIRST_LABEL,
            size,
        };
        let mut decals = Vec::new();
        let mut lamps = Vec::new();

        // One wall stays entirely white and bare: the texture-less case stereo and depth
        // networks struggle with. The others get posters and a checkerboard.
        let bare_wall = rng.below(4) as usize;
        let door_wall = (bare_wall + 1 + rng.below(3) as usize) % 4;
        let mut face_materials = [Material::WhiteWall; 6];
        for (face, material) in face_materials.iter_mut().enumerate().take(4) {
            if face != bare_wall && rng.next_f64() < 0.5 {
                *material = Material::Paint {
                    albedo: rng.range(0.45, 0.75) as f32,
                };
            }
        }
        face_materials[4] = Material::Carpet;
        face_materials[5] = Material::WhiteWall;

        let door_along = {
            let (start, end) = along_range(door_wall, size);
            rng.range(start + 0.2, end - 1.1)
        };
        builder.door(door_wall, door_along);

        let mut checker_placed = false;
        let mut floor_lamps = 0;
        for wall in 0..4 {
            let (start, end) = along_range(wall, size);
            let mut along = start + rng.range(0.0, 0.4);
            while along < end - 0.5 {
                let door_overlap =
                    wall == door_wall && along < door_along + 1.0 && along > door_along - 1.6;
                if door_overlap {
                    along = door_along + 1.0;
                    continue;
                }
                let width = rng.range(0.5, 1.5).min(end - along);
                let mut kind = rng.below(5);
                if kind == 4 && floor_lamps == MAX_FLOOR_LAMPS {
                    kind = 3;
                }
                match kind {
                    0 | 1 => builder.table(wall, along, width, &mut rng),
                    2 => builder.shelf(wall, along, width, &mut rng),
                    3 => builder.box_stack(wall, along, width, &mut rng),
                    _ => {
                        floor_lamps += 1;
                        let shade = builder.floor_lamp(wall, along);
                        lamps.push(Lamp {
                            position: shade,
                            power: 1.2,
                        });
                    }
                }
                along += width + rng.range(0.1, 0.8);
            }
            if wall != bare_wall {
                add_pictures(wall, size, &mut rng, &mut decals, &mut checker_placed);
            }
        }

        // Ceiling panels, over the walk: the main light.
        let panel_count = 1 + rng.below(2);
        for index in 0..panel_count {
            let x = size.x * (index as f64 + 1.0) / (panel_count as f64 + 1.0);
            let y = size.y * rng.range(0.4, 0.6);
            lamps.push(builder.ceiling_panel(x, y, panel_count));
        }

        let margin = FURNITURE_BAND_M + 0.5;
        Self {
            size,
            face_materials,
            boxes: builder.boxes,
            decals,
            lamps,
            walk_centre: DVec2::new(size.x * 0.5, size.y * 0.5),
            walk_semi_axes: DVec2::new(
                (size.x * 0.5 - margin).max(0.2),
                (size.y * 0.5 - margin).max(0.2),
            ),
        }
    }
}

/// One to three pictures on a wall above the furniture; the first picture of the room is a
/// checkerboard.
pub(super) fn add_pictures(
    wall: usize,
    size: DVec3,
    rng: &mut SplitMix64,
    decals: &mut Vec<Decal>,
    checker_placed: &mut bool,
) {
    let (start, end) = along_range(wall, size);
    let count = 1 + rng.below(3);
    for _ in 0..count {
        let w = rng.range(0.4, 1.0);
        let h = rng.range(0.5, 0.9);
        let u0 = rng.range(start + 0.3, (end - 0.3 - w).max(start + 0.3));
        let v0 = rng.range(1.3, (size.z - 0.2 - h).max(1.3));
        let kind = if *checker_placed {
            DecalKind::Poster {
                seed: rng.next_u64(),
            }
        } else {
            *checker_placed = true;
            DecalKind::Checker {
                cell_m: rng.range(0.06, 0.12) as f32,
            }
        };
        decals.push(Decal {
            face: wall,
            min: DVec2::new(u0, v0),
            max: DVec2::new(u0 + w, v0 + h),
            kind,
        });
    }
}

/// The stretch of a wall along which furniture may stand; walls 2 and 3 leave the corners to
/// walls 0 and 1, so furniture of neighbouring walls never overlaps.
pub(super) fn along_range(wall: usize, size: DVec3) -> (f64, f64) {
    if wall < 2 {
        (0.05, size.y - 0.05)
    } else {
        (FURNITURE_BAND_M + 0.05, size.x - FURNITURE_BAND_M - 0.05)
    }
}

pub(super) struct Builder {
    pub(super) boxes: Vec<SceneBox>,
    pub(super) next_label: u16,
    pub(super) size: DVec3,
}

impl Builder {
    /// A ceiling light panel centred at (x, y), one of `panel_count`: the box and its lamp.
    pub(super) fn ceiling_panel(&mut self, x: f64, y: f64, panel_count: u64) -> Lamp {
        let height = self.size.z;
        self.push(
            DVec3::new(x - 0.3, y - 0.3, height - 0.04),
            DVec3::new(x + 0.3, y + 0.3, height),
            Material::Emissive { radiance: 1.6 },
        );
        Lamp {
            position: DVec3::new(x, y, height - 0.15),
            power: 3.2 / panel_count as f32 + 0.8,
        }
    }

    pub(super) fn push(&mut self, min: DVec3, max: DVec3, material: Material) {
        self.boxes.push(SceneBox {
            min,
            max,
            material,
            first_label: self.next_label,
        });
        self.next_label += 6;
    }

    /// A box given in wall coordinates: `along` the wall, `out` from it, `z` up.
    pub(super) fn push_wall(
        &mut self,
        wall: usize,
        along: (f64, f64),
        out: (f64, f64),
        z: (f64, f64),
        material: Material,
    ) {
        let (lo, hi) = match wall {
            0 => (
                DVec3::new(out.0, along.0, z.0),
                DVec3::new(out.1, along.1, z.1),
            ),
            1 => (
                DVec3::new(self.size.x - out.1, along.0, z.0),
                DVec3::new(self.size.x - out.0, along.1, z.1),
            ),
            2 => (
                DVec3::new(along.0, out.0, z.0),
                DVec3::new(along.1, out.1, z.1),
            ),
            _ => (
                DVec3::new(along.0, self.size.y - out.1, z.0),
                DVec3::new(along.1, self.size.y - out.0, z.1),
            ),
        };
        self.push(lo, hi, material);
    }

    pub(super) fn door(&mut self, wall: usize, along: f64) {
        let wood = Material::Wood {
            albedo: 0.45,
            rings_per_m: 9.0,
        };
        self.push_wall(wall, (along, along + 0.9), (0.0, 0.04), (0.0, 2.05), wood);
        self.push_wall(
            wall,
            (along + 0.72, along + 0.84),
            (0.04, 0.09),
            (0.98, 1.02),
            Material::Metal,
        );
    }

    pub(super) fn table(&mut self, wall: usize, along: f64, width: f64, rng: &mut SplitMix64) {
        let depth = rng.range(0.5, 0.85);
        let height = rng.range(0.7, 0.78);
        let wood = Material::Wood {
            albedo: rng.range(0.35, 0.6) as f32,
            rings_per_m: rng.range(12.0, 25.0) as f32,
        };
        let top = 0.035;
        self.push_wall(
            wall,
            (along, along + width),
            (0.05, 0.05 + depth),
            (height - top, height),
            wood,
        );
        let leg = 0.05;
        for (a, o) in [
            (along + 0.03, 0.08),
            (along + width - 0.03 - leg, 0.08),
            (along + 0.03, depth - 0.03),
            (along + width - 0.03 - leg, depth - 0.03),
        ] {
            self.push_wall(
                wall,
                (a, a + leg),
                (o, o + leg),
                (0.0, height - top),
                Material::Metal,
            );
        }
        if rng.next_f64() < 0.6 {
            let w = rng.range(0.2, 0.4).min(width * 0.5);
            let a = along + rng.range(0.05, width - w - 0.05);
            let material = if rng.next_f64() < 0.4 {
                Material::Checker { cell_m: 0.05 }
            } else {
                Material::Cardboard
            };
            self.push_wall(
                wall,
                (a, a + w),
                (0.1, 0.1 + rng.range(0.2, depth - 0.1)),
                (height, height + rng.range(0.1, 0.35)),
                material,
            );
        }
    }

    pub(super) fn shelf(&mut self, wall: usize, along: f64, width: f64, rng: &mut SplitMix64) {
        let depth = rng.range(0.3, 0.45);
        let height = rng.range(1.4, 2.1).min(self.size.z - 0.2);
        let wood = Material::Wood {
            albedo: rng.range(0.5, 0.7) as f32,
            rings_per_m: rng.range(15.0, 30.0) as f32,
        };
        let board = 0.025;
        self.push_wall(
            wall,
            (along, along + board),
            (0.0, depth),
            (0.0, height),
            wood,
        );
        self.push_wall(
            wall,
            (along + width - board, along + width),
            (0.0, depth),
            (0.0, height),
            wood,
        );
        self.push_wall(
            wall,
            (along + board, along + width - board),
            (0.0, 0.015),
            (0.0, height),
            Material::Paint { albedo: 0.3 },
        );
        let shelves = 3 + rng.below(3);
        for index in 0..=shelves {
            let z = height * index as f64 / shelves as f64;
            let z0 = (z - board).max(0.0);
            self.push_wall(
                wall,
                (along + board, along + width - board),
                (0.015, depth),
                (z0, z0 + board),
                wood,
            );
            if index < shelves && rng.next_f64() < 0.7 {
                let w = rng.range(0.15, 0.35).min(width - 2.0 * board - 0.1);
                let a = along + board + rng.range(0.02, width - 2.0 * board - w - 0.02);
                let gap = height / shelves as f64 - board;
                self.push_wall(
                    wall,
                    (a, a + w),
                    (0.03, depth - 0.03),
                    (z0 + board, z0 + board + gap * rng.range(0.4, 0.8)),
                    Material::Cardboard,
                );
            }
        }
    }

    pub(super) fn box_stack(&mut self, wall: usize, along: f64, width: f64, rng: &mut SplitMix64) {
        let mut z = 0.0;
        let levels = 1 + rng.below(3);
        let mut w = width.min(0.7);
        for _ in 0..levels {
            let h = rng.range(0.25, 0.5);
            let d = rng.range(0.3, 0.7).min(w + 0.2);
            let a = along + (width - w) * 0.5;
            let material = if rng.next_f64() < 0.25 {
                Material::Checker {
                    cell_m: rng.range(0.04, 0.08) as f32,
                }
            } else {
                Material::Cardboard
            };
            self.push_wall(wall, (a, a + w), (0.05, 0.05 + d), (z, z + h), material);
            z += h;
            w *= rng.range(0.6, 0.9);
        }
    }

    /// A floor lamp; returns the position of its light.
    pub(super) fn floor_lamp(&mut self, wall: usize, along: f64) -> DVec3 {
        let centre_out = 0.3;
        self.push_wall(
            wall,
            (along + 0.2, along + 0.24),
            (centre_out - 0.02, centre_out + 0.02),
            (0.0, 1.45),
            Material::Metal,
        );
        self.push_wall(
            wall,
            (along + 0.07, along + 0.37),
            (centre_out - 0.15, centre_out + 0.15),
            (1.45, 1.75),
            Material::Emissive { radiance: 1.4 },
        );
        let last = self.boxes[self.boxes.len() - 1];
        let mut light = last.centre();
        light.z = last.min.z - 0.05;
        light
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn furniture_stays_in_the_band_and_clear_of_the_walk() {
        for seed in 0..20 {
            let room = Room::generate(seed);
            for scene_box in &room.boxes {
                assert!(
                    scene_box.min.cmpge(DVec3::ZERO).all(),
                    "{seed}: {scene_box:?}"
                );
                assert!(
                    scene_box.max.cmple(room.size).all(),
                    "{seed}: {scene_box:?}"
                );
                // Either on the ceiling or within the band near a wall.
                let near_wall = scene_box.min.x < FURNITURE_BAND_M
                    || scene_box.max.x > room.size.x - FURNITURE_BAND_M
                    || scene_box.min.y < FURNITURE_BAND_M
                    || scene_box.max.y > room.size.y - FURNITURE_BAND_M;
                assert!(near_wall || scene_box.min.z > 2.0, "{seed}: {scene_box:?}");
            }
            assert!(
                room.boxes.len() > 8,
                "{seed}: only {} boxes",
                room.boxes.len()
            );
            assert!(room.walk_semi_axes.min_element() > 0.0);
        }
    }

    #[test]
    fn rooms_differ_by_seed_and_repeat_by_seed() {
        assert_eq!(Room::generate(3), Room::generate(3));
        assert_ne!(Room::generate(3), Room::generate(4));
    }
}
