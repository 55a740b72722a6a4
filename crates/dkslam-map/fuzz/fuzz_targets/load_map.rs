//! Fuzzes the map loader: arbitrary bytes as a whole file, and as a payload behind a valid
//! header and checksum (so mutations reach the parser and the invariant check instead of
//! stopping at the checksum). Loading must never panic; a map that loads must pass its
//! invariant check and survive a save/load round trip unchanged.
#![no_main]

use std::path::Path;

use dkslam_map::{fuzzing, Map};
use libfuzzer_sys::fuzz_target;

fn loads(bytes: &[u8]) {
    let path = Path::new("fuzz-input");
    if let Ok(map) = Map::from_bytes(bytes, path) {
        if let Err(e) = map.check() {
            panic!("a loaded map breaks an invariant: {e}");
        }
        let again = Map::from_bytes(&map.to_bytes(), path).expect("a loaded map reloads");
        assert!(again == map, "round trip changed the map");
    }
}

fuzz_target!(|data: &[u8]| {
    loads(data);
    // Seeds hold whole saved maps; their payload behind a fresh envelope, with the BoW flag
    // either way, reaches the parser.
    let payload = fuzzing::payload(data).unwrap_or(data);
    loads(&fuzzing::wrap(payload, false));
    loads(&fuzzing::wrap(payload, true));
    loads(&fuzzing::wrap(data, false));
});
