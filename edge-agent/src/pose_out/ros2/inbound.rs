//! The loop every subscription the edge takes in runs (the robot's odometry, its IMU): each
//! message is handed to the source it feeds; what the source refuses is logged, one line in a
//! hundred; the loop ends when the source is gone.

use futures::StreamExt;
use ros2_client::dds::Subscription;
use serde::de::DeserializeOwned;

/// What a source did with one message.
pub enum Taken {
    /// Used.
    Used,
    /// Not used, and why.
    Refused(&'static str),
    /// The source is gone: stop.
    Closed,
}

/// Hands every message of `sub` (on `topic`; `what` names its kind in the log) to `take` until
/// it answers [`Taken::Closed`] or the subscription ends.
pub async fn receive_each<M: DeserializeOwned + 'static>(
    sub: Subscription<M>,
    topic: &str,
    what: &'static str,
    mut take: impl FnMut(&M) -> Taken,
) {
    let stream = sub.async_stream();
    futures::pin_mut!(stream);
    let mut dropped = 0u64;
    while let Some(message) = stream.next().await {
        let why = match message {
            Ok((m, _)) => match take(&m) {
                Taken::Used => continue,
                Taken::Closed => return,
                Taken::Refused(why) => why,
            },
            Err(e) => {
                tracing::warn!(topic, what, error = ?e, "message not read");
                continue;
            }
        };
        if dropped.is_multiple_of(100) {
            tracing::warn!(topic, what, why, dropped, "message dropped");
        }
        dropped += 1;
    }
}
