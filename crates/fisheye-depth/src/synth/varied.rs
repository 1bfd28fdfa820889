//! Varied rooms ([`SceneKind::Varied`](super::scene::SceneKind)): rooms of 3.5-10 m by 2.5-8 m,
//! some of them corridors, some L-shaped (a structural box filling one corner), some with
//! pillars; furniture along the walls, an open door, and free-standing clutter around a walk
//! region that is larger than the standard one, so that the head comes close to things. Every
//! surface is still an axis-aligned box face with its own planar label.

use glam::{DVec2, DVec3};

use super::prng::SplitMix64;
use super::scene::{
    add_pictures, along_range, Builder, Lamp, Material, Room, SceneBox, FURNITURE_FIRST_LABEL,
    MAX_FLOOR_LAMPS, STRUCTURE_FIRST_LABEL,
};

/// Boxes higher than this are on the ceiling (light panels): clutter placement ignores them.
const CEILING_ITEMS_ABOVE_M: f64 = 2.25;
/// Free-standing clutter keeps this far from the walk region and from other boxes.
const CLUTTER_WALK_GAP_M: f64 = 0.35;
const CLUTTER_BOX_GAP_M: f64 = 0.08;

/// A footprint on the floor, `min..max` in x and y.
#[derive(Clone, Copy, Debug)]
struct Footprint {
    min: DVec2,
    max: DVec2,
}

impl Footprint {
    fn around(centre: DVec2, half: DVec2) -> Self {
        Self {
            min: centre - half,
            max: centre + half,
        }
    }
    fn grown(self, by: f64) -> Self {
        Self {
            min: self.min - DVec2::splat(by),
            max: self.max + DVec2::splat(by),
        }
    }
    fn overlaps(self, other: Self) -> bool {
        self.min.x < other.max.x
            && other.min.x < self.max.x
            && self.min.y < other.max.y
            && other.min.y < self.max.y
    }
    fn of_box(scene_box: &SceneBox) -> Self {
        Self {
            min: scene_box.min.truncate(),
            max: scene_box.max.truncate(),
        }
    }
}

