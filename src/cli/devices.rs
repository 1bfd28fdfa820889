//! `devices`: the V4L2 devices of this machine, with what each captures.

use std::process::ExitCode;

use fisheye_depth::capture::v4l2::{list_devices, DeviceInfo};

pub fn run() -> ExitCode {
    let listings = list_devices();
    if listings.is_empty() {
        println!("no V4L2 devices (nothing matches /dev/video*)");
        return ExitCode::SUCCESS;
    }
    for listing in &listings {
        match &listing.info {
            Ok(info) => print_device(info),
            Err(error) => println!(
                "{}: {}",
                listing.path.display(),
                fisheye_depth::errors::chain(error)
            ),
        }
    }
    ExitCode::SUCCESS
}

fn print_device(info: &DeviceInfo) {
    println!(
        "{}  card `{}`  bus `{}`  driver {}",
        info.path.display(),
        info.card,
        info.bus_info,
        info.driver
    );
    if !info.streaming_capture {
        println!("  not a streaming video capture node (metadata or output)");
        return;
    }
    for format in &info.formats {
        let usable = if format.usable {
            ""
        } else {
            "  (not readable by fisheye-depth)"
        };
        println!("  {} ({}){usable}", format.fourcc, format.description);
        for size in &format.sizes {
            let rates: Vec<String> = size.rates.iter().map(ToString::to_string).collect();
            let rates = if rates.is_empty() {
                "rates not listed".to_owned()
            } else {
                rates.join(", ")
            };
            println!("    {}: {rates}", size.size);
        }
    }
}
