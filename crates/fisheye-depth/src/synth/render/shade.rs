//! Shading: the radiance a hit point sends towards the camera (albedo, ambient, lamps with a
//! softened inverse-square falloff and Lambert's cosine; the body parts with their true normal).

use glam::{DVec2, DVec3};

use super::super::body::BodyPart;
use super::super::scene::{face_uv, Material, Room};
use super::super::texture;
use super::cast::Hit;

/// Light that reaches every surface regardless of the lamps (linear units).
pub(super) const AMBIENT: f32 = 0.2;

/// Size of the lamps as area lights (metres): softens the inverse-square falloff near them.
pub(super) const LAMP_SOFTENING_M: f64 = 0.5;

/// Four lamps side by side (f32, structure of arrays) so that shading handles them in one
/// vector step; unused slots have power 0.
#[derive(Clone, Copy, Default)]
pub(super) struct LampGroup {
    pub(super) x: [f32; 4],
    pub(super) y: [f32; 4],
    pub(super) z: [f32; 4],
    pub(super) power: [f32; 4],
}

/// Radiance leaving the hit point towards the camera: albedo times (ambient + lamps with inverse
/// square falloff and Lambert's cosine); emissive surfaces give their own radiance.
pub(super) fn shade(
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
pub(super) fn shade_curved(
    part: &BodyPart,
    lamps: &[LampGroup],
    point: DVec3,
    textured: bool,
) -> f32 {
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
