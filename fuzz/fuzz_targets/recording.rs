//! The recording reader on arbitrary bytes: MCAP records, chunk compression, channels and
//! their format versions, the recorded mission and every `/law/tick`, as replay and report
//! read them. A clear error, or what came before the damage, never a panic.
#![no_main]

use std::path::Path;

use cfbridge::flight_log::FlightLog;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = FlightLog::from_bytes(Path::new("fuzz.mcap"), data);
});
