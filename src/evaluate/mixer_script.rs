//! What lua/nfft_mixer.lua does with the bridge's output, in-process: a mixer table or a
//! revert reaches `Motors_dynamic:load_factors` and a feed-forward reaches
//! `poscontrol:set_posvelaccel_offset(0, 0, a)`, both on the script's 10 ms loop (LOOP_MS),
//! a fixed latency after the bridge produced them. The table arrives 12-bit packed
//! (`channel::uplink::quantised`) and the feed-forward is re-issued every loop (FF_REFRESH_MS):
//! AC_PosControl advances its offset target as a trajectory, so a held acceleration must be
//! reset each loop.

use std::collections::VecDeque;

use nalgebra::Vector3;

use crate::channel::uplink::quantised;
use crate::model::FactorTable;
use crate::sim::SimVehicle;

/// lua/nfft_mixer.lua's LOOP_MS.
pub const SCRIPT_LOOP_US: u64 = 10_000;

/// NFFT_FF_MAX's default: the script refuses a feed-forward beyond this on any NED axis.
pub const SCRIPT_FF_MAX_MPS2: f64 = 5.0;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UplinkModel {
    /// From the estimate that produced a command to the script holding it: one telemetry
    /// period (the sample reaching the bridge) plus the frame's time on the link, ms.
    pub latency_ms: f64,
}

impl Default for UplinkModel {
    fn default() -> Self {
        // 10 ms: one 100 Hz SERVO_OUTPUT_RAW period; + 5 ms: a 60-byte frame at 115200 baud.
        UplinkModel { latency_ms: 15.0 }
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Command {
    Table(FactorTable),
    Nominal,
    Feedforward(Vector3<f64>),
}

/// The script's side: commands in flight, then applied on its loop.
#[derive(Clone, Debug)]
pub struct MixerScript {
    latency_us: u64,
    nominal: FactorTable,
    queue: VecDeque<(u64, Command)>,
    next_loop_us: u64,
    feedforward: Option<Vector3<f64>>,
    last_ff_queued_us: Option<u64>,
    /// Every table loaded: simulated µs, whether it was the nominal one, the table as loaded.
    pub applied: Vec<(u64, bool, FactorTable)>,
}

impl MixerScript {
    pub fn new(model: &UplinkModel, nominal: FactorTable) -> Self {
        MixerScript {
            latency_us: (model.latency_ms.max(0.0) * 1000.0).round() as u64,
            nominal,
            queue: VecDeque::new(),
            next_loop_us: 0,
            feedforward: None,
            last_ff_queued_us: None,
            applied: Vec::new(),
        }
    }

    /// A mixer the bridge sent at `now_us`; `nominal` is a revert.
    pub fn send_table(&mut self, now_us: u64, table: &FactorTable, nominal: bool) {
        let c = if nominal {
            Command::Nominal
        } else {
            Command::Table(quantised(table))
        };
        self.queue.push_back((now_us + self.latency_us, c));
    }

    /// A feed-forward the bridge sent at `now_us`. The script uses at most one a loop, so newer
    /// ones within a loop period replace nothing already on the wire.
    pub fn send_feedforward(&mut self, now_us: u64, accel_ned_mps2: Vector3<f64>) {
        if self
            .last_ff_queued_us
            .is_some_and(|t| now_us < t + SCRIPT_LOOP_US)
        {
            return;
        }
        self.last_ff_queued_us = Some(now_us);
        self.queue.push_back((
            now_us + self.latency_us,
            Command::Feedforward(accel_ned_mps2),
        ));
    }

    /// Runs the script's loop when it is due: applies what has arrived, refreshes the offset.
    pub fn step(&mut self, sim: &mut SimVehicle) {
        let now = sim.time_us();
        if now < self.next_loop_us {
            return;
        }
        self.next_loop_us = now + SCRIPT_LOOP_US;
        while let Some(&(at, c)) = self.queue.front() {
            if at > now {
                break;
            }
            self.queue.pop_front();
            match c {
                Command::Table(t) => {
                    if sim.set_factor_table(t) {
                        self.applied.push((now, false, t));
                    }
                }
                Command::Nominal => {
                    if sim.set_factor_table(self.nominal) {
                        self.applied.push((now, true, self.nominal));
                    }
                }
                // read_ff: a non-finite or out-of-bounds value is refused, the last one stays.
                Command::Feedforward(a) => {
                    if a.iter()
                        .all(|v| v.is_finite() && v.abs() <= SCRIPT_FF_MAX_MPS2)
                    {
                        self.feedforward = Some(a);
                    }
                }
            }
        }
        if let Some(a) = self.feedforward {
            sim.set_posvelaccel_offset(Vector3::zeros(), Vector3::zeros(), a);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::evaluate::EvalSetup;
    use crate::sim::SimVehicleConfig;

    #[test]
    fn commands_land_on_the_first_script_loop_after_the_latency() {
        let vehicle = EvalSetup::shipped().unwrap().vehicle;
        let mut sim = SimVehicle::new(vehicle, SimVehicleConfig::default());
        let nominal = *sim.fc().mixer.factors();
        let mut script = MixerScript::new(&UplinkModel { latency_ms: 15.0 }, nominal);
        let mut table = nominal;
        table.rows_mut()[0].throttle = 0.5;
        let sent_us = sim.time_us();
        script.send_table(sent_us, &table, false);
        script.send_feedforward(sent_us, Vector3::new(0.5, 0.0, 0.0));
        // A second feed-forward within one loop is not sent again.
        script.send_feedforward(sent_us + 1000, Vector3::new(9.0, 0.0, 0.0));
        let mut loaded_us = None;
        for _ in 0..120 {
            script.step(&mut sim);
            if loaded_us.is_none() && sim.fc().mixer.factors().rows()[0].throttle == 0.5 {
                loaded_us = Some(sim.time_us());
            }
            sim.step();
        }
        let t = loaded_us.expect("table loaded") - sent_us;
        assert!(
            (15_000..15_000 + SCRIPT_LOOP_US).contains(&t),
            "loaded {t} µs after"
        );
        assert_eq!(script.applied.len(), 1);
        assert!(!script.applied[0].1);
        let (_, _, a) = sim.fc().position.offset_targets();
        assert_eq!(a, Vector3::new(0.5, 0.0, 0.0));
        // Beyond NFFT_FF_MAX the script refuses it and keeps the last one.
        script.send_feedforward(sim.time_us(), Vector3::new(0.0, 6.0, 0.0));
        for _ in 0..60 {
            script.step(&mut sim);
            sim.step();
        }
        let (_, _, a) = sim.fc().position.offset_targets();
        assert_eq!(a, Vector3::new(0.5, 0.0, 0.0));
        script.send_table(sim.time_us(), &table, true);
        for _ in 0..60 {
            script.step(&mut sim);
            sim.step();
        }
        assert_eq!(
            *sim.fc().mixer.factors(),
            nominal,
            "a revert restores the nominal table"
        );
    }
}
