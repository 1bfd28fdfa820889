//! Reading typed fields out of a parsed YAML or JSON document, with errors that name the file, the
//! field (as a dotted path like `cam0.intrinsics`) and what was expected.

use std::path::{Path, PathBuf};

use glam::{DAffine3, DMat3, DQuat, DVec3};
use yaml_serde::Value;

use super::{is_kannala_brandt_name, CalibrationError, RigCamera};
use crate::camera::{KannalaBrandt, KannalaBrandtParams};

/// A 4x4 transform whose rotation part is further than this from orthonormal is refused.
const ROTATION_TOLERANCE: f64 = 1e-5;
/// A quaternion whose norm is this far from 1 is refused rather than silently normalised.
const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

/// The file being read, for errors.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Fields<'a> {
    pub path: &'a Path,
}

/// A short description of a value for `found` in errors.
pub(crate) fn describe(value: &Value) -> String {
    match value {
        Value::Null => "nothing (null)".to_owned(),
        Value::Bool(b) => format!("the boolean {b}"),
        Value::Number(n) => format!("the number {n}"),
        Value::String(s) => format!("the string {s:?}"),
        Value::Sequence(items) => format!("a list of {} item(s)", items.len()),
        Value::Mapping(map) => format!("a map of {} key(s)", map.len()),
        Value::Tagged(tagged) => format!("a value tagged {}", tagged.tag),
    }
}

/// Joins a parent field path and a key (`cam0` + `intrinsics` = `cam0.intrinsics`).
pub(crate) fn join(parent: &str, key: &str) -> String {
    if parent.is_empty() {
        key.to_owned()
    } else {
        format!("{parent}.{key}")
    }
}

/// Drops any YAML tag: the value under it is what the formats define.
fn untagged(value: &Value) -> &Value {
    match value {
        Value::Tagged(tagged) => untagged(&tagged.value),
        other => other,
    }
}

impl<'a> Fields<'a> {
    pub fn new(path: &'a Path) -> Self {
        Self { path }
    }

    fn path_buf(&self) -> PathBuf {
        self.path.to_owned()
    }

    pub fn missing(&self, field: &str, expected: &'static str) -> CalibrationError {
        CalibrationError::MissingField {
            path: self.path_buf(),
            field: field.to_owned(),
            expected,
        }
    }

    pub fn bad(&self, field: &str, expected: &'static str, found: String) -> CalibrationError {
        CalibrationError::BadField {
            path: self.path_buf(),
            field: field.to_owned(),
            expected,
            found,
        }
    }

    pub fn unsupported(&self, field: &str, model: &str) -> CalibrationError {
        CalibrationError::UnsupportedModel {
            path: self.path_buf(),
            field: field.to_owned(),
            model: model.to_owned(),
        }
    }

