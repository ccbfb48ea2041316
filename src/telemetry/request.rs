//! Asks the flight controller for the streams with MAV_CMD_SET_MESSAGE_INTERVAL and waits for
//! each COMMAND_ACK, falling back to the next message id when one is refused (an IMU stream
//! can be HIGHRES_IMU, RAW_IMU or SCALED_IMU, whichever the firmware serves).

use std::time::Duration;

use mavlink::dialects::ardupilotmega::{MavCmd, MavMessage, MavResult};
use mavlink::Message;
use tokio::sync::broadcast::error::RecvError;
use tokio::time::{timeout_at, Instant};

use super::streams::{interval_us, Stream, StreamError};
use crate::link::{messages, LinkError, LinkHandle};

#[derive(Debug, thiserror::Error)]
pub enum RequestError {
    #[error(transparent)]
    Link(#[from] LinkError),
    #[error(transparent)]
    Rate(#[from] StreamError),
    #[error("stream {stream}: the vehicle refused every message that could serve it ({tried})")]
    Refused { stream: &'static str, tried: String },
    #[error("stream {stream}: no COMMAND_ACK for SET_MESSAGE_INTERVAL({message}) after {tries} tries of {timeout_ms} ms")]
    NoAck {
        stream: &'static str,
        message: &'static str,
        tries: u32,
        timeout_ms: u128,
    },
}

/// A stream the vehicle agreed to send.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StreamGrant {
    pub stream: Stream,
    pub message_id: u32,
    pub message_name: &'static str,
    pub interval_us: u32,
}

#[derive(Debug, Clone, Copy)]
pub struct RequestTarget {
    pub system: u8,
    pub component: u8,
    pub ack_timeout: Duration,
    pub tries: u32,
}

fn message_name(id: u32) -> &'static str {
    MavMessage::default_message_from_id(id)
        .map(|m| m.message_name())
        .unwrap_or("unknown")
}

/// Requests every stream in `streams` at `rate_hz`. Sequential on purpose: COMMAND_ACK does
/// not say which message it acknowledges, so only one request is in flight at a time.
pub async fn request_streams(
    link: &LinkHandle,
    target: RequestTarget,
    streams: &[Stream],
    rate_hz: f64,
) -> Result<Vec<StreamGrant>, RequestError> {
    let interval = interval_us(rate_hz)?;
    let mut inbound = link.subscribe();
    let mut grants = Vec::with_capacity(streams.len());
    'streams: for &stream in streams {
        let mut tried = Vec::new();
        for &id in stream.request_candidates() {
            let name = message_name(id);
            let mut answered = None;
            for _ in 0..target.tries.max(1) {
                link.send(messages::set_message_interval(
                    target.system,
                    target.component,
                    id,
                    interval as f32,
                ))
                .await?;
                let deadline = Instant::now() + target.ack_timeout;
                while let Ok(r) = timeout_at(deadline, inbound.recv()).await {
                    match r {
                        Ok(frame) => {
                            if let MavMessage::COMMAND_ACK(ack) = &frame.message {
                                if ack.command == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL
                                    && frame.header.system_id == u32::from(target.system)
                                {
                                    answered = Some(ack.result);
                                    break;
                                }
                            }
                        }
                        Err(RecvError::Lagged(_)) => continue,
                        Err(RecvError::Closed) => return Err(LinkError::Closed.into()),
                    }
                }
                if answered.is_some() {
                    break;
                }
            }
            match answered {
                Some(MavResult::MAV_RESULT_ACCEPTED) => {
                    grants.push(StreamGrant {
                        stream,
                        message_id: id,
                        message_name: name,
                        interval_us: interval,
                    });
                    continue 'streams;
                }
                Some(result) => tried.push(format!("{name}: {result:?}")),
                None => {
                    return Err(RequestError::NoAck {
                        stream: stream.name(),
                        message: name,
                        tries: target.tries.max(1),
                        timeout_ms: target.ack_timeout.as_millis(),
                    })
                }
            }
        }
        return Err(RequestError::Refused {
            stream: stream.name(),
            tried: tried.join(", "),
        });
    }
    Ok(grants)
}
