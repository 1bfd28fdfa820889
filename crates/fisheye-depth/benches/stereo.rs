//! The stereo scale per frame pair on one core (`stereo::StereoScale::measure` and the filter),
//! on a rendered pair of the example rig (configs/glasses.toml: two 640x400 fisheyes, 6.4 cm).

use std::path::Path;

use criterion::{criterion_group, criterion_main, Criterion};
use fisheye_depth::config::Config;
use fisheye_depth::stereo::{FilterSettings, ScaleFilter, StereoScale, SweepSettings};
use fisheye_depth::synth::{Condition, FrameOut, SynthSettings, SyntheticRig};

fn scale(c: &mut Criterion) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let config = Config::load(&root.join("configs/glasses.toml")).expect("glasses.toml");
    let cameras: Vec<_> = config
        .cameras
        .iter()
        .map(|c| (c.model, c.body_from_camera.expect("posed")))
        .collect();
    let mut group = c.benchmark_group("stereo scale 640x400 pair");
    for condition in [Condition::Normal, Condition::LowLight] {
        let settings = SynthSettings {
            seed: 3,
            room: 3,
            condition,
            ..SynthSettings::default()
        };
        let mut rig = SyntheticRig::new(&cameras, settings);
        let n = 640 * 400;
        let (mut image0, mut depth0, mut image1) = (vec![0; n], vec![0.0; n], vec![0; n]);
        let out0 = FrameOut {
            image: &mut image0,
            depth_m: Some(&mut depth0),
            labels: None,
        };
        rig.render(0, 5, out0).expect("cam0");
        let out1 = FrameOut {
            image: &mut image1,
            depth_m: None,
            labels: None,
        };
        rig.render(1, 5, out1).expect("cam1");
        // The default sweep, and without the depth balance (the cost it adds).
        for (name, balance_depths) in [("", true), (" unbalanced", false)] {
            let sweep = SweepSettings {
                balance_depths,
                ..SweepSettings::default()
            };
            let mut stereo = StereoScale::new(
                &cameras[0].0,
                &cameras[1].0,
                cameras[1].1.inverse() * cameras[0].1,
                sweep,
            )
            .expect("overlapping rig");
            let mut filter = ScaleFilter::new(FilterSettings::default());
            group.bench_function(format!("{}{name}", condition.name()), |b| {
                b.iter(|| filter.update(stereo.measure(&depth0, &image0, &image1)));
            });
        }
    }
    group.finish();
}

criterion_group!(benches, scale);
criterion_main!(benches);
