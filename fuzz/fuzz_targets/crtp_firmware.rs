//! The virtual Crazyflie's CRTP decoders and services on arbitrary packets: a byte string cut
//! into frames (a length byte, then a header byte and up to 30 bytes of payload, as one radio
//! payload or one UDP datagram), each handed to a booted vehicle, unicast or broadcast, with
//! firmware ticks between them and its answers drained. Nothing may panic.
#![no_main]

use cfbridge_sim::crtp::Packet;
use cfbridge_sim::vehicle::{Vehicle, VehicleConfig};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let mut v = Vehicle::new(VehicleConfig::default());
    let mut out = Vec::new();
    let mut rest = data;
    while let Some((&len, tail)) = rest.split_first() {
        let n = usize::from(len & 0x1f).min(tail.len());
        let (frame, after) = tail.split_at(n);
        rest = after;
        if let Ok(pkt) = Packet::from_bytes(frame) {
            if len & 0x80 != 0 {
                v.receive_broadcast(&pkt);
            } else {
                v.receive(&pkt);
            }
        }
        // Bits 5 and 6: 0 to 3 ms of firmware time before the next frame.
        for _ in 0..(len >> 5) & 0x03 {
            v.step();
        }
        v.drain(&mut out);
        out.clear();
    }
    // A second of flight on whatever it was told.
    for _ in 0..1000 {
        v.step();
    }
});
