//! The resampling of the teacher: the frame onto the teacher's input (stretched, padded or
//! cropped; area or bilinear) and the teacher's output back onto the frame (bilinear). Each axis
//! is an affine map between the frame's and the network's pixel edges, `x = u * scale + offset`,
//! so pixel centres map as `x + 0.5 = (u + 0.5) * scale + offset` (half-pixel centres, the
//! convention of OpenCV's `INTER_LINEAR` / `INTER_AREA` and of `infer::resample`).

use serde::{Deserialize, Serialize};

/// How the frame's aspect ratio meets the teacher's input: `teacher.aspect` in the config.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum TeacherAspect {
    /// Resize the whole frame to the input, each axis on its own (what MiDaS's and DPT's own
    /// scripts do for their fixed-size ONNX exports): the teacher sees a squeezed image.
    #[default]
    Stretch,
    /// Scale the frame to fit inside the input, keeping its aspect ratio, and fill the rest with
    /// black (the colour outside a fisheye's lens); every frame pixel gets a teacher value.
    Pad,
    /// Scale the frame to cover the input, keeping its aspect ratio, and cut the centre: the
    /// teacher sees the frame at the highest resolution, the cut-off sides get no value (NaN).
    Crop,
}

/// How the frame is resampled to the input: `teacher.resize` in the config.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum TeacherResize {
    /// The mean over each input pixel's footprint where the frame is shrunk (OpenCV's
    /// `INTER_AREA`: no aliasing), bilinear where it is enlarged.
    #[default]
    Area,
    /// Bilinear with half-pixel centres (OpenCV's `INTER_LINEAR`).
    Bilinear,
}

/// One axis: `source` frame pixels, `destination` network pixels, edges `x = u * scale + offset`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AxisMap {
    pub source: u32,
    pub destination: u32,
    pub scale: f64,
    pub offset: f64,
}

impl AxisMap {
    /// Both axes for a `frame` (width, height) onto a `network` (width, height) input.
    pub fn pair(frame: (u32, u32), network: (u32, u32), aspect: TeacherAspect) -> [Self; 2] {
        let sx = f64::from(network.0) / f64::from(frame.0);
        let sy = f64::from(network.1) / f64::from(frame.1);
        let (scale_x, scale_y) = match aspect {
            TeacherAspect::Stretch => (sx, sy),
            TeacherAspect::Pad => (sx.min(sy), sx.min(sy)),
            TeacherAspect::Crop => (sx.max(sy), sx.max(sy)),
        };
        let axis = |source: u32, destination: u32, scale: f64| Self {
            source,
            destination,
            scale,
            offset: (f64::from(destination) - f64::from(source) * scale) / 2.0,
        };
        [
            axis(frame.0, network.0, scale_x),
            axis(frame.1, network.1, scale_y),
        ]
    }

    /// The network pixels whose centres fall on the frame (the rest is padding).
    fn covered(&self) -> (u32, u32) {
        let last = i64::from(self.destination) - 1;
        let start = (self.offset - 0.5).ceil().max(0.0) as i64;
        let end = (self.offset + f64::from(self.source) * self.scale - 0.5)
            .floor()
            .min(last as f64) as i64;
        let start = start.clamp(0, last.max(0));
        let end = end.clamp(start, last.max(0));
        (start as u32, end as u32)
    }
}

/// The source samples of one destination sample: `len` consecutive indices from `first`,
/// weights at `weights[at..at + len]`; `len == 0` is padding.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Span {
    pub first: u32,
    pub len: u32,
    pub at: u32,
}

/// A resampling table for one axis.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Taps {
    pub spans: Vec<Span>,
    pub weights: Vec<f32>,
}

impl Taps {
    fn push(&mut self, first: u32, weights: &[f64]) {
        let at = self.weights.len() as u32;
        self.weights.extend(weights.iter().map(|&w| w as f32));
        self.spans.push(Span {
            first,
            len: weights.len() as u32,
            at,
        });
    }

    fn pad(&mut self) {
        self.spans.push(Span {
            first: 0,
            len: 0,
            at: 0,
        });
    }

    /// The weighted sum of `values` (one per source index) for destination `index`, `None` for
    /// padding.
    pub fn apply(&self, index: usize, mut value: impl FnMut(usize) -> f32) -> Option<f32> {
        let span = self.spans[index];
        if span.len == 0 {
            return None;
        }
        let weights = &self.weights[span.at as usize..(span.at + span.len) as usize];
        Some(
            weights
                .iter()
                .enumerate()
                .map(|(i, w)| w * value(span.first as usize + i))
                .sum(),
        )
    }
}

