//! The link's hot path (frame decode, frame encode, telemetry ingest) allocates nothing per
//! frame, counted with a counting global allocator over a real SITL log.

mod alloc_counter;

use nfft::link::tlog::Tlog;
use nfft::link::{FrameDecoder, FrameEncoder};
use nfft::telemetry::{StreamMonitor, TelemetryIngest, ALL_STREAMS};

#[test]
fn decode_encode_and_ingest_allocate_nothing_per_frame() {
    let path = format!(
        "{}/tests/data/sitl/fwd5-m6-half.tlog",
        env!("CARGO_MANIFEST_DIR")
    );
    let tlog = Tlog::open(path).unwrap();
    let raw: Vec<(u64, Vec<u8>)> = tlog
        .raw_records()
        .take(20_000)
        .map(|r| (r.time_us, r.frame.to_vec()))
        .collect();
    let mut decoder = FrameDecoder::new(Some(1));
    let mut encoder = FrameEncoder::new(1, 191);
    let mut ingest = TelemetryIngest::new(StreamMonitor::new(&ALL_STREAMS, raw[0].0, 500_000));

    alloc_counter::start();
    let mut frames = 0u64;
    let mut samples = 0u64;
    let mut bytes_out = 0usize;
    for (time_us, bytes) in &raw {
        decoder.push(bytes);
        while let Some(frame) = decoder.next_frame() {
            frames += 1;
            if ingest.step(*time_us, &frame.message).is_some() {
                samples += 1;
            }
            bytes_out += encoder.encode(&frame.message).len();
        }
    }
    let allocs = alloc_counter::stop();
    println!(
        "{frames} frames, {samples} samples, {bytes_out} bytes re-encoded: {allocs} allocations"
    );
    assert!(frames > 19_000 && samples > 15_000);
    assert_eq!(allocs, 0);
}
