//! The sensor frame (u8, e.g. 640x400) to the network input (f32 in [0,1], NCHW, e.g.
//! 1x3x384x640): resized by default, as the paper does, or centre-cropped. The network's camera
//! (the intrinsics as the network sees them) follows either way.

use crate::camera::KannalaBrandt;

use super::contract::InputChannels;
use super::lens::{self, PointTap, OUTSIDE};
use super::resample::{halving_weight, is_identity, resize_taps, Tap};
use super::{FrameFit, InferError, ModelError};

/// Turns frames into network inputs; all tables are built once.
#[derive(Clone, Debug)]
pub struct Preprocessor {
    sensor_width: u32,
    sensor_height: u32,
    network_width: u32,
    network_height: u32,
    channels: InputChannels,
    network_camera: KannalaBrandt,
    mapping: Mapping,
}

/// Where the network's pixels come from in the frame.
#[derive(Clone, Debug)]
enum Mapping {
    /// Resize or crop: a tap per network row and column.
    Separable(Separable),
    /// Lens resampling: where each network pixel samples the frame.
    Gather(Vec<PointTap>),
}

/// The tables of a resize or crop.
#[derive(Clone, Debug)]
struct Separable {
    rows: Vec<Tap>,
    columns: Vec<Tap>,
    /// How the horizontal pass applies `columns`.
    column_pass: ColumnPass,
    /// One blended source row, reused every frame.
    row_scratch: Vec<f32>,
}

/// The horizontal pass of a resize or crop, by the shape of its column taps.
#[derive(Clone, Copy, Debug, PartialEq)]
enum ColumnPass {
    /// The same width: a copy.
    Identity,
    /// Half the width (`resample::halving_weight`): each pair of source columns blended by
    /// position with this weight, without per-column taps.
    Halving(f32),
    /// Any other: a tap per column.
    Taps,
}

impl ColumnPass {
    fn of(columns: &[Tap]) -> Self {
        if is_identity(columns) {
            Self::Identity
        } else if let Some(weight) = halving_weight(columns) {
            Self::Halving(weight)
        } else {
            Self::Taps
        }
    }
}

const INV_255: f32 = 1.0 / 255.0;

impl Preprocessor {
    pub fn new(
        sensor: &KannalaBrandt,
        network_width: u32,
        network_height: u32,
        fit: FrameFit,
        channels: InputChannels,
    ) -> Result<Self, ModelError> {
        let (sw, sh) = (sensor.width(), sensor.height());
        let network_camera = network_camera(sensor, network_width, network_height, fit)?;
        let (rows, columns) = match fit {
            FrameFit::Resize => (
                resize_taps(sh, network_height),
                resize_taps(sw, network_width),
            ),
            FrameFit::Crop => {
                let (left, top) = crop_origin(sw, sh, network_width, network_height)?;
                let offset = |start: u32, count: u32| {
                    (0..count)
                        .map(|i| Tap {
                            first: start + i,
                            second: start + i,
                            second_weight: 0.0,
                        })
                        .collect::<Vec<_>>()
                };
                (offset(top, network_height), offset(left, network_width))
            }
        };
        Ok(Self {
            sensor_width: sw,
            sensor_height: sh,
            network_width,
            network_height,
            channels,
            network_camera,
            mapping: Mapping::Separable(Separable {
                column_pass: ColumnPass::of(&columns),
                rows,
                columns,
                row_scratch: vec![0.0; sw as usize],
            }),
        })
    }

    /// Resamples `sensor` frames into `training`, the student's training camera, seen at the
    /// network's size through `fit` (module `lens`).
    pub fn resampled(
        sensor: &KannalaBrandt,
        training: &KannalaBrandt,
        network_width: u32,
        network_height: u32,
        fit: FrameFit,
        channels: InputChannels,
    ) -> Result<Self, ModelError> {
        let network_camera = network_camera(training, network_width, network_height, fit)?;
        let taps = lens::point_taps(&crate::camera::RayTable::new(&network_camera), sensor);
        Ok(Self {
            sensor_width: sensor.width(),
            sensor_height: sensor.height(),
            network_width,
            network_height,
            channels,
            network_camera,
            mapping: Mapping::Gather(taps),
        })
    }

