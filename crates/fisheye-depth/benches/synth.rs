//! Render speed of the synthetic camera at the default 640x400 camera, on one core: the live
//! source (one ray per pixel, as the daemon's synthetic source runs), the supersampled image used
//! for datasets, and the stand-in teacher.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};

use fisheye_depth::capture::synthetic::SyntheticSource;
use fisheye_depth::capture::FrameSource;
use fisheye_depth::config::Config;
use fisheye_depth::synth::{Condition, SynthSettings, Teacher, TeacherDistortion};

fn render(c: &mut Criterion) {
    let config = Config::synthetic_default();
    let camera = config.cameras[0].model;
    let pixel_count = camera.width() as usize * camera.height() as usize;
    let mut group = c.benchmark_group("synth");
    group.throughput(Throughput::Elements(1));
    for (name, condition, supersample) in [
        ("live_normal", Condition::Normal, false),
        ("live_low_light", Condition::LowLight, false),
        ("live_over_exposed", Condition::OverExposed, false),
        ("live_textureless", Condition::Textureless, false),
        ("supersampled_normal", Condition::Normal, true),
    ] {
        let settings = SynthSettings {
            condition,
            supersample,
            ..SynthSettings::default()
        };
        let mut source = SyntheticSource::new(&camera, settings, None);
        let mut pixels = vec![0_u8; pixel_count];
        group.bench_function(name, |b| {
            b.iter(|| source.next_frame(&mut pixels).expect("frame"));
        });
    }
    let mut source = SyntheticSource::new(&camera, SynthSettings::default(), None);
    let mut pixels = vec![0_u8; pixel_count];
    let mut depth = vec![0_f32; pixel_count];
    group.bench_function("with_depth_and_labels", |b| {
        let mut labels = vec![0_u16; pixel_count];
        b.iter(|| {
            source
                .next_with_truth(&mut pixels, Some(&mut depth), Some(&mut labels))
                .expect("frame")
        });
    });
    let mut teacher = Teacher::default();
    let mut out = vec![0_f32; pixel_count];
    group.bench_function("teacher", |b| {
        b.iter(|| {
            teacher.run(
                &depth,
                camera.width() as usize,
                camera.height() as usize,
                TeacherDistortion::for_frame(0, 0),
                0,
                &mut out,
            );
        });
    });
    group.finish();
}

criterion_group!(benches, render);
criterion_main!(benches);