impl Room {
    /// A varied room; the same `room_seed` always gives the same room (a different stream from
    /// [`Room::generate`], which stays as it was).
    // The draws are one seeded sequence: the order of the steps is the room's identity, so they
    // stay in one function (splitting it is planned with the rest of the synth refactor).
    #[allow(clippy::too_many_lines)]
    pub fn generate_varied(room_seed: u64) -> Self {
        let mut rng = SplitMix64::for_stream(room_seed, 3);
        let corridor = rng.next_f64() < 0.2;
        let height = rng.range(2.3, 3.4);
        let size = if corridor {
            let long = rng.range(6.0, 10.0);
            let wide = rng.range(1.8, 2.6);
            if rng.next_f64() < 0.5 {
                DVec3::new(long, wide, height)
            } else {
                DVec3::new(wide, long, height)
            }
        } else {
            DVec3::new(rng.range(3.5, 10.0), rng.range(2.5, 8.0), height)
        };
        let mut builder = Builder {
            boxes: Vec::new(),
            next_label: FURNITURE_FIRST_LABEL,
            size,
        };
        let mut structure = Vec::new();
        let wall_material = |rng: &mut SplitMix64| {
            if rng.next_f64() < 0.4 {
                Material::WhiteWall
            } else {
                Material::Paint {
                    albedo: rng.range(0.4, 0.8) as f32,
                }
            }
        };

        let bare_wall = rng.below(4) as usize;
        let mut face_materials = [Material::WhiteWall; 6];
        for (face, material) in face_materials.iter_mut().enumerate().take(4) {
            if face != bare_wall && rng.next_f64() < 0.5 {
                *material = Material::Paint {
                    albedo: rng.range(0.45, 0.75) as f32,
                };
            }
        }
        face_materials[4] = if rng.next_f64() < 0.7 {
            Material::Carpet
        } else {
            Material::Wood {
                albedo: rng.range(0.3, 0.55) as f32,
                rings_per_m: rng.range(6.0, 14.0) as f32,
            }
        };
        face_materials[5] = Material::WhiteWall;

        // The walk region: a rectangle in the free part of the room.
        let (mut walk_min, mut walk_max) = (DVec2::ZERO, size.truncate());
        if !corridor && rng.next_f64() < 0.35 {
            // An L: a floor-to-ceiling box fills one corner.
            let fraction = DVec2::new(rng.range(0.3, 0.5), rng.range(0.3, 0.5));
            let corner = rng.below(4);
            let extent = size.truncate() * fraction;
            let low_x = corner & 1 == 0;
            let low_y = corner & 2 == 0;
            let x = if low_x {
                (0.0, extent.x)
            } else {
                (size.x - extent.x, size.x)
            };
            let y = if low_y {
                (0.0, extent.y)
            } else {
                (size.y - extent.y, size.y)
            };
            push_structure(
                &mut structure,
                DVec3::new(x.0, y.0, 0.0),
                DVec3::new(x.1, y.1, size.z),
                wall_material(&mut rng),
            );
            // Walk in the larger arm of the L (it holds the corner opposite the box).
            if (size.x - extent.x) * size.y > size.x * (size.y - extent.y) {
                if low_x {
                    walk_min.x = extent.x;
                } else {
                    walk_max.x = size.x - extent.x;
                }
            } else if low_y {
                walk_min.y = extent.y;
            } else {
                walk_max.y = size.y - extent.y;
            }
        }
        let margin = if corridor { 0.6 } else { rng.range(0.5, 1.4) };
        let walk_centre = (walk_min + walk_max) * 0.5;
        let walk_half =
            ((walk_max - walk_min) * 0.5 - DVec2::splat(margin)).max(DVec2::splat(0.15));
        let walk = Footprint::around(walk_centre, walk_half);

        // Wall furniture, as in the standard rooms; an item that would stand in the structure
        // is left out.
        // A corridor's door is on one of its long walls.
        let door_wall = if !corridor {
            (bare_wall + 1 + rng.below(3) as usize) % 4
        } else if size.x > size.y {
            2 + rng.below(2) as usize
        } else {
            rng.below(2) as usize
        };
        let (door_start, door_end) = along_range(door_wall, size);
        let door_along = rng.range(door_start + 0.2, (door_end - 1.1).max(door_start + 0.3));
        let mut lamps = Vec::new();
        let mut decals = Vec::new();
        let blocked = |boxes: &[SceneBox], structure: &[SceneBox]| {
            boxes.iter().any(|item| {
                structure.iter().any(|s| {
                    Footprint::of_box(item)
                        .grown(0.02)
                        .overlaps(Footprint::of_box(s))
                })
            })
        };
        let start = builder.boxes.len();
        open_door(&mut builder, door_wall, door_along);
        if door_along + 1.0 > door_end || blocked(&builder.boxes[start..], &structure) {
            builder.boxes.truncate(start);
            builder.next_label = FURNITURE_FIRST_LABEL;
        }
        let mut checker_placed = false;
        let mut floor_lamps = 0;
        for wall in 0..4 {
            let (start, end) = along_range(wall, size);
            // Corridors have furniture along their long walls only, and less of it.
            let long_wall = if size.x > size.y { wall >= 2 } else { wall < 2 };
            let mut along = start + rng.range(0.0, 0.4);
            while along < end - 0.5 {
                if wall == door_wall && along < door_along + 1.1 && along > door_along - 1.6 {
                    along = door_along + 1.1;
                    continue;
                }
                let width = rng.range(0.5, 1.5).min(end - along);
                let mut kind = rng.below(6);
                if kind == 4 && floor_lamps == MAX_FLOOR_LAMPS {
                    kind = 3;
                }
                let skip = kind == 5 || (corridor && (!long_wall || rng.next_f64() < 0.4));
                let first_box = builder.boxes.len();
                let first_label = builder.next_label;
                let mut lamp = None;
                if !skip {
                    match kind {
                        0 | 1 if !corridor => builder.table(wall, along, width, &mut rng),
                        0..=2 => builder.shelf(wall, along, width, &mut rng),
                        3 => builder.box_stack(wall, along, width, &mut rng),
                        _ => lamp = Some(builder.floor_lamp(wall, along)),
                    }
                }
                if blocked(&builder.boxes[first_box..], &structure) {
                    builder.boxes.truncate(first_box);
                    builder.next_label = first_label;
                } else if let Some(position) = lamp {
                    floor_lamps += 1;
                    lamps.push(Lamp {
                        position,
                        power: 1.2,
                    });
                }
                along += width + rng.range(0.1, 0.8);
            }
            if wall != bare_wall {
                add_pictures(wall, size, &mut rng, &mut decals, &mut checker_placed);
            }
        }

        // Pillars and clutter stand free between the walk region and the walls.
        let pillars = if corridor { 0 } else { rng.below(3) };
        for _ in 0..pillars {
            let half = DVec2::splat(rng.range(0.12, 0.25));
            let material = wall_material(&mut rng);
            if let Some(centre) = free_spot(&mut rng, size, half, walk, &builder.boxes, &structure)
            {
                push_structure(
                    &mut structure,
                    (centre - half).extend(0.0),
                    (centre + half).extend(size.z),
                    material,
                );
            }
        }
        let clutter = rng.below(if corridor { 3 } else { 11 });
        for _ in 0..clutter {
            let kind = rng.below(4);
            let half = match kind {
                0 => DVec2::new(rng.range(0.1, 0.3), rng.range(0.1, 0.3)),
                1 => DVec2::new(rng.range(0.2, 0.45), rng.range(0.2, 0.4)),
                2 => DVec2::splat(rng.range(0.15, 0.3)),
                _ => DVec2::splat(rng.range(0.04, 0.12)),
            };
            let Some(centre) = free_spot(&mut rng, size, half, walk, &builder.boxes, &structure)
            else {
                continue;
            };
            let (min, max) = (centre - half, centre + half);
            match kind {
                0 => {
                    let h = rng.range(0.1, 0.9);
                    let material = clutter_material(&mut rng);
                    builder.push(min.extend(0.0), max.extend(h), material);
                }
                1 => small_table(&mut builder, min, max, &mut rng),
                2 => {
                    let mut z = 0.0;
                    let mut inset = 0.0;
                    for _ in 0..2 + rng.below(2) {
                        let h = rng.range(0.2, 0.45);
                        let material = clutter_material(&mut rng);
                        let offset = DVec2::splat(inset);
                        builder.push(
                            (min + offset).extend(z),
                            (max - offset).extend(z + h),
                            material,
                        );
                        z += h;
                        inset += rng.range(0.02, 0.06);
                    }
                }
                _ => {
                    let h = rng.range(1.2, 2.2).min(size.z - 0.1);
                    let material = if rng.next_f64() < 0.5 {
                        Material::Metal
                    } else {
                        Material::Wood {
                            albedo: rng.range(0.35, 0.65) as f32,
                            rings_per_m: rng.range(15.0, 30.0) as f32,
                        }
                    };
                    builder.push(min.extend(0.0), max.extend(h), material);
                }
            }
        }

        // Ceiling panels.
        let panel_count = 1 + rng.below(2);
        for index in 0..panel_count {
            let (x, y) = if size.x >= size.y {
                (
                    size.x * (index as f64 + 1.0) / (panel_count as f64 + 1.0),
                    size.y * rng.range(0.4, 0.6),
                )
            } else {
                (
                    size.x * rng.range(0.4, 0.6),
                    size.y * (index as f64 + 1.0) / (panel_count as f64 + 1.0),
                )
            };
            let centre = DVec2::new(x, y);
            let panel = Footprint::around(centre, DVec2::splat(0.3));
            if structure
                .iter()
                .any(|s| panel.overlaps(Footprint::of_box(s)))
            {
                continue;
            }
            lamps.push(builder.ceiling_panel(x, y, panel_count));
        }
        if lamps.is_empty() {
            lamps.push(Lamp {
                position: walk_centre.extend(size.z - 0.15),
                power: 3.0,
            });
        }

        let mut boxes = builder.boxes;
        boxes.extend(structure);
        Self {
            size,
            face_materials,
            boxes,
            decals,
            lamps,
            walk_centre,
            walk_semi_axes: walk_half,
        }
    }

