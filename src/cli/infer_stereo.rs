//! `infer --partner`: the stereo partner's frames, read from the same recording, give each depth
//! map its metric scale (`fisheye_depth::stereo`); the scales go to OUT/scale.csv.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{bail, Context};
use fisheye_depth::calibration::RigCamera;
use fisheye_depth::capture::{FrameMeta, FrameSource, Next};
use fisheye_depth::config::Config;
use fisheye_depth::stereo::ScaleTracker;

use super::infer::InferArgs;
use super::source;

pub struct Partner {
    name: String,
    source: Box<dyn FrameSource>,
    frame: Vec<u8>,
    meta: Option<FrameMeta>,
    /// The partner frame read before `frame`, and its timestamp.
    previous: Vec<u8>,
    previous_meta: Option<FrameMeta>,
    ended: bool,
    tracker: ScaleTracker,
    /// Partner frames further than this from the camera's frame in time are not used.
    max_gap_ns: u64,
    csv: String,
}

/// Which of the two partner frames held is nearest a camera frame.
#[derive(Clone, Copy)]
enum Nearest {
    Previous,
    Latest,
}

impl Partner {
    pub fn open(
        args: &InferArgs,
        config: &Config,
        camera: &RigCamera,
        name: &str,
    ) -> anyhow::Result<Self> {
        let index = config
            .cameras
            .iter()
            .position(|c| c.name == name)
            .with_context(|| format!("--partner {name}: the config has no camera `{name}`"))?;
        let partner = &config.cameras[index];
        if partner.name == camera.name {
            bail!(
                "--partner {name}: the partner must be another camera than `{}`",
                camera.name
            );
        }
        let tracker = ScaleTracker::new(camera, partner, &config.stereo)
            .with_context(|| format!("--partner {name}: no stereo scale from `{}`", camera.name))?;
        let Some(spec) = args.source.as_deref() else {
            bail!("--partner {name}: needs --source, a recording that holds both cameras");
        };
        let mut replay = args.replay.clone();
        replay.asl_camera = Some(index);
        replay.topic = args.partner_topic.clone().or_else(|| {
            args.replay
                .topic
                .as_ref()
                .filter(|topic| topic.contains(camera.name.as_str()))
                .map(|topic| topic.replacen(camera.name.as_str(), name, 1))
        });
        let (_, source) = source::open_for_camera(
            Some(spec),
            None,
            partner,
            &replay,
            config.source_retry,
            None,
            source::SyntheticView::seed(args.seed),
        )
        .with_context(|| format!("--partner {name}: cannot open its frames in `{spec}`"))?;
        if (source.width(), source.height()) != (partner.model.width(), partner.model.height()) {
            bail!(
                "--partner {name}: the recording's frames are {}x{}, the camera is {}x{}",
                source.width(),
                source.height(),
                partner.model.width(),
                partner.model.height()
            );
        }
        let pixels = partner.model.width() as usize * partner.model.height() as usize;
        Ok(Self {
            name: name.to_owned(),
            source,
            frame: vec![0; pixels],
            meta: None,
            previous: vec![0; pixels],
            previous_meta: None,
            ended: false,
            tracker,
            max_gap_ns: config.stereo.max_pair_gap_ns,
            csv: "timestamp_ns,source,scale,log_sigma,confidence,points,stale_frames\n".to_owned(),
        })
    }

    /// The partner frame nearest in time to `timestamp_ns`, within the gap: the last one before
    /// it or the first one at or after it (each camera's own clock stamps its frames, so the
    /// partner's may come a little before or after).
    fn frame_at(&mut self, timestamp_ns: u64) -> anyhow::Result<Option<Nearest>> {
        while !self.ended && self.meta.is_none_or(|m| m.timestamp_ns < timestamp_ns) {
            // Read into the older buffer, then make it the newest.
            match self.source.next_frame(&mut self.previous) {
                Ok(Next::Frame(meta)) => {
                    std::mem::swap(&mut self.frame, &mut self.previous);
                    self.previous_meta = self.meta.replace(meta);
                }
                Ok(Next::EndOfStream) => self.ended = true,
                // The older buffer may hold part of a frame now.
                Err(error) if error.is_reconnecting() => self.previous_meta = None,
                Err(error) => return Err(error.into()),
            }
        }
        let gap = |meta: Option<FrameMeta>| {
            meta.map(|m| m.timestamp_ns.abs_diff(timestamp_ns))
                .filter(|&gap| gap <= self.max_gap_ns)
        };
        Ok(match (gap(self.previous_meta), gap(self.meta)) {
            (Some(before), after) if after.is_none_or(|after| before < after) => {
                Some(Nearest::Previous)
            }
            (_, Some(_)) => Some(Nearest::Latest),
            _ => None,
        })
    }

    /// Multiplies `depth` by the frame's filtered scale (once one is known) and logs it.
    pub fn scale(
        &mut self,
        meta: &FrameMeta,
        frame: &[u8],
        depth: &mut [f32],
    ) -> anyhow::Result<()> {
        let partner = match self.frame_at(meta.timestamp_ns)? {
            Some(Nearest::Previous) => Some(self.previous.as_slice()),
            Some(Nearest::Latest) => Some(self.frame.as_slice()),
            None => None,
        };
        let (state, _) = self.tracker.apply(meta.timestamp_ns, frame, partner, depth);
        let source = state.source.name();
        let _ = writeln!(
            self.csv,
            "{},{source},{},{},{},{},{}",
            meta.timestamp_ns,
            state.scale,
            state.log_sigma,
            state.confidence,
            state.points,
            state.stale_frames
        );
        Ok(())
    }

    pub fn finish(self, out: &Path) -> anyhow::Result<()> {
        let path = out.join("scale.csv");
        fisheye_depth::files::write_output(&path, self.csv.as_bytes())
            .with_context(|| format!("{}: cannot write", path.display()))?;
        let unscaled = self.tracker.report.unscaled;
        if unscaled > 0 {
            tracing::warn!(
                partner = %self.name,
                frames = unscaled,
                "no metric scale for these frames (the partner gave no sure measurement yet): \
                 their depth is up to the student's scale (scale.csv says `none`)"
            );
        }
        Ok(())
    }
}
