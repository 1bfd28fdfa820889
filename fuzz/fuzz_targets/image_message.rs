#![no_main]

use fisheye_depth::capture::replay::{decode_foxglove_raw_image, decode_ros2_image};
use libfuzzer_sys::fuzz_target;

// The first byte picks the decoder (even: ROS 2 CDR, odd: foxglove.RawImage protobuf); a
// message that decodes is converted to gray, which must stay in bounds.
fuzz_target!(|data: &[u8]| {
    let Some((&selector, payload)) = data.split_first() else {
        return;
    };
    let decoded = if selector % 2 == 0 {
        decode_ros2_image(payload)
    } else {
        decode_foxglove_raw_image(payload)
    };
    if let Ok(message) = decoded {
        let mut gray = vec![0_u8; message.width as usize * message.height as usize];
        // Sizes were validated by the decoder, so writing must succeed.
        assert!(message.write_gray(&mut gray, u32::from(selector >> 1) % 9).is_ok());
    }
});
