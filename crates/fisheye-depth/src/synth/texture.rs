//! Procedural textures (wood grain, carpet, cardboard, checkerboards, posters) from hashed value
//! noise. Only +, *, floor and comparisons: no transcendental functions, so they are bit-identical
//! on every platform.

use glam::DVec2;

use super::prng::{hash2_unit, mix, SplitMix64};
use super::scene::{DecalKind, Material};

/// Side of the square lattice of random values that value noise reads (it repeats after this
/// many cells; the textures scale it so that the repeat is metres long).
const NOISE_SIZE: usize = 256;

/// The random lattice, made once: a table lookup is several times faster than hashing the
/// lattice coordinates per sample, which the per-pixel textures cannot afford.
fn noise_table() -> &'static [f32] {
    static TABLE: std::sync::OnceLock<Vec<f32>> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        let mut rng = SplitMix64::new(0x5EED_0F7E_C701);
        (0..NOISE_SIZE * NOISE_SIZE)
            .map(|_| rng.next_f32())
            .collect()
    })
}

/// `x.floor()` as an integer. `f64::floor` is a library call on the baseline x86-64 target (no
/// SSE4.1 rounding instruction), which the per-pixel textures cannot afford; this is exact for
/// every |x| < 2^63.
#[inline]
pub fn floor_i64(x: f64) -> i64 {
    let truncated = x as i64;
    truncated - i64::from((truncated as f64) > x)
}

/// Smooth value noise in [0, 1) at `point` (lattice spacing 1); `seed` shifts the lattice.
pub fn value_noise(seed: u64, point: DVec2) -> f32 {
    let table = noise_table();
    let (cell_x, cell_y) = (floor_i64(point.x), floor_i64(point.y));
    let frac = point - DVec2::new(cell_x as f64, cell_y as f64);
    let offset = mix(seed);
    let mask = NOISE_SIZE as i64 - 1;
    let x0 = (cell_x.wrapping_add(offset as i64) & mask) as usize;
    let y0 = (cell_y.wrapping_add((offset >> 16) as i64) & mask) as usize;
    let x1 = (x0 + 1) & (NOISE_SIZE - 1);
    let y1 = (y0 + 1) & (NOISE_SIZE - 1);
    let sx = (frac.x * frac.x * (3.0 - 2.0 * frac.x)) as f32;
    let sy = (frac.y * frac.y * (3.0 - 2.0 * frac.y)) as f32;
    let a = table[y0 * NOISE_SIZE + x0];
    let b = table[y0 * NOISE_SIZE + x1];
    let c = table[y1 * NOISE_SIZE + x0];
    let d = table[y1 * NOISE_SIZE + x1];
    let top = a + (b - a) * sx;
    let bottom = c + (d - c) * sx;
    top + (bottom - top) * sy
}

/// Triangle wave of period 1 in [0, 1].
fn triangle(x: f64) -> f32 {
    let f = x - floor_i64(x) as f64;
    (2.0 * f - 1.0).abs() as f32
}

/// Albedo of a material at texture coordinates `uv` (metres on the face).
pub fn albedo(material: Material, uv: DVec2) -> f32 {
    match material {
        Material::WhiteWall => 0.82,
        Material::Paint { albedo } => albedo,
        Material::Metal => 0.2,
        Material::Emissive { radiance } => radiance,
        Material::Carpet => {
            0.26 + 0.16 * value_noise(11, uv * 70.0) + 0.12 * value_noise(12, uv * 5.0)
        }
        Material::Cardboard => {
            let fibres = value_noise(21, DVec2::new(uv.x * 40.0, uv.y * 9.0));
            0.44 + 0.1 * fibres + 0.06 * value_noise(22, uv * 4.0)
        }
        Material::Wood {
            albedo,
            rings_per_m,
        } => {
            // Rings across the grain, bent by low-frequency noise; fine streaks along it.
            let warp = f64::from(value_noise(31, DVec2::new(uv.x * 1.3, uv.y * 3.0)));
            let ring = triangle(uv.y * f64::from(rings_per_m) + warp * 1.6);
            let streak = value_noise(32, DVec2::new(uv.x * 4.0, uv.y * 160.0));
            albedo * (0.72 + 0.3 * ring * ring + 0.12 * streak)
        }
        Material::Checker { cell_m } => checker(uv, f64::from(cell_m)),
    }
}

