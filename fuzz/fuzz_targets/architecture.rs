//! `Architecture::from_json` (the `architecture` object of a bundle's manifest and of the
//! weights' `__metadata__`) on arbitrary text. Whatever it returns must answer `validate`
//! and every tensor query without panicking; a valid one has exactly `tensor_count`
//! tensors.
#![no_main]

use libfuzzer_sys::fuzz_target;
use sutureformer_core::model::Architecture;

fuzz_target!(|data: &[u8]| {
    let a = match Architecture::from_json(data, 0) {
        Ok(a) => a,
        Err(e) => {
            let _ = e.to_string();
            return;
        }
    };
    let valid = a.validate().is_ok();
    let count = a.tensor_count();
    for k in 0..count.min(1024) {
        let spec = a.tensor(k);
        assert!(!valid || spec.is_some(), "tensor {k} of {count} is missing");
    }
    if valid {
        assert!(a.tensor(count).is_none(), "a tensor past tensor_count");
    }
    let _ = (
        a.tensor(usize::MAX),
        a.n_convs(),
        a.d_head(),
        a.coord_in(),
        a.d_state(),
    );
});
