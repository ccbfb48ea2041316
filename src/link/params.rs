//! The PARAM protocol client: reads named parameters with PARAM_REQUEST_READ and collects the
//! PARAM_VALUE answers, re-asking for the ones that did not come (UDP loses datagrams).

use std::collections::BTreeMap;
use std::time::Duration;

use mavlink::dialects::ardupilotmega::MavMessage;
use tokio::sync::broadcast::error::RecvError;
use tokio::time::{timeout_at, Instant};

use super::actor::{LinkError, LinkHandle};
use super::messages;

/// At most this many requests in flight: ArduPilot queues parameter replies and drops the
/// excess when its queue is full (GCS_Param.cpp keeps a small queue of requests).
const IN_FLIGHT: usize = 8;

/// Values read, and the names the vehicle never answered for (it may not have them at all:
/// ArduPilot ignores a read of an unknown name rather than say so).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ParamReadout {
    pub values: BTreeMap<String, f32>,
    pub missing: Vec<String>,
}

impl ParamReadout {
    pub fn get(&self, name: &str) -> Option<f32> {
        self.values.get(name).copied()
    }
}

#[derive(Debug, Clone, Copy)]
pub struct ParamTarget {
    pub system: u8,
    pub component: u8,
    /// How long to wait for one round of answers before asking again.
    pub round_timeout: Duration,
    pub rounds: u32,
}

impl Default for ParamTarget {
    fn default() -> Self {
        Self {
            system: 1,
            component: 1,
            round_timeout: Duration::from_millis(500),
            rounds: 4,
        }
    }
}

/// Reads `names`. Never fails for a missing parameter; only a closed link is an error.
pub async fn read_params(
    link: &LinkHandle,
    target: ParamTarget,
    names: &[String],
) -> Result<ParamReadout, LinkError> {
    let mut inbound = link.subscribe();
    let mut readout = ParamReadout::default();
    let mut wanted: Vec<String> = names.to_vec();
    for round in 0..target.rounds.max(1) {
        if wanted.is_empty() {
            break;
        }
        let before = wanted.len();
        for chunk in wanted.chunks(IN_FLIGHT) {
            for name in chunk {
                link.send(messages::param_request_read(
                    target.system,
                    target.component,
                    name,
                ))
                .await?;
            }
            let deadline = Instant::now() + target.round_timeout;
            let mut pending: Vec<&String> = chunk.iter().collect();
            while !pending.is_empty() {
                let Ok(r) = timeout_at(deadline, inbound.recv()).await else {
                    break;
                };
                match r {
                    Ok(frame) => {
                        if frame.header.system_id != u32::from(target.system) {
                            continue;
                        }
                        if let MavMessage::PARAM_VALUE(v) = &frame.message {
                            let name = messages::param_name(&v.param_id);
                            pending.retain(|p| **p != name);
                            if names.contains(&name) {
                                readout.values.insert(name, v.param_value);
                            }
                        }
                    }
                    Err(RecvError::Lagged(_)) => continue,
                    Err(RecvError::Closed) => return Err(LinkError::Closed),
                }
            }
        }
        wanted.retain(|n| !readout.values.contains_key(n));
        // A repeat round that brings nothing: the vehicle does not have these (ArduPilot stays
        // silent on unknown names), and asking again only delays the start.
        if round >= 1 && wanted.len() == before {
            break;
        }
    }
    readout.missing = wanted;
    Ok(readout)
}