    /// The value of `key` in the map `map`, if present and not null.
    #[allow(clippy::unused_self)] // a method, so that every field read goes through `Fields`
    pub fn optional<'v>(&self, map: &'v Value, key: &str) -> Option<&'v Value> {
        untagged(map)
            .as_mapping()
            .and_then(|m| m.get(key))
            .map(untagged)
            .filter(|v| !v.is_null())
    }

    /// The value of the first of `keys` present in `map`, with its field path.
    pub fn any_of<'v>(
        &self,
        map: &'v Value,
        parent: &str,
        keys: &[&str],
        expected: &'static str,
    ) -> Result<(&'v Value, String), CalibrationError> {
        keys.iter()
            .find_map(|key| self.optional(map, key).map(|v| (v, join(parent, key))))
            .ok_or_else(|| self.missing(&join(parent, &keys.join("` or `")), expected))
    }

    pub fn require<'v>(
        &self,
        map: &'v Value,
        parent: &str,
        key: &str,
        expected: &'static str,
    ) -> Result<&'v Value, CalibrationError> {
        self.optional(map, key)
            .ok_or_else(|| self.missing(&join(parent, key), expected))
    }

    pub fn map<'v>(&self, value: &'v Value, field: &str) -> Result<&'v Value, CalibrationError> {
        if untagged(value).is_mapping() {
            Ok(untagged(value))
        } else {
            Err(self.bad(field, "a map of named fields", describe(value)))
        }
    }

    pub fn string<'v>(&self, value: &'v Value, field: &str) -> Result<&'v str, CalibrationError> {
        untagged(value)
            .as_str()
            .ok_or_else(|| self.bad(field, "a string", describe(value)))
    }

    /// A finite number. YAML 1.1 spellings of NaN and infinity that `yaml_serde` (YAML 1.2) reads
    /// as strings, such as OpenCV's `.Nan`, are reported as the non-finite numbers they mean.
    pub fn number(&self, value: &Value, field: &str) -> Result<f64, CalibrationError> {
        const EXPECTED: &str = "a finite number";
        let number = match untagged(value) {
            Value::Number(n) => n.as_f64(),
            Value::String(s) => yaml11_special_float(s),
            _ => None,
        }
        .ok_or_else(|| self.bad(field, EXPECTED, describe(value)))?;
        if number.is_finite() {
            Ok(number)
        } else {
            Err(self.bad(field, EXPECTED, number.to_string()))
        }
    }

    /// A positive whole number of pixels.
    pub fn size(&self, value: &Value, field: &str) -> Result<u32, CalibrationError> {
        const EXPECTED: &str = "a positive whole number of pixels";
        untagged(value)
            .as_u64()
            .and_then(|n| u32::try_from(n).ok())
            .filter(|&n| n > 0)
            .ok_or_else(|| self.bad(field, EXPECTED, describe(value)))
    }

    /// A list of exactly `N` finite numbers.
    pub fn numbers<const N: usize>(
        &self,
        value: &Value,
        field: &str,
        expected: &'static str,
    ) -> Result<[f64; N], CalibrationError> {
        let items = self.number_list(value, field, expected)?;
        <[f64; N]>::try_from(items.as_slice()).map_err(|_| {
            self.bad(
                field,
                expected,
                format!("a list of {} number(s)", items.len()),
            )
        })
    }

    /// A list of finite numbers of any length.
    pub fn number_list(
        &self,
        value: &Value,
        field: &str,
        expected: &'static str,
    ) -> Result<Vec<f64>, CalibrationError> {
        let items = untagged(value)
            .as_sequence()
            .ok_or_else(|| self.bad(field, expected, describe(value)))?;
        items
            .iter()
            .enumerate()
            .map(|(index, item)| self.number(item, &format!("{field}[{index}]")))
            .collect()
    }

    /// `[width, height]` in pixels.
    pub fn resolution(&self, value: &Value, field: &str) -> Result<(u32, u32), CalibrationError> {
        const EXPECTED: &str = "[width, height] in pixels";
        match untagged(value).as_sequence().map(Vec::as_slice) {
            Some([w, h]) => Ok((
                self.size(w, &format!("{field}[0]"))?,
                self.size(h, &format!("{field}[1]"))?,
            )),
            _ => Err(self.bad(field, EXPECTED, describe(value))),
        }
    }

    /// A matrix written as `{rows, cols, data}` (OpenCV, ROS, EuRoC), a flat list or a list of
    /// rows, with `rows * cols` values in row-major order. A vector of `rows * cols` values may be
    /// given as a row or a column (`shape_free`).
    pub fn matrix(
        &self,
        value: &Value,
        field: &str,
        (rows, cols): (usize, usize),
        shape_free: bool,
        expected: &'static str,
    ) -> Result<Vec<f64>, CalibrationError> {
        let value = untagged(value);
        let data = if value.is_mapping() {
            let data_field = join(field, "data");
            let data = self.require(value, field, "data", expected)?;
            let data = self.number_list(data, &data_field, expected)?;
            let dimension = |key: &str| -> Result<Option<usize>, CalibrationError> {
                self.optional(value, key)
                    .map(|v| {
                        v.as_u64()
                            .map(|n| n as usize)
                            .ok_or_else(|| self.bad(&join(field, key), expected, describe(v)))
                    })
                    .transpose()
            };
            if let (Some(r), Some(c)) = (dimension("rows")?, dimension("cols")?) {
                let shape_ok = (r, c) == (rows, cols)
                    || (shape_free && r * c == rows * cols && (r == 1 || c == 1));
                if !shape_ok || r * c != data.len() {
                    return Err(self.bad(
                        field,
                        expected,
                        format!("{r}x{c} with {} value(s)", data.len()),
                    ));
                }
            }
            data
        } else if let Some(items) = value.as_sequence() {
            if items.iter().all(|row| untagged(row).is_sequence()) && !items.is_empty() {
                let mut flat = Vec::with_capacity(rows * cols);
                for (index, row) in items.iter().enumerate() {
                    let row = self.number_list(row, &format!("{field}[{index}]"), expected)?;
                    if row.len() != cols {
                        return Err(self.bad(
                            &format!("{field}[{index}]"),
                            expected,
                            format!("a row of {} number(s)", row.len()),
                        ));
                    }
                    flat.extend(row);
                }
                flat
            } else {
                self.number_list(value, field, expected)?
            }
        } else {
            return Err(self.bad(field, expected, describe(value)));
        };
        if data.len() != rows * cols {
            return Err(self.bad(field, expected, format!("{} value(s)", data.len())));
        }
        Ok(data)
    }

    /// A rigid 4x4 transform, row-major, with an orthonormal rotation and a `[0, 0, 0, 1]` last
    /// row.
    pub fn transform(&self, value: &Value, field: &str) -> Result<DAffine3, CalibrationError> {
        const EXPECTED: &str = "a rigid 4x4 transform (rotation and translation in metres)";
        let m = self.matrix(value, field, (4, 4), false, EXPECTED)?;
        rigid_from_row_major(&m).map_err(|reason| self.bad(field, EXPECTED, reason))
    }

    /// A rotation from a quaternion's parts, refused unless close to unit norm.
    pub fn quaternion(
        &self,
        [x, y, z, w]: [f64; 4],
        field: &str,
    ) -> Result<DQuat, CalibrationError> {
        let norm = (x * x + y * y + z * z + w * w).sqrt();
        if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
            return Err(self.bad(
                field,
                "a unit quaternion",
                format!("[qx {x}, qy {y}, qz {z}, qw {w}] of norm {norm}"),
            ));
        }
        Ok(DQuat::from_xyzw(x, y, z, w).normalize())
    }

    /// Checks a model name (`field` names where it was found).
    pub fn require_kannala_brandt(&self, name: &str, field: &str) -> Result<(), CalibrationError> {
        if is_kannala_brandt_name(name) {
            Ok(())
        } else {
            Err(self.unsupported(field, name))
        }
    }

    /// Builds and validates a camera; the model's own checks (focal length, principal point,
    /// folding) are reported with the camera's name.
    pub fn camera(
        &self,
        name: &str,
        params: KannalaBrandtParams,
        body_from_camera: Option<DAffine3>,
    ) -> Result<RigCamera, CalibrationError> {
        let model =
            KannalaBrandt::new(params).map_err(|error| CalibrationError::InvalidCamera {
                path: self.path_buf(),
                camera: name.to_owned(),
                error,
            })?;
        Ok(RigCamera {
            name: name.to_owned(),
            model,
            body_from_camera,
        })
    }
}