/// Frame to network along one axis.
pub fn input_taps(axis: &AxisMap, resize: TeacherResize) -> Taps {
    let n = f64::from(axis.source);
    let mut taps = Taps::default();
    for x in 0..axis.destination {
        let centre = (f64::from(x) + 0.5 - axis.offset) / axis.scale;
        if !(0.0..=n).contains(&centre) {
            taps.pad();
            continue;
        }
        if resize == TeacherResize::Area && axis.scale < 1.0 {
            let lo = ((f64::from(x) - axis.offset) / axis.scale).max(0.0);
            let hi = ((f64::from(x) + 1.0 - axis.offset) / axis.scale).min(n);
            let first = lo.floor() as u32;
            let last = (hi.ceil() as u32).clamp(first + 1, axis.source);
            let weights: Vec<f64> = (first..last)
                .map(|i| (hi.min(f64::from(i) + 1.0) - lo.max(f64::from(i))).max(0.0) / (hi - lo))
                .collect();
            taps.push(first, &weights);
        } else {
            bilinear(&mut taps, centre - 0.5, 0, axis.source - 1);
        }
    }
    taps
}

/// Network back to frame along one axis (bilinear inside the network pixels that cover the
/// frame); frame pixels the network does not cover (the cut sides of `crop`) are `None`.
pub fn output_taps(axis: &AxisMap) -> Taps {
    let (start, end) = axis.covered();
    let extent = f64::from(axis.destination);
    let mut taps = Taps::default();
    for u in 0..axis.source {
        let edge = (f64::from(u) + 0.5) * axis.scale + axis.offset;
        if !(0.0..=extent).contains(&edge) {
            taps.pad();
            continue;
        }
        bilinear(&mut taps, edge - 0.5, start, end);
    }
    taps
}

fn bilinear(taps: &mut Taps, position: f64, low: u32, high: u32) {
    let position = position.clamp(f64::from(low), f64::from(high));
    let first = position.floor();
    let weight = position - first;
    let first = first as u32;
    if first >= high {
        taps.push(high, &[1.0]);
    } else {
        taps.push(first, &[1.0 - weight, weight]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn resample(taps: &Taps, values: &[f32]) -> Vec<Option<f32>> {
        (0..taps.spans.len())
            .map(|i| taps.apply(i, |j| values[j]))
            .collect()
    }

    #[test]
    fn area_averages_each_footprint_and_keeps_a_constant() {
        let [x, _] = AxisMap::pair((640, 400), (256, 256), TeacherAspect::Stretch);
        let taps = input_taps(&x, TeacherResize::Area);
        let ones = vec![1.0; 640];
        assert!(resample(&taps, &ones)
            .iter()
            .all(|v| (v.expect("covered") - 1.0).abs() < 1e-6));
        // 640 -> 256 is 2.5 source pixels per output: output 0 covers [0, 2.5).
        let ramp: Vec<f32> = (0..640).map(|i| i as f32).collect();
        let first = resample(&taps, &ramp)[0].expect("covered");
        assert!(
            (first - (0.0 + 1.0 + 0.5 * 2.0) / 2.5).abs() < 1e-5,
            "{first}"
        );
    }

    #[test]
    fn pad_fills_outside_the_frame_and_maps_back_onto_the_content() {
        let [x, y] = AxisMap::pair((640, 400), (256, 256), TeacherAspect::Pad);
        assert!((x.scale - 0.4).abs() < 1e-12 && x.offset.abs() < 1e-12);
        assert!((y.offset - (256.0 - 160.0) / 2.0).abs() < 1e-12);
        let rows = input_taps(&y, TeacherResize::Bilinear);
        let padded = rows.spans.iter().filter(|s| s.len == 0).count();
        assert_eq!(padded, 96);
        let back = output_taps(&y);
        assert!(back.spans.iter().all(|s| s.len > 0));
        assert!(back
            .spans
            .iter()
            .all(|s| s.first >= 48 && s.first < 48 + 160));
    }

    #[test]
    fn crop_leaves_the_cut_sides_without_values() {
        let [x, y] = AxisMap::pair((640, 400), (256, 256), TeacherAspect::Crop);
        assert!((y.scale - 0.64).abs() < 1e-12);
        let columns = output_taps(&x);
        let cut = columns.spans.iter().filter(|s| s.len == 0).count();
        // 640 * 0.64 = 409.6 network pixels wide, 256 kept: (409.6 - 256) / 0.64 = 240 cut.
        assert!((238..=242).contains(&cut), "{cut}");
        assert!(input_taps(&x, TeacherResize::Area)
            .spans
            .iter()
            .all(|s| s.len > 0));
    }

    #[test]
    fn same_size_is_the_identity_both_ways() {
        let [x, _] = AxisMap::pair((64, 48), (64, 48), TeacherAspect::Stretch);
        let values: Vec<f32> = (0..64).map(|i| (i * i) as f32).collect();
        for taps in [input_taps(&x, TeacherResize::Area), output_taps(&x)] {
            let out = resample(&taps, &values);
            for (o, v) in out.iter().zip(&values) {
                assert!((o.expect("covered") - v).abs() < 1e-3);
            }
        }
    }
}
