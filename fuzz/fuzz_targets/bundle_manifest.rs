//! A bundle's `model.json` alone (`sutureformer_bundle::Manifest::parse`: format version,
//! guidance mode, setting, extrapolator and its `kinematic.safetensors` entry, `delta_max`,
//! the files table), with no other file. What it accepts must satisfy what `Bundle::verify`
//! relies on. The `bundle` target verifies whole bundles.
#![no_main]

use libfuzzer_sys::fuzz_target;
use sutureformer_bundle::{FILES, KINEMATIC_FILE, Manifest};
use sutureformer_core::guide::KINEMATIC;

fuzz_target!(|data: &[u8]| {
    match Manifest::parse(data) {
        Ok(m) => {
            assert!(m.delta_max.is_finite() && m.delta_max > 0.0);
            for f in FILES {
                assert!(m.file(f).is_some(), "{f} not listed");
            }
            let kinematic = m.file(KINEMATIC_FILE).is_some();
            assert_eq!(kinematic, m.extrapolator == KINEMATIC);
            assert!(!kinematic || m.format_version >= 2);
        }
        Err(e) => {
            let _ = e.to_string();
        }
    }
});
