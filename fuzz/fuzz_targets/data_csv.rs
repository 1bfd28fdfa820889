#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(rows) = fisheye_depth::capture::replay::parse_data_csv(data) {
        for row in rows {
            assert!(!row.file_name.is_empty());
        }
    }
});
