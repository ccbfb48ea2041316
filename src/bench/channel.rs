//! `channel_encode_us` and `channel_decode_us`: one full 8-motor mixer frame with feed-forward,
//! the frame the bridge sends at 50 Hz (issue 5).

use super::{time_us, Report};
use crate::channel::frame::MAX_FRAME;
use crate::channel::{decode, Message, MixerUpdate};
use crate::model::{FactorTable, MotorFactors};
use std::hint::black_box;

fn octa_table() -> FactorTable {
    let mut rows = [MotorFactors::default(); 8];
    for (i, r) in rows.iter_mut().enumerate() {
        let a = (i as f32) * std::f32::consts::FRAC_PI_4;
        *r = MotorFactors {
            throttle: 1.0,
            roll: 0.5 * a.sin(),
            pitch: 0.5 * a.cos(),
            yaw: if i % 2 == 0 { 0.5 } else { -0.5 },
        };
    }
    FactorTable::new(&rows).expect("8 rows")
}

pub fn run(report: &mut Report) {
    let msg = Message::Mixer(MixerUpdate::full(&octa_table(), Some([0.1, -0.2, 0.3])));
    let mut out = [0u8; MAX_FRAME];
    let mut seq = 0u8;
    let encode = time_us(20_000, || {
        seq = seq.wrapping_add(1);
        let n = black_box(&msg).encode(seq, &mut out).unwrap_or(0);
        black_box(n);
    });
    report.insert_stats("channel_encode_us", encode);
    let n = msg.encode(0, &mut out).unwrap_or(0);
    let frame = out;
    let decode_stats = time_us(20_000, || {
        black_box(decode(black_box(&frame[..n])).ok());
    });
    report.insert_stats("channel_decode_us", decode_stats);
}
