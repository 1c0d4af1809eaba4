//! The CLI's dataset reader and the browser's `parseLabels` give every labels file the
//! same verdict (issue 18: they were two readers that disagreed on `3.0` and on a
//! `frame_index` present on some entries only). Both now call `sutureformer-data`'s
//! reader; this test feeds both surfaces the same bytes — the fuzz corpus of `labels`
//! and hand-made cases at each rule of data-format.md §1 — and requires the same
//! outcome: the same entries, or a refusal of the same entry (or of the whole file).

use std::path::Path;

use sutureformer_core::geometry::FrameSize;
use sutureformer_data::dataset::{Dataset, DatasetError, TrajectoryId, TrajectoryRef};

/// What a surface made of a file: its entries `(frame, x, y, keyframe, confidence)`, or
/// the refused entry (`None`: the file as a whole).
#[derive(Debug, PartialEq)]
enum Verdict {
    Read(Vec<(u32, i64, i64, bool, f64)>),
    Refused(Option<usize>),
}

const W: u32 = 64;
const H: u32 = 48;

/// The CLI's reader: a loose clip whose frame size is declared (`--frame-size`), as the
/// browser's is the video's.
fn cli(dir: &Path, bytes: &[u8]) -> Verdict {
    let labels_path = dir.join("clip_labels.json");
    std::fs::write(&labels_path, bytes).unwrap();
    let r = TrajectoryRef {
        id: TrajectoryId {
            patient: "clip".into(),
            trajectory: "clip".into(),
        },
        dir: dir.to_path_buf(),
        labels_path,
    };
    let dataset = Dataset::loose(dir)
        .with_frame_size(FrameSize::new(W, H).unwrap())
        .unwrap();
    match dataset.load(&r, false) {
        Ok(t) => Verdict::Read(
            t.labels
                .iter()
                .enumerate()
                .map(|(i, l)| {
                    (
                        l.frame_index.unwrap_or(i as u32),
                        l.x,
                        l.y,
                        l.is_keyframe,
                        l.confidence,
                    )
                })
                .collect(),
        ),
        Err(DatasetError::Entry { index, .. }) => Verdict::Refused(Some(index)),
        Err(_) => Verdict::Refused(None),
    }
}

/// The browser's reader (`parseLabels` of the wasm API, natively).
fn page(bytes: &[u8]) -> Verdict {
    match sutureformer_wasm::labels::parse(bytes, FrameSize::new(W, H).unwrap()) {
        Ok(l) => Verdict::Read(
            l.entries
                .iter()
                .map(|e| (e.frame_index, e.x, e.y, e.is_keyframe, e.confidence))
                .collect(),
        ),
        Err(sutureformer_wasm::Error::Labels { index, .. }) => Verdict::Refused(index),
        Err(e) => panic!("a labels file refused as something else: {e}"),
    }
}

fn entry(x: &str, key: bool, extra: &str) -> String {
    format!(
        r#"{{"frame_file": "f.png", "pos_x": {x}, "pos_y": 5, "is_keyframe": {key}, "confidence": 1.0{extra}}}"#
    )
}

fn file(head: &str, entries: &[String]) -> Vec<u8> {
    format!(r#"{{{head}"labels": [{}]}}"#, entries.join(",")).into_bytes()
}

/// Hand-made files, each at one rule, with the verdict data-format.md §1 gives.
fn cases() -> Vec<(&'static str, Vec<u8>, Verdict)> {
    let two = |a: &str, b: &str| vec![entry(a, true, ""), entry(b, true, "")];
    vec![
        (
            "integral floats are integers",
            file("", &two("3.0", "4")),
            Verdict::Read(vec![(0, 3, 5, true, 1.0), (1, 4, 5, true, 1.0)]),
        ),
        (
            "a fractional coordinate",
            file("", &two("3.5", "4")),
            Verdict::Refused(Some(0)),
        ),
        (
            "frame_index on some entries only",
            file(
                "",
                &[
                    entry("1", true, r#", "frame_index": 3"#),
                    entry("2", true, ""),
                ],
            ),
            Verdict::Refused(Some(1)),
        ),
        (
            "frame_index on every entry",
            file(
                "",
                &[
                    entry("1", true, r#", "frame_index": 3"#),
                    entry("2", true, r#", "frame_index": 7"#),
                ],
            ),
            Verdict::Read(vec![(3, 1, 5, true, 1.0), (7, 2, 5, true, 1.0)]),
        ),
        (
            "a frame_index that does not increase",
            file(
                "",
                &[
                    entry("1", true, r#", "frame_index": 3"#),
                    entry("2", true, r#", "frame_index": 3"#),
                ],
            ),
            Verdict::Refused(Some(1)),
        ),
        (
            "a point outside the frame",
            file("", &two("1", "64")),
            Verdict::Refused(Some(1)),
        ),
        (
            "no frame_file",
            file(
                "",
                &[
                    entry("1", true, "").replace(r#""frame_file": "f.png", "#, ""),
                    entry("2", true, ""),
                ],
            ),
            Verdict::Refused(Some(0)),
        ),
        (
            "one keyframe",
            file("", &[entry("1", true, ""), entry("2", false, "")]),
            Verdict::Refused(None),
        ),
        (
            "its own size, equal to the clip's",
            file(r#""width": 64, "height": 48, "#, &two("1", "2")),
            Verdict::Read(vec![(0, 1, 5, true, 1.0), (1, 2, 5, true, 1.0)]),
        ),
        (
            "its own size, not the clip's",
            file(r#""width": 100, "height": 48, "#, &two("1", "2")),
            Verdict::Refused(None),
        ),
        (
            "width without height",
            file(r#""width": 64, "#, &two("1", "2")),
            Verdict::Refused(None),
        ),
        (
            "not JSON",
            b"{\"labels\": [".to_vec(),
            Verdict::Refused(None),
        ),
        (
            "no labels array",
            b"{\"label\": []}".to_vec(),
            Verdict::Refused(None),
        ),
    ]
}

#[test]
fn hand_made_files_get_the_documented_verdict_on_both_surfaces() {
    let dir = tempfile::tempdir().unwrap();
    for (what, bytes, want) in cases() {
        assert_eq!(cli(dir.path(), &bytes), want, "CLI: {what}");
        assert_eq!(page(&bytes), want, "page: {what}");
    }
}

#[test]
fn the_fuzz_corpus_gets_one_verdict_on_both_surfaces() {
    let corpus = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fuzz/corpus/labels");
    let dir = tempfile::tempdir().unwrap();
    let mut files: Vec<_> = std::fs::read_dir(&corpus)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    assert!(!files.is_empty(), "{}: empty corpus", corpus.display());
    let mut read = 0;
    for path in &files {
        let input = std::fs::read(path).unwrap();
        // The target's first byte is its mode; the rest is the labels file.
        let Some((_, bytes)) = input.split_first() else {
            continue;
        };
        let (a, b) = (cli(dir.path(), bytes), page(bytes));
        assert_eq!(a, b, "{}", path.display());
        read += usize::from(matches!(a, Verdict::Read(_)));
    }
    // The corpus holds readable files (a verdict of "refused" everywhere would compare
    // nothing of the entries).
    assert!(read > 0, "no corpus file reads on a 64x48 clip");
}
