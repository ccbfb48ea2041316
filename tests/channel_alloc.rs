//! Encoding, decoding, stream deframing and the sender's poll allocate nothing per frame
//! (checked with a counting global allocator).

mod alloc_counter;

use nfft::channel::frame::MAX_FRAME;
use nfft::channel::{decode, Deframer, Message, MixerUpdate, Uplink, UplinkConfig};
use nfft::model::{FactorTable, MotorFactors};

#[test]
fn hot_paths_allocate_nothing_per_frame() {
    let rows = [MotorFactors {
        throttle: 0.9,
        roll: 0.3,
        pitch: -0.3,
        yaw: 0.5,
    }; 8];
    let t = FactorTable::new(&rows).unwrap();
    let msg = Message::Mixer(MixerUpdate::full(&t, Some([0.1, 0.2, 0.3])));
    let mut out = [0u8; MAX_FRAME];
    let mut d = Deframer::default();
    let mut up = Uplink::new(UplinkConfig::default());
    up.set_table(&t).unwrap();
    alloc_counter::start();
    let mut frames = 0;
    for seq in 0..1000u32 {
        let n = msg.encode(seq as u8, &mut out).unwrap();
        assert!(decode(&out[..n]).is_ok());
        d.push(&out[..n], |_| frames += 1);
        let now = seq as u64 * 20;
        if let Some((fseq, fkind)) = up.poll(now).map(|f| (f[3], f[2])) {
            up.on_reply(
                now + 5,
                &Message::Ack {
                    seq: fseq,
                    kind: fkind,
                    status: 0,
                },
            );
        }
    }
    assert_eq!(alloc_counter::stop(), 0);
    assert_eq!(frames, 1000);
}
