//! Subscribes to one camera's depth stream and prints statistics once a second.
//!
//! `cargo run -p fisheye-depth-client --example subscribe_depth -- [camera] [prefix] [seconds]`

use std::time::{Duration, Instant};

use fisheye_depth_client::{wire, Client, ClientError};

fn main() -> Result<(), ClientError> {
    let mut args = std::env::args().skip(1);
    let camera = args.next().unwrap_or_else(|| "cam0".to_owned());
    let prefix = args
        .next()
        .unwrap_or_else(|| wire::SERVICE_PREFIX.to_owned());
    let seconds: u64 = args.next().and_then(|s| s.parse().ok()).unwrap_or(10);

    let client = Client::new(&prefix)?;
    let mut depth = client.depth(&camera)?;
    println!("subscribed to {}", depth.service_name());

    let end = Instant::now() + Duration::from_secs(seconds);
    let mut last_report = Instant::now();
    let mut received_since = 0u64;
    while Instant::now() < end {
        match depth.recv(Duration::from_millis(500)) {
            Ok(Some(message)) => {
                received_since += 1;
                if last_report.elapsed() >= Duration::from_secs(1) {
                    let header = message.header();
                    let values = message.data();
                    let valid = values.iter().filter(|v| v.is_finite()).count();
                    println!(
                        "seq {} {}x{} model {:?} valid {:.1}% | {:.1} msg/s | inference {:.1} ms | {:?}",
                        header.sequence,
                        header.width,
                        header.height,
                        header.model_id(),
                        100.0 * valid as f64 / values.len().max(1) as f64,
                        received_since as f64 / last_report.elapsed().as_secs_f64(),
                        header.inference_ns as f64 / 1e6,
                        depth.stats(),
                    );
                    received_since = 0;
                    last_report = Instant::now();
                }
            }
            Ok(None) if !depth.is_connected() => println!("waiting for {}", depth.service_name()),
            Ok(None) => {}
            // A refused message is reported and the stream goes on.
            Err(error @ ClientError::InvalidMessage { .. }) => eprintln!("{error}"),
            Err(error) => return Err(error),
        }
    }
    println!("final: {:?}", depth.stats());
    Ok(())
}
