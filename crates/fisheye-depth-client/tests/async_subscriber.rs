//! The async subscriber against a real iceoryx2 publisher (bare iceoryx2 calls in
//! `common/publisher.rs`): each test opens its services under its own prefix, so the tests run
//! in parallel. No test asserts a time; the timeouts only bound how long a broken test hangs.

#[path = "common/publisher.rs"]
mod publisher;

use std::future::{poll_fn, Future as _};
use std::sync::mpsc;
use std::task::Poll;
use std::time::Duration;

use fisheye_depth_client::wire::WireError;
use fisheye_depth_client::{AsyncDepthSubscriber, Client, ClientError, DepthStream};
use futures_util::StreamExt as _;
use publisher::{unique_prefix, DepthPublisher, CAMERA};
use tokio::time::timeout;

/// Generous: only a bound on how long a broken test hangs, never an assertion.
const DEADLINE: Duration = Duration::from_secs(20);
/// One wait of a test that waits for a state (connected or not), a bound of one slice only.
const SLICE: Duration = Duration::from_millis(200);

fn subscriber(prefix: &str) -> (Client, AsyncDepthSubscriber) {
    let client = Client::new(prefix).expect("client");
    let depth = client.depth(CAMERA).expect("subscriber").into_async();
    (client, depth)
}

async fn next(depth: &mut AsyncDepthSubscriber) -> u64 {
    let message = timeout(DEADLINE, depth.recv_async())
        .await
        .expect("a message before the deadline")
        .expect("recv");
    message.header().sequence
}

#[tokio::test]
#[allow(clippy::float_cmp)] // the values compared are copied through, not computed
async fn recv_async_gets_each_message_in_order_as_it_is_sent() {
    let prefix = unique_prefix("recv-async");
    let publisher = DepthPublisher::new(&prefix);
    let (_client, mut depth) = subscriber(&prefix);
    assert!(depth.is_connected());
    // The publisher sends the next message only when the test has the previous one, so each
    // receive waits on an empty queue and is woken by the notification.
    let (ack, acks) = mpsc::channel::<()>();
    let sender = std::thread::spawn(move || {
        for sequence in 0..5 {
            publisher.send(sequence, sequence as f32);
            if acks.recv().is_err() {
                break;
            }
        }
    });
    for expected in 0..5 {
        let message = timeout(DEADLINE, depth.recv_async())
            .await
            .expect("a message before the deadline")
            .expect("recv");
        assert_eq!(message.header().sequence, expected);
        assert!(message.data().iter().all(|&v| v == expected as f32));
        ack.send(()).expect("the sender waits");
    }
    sender.join().expect("sender");
    let stats = depth.stats();
    assert_eq!(
        (stats.received, stats.lost, stats.invalid),
        (5, 0, 0),
        "{stats:?}"
    );
}

/// With tokio's clock stopped (and a busy task keeping it from advancing on its own) the
/// subscriber's timer cannot fire: a message still arriving shows that the listener's
/// notification woke the task, not the timer.
#[tokio::test(start_paused = true)]
async fn the_listener_wakes_the_receiver_without_the_timer() {
    let prefix = unique_prefix("wake");
    let publisher = DepthPublisher::new(&prefix);
    let (_client, mut depth) = subscriber(&prefix);
    let busy = tokio::spawn(async {
        loop {
            tokio::task::yield_now().await;
        }
    });
    // Real time, outside tokio's clock: gives up on a broken wake-up.
    let (give_up, gave_up) = tokio::sync::oneshot::channel::<()>();
    std::thread::spawn(move || {
        std::thread::sleep(DEADLINE);
        let _ = give_up.send(());
    });

    let mut recv = std::pin::pin!(depth.recv_async());
    let first = poll_fn(|cx| Poll::Ready(recv.as_mut().poll(cx).is_pending())).await;
    assert!(first, "nothing was sent yet");
    let sender = std::thread::spawn(move || {
        publisher.send(0, 1.0);
        publisher
    });
    let message = tokio::select! {
        message = recv => message.expect("recv"),
        _ = gave_up => panic!("the notification did not wake the receiver"),
    };
    assert_eq!(message.header().sequence, 0);
    drop(message);
    busy.abort();
    drop(sender.join().expect("sender"));
}

