//! The synthetic camera as a frame source: renders frame after frame of a
//! [`SyntheticRig`](crate::synth::SyntheticRig) into the caller's buffer. Depth, labels and pose
//! of the same frames are available through [`SyntheticSource::next_with_truth`] for the dataset
//! writer and the tests.

use glam::DAffine3;

use super::{FrameSource, Next, SourceError};
use crate::camera::KannalaBrandt;
use crate::synth::{FrameOut, FrameTruth, SynthError, SynthSettings, SyntheticRig};

/// An endless (or `frame_count`-long) sequence of one synthetic camera.
pub struct SyntheticSource {
    rig: SyntheticRig,
    width: u32,
    height: u32,
    next_frame: u64,
    frame_count: Option<u64>,
}

impl SyntheticSource {
    /// A source for `camera` (placed at the head's origin) under `settings`; `frame_count`
    /// `None` never ends.
    pub fn new(camera: &KannalaBrandt, settings: SynthSettings, frame_count: Option<u64>) -> Self {
        Self::at_pose(camera, DAffine3::IDENTITY, settings, frame_count)
    }

    /// A source for `camera` at `body_from_camera` on the head: the cameras of a stereo pair,
    /// each its own source with the same settings, see one scene from their own places.
    pub fn at_pose(
        camera: &KannalaBrandt,
        body_from_camera: DAffine3,
        settings: SynthSettings,
        frame_count: Option<u64>,
    ) -> Self {
        let rig = SyntheticRig::new(&[(*camera, body_from_camera)], settings);
        Self {
            rig,
            width: camera.width(),
            height: camera.height(),
            next_frame: 0,
            frame_count,
        }
    }

    pub fn rig(&self) -> &SyntheticRig {
        &self.rig
    }

    /// Like [`FrameSource::next_frame`], also writing the exact z-depth (metres, NaN invalid) and
    /// surface labels (0 invalid) and returning the pose.
    pub fn next_with_truth(
        &mut self,
        pixels: &mut [u8],
        depth_m: Option<&mut [f32]>,
        labels: Option<&mut [u16]>,
    ) -> Result<Option<FrameTruth>, SourceError> {
        if self
            .frame_count
            .is_some_and(|count| self.next_frame >= count)
        {
            return Ok(None);
        }
        let expected = self.width as usize * self.height as usize;
        if pixels.len() != expected {
            return Err(SourceError::BufferSize {
                expected,
                found: pixels.len(),
                width: self.width,
                height: self.height,
            });
        }
        let truth = self
            .rig
            .render(
                0,
                self.next_frame,
                FrameOut {
                    image: pixels,
                    depth_m,
                    labels,
                },
            )
            .map_err(|error| match error {
                SynthError::BufferSize {
                    expected, found, ..
                } => SourceError::BufferSize {
                    expected,
                    found,
                    width: self.width,
                    height: self.height,
                },
                SynthError::NoSuchCamera { .. } => SourceError::BufferSize {
                    expected: 0,
                    found: 0,
                    width: self.width,
                    height: self.height,
                },
            })?;
        self.next_frame += 1;
        Ok(Some(truth))
    }
}

impl FrameSource for SyntheticSource {
    fn width(&self) -> u32 {
        self.width
    }
    fn height(&self) -> u32 {
        self.height
    }
    fn next_frame(&mut self, pixels: &mut [u8]) -> Result<Next, SourceError> {
        Ok(match self.next_with_truth(pixels, None, None)? {
            Some(truth) => Next::Frame(truth.meta),
            None => Next::EndOfStream,
        })
    }
    fn rewind(&mut self) -> Result<(), SourceError> {
        self.next_frame = 0;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::KannalaBrandtParams;

    fn small_camera() -> KannalaBrandt {
        KannalaBrandt::new(KannalaBrandtParams {
            fx: 60.0,
            fy: 60.0,
            cx: 63.5,
            cy: 39.5,
            k: [-0.01, 0.0, 0.0, 0.0],
            width: 128,
            height: 80,
        })
        .expect("valid camera")
    }

    #[test]
    fn counts_frames_rewinds_and_checks_the_buffer() {
        let mut source = SyntheticSource::new(&small_camera(), SynthSettings::default(), Some(2));
        let mut pixels = vec![0; 128 * 80];
        let first = source.next_frame(&mut pixels).expect("frame");
        let first_pixels = pixels.clone();
        assert!(matches!(first, Next::Frame(meta) if meta.sequence == 0 && meta.timestamp_ns == 0));
        match source.next_frame(&mut pixels).expect("frame") {
            Next::Frame(meta) => assert_eq!(meta.timestamp_ns, 33_333_333),
            Next::EndOfStream => panic!("expected a second frame"),
        }
        assert_eq!(
            source.next_frame(&mut pixels).expect("end"),
            Next::EndOfStream
        );
        source.rewind().expect("rewind");
        source.next_frame(&mut pixels).expect("frame");
        assert_eq!(pixels, first_pixels);
        let mut short = vec![0; 10];
        assert!(matches!(
            source.next_frame(&mut short),
            Err(SourceError::BufferSize { found: 10, .. })
        ));
    }
}
