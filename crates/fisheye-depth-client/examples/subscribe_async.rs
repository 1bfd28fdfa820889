//! `subscribe_depth` in async form: subscribes to one camera's depth stream and its calibration
//! on one tokio task each (one thread for both) and prints statistics once a second.
//!
//! `cargo run -p fisheye-depth-client --features tokio --example subscribe_async -- [camera] [prefix] [seconds]`

use std::time::{Duration, Instant};

use fisheye_depth_client::{wire, AsyncDepthSubscriber, Client, ClientError};
use futures_util::StreamExt as _;

#[tokio::main(flavor = "current_thread")]
async fn main() -> Result<(), ClientError> {
    let mut args = std::env::args().skip(1);
    let camera = args.next().unwrap_or_else(|| "cam0".to_owned());
    let prefix = args
        .next()
        .unwrap_or_else(|| wire::SERVICE_PREFIX.to_owned());
    let seconds: u64 = args.next().and_then(|s| s.parse().ok()).unwrap_or(10);

    let client = Client::new(&prefix)?;
    let depth = client.depth(&camera)?.into_async();
    println!("subscribed to {}", depth.service_name());
    // The calibration as a `Stream`: the service keeps the current one, so it comes at once.
    let mut calibration = client.calibration(&camera)?.into_async();
    let calibration_task = tokio::spawn(async move {
        while let Some(message) = calibration.next().await {
            match message {
                Ok(message) => {
                    let c = message.data();
                    println!(
                        "calibration {:?}: {}x{} fx {:.1} fy {:.1}",
                        c.camera_name(),
                        c.width,
                        c.height,
                        c.fx_px,
                        c.fy_px
                    );
                }
                Err(error @ ClientError::InvalidMessage { .. }) => eprintln!("{error}"),
                Err(error) => return Err(error),
            }
        }
        Ok(())
    });

    let depth = tokio::time::timeout(Duration::from_secs(seconds), report_depth(depth)).await;
    calibration_task.abort();
    match depth {
        // The time is up: the normal end.
        Err(_elapsed) => Ok(()),
        Ok(result) => result,
    }
}

/// Receives depth maps until an error that is not one refused message.
async fn report_depth(mut depth: AsyncDepthSubscriber) -> Result<(), ClientError> {
    let mut last_report = Instant::now();
    let mut received_since = 0u64;
    loop {
        // Waits as long as it takes: woken by the daemon's notification, not by polling.
        match depth.recv_async().await {
            Ok(message) => {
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
            // A refused message is reported and the stream goes on.
            Err(error @ ClientError::InvalidMessage { .. }) => eprintln!("{error}"),
            Err(error) => return Err(error),
        }
    }
}