fn checker(uv: DVec2, cell_m: f64) -> f32 {
    let cell = uv / cell_m;
    if (floor_i64(cell.x) + floor_i64(cell.y)) & 1 == 0 {
        0.07
    } else {
        0.86
    }
}

/// Albedo of a decal at `uv` (metres) given its rectangle.
pub fn decal_albedo(kind: DecalKind, min: DVec2, max: DVec2, uv: DVec2) -> f32 {
    match kind {
        DecalKind::Checker { cell_m } => {
            let border = f64::from(cell_m) * 0.5;
            if uv.x < min.x + border
                || uv.y < min.y + border
                || uv.x > max.x - border
                || uv.y > max.y - border
            {
                0.9
            } else {
                checker(uv - min - DVec2::splat(border), f64::from(cell_m))
            }
        }
        DecalKind::Poster { seed } => poster(seed, (uv - min) / (max - min)),
    }
}

/// A poster in local coordinates 0..1: a dark frame around one of three designs.
fn poster(seed: u64, local: DVec2) -> f32 {
    if local.x < 0.035 || local.y < 0.035 || local.x > 0.965 || local.y > 0.965 {
        return 0.08;
    }
    let style = mix(seed) % 3;
    let tone = (mix(seed ^ 1) % 1000) as f32 / 1000.0;
    match style {
        0 => {
            // Diagonal stripes of varying width.
            let k1 = 3.0 + (mix(seed ^ 2) % 7) as f64;
            let k2 = 1.0 + (mix(seed ^ 3) % 5) as f64;
            0.15 + 0.7 * triangle(local.x * k1 + local.y * k2)
        }
        1 => {
            // Blobs over a gradient.
            let blob = value_noise(seed, local * 7.0);
            if blob > 0.55 {
                0.88 - 0.2 * tone
            } else {
                0.15 + 0.35 * local.y as f32
            }
        }
        _ => {
            // A title band and lines of "text" blocks.
            if local.y > 0.78 {
                return 0.12 + 0.2 * tone;
            }
            let row = floor_i64(local.y * 22.0);
            let column = floor_i64(local.x * 14.0);
            let in_line = local.y * 22.0 - (row as f64) < 0.6;
            if in_line && hash2_unit(seed, column, row) > 0.35 {
                0.1
            } else {
                0.9
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_is_continuous_and_bounded() {
        let a = value_noise(5, DVec2::new(3.999_999, 1.5));
        let b = value_noise(5, DVec2::new(4.000_001, 1.5));
        assert!((a - b).abs() < 1e-4);
        for i in 0..1000 {
            let v = value_noise(9, DVec2::new(f64::from(i) * 0.37, f64::from(i) * 0.11));
            assert!((0.0..1.0).contains(&v));
        }
    }

    #[test]
    fn textures_have_contrast_except_white_walls() {
        let samples = |material| -> (f32, f32) {
            let values: Vec<f32> = (0..400)
                .map(|i| {
                    albedo(
                        material,
                        DVec2::new(f64::from(i % 20) * 0.013, f64::from(i / 20) * 0.017),
                    )
                })
                .collect();
            let lo = values.iter().copied().fold(f32::INFINITY, f32::min);
            let hi = values.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            (lo, hi)
        };
        let (lo, hi) = samples(Material::WhiteWall);
        assert!((hi - lo).abs() < f32::EPSILON);
        for material in [
            Material::Carpet,
            Material::Cardboard,
            Material::Wood {
                albedo: 0.5,
                rings_per_m: 20.0,
            },
            Material::Checker { cell_m: 0.05 },
        ] {
            let (lo, hi) = samples(material);
            assert!(hi - lo > 0.05, "{material:?}: {lo}..{hi}");
            assert!(lo >= 0.0 && hi <= 1.0, "{material:?}: {lo}..{hi}");
        }
    }
}
