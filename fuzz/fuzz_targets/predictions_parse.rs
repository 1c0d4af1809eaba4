//! `score`'s predictions format alone (`score::parse_predictions`), in memory: whatever it
//! accepts holds only finite points, and every refusal names the file. The `predictions`
//! target reads files and scores what it accepts.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use sutureformer_eval::score::parse_predictions;

fuzz_target!(|data: &[u8]| {
    let path = Path::new("predictions.json");
    match parse_predictions(data, path) {
        Ok(p) => {
            for (id, pts) in &p {
                for q in pts {
                    assert!(q.x.is_finite() && q.y.is_finite(), "{id}: accepted {q:?}");
                }
            }
        }
        Err(e) => {
            let text = e.to_string();
            assert!(
                text.contains("predictions.json"),
                "the error names the file: {text}"
            );
        }
    }
});