    /// The camera as the network sees it.
    pub fn network_camera(&self) -> &KannalaBrandt {
        &self.network_camera
    }

    /// Number of f32 values of the network input.
    pub fn input_len(&self) -> usize {
        self.channels.count() * self.network_width as usize * self.network_height as usize
    }

    /// Writes the network input for `frame` (row-major u8, sensor size) into `input`.
    pub fn run(&mut self, frame: &[u8], input: &mut [f32]) -> Result<(), InferError> {
        let frame_len = self.sensor_width as usize * self.sensor_height as usize;
        if frame.len() != frame_len {
            return Err(InferError::FrameSize {
                expected: frame_len,
                found: frame.len(),
                width: self.sensor_width,
                height: self.sensor_height,
            });
        }
        if input.len() != self.input_len() {
            return Err(InferError::TensorSize {
                what: "network input",
                expected: self.input_len(),
                found: input.len(),
            });
        }
        let sw = self.sensor_width as usize;
        let nw = self.network_width as usize;
        let plane = nw * self.network_height as usize;
        let (first_plane, other_planes) = input.split_at_mut(plane);
        match &mut self.mapping {
            Mapping::Gather(taps) => gather_u8(taps, frame, sw, first_plane),
            Mapping::Separable(tables) => resize(tables, frame, sw, nw, first_plane),
        }
        // The gray frame replicated to every further channel.
        for channel in other_planes.chunks_exact_mut(plane) {
            channel.copy_from_slice(first_plane);
        }
        Ok(())
    }
}

crate::simd::kernel! {
    /// The resize or crop of `frame` (`sw` wide) into the first plane of the input (`nw` wide):
    /// each network row blends two frame rows, then its columns.
    fn resize(tables: &mut Separable, frame: &[u8], sw: usize, nw: usize, first_plane: &mut [f32]) {
        let Separable {
            rows,
            columns,
            column_pass,
            row_scratch,
        } = tables;
        for (out_row, tap) in first_plane.chunks_exact_mut(nw).zip(rows.iter()) {
            let a = &frame[tap.first as usize * sw..][..sw];
            let b = &frame[tap.second as usize * sw..][..sw];
            let w = tap.second_weight;
            for ((s, &pa), &pb) in row_scratch.iter_mut().zip(a).zip(b) {
                *s = (f32::from(pa) + w * (f32::from(pb) - f32::from(pa))) * INV_255;
            }
            match *column_pass {
                ColumnPass::Identity => out_row.copy_from_slice(&row_scratch[..nw]),
                ColumnPass::Halving(w) => {
                    for (o, pair) in out_row.iter_mut().zip(row_scratch.chunks_exact(2)) {
                        *o = pair[0] + w * (pair[1] - pair[0]);
                    }
                }
                ColumnPass::Taps => {
                    for (o, c) in out_row.iter_mut().zip(columns.iter()) {
                        let pa = row_scratch[c.first as usize];
                        let pb = row_scratch[c.second as usize];
                        *o = pa + c.second_weight * (pb - pa);
                    }
                }
            }
        }
    }
}

/// Pixels gathered in one batch by `gather_u8`.
const LANES: usize = 8;

/// The lens-resampled input: each network pixel's bilinear sample of the frame
/// (`lens::sample_u8`, 0 where the frame does not see its ray), over 255. In batches of `LANES`:
/// the taps' corners are fetched one pixel at a time (scalar loads), then blended together
/// (`lens::blend`, as `lens::sample_u8` blends), which the compiler puts in vector lanes.
fn gather_u8(taps: &[PointTap], frame: &[u8], width: usize, out: &mut [f32]) {
    let mut outs = out.chunks_exact_mut(LANES);
    let mut batches = taps.chunks_exact(LANES);
    for (out, batch) in (&mut outs).zip(&mut batches) {
        // One array per corner (top left, top right, bottom left, bottom right), so that the
        // blend reads each in order.
        let mut corners = [[0.0f32; LANES]; 4];
        let (mut wx, mut wy) = ([0.0f32; LANES], [0.0f32; LANES]);
        for (k, tap) in batch.iter().enumerate() {
            if tap.index == OUTSIDE {
                continue; // all zero: blends to 0
            }
            let i = tap.index as usize;
            let (top, bottom) = (&frame[i..i + 2], &frame[i + width..i + width + 2]);
            corners[0][k] = f32::from(top[0]);
            corners[1][k] = f32::from(top[1]);
            corners[2][k] = f32::from(bottom[0]);
            corners[3][k] = f32::from(bottom[1]);
            (wx[k], wy[k]) = (tap.wx, tap.wy);
        }
        let [a, b, c, d] = corners;
        for k in 0..LANES {
            let corners = [a[k], b[k], c[k], d[k]];
            out[k] = lens::blend(corners, wx[k], wy[k]).clamp(0.0, 255.0) * INV_255;
        }
    }
    for (out, &tap) in outs.into_remainder().iter_mut().zip(batches.remainder()) {
        *out = if tap.index == OUTSIDE {
            0.0
        } else {
            lens::sample_u8(frame, width, tap) * INV_255
        };
    }
}