    /// Distance from `point` to the nearest surface: the room's faces and every box (0 inside
    /// a box or outside the room).
    pub fn clearance(&self, point: DVec3) -> f64 {
        let mut nearest = point.min_element().min((self.size - point).min_element());
        for scene_box in &self.boxes {
            let outside = (scene_box.min - point)
                .max(point - scene_box.max)
                .max(DVec3::ZERO);
            nearest = nearest.min(outside.length());
        }
        nearest.max(0.0)
    }
}

/// A structural box: its labels follow the structure's before it from
/// [`STRUCTURE_FIRST_LABEL`] on.
fn push_structure(structure: &mut Vec<SceneBox>, min: DVec3, max: DVec3, material: Material) {
    let first_label = STRUCTURE_FIRST_LABEL + 6 * structure.len() as u16;
    structure.push(SceneBox {
        min,
        max,
        material,
        first_label,
    });
}

fn clutter_material(rng: &mut SplitMix64) -> Material {
    match rng.below(4) {
        0 => Material::Checker {
            cell_m: rng.range(0.03, 0.08) as f32,
        },
        1 => Material::Paint {
            albedo: rng.range(0.15, 0.85) as f32,
        },
        _ => Material::Cardboard,
    }
}

/// A place for a footprint of half size `half` clear of the walk region, the walls, the boxes
/// and the structure, or `None` after a bounded number of tries.
fn free_spot(
    rng: &mut SplitMix64,
    size: DVec3,
    half: DVec2,
    walk: Footprint,
    boxes: &[SceneBox],
    structure: &[SceneBox],
) -> Option<DVec2> {
    let low = half + DVec2::splat(0.05);
    let high = size.truncate() - half - DVec2::splat(0.05);
    if low.cmpge(high).any() {
        return None;
    }
    for _ in 0..24 {
        let centre = DVec2::new(rng.range(low.x, high.x), rng.range(low.y, high.y));
        let footprint = Footprint::around(centre, half);
        let clear = !footprint.overlaps(walk.grown(CLUTTER_WALK_GAP_M))
            && boxes
                .iter()
                .chain(structure)
                .filter(|b| b.min.z < CEILING_ITEMS_ABOVE_M)
                .all(|b| {
                    !footprint
                        .grown(CLUTTER_BOX_GAP_M)
                        .overlaps(Footprint::of_box(b))
                });
        if clear {
            return Some(centre);
        }
    }
    None
}