#[tokio::test]
async fn the_stream_yields_messages_in_order_and_goes_on_after_an_invalid_one() {
    let prefix = unique_prefix("stream");
    let publisher = DepthPublisher::new(&prefix);
    let (_client, mut depth) = subscriber(&prefix);
    publisher.send(0, 1.0);
    // A header that disagrees with its payload (its sequence number is not trusted either).
    publisher.send_with_width(99, 1.0, publisher::WIDTH + 1);
    publisher.send(1, 2.0);
    publisher.send(2, 3.0);

    let first = timeout(DEADLINE, depth.next()).await.expect("deadline");
    assert_eq!(first.expect("an item").expect("valid").header().sequence, 0);
    let refused = timeout(DEADLINE, depth.next()).await.expect("deadline");
    let error = refused.expect("an item").expect_err("refused");
    assert!(
        matches!(
            error,
            ClientError::InvalidMessage {
                source: WireError::PayloadLength { .. },
                ..
            }
        ),
        "{error:?}"
    );
    let mut sequences = Vec::new();
    while sequences.len() < 2 {
        let item = timeout(DEADLINE, depth.next()).await.expect("deadline");
        sequences.push(item.expect("an item").expect("valid").header().sequence);
    }
    assert_eq!(sequences, [1, 2]);
    let stats = depth.stats();
    assert_eq!(
        (stats.received, stats.invalid, stats.lost),
        (3, 1, 0),
        "{stats:?}"
    );
}

#[tokio::test]
async fn losses_and_skips_are_counted() {
    let prefix = unique_prefix("losses");
    let publisher = DepthPublisher::new(&prefix);
    let client = Client::new(&prefix).expect("client");
    let mut depth = client
        .subscribe_with_buffer::<DepthStream>(CAMERA, 2)
        .expect("subscriber")
        .into_async();
    publisher.send(0, 0.0);
    assert_eq!(next(&mut depth).await, 0);
    // Six sent while the subscriber does not read: its queue of two keeps the newest two.
    for sequence in 1..=6 {
        publisher.send(sequence, 0.0);
    }
    assert_eq!(next(&mut depth).await, 5);
    assert_eq!(next(&mut depth).await, 6);
    assert_eq!(depth.stats().lost, 4, "{:?}", depth.stats());
    // A gap in the sequence numbers is a loss too.
    publisher.send(9, 0.0);
    assert_eq!(next(&mut depth).await, 9);
    assert_eq!(depth.stats().lost, 6, "{:?}", depth.stats());
    // recv_latest_async passes over the older of two queued messages.
    publisher.send(10, 0.0);
    publisher.send(11, 0.0);
    let latest = timeout(DEADLINE, depth.recv_latest_async())
        .await
        .expect("deadline")
        .expect("recv");
    assert_eq!(latest.header().sequence, 11);
    drop(latest);
    let stats = depth.stats();
    assert_eq!(
        (stats.received, stats.lost, stats.skipped),
        (6, 6, 1),
        "{stats:?}"
    );
}

/// Sends (with sequence numbers from `from`) until one arrives: a subscriber that is not
/// connected yet misses what is sent before it connects.
async fn send_until_received(
    publisher: &DepthPublisher,
    depth: &mut AsyncDepthSubscriber,
    from: u64,
) -> u64 {
    let start = std::time::Instant::now();
    let mut sequence = from;
    while start.elapsed() < DEADLINE {
        publisher.send(sequence, 0.0);
        sequence += 1;
        if let Ok(message) = timeout(SLICE, depth.recv_async()).await {
            return message.expect("recv").header().sequence;
        }
    }
    panic!("nothing arrived: {:?}", depth.stats());
}

#[tokio::test]
async fn a_subscriber_made_before_the_service_connects_when_it_starts() {
    let prefix = unique_prefix("late-service");
    let (_client, mut depth) = subscriber(&prefix);
    assert!(!depth.is_connected());
    let publisher = DepthPublisher::new(&prefix);
    send_until_received(&publisher, &mut depth, 0).await;
    assert!(depth.is_connected());
    assert_eq!(
        depth.stats().reconnects,
        0,
        "the first connection is no reconnection"
    );
}

#[tokio::test]
async fn it_reconnects_after_the_service_goes_away_and_comes_back() {
    let prefix = unique_prefix("reconnect");
    let first = DepthPublisher::new(&prefix);
    let (_client, mut depth) = subscriber(&prefix);
    first.send(0, 0.0);
    assert_eq!(next(&mut depth).await, 0);

    drop(first);
    // Waiting (on nothing) lets it notice that the publisher went away.
    let start = std::time::Instant::now();
    while depth.is_connected() && start.elapsed() < DEADLINE {
        let nothing = timeout(SLICE, depth.recv_async()).await;
        assert!(nothing.is_err(), "nothing was sent: {nothing:?}");
    }
    assert!(
        !depth.is_connected(),
        "still connected to a service without publisher"
    );

    let second = DepthPublisher::new(&prefix);
    let sequence = send_until_received(&second, &mut depth, 0).await;
    // In order after the reconnection too.
    second.send(sequence + 1, 0.0);
    assert_eq!(next(&mut depth).await, sequence + 1);
    let stats = depth.stats();
    assert_eq!(
        (stats.reconnects, stats.publisher_changes),
        (1, 1),
        "{stats:?}"
    );
}