/// `camera` as the network sees it: resized to the network's size or centre-cropped (`fit`).
pub(crate) fn network_camera(
    camera: &KannalaBrandt,
    network_width: u32,
    network_height: u32,
    fit: FrameFit,
) -> Result<KannalaBrandt, ModelError> {
    let camera_error = |error| ModelError::NetworkCamera {
        network_width,
        network_height,
        error,
    };
    match fit {
        FrameFit::Resize => camera
            .resized(network_width, network_height)
            .map_err(camera_error),
        FrameFit::Crop => {
            let (left, top) = crop_origin(
                camera.width(),
                camera.height(),
                network_width,
                network_height,
            )?;
            camera
                .cropped(left, top, network_width, network_height)
                .map_err(camera_error)
        }
    }
}

/// Top-left corner of a centred crop; the network size must fit in the sensor.
pub(crate) fn crop_origin(
    sensor_width: u32,
    sensor_height: u32,
    network_width: u32,
    network_height: u32,
) -> Result<(u32, u32), ModelError> {
    if network_width > sensor_width || network_height > sensor_height {
        return Err(ModelError::CropTooLarge {
            sensor_width,
            sensor_height,
            network_width,
            network_height,
        });
    }
    Ok((
        (sensor_width - network_width) / 2,
        (sensor_height - network_height) / 2,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::synthetic_camera_params;

    fn sensor() -> KannalaBrandt {
        KannalaBrandt::new(synthetic_camera_params()).expect("valid")
    }

    #[test]
    fn resize_keeps_a_vertical_gradient_linear() {
        let camera = sensor();
        let mut pre = Preprocessor::new(&camera, 640, 384, FrameFit::Resize, InputChannels::Gray3)
            .expect("fits");
        let frame: Vec<u8> = (0..400u32)
            .flat_map(|v| std::iter::repeat_n((v * 255 / 399) as u8, 640))
            .collect();
        let mut input = vec![0.0; pre.input_len()];
        pre.run(&frame, &mut input).expect("runs");
        // Every channel holds the same plane.
        let plane = 640 * 384;
        assert_eq!(input[..plane], input[plane..2 * plane]);
        assert_eq!(input[..plane], input[2 * plane..]);
        // Row 192 of the input samples sensor row 192.5 * 400/384 - 0.5.
        let source_row: f64 = 192.5 * 400.0 / 384.0 - 0.5;
        let (r0, r1) = (source_row.floor() as u32, source_row.floor() as u32 + 1);
        let w = source_row - source_row.floor();
        let value = |r: u32| f64::from((r * 255 / 399) as u8) / 255.0;
        let expected = value(r0) * (1.0 - w) + value(r1) * w;
        assert!((f64::from(input[192 * 640 + 17]) - expected).abs() < 1e-6);
    }

    #[test]
    fn crop_takes_the_centre_rows_and_shifts_the_intrinsics() {
        let camera = sensor();
        let mut pre = Preprocessor::new(&camera, 640, 384, FrameFit::Crop, InputChannels::Gray1)
            .expect("fits");
        let frame: Vec<u8> = (0..400u32)
            .flat_map(|v| std::iter::repeat_n(v as u8, 640))
            .collect();
        let mut input = vec![0.0; pre.input_len()];
        pre.run(&frame, &mut input).expect("runs");
        assert!((input[0] - 8.0 / 255.0).abs() < 1e-7);
        let cy = pre.network_camera().params().cy;
        assert!((cy - (camera.params().cy - 8.0)).abs() < 1e-12);
    }

    #[test]
    fn wrong_frame_size_is_an_error() {
        let camera = sensor();
        let mut pre = Preprocessor::new(&camera, 640, 384, FrameFit::Resize, InputChannels::Gray3)
            .expect("fits");
        let mut input = vec![0.0; pre.input_len()];
        let error = pre.run(&[0; 100], &mut input).expect_err("too small");
        assert!(error.to_string().contains("256000"), "{error}");
    }

    #[test]
    fn halving_the_width_by_position_matches_the_taps_bit_for_bit() {
        let camera = KannalaBrandt::new(synthetic_camera_params()).expect("valid");
        let mut pre = Preprocessor::new(&camera, 320, 192, FrameFit::Resize, InputChannels::Gray3)
            .expect("fits");
        let frame: Vec<u8> = (0..640 * 400u32)
            .map(|i| (i.wrapping_mul(2_654_435_761) >> 24) as u8)
            .collect();
        let mut fast = vec![0.0; pre.input_len()];
        pre.run(&frame, &mut fast).expect("runs");
        let Mapping::Separable(Separable { column_pass, .. }) = &mut pre.mapping else {
            panic!("separable")
        };
        assert_eq!(*column_pass, ColumnPass::Halving(0.5));
        *column_pass = ColumnPass::Taps;
        let mut plain = vec![0.0; pre.input_len()];
        pre.run(&frame, &mut plain).expect("runs");
        assert!(fast
            .iter()
            .zip(&plain)
            .all(|(a, b)| a.to_bits() == b.to_bits()));
    }

    #[test]
    fn the_vector_copies_of_the_resize_give_the_same_bits() {
        let camera = KannalaBrandt::new(synthetic_camera_params()).expect("valid");
        let frame: Vec<u8> = (0..640 * 400u32)
            .map(|i| (i.wrapping_mul(2_654_435_761) >> 24) as u8)
            .collect();
        // Halving, per-column taps and a crop (identity columns).
        for (w, h, fit) in [
            (320, 192, FrameFit::Resize),
            (256, 160, FrameFit::Resize),
            (320, 192, FrameFit::Crop),
        ] {
            let mut pre =
                Preprocessor::new(&camera, w, h, fit, InputChannels::Gray3).expect("fits");
            let mut wide = vec![0.0; pre.input_len()];
            pre.run(&frame, &mut wide).expect("runs");
            let mut narrow = vec![0.0; pre.input_len()];
            crate::simd::baseline(|| pre.run(&frame, &mut narrow)).expect("runs");
            assert!(
                wide.iter()
                    .zip(&narrow)
                    .all(|(a, b)| a.to_bits() == b.to_bits()),
                "{w}x{h} {fit:?}"
            );
        }
    }

    #[test]
    fn the_batched_gather_matches_the_per_pixel_sample_bit_for_bit() {
        let sensor = KannalaBrandt::new(synthetic_camera_params()).expect("valid");
        // A training camera that sees wider than the sensor: some of its rays fall outside.
        let mut params = synthetic_camera_params();
        params.fx *= 0.6;
        params.fy *= 0.6;
        let training = KannalaBrandt::new(params).expect("valid");
        let pre = Preprocessor::resampled(
            &sensor,
            &training,
            320,
            192,
            FrameFit::Resize,
            InputChannels::Gray3,
        )
        .expect("fits");
        let Mapping::Gather(taps) = &pre.mapping else {
            panic!("lens-resampled")
        };
        assert!(taps.iter().any(|t| t.index == OUTSIDE));
        let frame: Vec<u8> = (0..640 * 400u32)
            .map(|i| (i.wrapping_mul(2_654_435_761) >> 24) as u8)
            .collect();
        // An odd length leaves a remainder for the scalar tail.
        let taps = &taps[..taps.len() - 3];
        let mut batched = vec![0.0; taps.len()];
        gather_u8(taps, &frame, 640, &mut batched);
        for (k, (&tap, got)) in taps.iter().zip(&batched).enumerate() {
            let expected = if tap.index == OUTSIDE {
                0.0
            } else {
                lens::sample_u8(&frame, 640, tap) * INV_255
            };
            assert_eq!(got.to_bits(), expected.to_bits(), "pixel {k}");
        }
    }
}