/// A small free-standing table: a top on four legs, sometimes with a box on it.
fn small_table(builder: &mut Builder, min: DVec2, max: DVec2, rng: &mut SplitMix64) {
    let height = rng.range(0.45, 0.78);
    let top = 0.03;
    let wood = Material::Wood {
        albedo: rng.range(0.3, 0.65) as f32,
        rings_per_m: rng.range(12.0, 25.0) as f32,
    };
    builder.push(min.extend(height - top), max.extend(height), wood);
    let leg = 0.04;
    for (x, y) in [
        (min.x + 0.02, min.y + 0.02),
        (max.x - 0.02 - leg, min.y + 0.02),
        (min.x + 0.02, max.y - 0.02 - leg),
        (max.x - 0.02 - leg, max.y - 0.02 - leg),
    ] {
        builder.push(
            DVec3::new(x, y, 0.0),
            DVec3::new(x + leg, y + leg, height - top),
            Material::Metal,
        );
    }
    if rng.next_f64() < 0.6 {
        let extent = max - min;
        let half = DVec2::new(rng.range(0.05, 0.15), rng.range(0.05, 0.15)).min(extent * 0.4);
        let centre = min + extent * 0.5;
        let material = clutter_material(rng);
        builder.push(
            (centre - half).extend(height),
            (centre + half).extend(height + rng.range(0.05, 0.3)),
            material,
        );
    }
}

