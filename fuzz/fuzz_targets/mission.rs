//! The mission parser and its checks on arbitrary text: a clear error or a mission, never a
//! panic; a mission that parses also goes through `cfbridge check`'s conditions.
#![no_main]

use cfbridge::mission::Mission;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(m) = Mission::parse(text, "fuzz.toml") {
        let _ = cfbridge::check::report_of(&m);
        let _ = cfbridge::check::refusal(&m);
    }
});