/// NaN and infinity as YAML 1.1 (and OpenCV) spell them but YAML 1.2's core schema does not.
fn yaml11_special_float(text: &str) -> Option<f64> {
    match text {
        ".nan" | ".NaN" | ".NAN" | ".Nan" | "nan" | "NaN" => Some(f64::NAN),
        ".inf" | ".Inf" | ".INF" | "+.inf" | "+.Inf" | "+.INF" | "inf" => Some(f64::INFINITY),
        "-.inf" | "-.Inf" | "-.INF" | "-inf" => Some(f64::NEG_INFINITY),
        _ => None,
    }
}

/// A rigid transform from 16 row-major values, or why they are not one.
pub(crate) fn rigid_from_row_major(m: &[f64]) -> Result<DAffine3, String> {
    if m.len() != 16 {
        return Err(format!("{} value(s)", m.len()));
    }
    let last_row = [m[12], m[13], m[14], m[15]];
    let expected_last_row = [0.0, 0.0, 0.0, 1.0];
    if last_row
        .iter()
        .zip(expected_last_row)
        .any(|(v, e)| (v - e).abs() > ROTATION_TOLERANCE)
    {
        return Err(format!("last row {last_row:?} instead of [0, 0, 0, 1]"));
    }
    // glam matrices are built from columns.
    let rotation = DMat3::from_cols(
        DVec3::new(m[0], m[4], m[8]),
        DVec3::new(m[1], m[5], m[9]),
        DVec3::new(m[2], m[6], m[10]),
    );
    let gram_error = (rotation.transpose() * rotation - DMat3::IDENTITY)
        .to_cols_array()
        .iter()
        .fold(0.0f64, |worst, v| worst.max(v.abs()));
    let determinant = rotation.determinant();
    if gram_error > ROTATION_TOLERANCE || determinant < 0.0 {
        return Err(format!(
            "a rotation part that is not a rotation (|R^T R - I| = {gram_error:.2e}, det {determinant:.6})"
        ));
    }
    Ok(DAffine3::from_mat3_translation(
        rotation,
        DVec3::new(m[3], m[7], m[11]),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn yaml(text: &str) -> Value {
        yaml_serde::from_str(text).expect("test YAML parses")
    }

    #[test]
    fn opencv_spelling_of_nan_is_a_non_finite_number() {
        let fields = Fields::new(Path::new("x.yaml"));
        let error = fields
            .number(&yaml(".Nan"), "K.data[0]")
            .expect_err("NaN refused");
        let message = error.to_string();
        assert!(
            message.contains("K.data[0]") && message.contains("NaN"),
            "{message}"
        );
    }

    #[test]
    fn matrix_accepts_map_flat_and_nested_forms() {
        let fields = Fields::new(Path::new("x.yaml"));
        let expected = vec![1.0, 2.0, 3.0, 4.0];
        for text in [
            "{rows: 2, cols: 2, data: [1, 2, 3, 4]}",
            "[1, 2, 3, 4]",
            "[[1, 2], [3, 4]]",
        ] {
            let m = fields
                .matrix(&yaml(text), "m", (2, 2), false, "a 2x2 matrix")
                .expect(text);
            assert_eq!(m, expected, "{text}");
        }
        assert!(fields
            .matrix(
                &yaml("{rows: 4, cols: 1, data: [1, 2, 3, 4]}"),
                "d",
                (1, 4),
                true,
                "4"
            )
            .is_ok());
        assert!(fields
            .matrix(
                &yaml("{rows: 2, cols: 2, data: [1, 2, 3]}"),
                "m",
                (2, 2),
                false,
                "m"
            )
            .is_err());
    }

    #[test]
    fn non_rigid_transform_is_refused() {
        let mut m = [0.0; 16];
        m[0] = 2.0;
        m[5] = 1.0;
        m[10] = 1.0;
        m[15] = 1.0;
        assert!(rigid_from_row_major(&m).is_err());
        m[0] = 1.0;
        assert!(rigid_from_row_major(&m).is_ok());
    }
}