/// An open door: the dark doorway on the wall and the door leaf swung open, perpendicular to
/// the wall, with its handle.
fn open_door(builder: &mut Builder, wall: usize, along: f64) {
    builder.push_wall(
        wall,
        (along + 0.04, along + 0.94),
        (0.0, 0.01),
        (0.0, 2.05),
        Material::Paint { albedo: 0.06 },
    );
    builder.push_wall(
        wall,
        (along, along + 0.04),
        (0.0, 0.9),
        (0.0, 2.05),
        Material::Wood {
            albedo: 0.45,
            rings_per_m: 9.0,
        },
    );
    builder.push_wall(
        wall,
        (along + 0.04, along + 0.09),
        (0.72, 0.84),
        (0.98, 1.02),
        Material::Metal,
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::scene::BODY_FIRST_LABEL;

    #[test]
    fn varied_rooms_are_varied_and_well_formed() {
        let (mut corridors, mut structured, mut l_shapes) = (0, 0, 0);
        for seed in 0..60 {
            let room = Room::generate_varied(seed);
            assert_eq!(room, Room::generate_varied(seed));
            let shorter = room.size.x.min(room.size.y);
            let longer = room.size.x.max(room.size.y);
            if shorter < 2.61 && longer >= 6.0 {
                corridors += 1;
            }
            let mut labels = Vec::new();
            for scene_box in &room.boxes {
                assert!(
                    scene_box.min.cmpge(DVec3::ZERO).all(),
                    "{seed}: {scene_box:?}"
                );
                assert!(
                    scene_box.max.cmple(room.size + 1e-12).all(),
                    "{seed}: {scene_box:?}"
                );
                assert!(scene_box.first_label + 5 < BODY_FIRST_LABEL);
                if scene_box.first_label >= STRUCTURE_FIRST_LABEL {
                    structured += 1;
                    if scene_box.max.z >= room.size.z && scene_box.max.x - scene_box.min.x > 1.0 {
                        l_shapes += 1;
                    }
                } else {
                    assert!(scene_box.first_label + 5 < STRUCTURE_FIRST_LABEL);
                }
                labels.push(scene_box.first_label);
            }
            labels.sort_unstable();
            labels.dedup();
            assert_eq!(labels.len(), room.boxes.len(), "{seed}: labels repeat");
            // The walk's centre is free (the last try of a walk stands there).
            let centre_clearance = room.clearance(room.walk_centre.extend(1.6));
            assert!(
                centre_clearance > crate::synth::HEAD_CLEARANCE_M + 0.05,
                "{seed}: {centre_clearance}"
            );
        }
        assert!(corridors >= 4, "{corridors}");
        assert!(l_shapes >= 8, "{l_shapes}");
        assert!(structured > l_shapes, "{structured}");
    }

    #[test]
    fn clearance_is_the_distance_to_the_nearest_surface() {
        let mut room = Room::shoebox(DVec3::new(4.0, 3.0, 2.5));
        assert!((room.clearance(DVec3::new(1.0, 1.5, 1.2)) - 1.0).abs() < 1e-12);
        room.boxes.push(SceneBox {
            min: DVec3::new(1.5, 1.0, 0.0),
            max: DVec3::new(2.0, 2.0, 1.0),
            material: Material::Metal,
            first_label: FURNITURE_FIRST_LABEL,
        });
        // Above the box's top edge: sqrt(0.3^2 + 0.2^2).
        let expected = (0.3_f64 * 0.3 + 0.2 * 0.2).sqrt();
        assert!((room.clearance(DVec3::new(1.2, 1.5, 1.2)) - expected).abs() < 1e-12);
        assert!(room.clearance(DVec3::new(1.7, 1.5, 0.5)).abs() < 1e-12);
    }
}
