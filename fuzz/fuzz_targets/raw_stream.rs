#![no_main]

use std::io::Cursor;
use std::path::Path;

use fisheye_depth::capture::replay::{RawY8Source, ReplayOptions};
use fisheye_depth::capture::{FrameSource, Next};
use libfuzzer_sys::fuzz_target;

// The first two bytes give a small frame size; the rest is the stream, replayed to its end
// (or its truncation error), then rewound and replayed once more.
fuzz_target!(|data: &[u8]| {
    let Some((&[width, height], stream)) = data.split_first_chunk::<2>() else {
        return;
    };
    let options = ReplayOptions {
        frame_size: Some((u32::from(width), u32::from(height))),
        ..ReplayOptions::default()
    };
    let Ok(mut source) = RawY8Source::from_reader(Cursor::new(stream), Path::new("fuzz.raw"), &options) else {
        return;
    };
    let mut pixels = vec![0_u8; usize::from(width) * usize::from(height)];
    for _ in 0..2 {
        while let Ok(Next::Frame(_)) = source.next_frame(&mut pixels) {}
        if source.rewind().is_err() {
            return;
        }
    }
});
